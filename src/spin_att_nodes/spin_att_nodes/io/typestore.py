"""The rosbags typestore with ``spin_att_msgs`` registered from the project's own .msg text.

Offline tools (``spin-att process``, ``simulate``, scoring) need neither DDS nor a built
workspace: the message definitions are read from ``spin_att_nodes/msg/*.msg`` (a link to
``src/spin_att_msgs/msg``) and registered into a Kilted typestore.
"""
from __future__ import annotations

import struct
from functools import cache, lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from spin_att_nodes.io.gpstime import gps_to_ros_ns, ros_to_gps_ns

MSG_DIR = Path(__file__).resolve().parent.parent / "msg"
PACKAGE = "spin_att_msgs"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Return the shared typestore (ROS 2 Kilted standard types + spin_att_msgs)."""
    store = get_typestore(Stores.ROS2_KILTED)
    types: dict[str, Any] = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store


def msg_type(typename: str) -> Any:
    """Return the message class for ``typename`` (e.g. ``spin_att_msgs/msg/SatTrack``)."""
    return typestore().types[typename]


def serialize(msg: Any, typename: str) -> bytes:
    """Serialize a typestore message to CDR bytes (little endian), as rclpy expects.

    The result is zero-padded to a multiple of 4 bytes: Fast DDS pads every payload it sends
    between processes that way, so bytes written to a bag here are exactly the bytes a
    subscriber receives and ``record`` writes back (byte-for-byte replay -> record).
    """
    data = bytes(typestore().serialize_cdr(msg, typename))
    return data + b"\x00" * (-len(data) % 4)


def deserialize(data: bytes | memoryview, typename: str) -> Any:
    """Deserialize CDR bytes into a typestore message.

    Bytes after the end of the message are ignored. rclpy's ``serialize_message`` (Fast CDR)
    returns a buffer sized by its estimate, which for empty 8-byte-element sequences runs past
    the message end with padding, so rosbags' own exact-size check would reject valid data.

    Raises:
        SerdeError: unknown encapsulation, or bytes that do not decode as ``typename``.
    """
    view = memoryview(data)
    if len(view) < 4 or bytes(view[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise SerdeError(f"{typename}: invalid or unsupported CDR encapsulation")
    store = typestore()
    msgdef = store.get_msgdef(typename)
    func = msgdef.deserialize_cdr_le if view[1] else msgdef.deserialize_cdr_be
    try:
        return func(view[4:], 0, msgdef.cls, store)[0]
    except (SerdeError, struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
        raise SerdeError(f"{typename}: cannot deserialize: {exc}") from None


def ros_time(t_ros_ns: int) -> Any:
    """A ``builtin_interfaces/Time`` at ROS time ``t_ros_ns`` (int ns since 1970-01-01 UTC)."""
    sec, nanosec = divmod(int(t_ros_ns), 1_000_000_000)
    return msg_type("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def ros_header(t_ros_ns: int, frame_id: str) -> Any:
    """A ``std_msgs/Header`` stamped at ROS time ``t_ros_ns`` (int ns since 1970-01-01 UTC)."""
    return msg_type(HEADER_TYPE)(stamp=ros_time(t_ros_ns), frame_id=frame_id)


HEADER_TYPE = "std_msgs/msg/Header"


def header_cdr(t_ros_ns: int, frame_id: str) -> bytes:
    """``serialize(ros_header(t_ros_ns, frame_id), HEADER_TYPE)``, packed directly: int32 sec,
    uint32 nanosec, then the string (uint32 length with its NUL, the bytes), little endian,
    zero-padded to 4 bytes (20x cheaper; the head of :func:`header_float64_cdr`'s messages)."""
    sec, nanosec = divmod(int(t_ros_ns), 1_000_000_000)
    text = frame_id.encode() + b"\x00"
    data = b"\x00\x01\x00\x00" + struct.pack("<iII", sec, nanosec, len(text)) + text
    return data + b"\x00" * (-len(data) % 4)


def header(t_gps_ns: int, frame_id: str) -> Any:
    """A ``std_msgs/Header`` for GPS time ``t_gps_ns``: the stamp is its ROS time (UTC, Unix epoch)."""
    return ros_header(gps_to_ros_ns(t_gps_ns), frame_id)


def ros_stamp_ns(msg: Any) -> int:
    """``msg.header.stamp`` as it is: ROS time, int ns since 1970-01-01 UTC."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def stamp_ns(msg: Any) -> int:
    """GPS time of ``msg.header.stamp`` (a ROS time) in int ns since the GPS epoch."""
    return ros_to_gps_ns(ros_stamp_ns(msg))


@cache
def has_header(typename: str) -> bool:
    """True when the first field of ``typename`` is a ``std_msgs/Header``."""
    fields = typestore().fielddefs[typename][1]
    return bool(fields) and fields[0][1][1] == "std_msgs/msg/Header"


def cdr_stamp_ns(data: bytes | memoryview, typename: str) -> int | None:
    """``header.stamp`` (ROS time) in int ns read straight from CDR bytes, or None for header-less types.

    A ``tf2_msgs/TFMessage`` gives its first transform's stamp (None when it has none).

    The stamp (int32 sec, uint32 nanosec) is the first thing after the 4-byte encapsulation
    header, so no deserialization is needed (used by ``record`` for every message).
    """
    view = memoryview(data)
    order: Literal["little", "big"] = "little" if view[1] & 1 else "big"
    if typename == TF_MESSAGE:  # uint32 length, then the first TransformStamped's header
        if len(view) < 16 or int.from_bytes(view[4:8], order) == 0:
            return None
        offset = 8
    elif has_header(typename):
        offset = 4
    else:
        return None
    sec = int.from_bytes(view[offset:offset + 4], order, signed=True)
    nanosec = int.from_bytes(view[offset + 4:offset + 8], order, signed=False)
    return sec * 1_000_000_000 + nanosec


def cdr_restamp(data: bytes | memoryview, typename: str, t_ros_ns: int) -> bytes:
    """The CDR bytes of a header-first message with ``header.stamp`` set to ``t_ros_ns`` (nothing else changes).

    Raises:
        ValueError: ``typename`` has no header.
    """
    if not has_header(typename):
        raise ValueError(f"{typename}: no header to restamp")
    out = bytearray(data)
    order: Literal["little", "big"] = "little" if out[1] & 1 else "big"
    sec, nanosec = divmod(int(t_ros_ns), 1_000_000_000)
    out[4:8] = sec.to_bytes(4, order, signed=True)
    out[8:12] = nanosec.to_bytes(4, order, signed=False)
    return bytes(out)


def header_float64_cdr(t_ros_ns: NDArray[np.int64], frame_id: str, values: NDArray[np.float64]) -> list[bytes]:
    """The CDR bytes (little endian, as :func:`serialize` pads them) of messages made of a
    ``std_msgs/Header`` and then only float64 fields (``geometry_msgs/QuaternionStamped``:
    x, y, z, w; ``Vector3Stamped``; ``sensor_msgs/MagneticField``: the vector, then the
    covariance), one per row of ``values`` (``(N, k)``, in field order), all at once.

    The layout (OMG CDR, alignment from the start of the body): the header (:func:`header_cdr`),
    zeros up to a multiple of 8, then the k doubles (the body ends on a multiple of 8, so the message is already padded to 4).
    """
    head = header_cdr(0, frame_id)  # the stamps are filled in below
    head += bytes(-(len(head) - 4) % 8)
    v = np.ascontiguousarray(values, dtype="<f8")
    sec, nanosec = np.divmod(np.asarray(t_ros_ns, dtype=np.int64), 1_000_000_000)
    rows = np.empty((len(v), len(head) + v.shape[1] * 8), dtype=np.uint8)
    rows[:, :len(head)] = np.frombuffer(head, dtype=np.uint8)
    rows[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(-1, 4)
    rows[:, 8:12] = nanosec.astype("<u4").view(np.uint8).reshape(-1, 4)
    rows[:, len(head):] = v.view(np.uint8).reshape(len(v), -1)
    return [r.tobytes() for r in rows]
