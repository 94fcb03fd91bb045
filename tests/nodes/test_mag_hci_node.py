"""The mag_hci node in an in-process graph (replay -> mag_hci -> record) agrees with the offline
stage, is accurate against the simulator's truth; a bag without the sensors degrades with reasons."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.convert import gps_s_to_ns
from spin_att_nodes.io.gpstime import gps_to_ros_ns
from spin_att_nodes.io.typestore import ros_stamp_ns, stamp_ns
from spin_att_nodes.pipeline.mag_hci import MagHciStage
from spin_att_nodes.sim.scenario import load_scenario
from spin_att_nodes.sim.simulate import _sensor_messages, build_flight

BATCH = "/attitude/mag_hci/batch"
QUAT = "/attitude/mag_hci/quaternion"


@pytest.fixture(scope="module")
def sensor_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any, int]:
    """The default scenario's magnetometer, HCI, receiver and truth messages over 14 s (3 batches)."""
    sc = load_scenario("mica_ideal")
    sc = dataclasses.replace(sc, window=dataclasses.replace(sc.window, duration_s=14.0))
    flight = build_flight(sc)
    start_ns = gps_s_to_ns(sc.start_gps_s)
    path = tmp_path_factory.mktemp("mag_hci") / "bag"
    with BagWriter(path) as writer:
        for t_ns, topic, typename, msg, data in _sensor_messages(sc, flight, start_ns):
            if data is None:
                writer.write(topic, typename, msg, gps_to_ros_ns(t_ns))
            else:
                writer.write_raw(topic, typename, data, gps_to_ros_ns(t_ns))
    return path, flight, start_ns


def _offline(bag: Path, topics: set[str]) -> list[Any]:
    stage = MagHciStage()
    out = []
    with BagReader(bag) as reader:
        for topic, _, t_ns, msg in reader.messages(sorted(topics)):
            out.extend(stage.on_message(topic, msg, t_ns))
    return out + stage.finish()


def _batches(outputs: list[Any]) -> list[Any]:
    return [o.msg for o in outputs if o.topic == BATCH]


def test_offline_stage_is_accurate_and_honest(sensor_bag: tuple[Path, Any, int]) -> None:
    bag, flight, start_ns = sensor_bag
    out = _offline(bag, set(MagHciStage.input_topics))
    batches = _batches(out)
    assert len(batches) == 3
    for b in batches:
        assert b.converged, b.status_reason
        t_rel = (stamp_ns(b) - start_ns) * 1e-9
        q_true, w_true = flight.attitude(np.array([t_rel]))
        q0 = np.array([b.q0.x, b.q0.y, b.q0.z, b.q0.w])
        w0 = np.array([b.omega0_body_rad_s.x, b.omega0_body_rad_s.y, b.omega0_body_rad_s.z])
        err = np.concatenate([quat.attitude_error_body_rad(q0, q_true[0]), w0 - w_true[0]])
        assert np.degrees(np.linalg.norm(err[:3])) < 0.5
        nees = err @ np.linalg.solve(np.asarray(b.covariance).reshape(6, 6), err)
        assert nees < 22.5  # chi-square 6 dof, 99.9 %
        assert b.window_start_rel_s == -3.0 and b.window_end_rel_s == 3.0
    # one 20 Hz stream over the three windows [0, 14] s, each stamp once (pipeline/stream.py)
    t_q = [stamp_ns(o.msg) - start_ns for o in out if o.topic == QUAT]
    assert t_q == [k * 50_000_000 for k in range(281)]


def test_without_magnetometer_and_hci_every_batch_says_why(sensor_bag: tuple[Path, Any, int]) -> None:
    bag, _, _ = sensor_bag
    batches = _batches(_offline(bag, {"/nav/receiver_state"}))
    assert len(batches) == 3
    for b in batches:
        assert not b.converged
        assert b.status_reason == "0 magnetometer bins (< 10): magnetometer dropout; 0 HCI crossing(s) (< 2)"
        assert np.isnan(b.q0.w)
    assert _batches(_offline(bag, set())) == []


def test_node_in_the_graph_matches_the_offline_stage(ros_graph: Any, sensor_bag: tuple[Path, Any, int], tmp_path: Path) -> None:
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from spin_att_nodes.nodes.base import StageNode
    from spin_att_nodes.nodes.record import RecordNode
    from spin_att_nodes.nodes.replay import ReplayNode
    from spin_att_nodes.pipeline.mag_hci import MagHciConfig

    bag, _, _ = sensor_bag
    out = tmp_path / "out"
    ctx = ros_graph.context
    ros_graph.add(RecordNode(context=ctx, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("topics", value=[BATCH, QUAT]),
        Parameter("expect_end_from", value=["mag_hci"])]))
    node = ros_graph.add(StageNode(MagHciStage, MagHciConfig, "mag_hci", context=ctx))
    ros_graph.add(ReplayNode(context=ctx, parameter_overrides=[
        Parameter("bag", value=str(bag)), Parameter("topics", value=sorted(MagHciStage.input_topics)),
        Parameter("wait_for_subscribers", value=["*"])]))
    assert ros_graph.spin_until_done(timeout_s=120)
    want = _batches(_offline(bag, set(MagHciStage.input_topics)))
    with BagReader(out) as reader:
        got = [msg for _, _, _, msg in reader.messages([BATCH])]
        n_quat = sum(1 for _ in reader.messages([QUAT]))
    assert node.published == {BATCH: 3, QUAT: 281}  # one stream over [0, 14] s
    assert n_quat == 281
    assert len(got) == len(want) == 3
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose([g.q0.x, g.q0.y, g.q0.z, g.q0.w], [w.q0.x, w.q0.y, w.q0.z, w.q0.w], atol=1e-12)
        np.testing.assert_allclose(g.covariance, w.covariance, rtol=1e-9)
        assert g.converged == w.converged


