"""Per-field corruption of every message type the stages consume.

One message of the type (from bags/mica_small; SatTrack and DiffPhase from its /truth/ topics,
which have the same types as the tracker's and diff_phase's outputs) is corrupted in one field:
NaN, infinity, an extreme or zero integer, an empty or shortened sequence, an odd string, a stamp
at 0 or a day later. The corrupted message goes through the bytes (serialize, deserialize: what a
bag or DDS delivers) into the real stage, amid the real messages around it, run as ``process``
and the nodes run stages (an exception costs the message, as in ``pipeline/process.py``).

A case passes when the stage rejects the message with a clear error (a ``ValueError``, the
project's bad-input type) or accepts it and every output is well-formed: it serializes, and
what claims to be valid (a TRACKED track, a single difference without ``status_reason``, a
converged batch) holds only finite numbers. Any other exception type (IndexError, KeyError,
ZeroDivisionError, ...) is a bug that would leak to the user: it counts as a traceback.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from faultlib import SCALE, SMALL_BAG, Faults

from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.typestore import deserialize, serialize, typestore
from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage
from spin_att_nodes.pipeline.diff_phase import DiffPhaseConfig, DiffPhaseStage
from spin_att_nodes.pipeline.mag_hci import MagHciConfig, MagHciStage
from spin_att_nodes.pipeline.tracker import TrackerConfig, TrackerStage

RENAMED = {"/truth/tracks": "/gnss/tracks", "/truth/diff_phase": "/gnss/diff_phase"}
FAST_BATCH = {"max_restarts": 2}
FAST_MAG_HCI = {"screen_starts": 16, "lm_starts": 1}
"""Batch stages in these cases try few starts: the cases test input handling, not accuracy."""

# consumer stage, its window of mica_small (s), the topic corrupted, which of its messages
CASES: dict[str, tuple[Callable[[], Any], float, str, int]] = {
    "RfBurst": (lambda: TrackerStage(TrackerConfig()), 0.01, "/rf/bursts", 0),
    "GpsEphemeris": (lambda: DiffPhaseStage(DiffPhaseConfig()), 1.6, "/gps/ephemeris", 3),
    "ReceiverState": (lambda: DiffPhaseStage(DiffPhaseConfig()), 1.6, "/nav/receiver_state", 1),
    "SatTrack": (lambda: DiffPhaseStage(DiffPhaseConfig()), 1.6, "/gnss/tracks", 5),
    "DiffPhase": (lambda: AttitudeStage(dataclasses.replace(AttitudeConfig(), **FAST_BATCH)), 6.6,
                  "/gnss/diff_phase", 40),
    "MagneticField": (lambda: MagHciStage(dataclasses.replace(MagHciConfig(), **FAST_MAG_HCI)), 6.6, "/mag/field", 100),
    "HorizonCrossing": (lambda: MagHciStage(dataclasses.replace(MagHciConfig(), **FAST_MAG_HCI)), 6.6,
                        "/hci/crossings", 1),
    "ReceiverState (mag_hci)": (lambda: MagHciStage(dataclasses.replace(MagHciConfig(), **FAST_MAG_HCI)), 6.6,
                                "/nav/receiver_state", 3),
}
_INT_MAX = {"uint8": 255, "uint16": 65535, "uint32": 2**32 - 1, "int8": 127, "int32": 2**31 - 1}


def _corruptions(node: tuple[Any, Any]) -> dict[str, Callable[[Any], Any]]:
    """name -> function(old value) -> corrupted value, for one field definition."""
    kind, spec = node
    if kind.name == "NAME" and spec == "std_msgs/msg/Header":
        def stamp(sec: Callable[[int], int]) -> Callable[[Any], Any]:
            def f(h: Any) -> Any:
                h = copy.deepcopy(h)
                h.stamp.sec = sec(h.stamp.sec)
                return h
            return f
        return {"stamp 0": stamp(lambda s: 0), "stamp a day later": stamp(lambda s: s + 86400)}
    if kind.name == "NAME":  # a Vector3 / Quaternion: NaN in x
        def nan_x(v: Any) -> Any:
            v = copy.deepcopy(v)
            v.x = math.nan
            return v
        return {"nan x": nan_x}
    if kind.name == "BASE":
        name = spec[0]
        if name in ("float32", "float64"):
            return {"nan": lambda v: math.nan, "inf": lambda v: math.inf, "-1e30": lambda v: -1e30}
        if name == "string":
            return {"empty string": lambda v: "", "odd string": lambda v: "\u00ff/../\u2603"}
        if name == "bool":
            return {"flipped": lambda v: not v}
        return {"max": lambda v: _INT_MAX.get(name, 2**31 - 1), "zero": lambda v: 0}
    sub = spec[0][1][0]
    if kind.name == "ARRAY":
        return {"nan": lambda v: np.full(len(v), np.nan), "inf": lambda v: np.full(len(v), np.inf)}
    if sub == "string":
        return {"empty": lambda v: [], "one more": lambda v: [*v, "C"]}
    out: dict[str, Callable[[Any], Any]] = {"empty": lambda v: np.asarray(v)[:0], "one short": lambda v: np.asarray(v)[:-1]}
    if sub in ("float32", "float64"):
        out["nan"] = lambda v: np.full(len(v), np.nan)
    else:
        out["zeros"] = lambda v: np.zeros_like(np.asarray(v))
    return out


def _params() -> list[Any]:
    cases = []
    for label, (_, _, topic, _) in CASES.items():
        typename = _typename(topic)
        for field, node in typestore().fielddefs[typename][1]:
            kinds = list(_corruptions(node))
            for kind in kinds if SCALE > 1 else kinds[:1]:
                cases.append(pytest.param(label, field, kind, id=f"{label}-{field}-{kind}"))
    return cases


def _typename(topic: str) -> str:
    return {"/rf/bursts": "spin_att_msgs/msg/RfBurst", "/gps/ephemeris": "spin_att_msgs/msg/GpsEphemeris",
            "/nav/receiver_state": "spin_att_msgs/msg/ReceiverState", "/gnss/tracks": "spin_att_msgs/msg/SatTrack",
            "/gnss/diff_phase": "spin_att_msgs/msg/DiffPhase", "/mag/field": "sensor_msgs/msg/MagneticField",
            "/hci/crossings": "spin_att_msgs/msg/HorizonCrossing"}[topic]


_WINDOWS: dict[tuple[float, frozenset[str]], list[tuple[str, str, int, bytes]]] = {}


def _window(seconds: float, topics: frozenset[str]) -> list[tuple[str, str, int, bytes]]:
    key = (seconds, topics)
    if key not in _WINDOWS:
        with BagReader(SMALL_BAG) as reader:
            stop = reader.start_ns + round(seconds * 1e9)
            _WINDOWS[key] = [(RENAMED.get(t, t), ty, n, d) for t, ty, n, d in
                             reader.raw_messages([t for t in reader.topics if RENAMED.get(t, t) in topics], stop_ns=stop)]
    return _WINDOWS[key]


def _check_output(topic: str, typename: str, msg: Any) -> str:
    """'' when the output is well-formed, else what is wrong."""
    deserialize(serialize(msg, typename), typename)
    if typename.endswith("SatTrack") and int(msg.status) == 0:
        arrays = [msg.carrier_phase_cycles, msg.carrier_phase_sigma_cycles, msg.doppler_hz, msg.code_phase_chips]
        if not (math.isfinite(msg.cn0_dbhz) and all(np.all(np.isfinite(a)) for a in arrays)):
            return f"{topic}: a TRACKED track with non-finite values"
    if typename.endswith("DiffPhase") and not msg.status_reason:
        values = [msg.single_diff_range_m, msg.sigma_m, msg.los_eci, msg.t_rel_s]
        if not all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in values) or np.any(
                np.asarray(msg.sigma_m) < 0):  # (the truth tracks used here have sigma 0)
            return f"{topic}: a single difference without status_reason but with non-finite values or sigma < 0"
    if typename.endswith("AttitudeBatch") and msg.converged:
        q = [msg.q0.x, msg.q0.y, msg.q0.z, msg.q0.w, msg.omega0_body_rad_s.x, *msg.covariance]
        if not all(math.isfinite(v) for v in q):
            return f"{topic}: a converged batch with non-finite values"
    return ""


@pytest.mark.parametrize(("label", "field", "kind"), _params())
def test_corrupted_field(label: str, field: str, kind: str, faults: Faults) -> None:
    make, seconds, topic, index = CASES[label]
    stage = make()
    typename = _typename(topic)
    messages = _window(seconds, frozenset(stage.input_topics))
    target = [i for i, m in enumerate(messages) if m[0] == topic][index]
    node = dict(typestore().fielddefs[typename][1])[field]
    original = deserialize(messages[target][3], typename)
    bad = copy.deepcopy(original)
    setattr(bad, field, _corruptions(node)[kind](getattr(original, field)))
    try:
        wire = serialize(bad, typename)
    except Exception:  # not representable on the wire (e.g. a fixed array of the wrong length)
        faults.clear_error()
        return
    errors: list[BaseException] = []
    outputs: list[Any] = []
    for i, (t, ty, t_ns, data) in enumerate(messages):
        try:
            msg = deserialize(wire if i == target else data, ty)
            outputs += stage.on_message(t, msg, t_ns)
        except Exception as exc:  # as the runners: the message is dropped
            if i != target:
                raise
            errors.append(exc)
    outputs += stage.finish()
    for exc in errors:
        if not isinstance(exc, ValueError):
            faults.fail("traceback", f"{type(exc).__name__}: {exc}")
    problems = [p for out in outputs if (p := _check_output(out.topic, out.typename, out.msg))]
    if problems:
        faults.fail("silent loss", problems[0])
    if errors:
        faults.clear_error(str(errors[0]))
    else:
        faults.complete()
