"""The frames stage: attitude solutions -> ``/tf``, antenna and sensor mountings -> ``/tf_static``.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/attitude/quaternion`` | geometry_msgs/QuaternionStamped | in | -> ``eci -> body`` |
| ``/attitude/mag_hci/quaternion`` | geometry_msgs/QuaternionStamped | in | -> ``eci -> body_mag_hci`` |
| ``/attitude/joint/quaternion`` | geometry_msgs/QuaternionStamped | in | -> ``eci -> body_joint`` |
| ``/attitude/smoothed/quaternion`` | geometry_msgs/QuaternionStamped | in | -> ``eci -> body_smoothed`` |
| ``/truth/attitude`` | geometry_msgs/QuaternionStamped | in | -> ``eci -> body_truth`` (simulated bags) |
| ``/rf/bursts`` | spin_att_msgs/RfBurst | in | the first burst's antenna positions -> ``body -> antenna_<id>`` |
| ``/hci/crossings`` | spin_att_msgs/HorizonCrossing | in | the first crossing's boresight -> ``body -> hci`` |
| ``/tf`` | tf2_msgs/TFMessage | out | one transform per input quaternion, same stamp and rotation |
| ``/tf_static`` | tf2_msgs/TFMessage | out | transient-local: the antennas (at the first burst), then ``hci`` |

It computes nothing new: it restates the attitude topics as the transforms a ROS user's tools
(tf2, Foxglove's 3D panel, RViz) draw, as REP 103/105 ask. A transform ``parent -> child`` is the
pose of ``child`` in ``parent``: for ``eci -> body`` the rotation is q, the orientation of body in
eci (the attitude topics' quaternion, unchanged), the translation zero (the rocket's position is
not an attitude product; eci is a frame centred on the rocket for viewing). The antennas are
translations in body with body's orientation. The ``hci`` frame has its x axis along the sensor's
boresight (REP 103: x forward), rotated from body's x by the smallest rotation. Each solution's
``eci`` is the frame of its own epoch (``eci_epoch_gps_s`` of its batches; the default graph's
epochs lie within a second of each other, which turns eci by under 1e-4 rad).

Reading ``/truth/attitude`` here only draws it; nothing flows back to an estimator.
Every ``/tf`` message is logged at its transform's stamp, as ``record`` logs it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.typestore import msg_type, ros_header, ros_stamp_ns
from spin_att_nodes.pipeline.stage import Output

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
QUATERNION_STAMPED = "geometry_msgs/msg/QuaternionStamped"
RF_BURST = "spin_att_msgs/msg/RfBurst"
HORIZON_CROSSING = "spin_att_msgs/msg/HorizonCrossing"
ECI_FRAME = "eci"
BODY_FRAME = "body"
HCI_FRAME = "hci"

BODY_FRAMES: dict[str, str] = {
    "/attitude/quaternion": "body",
    "/attitude/mag_hci/quaternion": "body_mag_hci",
    "/attitude/joint/quaternion": "body_joint",
    "/attitude/smoothed/quaternion": "body_smoothed",
    "/truth/attitude": "body_truth",
}
"""Attitude topic -> the child frame of its ``eci -> child`` transforms."""


@dataclass(frozen=True)
class FramesConfig:
    """Parameters of the ``frames`` node: none (the frames follow from the topics)."""


def antenna_frame(antenna_id: str) -> str:
    """``antenna_A`` for antenna id ``A``."""
    return f"antenna_{antenna_id}"


def rotation_from_x(direction: np.ndarray) -> np.ndarray:
    """The smallest rotation [x, y, z, w] that turns the x axis onto the unit vector ``direction``."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    axis = np.cross([1.0, 0.0, 0.0], d)
    s, c = np.linalg.norm(axis), float(d[0])
    if s < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0]) if c > 0 else np.array([0.0, 0.0, 1.0, 0.0])
    return quat.from_rotation_vector(axis / s * np.arctan2(s, c))


def transform(t_ros_ns: int, parent: str, child: str, translation_m: Any, rotation_xyzw: Any) -> Any:
    """A ``geometry_msgs/TransformStamped`` (pose of ``child`` in ``parent``) at ROS time ``t_ros_ns``."""
    v, q = np.asarray(translation_m, dtype=float), np.asarray(rotation_xyzw, dtype=float)
    return msg_type("geometry_msgs/msg/TransformStamped")(
        header=ros_header(t_ros_ns, parent),
        child_frame_id=child,
        transform=msg_type("geometry_msgs/msg/Transform")(
            translation=msg_type("geometry_msgs/msg/Vector3")(x=v[0], y=v[1], z=v[2]),
            rotation=msg_type("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


def tf_message(transforms: list[Any]) -> Any:
    """A ``tf2_msgs/TFMessage``."""
    return msg_type(TF_MESSAGE)(transforms=transforms)


class FramesStage:
    """Stage ``frames`` (see the module docstring)."""

    name = "frames"
    input_topics = {**dict.fromkeys(BODY_FRAMES, QUATERNION_STAMPED), "/rf/bursts": RF_BURST,
                    "/hci/crossings": HORIZON_CROSSING}
    output_topics = {"/tf": TF_MESSAGE, "/tf_static": TF_MESSAGE}

    def __init__(self, config: FramesConfig | None = None) -> None:
        self.config = config or FramesConfig()
        self._static_done: set[str] = set()

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """One ``/tf`` message per attitude message; ``/tf_static`` once per mounting."""
        t_ns = ros_stamp_ns(msg)
        if topic in BODY_FRAMES:
            q = msg.quaternion
            tf = transform(t_ns, msg.header.frame_id or ECI_FRAME, BODY_FRAMES[topic], (0.0, 0.0, 0.0),
                           (q.x, q.y, q.z, q.w))
            return [Output("/tf", TF_MESSAGE, tf_message([tf]), t_ns)]
        if topic == "/rf/bursts" and topic not in self._static_done:
            self._static_done.add(topic)
            positions = np.asarray(msg.antenna_positions_body_m, dtype=float).reshape(-1, 3)
            tfs = [transform(t_ns, BODY_FRAME, antenna_frame(a), p, (0.0, 0.0, 0.0, 1.0))
                   for a, p in zip(msg.antenna_ids, positions, strict=True)]
            return [Output("/tf_static", TF_MESSAGE, tf_message(tfs), t_ns)]
        if topic == "/hci/crossings" and topic not in self._static_done:
            self._static_done.add(topic)
            tf = transform(t_ns, BODY_FRAME, HCI_FRAME, (0.0, 0.0, 0.0), rotation_from_x(msg.boresight_body))
            return [Output("/tf_static", TF_MESSAGE, tf_message([tf]), t_ns)]
        return []

    def finish(self) -> list[Output]:
        """Nothing is buffered."""
        return []
