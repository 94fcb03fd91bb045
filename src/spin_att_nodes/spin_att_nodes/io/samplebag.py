"""Deterministic sample messages of any registered type, and a sample bag of every graph topic.

Plumbing fixtures for the bag I/O, replay and record (tests and the interim ``make demo``):
the field values are random (from a seeded ``numpy.random.Generator``) and mean nothing
physically. ``python -m spin_att_nodes.io.samplebag OUT [--messages N] [--seed S]`` writes one.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, cast

import numpy as np

from spin_att_nodes.io.bag import BagWriter
from spin_att_nodes.io.typestore import header, msg_type, ros_stamp_ns, typestore

GPS_T0_NS = 1_400_000_000 * 1_000_000_000
"""Sample start time (GPS ns, 2024-05-17 16:53:20 GPS)."""
SAMPLE_TOPICS: dict[str, str] = {
    "/rf/bursts": "spin_att_msgs/msg/RfBurst",
    "/gps/ephemeris": "spin_att_msgs/msg/GpsEphemeris",
    "/nav/receiver_state": "spin_att_msgs/msg/ReceiverState",
    "/mag/field": "sensor_msgs/msg/MagneticField",
    "/hci/crossings": "spin_att_msgs/msg/HorizonCrossing",
    "/gnss/tracks": "spin_att_msgs/msg/SatTrack",
    "/gnss/diff_phase": "spin_att_msgs/msg/DiffPhase",
    "/attitude/batch": "spin_att_msgs/msg/AttitudeBatch",
    "/attitude/quaternion": "geometry_msgs/msg/QuaternionStamped",
    "/attitude/angular_velocity": "geometry_msgs/msg/Vector3Stamped",
}
"""One topic per message type on the graph's edges (the types of docs/architecture.md)."""

_INT_RANGES = {
    "bool": (0, 2),
    "int8": (-128, 128),
    "uint8": (0, 256),
    "byte": (0, 256),
    "char": (0, 256),
    "int16": (-(2**15), 2**15),
    "uint16": (0, 2**16),
    "int32": (-(2**31), 2**31),
    "uint32": (0, 2**32),
    "int64": (-(2**62), 2**62),
    "uint64": (0, 2**63),
}
_DTYPES = {"byte": "uint8", "char": "uint8"}


def _base_array(name: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if name in ("float32", "float64"):
        return rng.normal(size=n).astype(name)
    lo, hi = _INT_RANGES[name]
    return rng.integers(lo, hi, size=n).astype(bool if name == "bool" else _DTYPES.get(name, name))


def _value(node: tuple[Any, Any], rng: np.random.Generator, seq_len: int) -> Any:
    kind, spec = node
    if kind.name == "BASE":
        name = spec[0]
        if name == "string":
            return "".join(rng.choice(list("abcdefgh"), size=int(rng.integers(0, 9))))
        value = _base_array(name, 1, rng)[0]
        return bool(value) if name == "bool" else value.item()
    if kind.name == "NAME":
        return random_message(spec, rng, seq_len)
    sub, length = spec
    n = length if kind.name == "ARRAY" else int(rng.integers(0, seq_len + 1))
    if sub[0].name == "BASE" and sub[1][0] != "string":
        return _base_array(sub[1][0], n, rng)
    return [_value(sub, rng, seq_len) for _ in range(n)]


def random_message(typename: str, rng: np.random.Generator, seq_len: int = 8) -> Any:
    """A typestore message of ``typename`` with every field random (sequences up to ``seq_len``)."""
    fields = typestore().fielddefs[typename][1]
    return msg_type(typename)(**{name: _value(node, rng, seq_len) for name, node in fields})


def _as_array(value: Any) -> np.ndarray:
    if isinstance(value, (bytes, bytearray)):
        return np.frombuffer(value, np.uint8)
    return np.asarray(value)


def field_differences(a: Any, b: Any, typename: str, prefix: str = "") -> list[str]:
    """Paths of the fields where messages ``a`` and ``b`` of ``typename`` differ (empty = equal).

    Works across message classes (a typestore message against an rclpy one): arrays, lists,
    ``array.array`` and numpy values are compared by value, nested messages field by field.
    """
    diffs: list[str] = []
    for name, node in typestore().fielddefs[typename][1]:
        path = f"{prefix}{name}"
        va, vb = getattr(a, name), getattr(b, name)
        kind, spec = cast(tuple[Any, Any], node)  # rosbags' field tuple: (Nodetype, type spec)
        if kind.name == "NAME":
            diffs += field_differences(va, vb, spec, f"{path}.")
        elif kind.name in ("ARRAY", "SEQUENCE") and spec[0][0].name == "NAME":
            if len(va) != len(vb):
                diffs.append(path)
            else:
                for i, (ea, eb) in enumerate(zip(va, vb, strict=True)):
                    diffs += field_differences(ea, eb, spec[0][1], f"{path}[{i}].")
        elif kind.name in ("ARRAY", "SEQUENCE") and spec[0][1][0] == "string":
            if list(va) != list(vb):
                diffs.append(path)
        elif kind.name in ("ARRAY", "SEQUENCE"):
            if not np.array_equal(_as_array(va), _as_array(vb)):
                diffs.append(path)
        elif va != vb:
            diffs.append(path)
    return diffs


def sample_messages(n_messages: int, seed: int = 0, seq_len: int = 8) -> list[tuple[str, str, int, Any]]:
    """``n_messages`` (topic, typename, log_time_ns, msg), cycling over :data:`SAMPLE_TOPICS`.

    Log times are distinct and increasing (1 ms apart, ROS time); every header stamp equals its log time.
    """
    rng = np.random.default_rng(seed)
    topics = list(SAMPLE_TOPICS.items())
    out = []
    for i in range(n_messages):
        topic, typename = topics[i % len(topics)]
        t_ns = GPS_T0_NS + i * 1_000_000
        msg = random_message(typename, rng, seq_len)
        msg.header = header(t_ns, msg.header.frame_id)
        out.append((topic, typename, ros_stamp_ns(msg), msg))
    return out


def write_sample_bag(path: str | Path, n_messages: int = 200, seed: int = 0, compress: bool = True) -> Path:
    """Write :func:`sample_messages` to a new rosbag2 MCAP bag at ``path``; returns the path."""
    with BagWriter(path, compress=compress) as writer:
        for topic, typename, t_ns, msg in sample_messages(n_messages, seed):
            writer.write(topic, typename, msg, t_ns)
    return Path(path)


def main(argv: list[str] | None = None) -> int:
    """Command line: write a sample bag."""
    parser = argparse.ArgumentParser(description="Write a sample bag of every graph message type.")
    parser.add_argument("out", type=Path)
    parser.add_argument("--messages", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(write_sample_bag(args.out, args.messages, args.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