def test_dropouts_and_bad_pulses_degrade_with_reasons(sensor_bag: tuple[Path, Any, int]) -> None:
    """Batch windows (bag time) [0, 6], [4, 10], [8, 14]: a spurious pulse at 1.5 s, the
    magnetometer silent from 4 to 8.5 s, and every HCI pulse after 8 s removed."""
    bag, flight, start_gps_ns = sensor_bag
    start_ns = gps_to_ros_ns(start_gps_ns)  # log times and stamps are ROS time
    stage = MagHciStage()
    out = []
    spurious_ns = start_ns + 1_500_000_000
    with BagReader(bag) as reader:
        for topic, _, t_ns, msg in reader.messages(sorted(MagHciStage.input_topics)):
            rel = (t_ns - start_ns) * 1e-9
            if (topic == "/mag/field" and 4.0 <= rel <= 8.5) or (topic == "/hci/crossings" and rel > 8.0):
                continue
            if topic == "/hci/crossings" and spurious_ns is not None and t_ns > spurious_ns:
                fake = type(msg)(header=type(msg.header)(stamp=type(msg.header.stamp)(
                    sec=spurious_ns // 1_000_000_000, nanosec=spurious_ns % 1_000_000_000), frame_id="body"),
                    sensor_id=msg.sensor_id, edge=msg.edge, boresight_body=msg.boresight_body,
                    timing_sigma_s=msg.timing_sigma_s)
                out.extend(stage.on_message(topic, fake, spurious_ns))
                spurious_ns = None
            out.extend(stage.on_message(topic, msg, t_ns))
    out.extend(stage.finish())
    b0, b1, b2 = _batches(out)
    assert b0.converged, b0.status_reason  # the spurious pulse was rejected
    q_true, _ = flight.attitude(np.array([3.0]))
    assert np.degrees(np.linalg.norm(quat.attitude_error_body_rad(
        np.array([b0.q0.x, b0.q0.y, b0.q0.z, b0.q0.w]), q_true[0]))) < 0.5
    assert b1.converged, b1.status_reason  # 1.5 s of magnetometer data is enough with the HCI
    assert not b2.converged
    assert b2.status_reason.startswith("0 HCI crossing(s) (< 2)")


def test_joint_node_in_the_graph_matches_the_offline_stage(ros_graph: Any, tmp_path: Path) -> None:
    """attitude_joint on the fixture bag's sensors and noisy true single differences (one batch)."""
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from spin_att_nodes.nodes.base import StageNode
    from spin_att_nodes.nodes.record import RecordNode
    from spin_att_nodes.nodes.replay import ReplayNode
    from spin_att_nodes.pipeline.mag_hci import SENSOR_TOPICS, JointAttitudeConfig, JointAttitudeStage
    from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth

    small = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
    msgs, truth = [], []
    with BagReader(small) as reader:
        for topic, typename, t_ns, msg in reader.messages([*SENSOR_TOPICS, "/truth/diff_phase"]):
            (truth if topic == "/truth/diff_phase" else msgs).append((topic, typename, t_ns, msg))
    phases = noisy_diff_phase_from_truth([m for *_, m in truth], 0.002, np.random.default_rng(7))
    t_end = stamp_ns(phases[0]) + 6_500_000_000
    msgs += [("/gnss/diff_phase", "spin_att_msgs/msg/DiffPhase", ros_stamp_ns(m), m) for m in phases if stamp_ns(m) < t_end]
    msgs.sort(key=lambda m: m[2])
    bag = tmp_path / "in"
    with BagWriter(bag) as writer:
        for topic, typename, t_ns, msg in msgs:
            writer.write(topic, typename, msg, t_ns)
    stage = JointAttitudeStage()
    want = [o.msg for topic, _, t_ns, msg in msgs for o in stage.on_message(topic, msg, t_ns)]
    want = [m for m in want + [o.msg for o in stage.finish()] if hasattr(m, "integer_ambiguities")]
    ctx, out = ros_graph.context, tmp_path / "out"
    ros_graph.add(RecordNode(context=ctx, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("topics", value=["/attitude/joint/batch"]),
        Parameter("expect_end_from", value=["attitude_joint"])]))
    ros_graph.add(StageNode(JointAttitudeStage, JointAttitudeConfig, "attitude_joint", context=ctx,
                            parameter_overrides=[Parameter("upstream", value=["replay"])]))
    ros_graph.add(ReplayNode(context=ctx, parameter_overrides=[
        Parameter("bag", value=str(bag)), Parameter("topics", value=sorted(JointAttitudeStage.input_topics)),
        Parameter("wait_for_subscribers", value=["*"])]))
    assert ros_graph.spin_until_done(timeout_s=120)
    with BagReader(out) as reader:
        got = [msg for _, _, _, msg in reader.messages(["/attitude/joint/batch"])]
    assert len(got) == len(want) == 1 and got[0].converged
    np.testing.assert_allclose(np.asarray(got[0].covariance), np.asarray(want[0].covariance), rtol=1e-9)
    assert (got[0].q0.x, got[0].q0.y, got[0].q0.z, got[0].q0.w) == (want[0].q0.x, want[0].q0.y, want[0].q0.z, want[0].q0.w)
