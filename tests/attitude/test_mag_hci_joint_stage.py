"""JointAttitudeStage on the fixture bag: the magnetometer and HCI rows tighten the GPS batch,
the result does not depend on how the topics interleave, and without the sensors it is the GPS
batch."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.pipeline.attitude import AttitudeStage
from spin_att_nodes.pipeline.mag_hci import SENSOR_TOPICS, JointAttitudeStage
from spin_att_nodes.pipeline.stage import Output
from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"


@pytest.fixture(scope="module")
def streams() -> tuple[list[tuple[str, Any]], list[tuple[str, Any]]]:
    """(phase messages, sensor messages) of the fixture bag, each in stamp order."""
    sensors, truth = [], []
    with BagReader(SMALL_BAG) as reader:
        for topic, _, _, msg in reader.messages([*SENSOR_TOPICS, "/truth/diff_phase"]):
            (truth if topic == "/truth/diff_phase" else sensors).append((topic, msg))
    phases = noisy_diff_phase_from_truth([m for _, m in truth], 0.002, np.random.default_rng(7))
    # the first 6.5 s: one whole batch window (the second, 4..10 s, is left open and not solved)
    t_end = stamp_ns(phases[0]) + 6_500_000_000
    return [("/gnss/diff_phase", m) for m in phases if stamp_ns(m) < t_end], sensors


def _run(stage: Any, messages: list[tuple[str, Any]]) -> list[Output]:
    out: list[Output] = []
    for topic, msg in messages:
        out += stage.on_message(topic, msg, stamp_ns(msg))
    return out + stage.finish()


def _batches(outputs: list[Output], topic: str) -> list[Any]:
    return [o.msg for o in outputs if o.topic == topic]


def test_joint_batches_are_tighter_and_order_independent(streams: Any) -> None:
    phases, sensors = streams
    gps = _batches(_run(AttitudeStage(), phases), "/attitude/batch")
    merged = sorted(phases + sensors, key=lambda tm: stamp_ns(tm[1]))
    joint = _batches(_run(JointAttitudeStage(), merged), "/attitude/joint/batch")
    sensors_first = _batches(_run(JointAttitudeStage(), sensors + phases), "/attitude/joint/batch")
    assert len(joint) == len(gps) == 1
    for j, g, s in zip(joint, gps, sensors_first, strict=True):
        assert j.converged and g.converged, (j.status_reason, g.status_reason)
        assert stamp_ns(j) == stamp_ns(g)
        cj, cg = np.asarray(j.covariance).reshape(6, 6), np.asarray(g.covariance).reshape(6, 6)
        assert np.all(np.diag(cj)[:3] < np.diag(cg)[:3])  # the field adds attitude information
        assert j.num_measurements == g.num_measurements  # the phase rows; extra rows are models
        np.testing.assert_array_equal(np.asarray(s.covariance), np.asarray(j.covariance))
        assert (s.q0.x, s.q0.y, s.q0.z, s.q0.w) == (j.q0.x, j.q0.y, j.q0.z, j.q0.w)


def test_without_sensors_the_joint_batch_is_the_gps_batch(streams: Any) -> None:
    phases, _ = streams
    gps = _run(AttitudeStage(), phases)
    joint = _run(JointAttitudeStage(), phases)
    assert [o.topic for o in joint] == [o.topic.replace("/attitude/", "/attitude/joint/") for o in gps]
    for j, g in zip(_batches(joint, "/attitude/joint/batch"), _batches(gps, "/attitude/batch"), strict=True):
        assert (j.q0.x, j.q0.y, j.q0.z, j.q0.w, j.cost) == (g.q0.x, g.q0.y, g.q0.z, g.q0.w, g.cost)
