"""A ros2_control robot's topics over Zenoh, for the ``ros2`` backend: the key expressions, CDR
payloads and attachments as ROS 2 exposes them to a Zenoh peer, in either way it does:

* ``rmw_zenoh`` (ROS 2 Jazzy and later with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp``): a topic's
  samples are put on ``<domain>/<topic without its leading and trailing slash>/<pkg>::msg::dds_::<Name>_/RIHS01_<hash>``
  (rmw_zenoh's ``liveliness_utils.cpp``, ``TopicInfo``; ``docs/design.md``), each with an
  attachment its subscribers require (:func:`rmw_attachment`); a sample without one is dropped;
* ``zenoh_bridge`` (zenoh-bridge-ros2dds, any distribution): the topic name as the key, plain
  CDR, no attachment.

Payloads are CDR with the 4-byte encapsulation header (``00 01 00 00``: little-endian), from
a real ROS 2 message library: rosbags' typestore for Jazzy (its ``serialize_cdr`` /
``deserialize_cdr`` and ``hash_rihs01``).
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass

import numpy as np

from motionmesh.errors import ConfigError, MotionMeshError

#: The two ways a ROS 2 topic reaches Zenoh (module docstring).
MODES = ("rmw_zenoh", "zenoh_bridge")
JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
#: rmw_zenoh's attachment (rmw_zenoh_cpp 0.2.4 and later, ``AttachmentData``): int64 sequence
#: number, int64 source timestamp (ns since the epoch), then the 16-byte GID as zenoh-cpp's
#: serializer writes a std::array: its length (16, one byte) before it. 33 bytes, little-endian.
#: (rmw_zenoh_cpp 0.2.3 and earlier wrote each field after its name: not spoken here.)
_ATTACHMENT = struct.Struct("<qqB16s")


class Ros2WireError(MotionMeshError):
    """A ROS 2 payload or attachment that cannot be read, with the reason."""


@functools.lru_cache(maxsize=1)
def typestore():
    """rosbags' typestore of ROS 2 Jazzy's messages."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def type_key_name(msgtype: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs::msg::dds_::JointState_`` (rmw_zenoh's
    ``_create_type_name``)."""
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def check_topic(topic: str, mode: str = "rmw_zenoh", domain: int = 0) -> str:
    """The topic's name without its slashes at the ends; a :class:`ConfigError` for an unknown
    mode, an empty name or (rmw_zenoh) a domain id out of range. Cheap: no type hash."""
    if mode not in MODES:
        raise ConfigError(f"unknown ROS 2 wire mode {mode!r} (known: {', '.join(MODES)})")
    name = topic.strip("/")
    if not name:
        raise ConfigError(f"a topic needs a name, got {topic!r}")
    if mode == "rmw_zenoh" and not (isinstance(domain, int) and 0 <= domain <= 232):
        raise ConfigError(f"the ROS domain id must be 0-232, got {domain!r}")
    return name


def topic_key(topic: str, msgtype: str, mode: str = "rmw_zenoh", domain: int = 0) -> str:
    """The key expression a topic's samples travel on (module docstring)."""
    name = check_topic(topic, mode, domain)
    if mode == "zenoh_bridge":
        return name
    return f"{domain}/{name}/{type_key_name(msgtype)}/{typestore().hash_rihs01(msgtype)}"


def rmw_attachment(sequence_number: int, timestamp_ns: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh subscribers require (:data:`_ATTACHMENT`); sequence numbers
    count from 1 per publisher."""
    if len(gid) != 16:
        raise ValueError(f"a GID is 16 bytes, got {len(gid)}")
    return _ATTACHMENT.pack(int(sequence_number), int(timestamp_ns), 16, bytes(gid))


def parse_rmw_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) of an rmw_zenoh attachment."""
    if len(data) != _ATTACHMENT.size:
        raise Ros2WireError(f"an rmw_zenoh attachment is {_ATTACHMENT.size} bytes, got {len(data)}")
    seq, stamp, length, gid = _ATTACHMENT.unpack(data)
    if length != 16:
        raise Ros2WireError(f"an rmw_zenoh attachment's GID is 16 bytes, its length says {length}")
    return seq, stamp, gid


@dataclass(frozen=True)
class JointStateMsg:
    """A ``sensor_msgs/msg/JointState``: names and, by name, positions (rad) and velocities
    (rad/s; empty where the robot does not report them); its stamp in ns."""

    names: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray
    stamp_ns: int


def decode_joint_state(data: bytes) -> JointStateMsg:
    """A JointState from CDR; :class:`Ros2WireError` with the reason if it is not one."""
    msg = _deserialize(data, JOINT_STATE)
    names = tuple(str(n) for n in msg.name)
    positions = np.asarray(msg.position, dtype=float)
    velocities = np.asarray(msg.velocity, dtype=float)
    if len(positions) != len(names) or len(velocities) not in (0, len(names)):
        raise Ros2WireError(f"a JointState with {len(names)} names, {len(positions)} positions and "
                            f"{len(velocities)} velocities")
    return JointStateMsg(names, positions, velocities, int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec))


def encode_float64_multi_array(values) -> bytes:
    """A ``std_msgs/msg/Float64MultiArray`` of ``values`` (no layout dimensions: what
    ForwardCommandController reads), CDR."""
    store = typestore()
    types = store.types
    layout = types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    msg = types[FLOAT64_MULTI_ARRAY](layout=layout, data=np.asarray(values, dtype=np.float64))
    return bytes(store.serialize_cdr(msg, FLOAT64_MULTI_ARRAY))


def _deserialize(data: bytes, msgtype: str):
    try:
        return typestore().deserialize_cdr(bytes(data), msgtype)
    except Exception as exc:  # rosbags raises its own errors (and struct's) on short or bad bytes
        raise Ros2WireError(f"not a {msgtype}: {exc}") from None


def _unit_quaternion(q, msgtype: str) -> np.ndarray:
    quat = np.array([q.x, q.y, q.z, q.w], dtype=float)
    norm = float(np.linalg.norm(quat))
    if not (np.isfinite(quat).all() and abs(norm - 1.0) < 1e-3):
        raise Ros2WireError(f"a {msgtype} whose orientation is no unit quaternion ({quat.round(4).tolist()})")
    return quat / norm


def decode_imu_orientation(data: bytes) -> np.ndarray:
    """The orientation (quaternion x, y, z, w) of a ``sensor_msgs/msg/Imu``; an IMU that gives
    none (its covariance's first entry -1, per the message's definition) is an error."""
    msg = _deserialize(data, IMU)
    if len(msg.orientation_covariance) and msg.orientation_covariance[0] == -1:
        raise Ros2WireError(f"a {IMU} without an orientation estimate (orientation_covariance[0] = -1)")
    return _unit_quaternion(msg.orientation, IMU)


def decode_odometry_pose(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) m, quaternion x, y, z, w) of a ``nav_msgs/msg/Odometry``'s pose."""
    msg = _deserialize(data, ODOMETRY)
    position = msg.pose.pose.position
    xyz = np.array([position.x, position.y, position.z], dtype=float)
    if not np.isfinite(xyz).all():
        raise Ros2WireError(f"a {ODOMETRY} with a non-finite position")
    return xyz, _unit_quaternion(msg.pose.pose.orientation, ODOMETRY)


def decode_pose_stamped(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) m, quaternion x, y, z, w) of a ``geometry_msgs/msg/PoseStamped`` (an
    object tracker's, in the world frame)."""
    msg = _deserialize(data, POSE_STAMPED)
    position = msg.pose.position
    xyz = np.array([position.x, position.y, position.z], dtype=float)
    if not np.isfinite(xyz).all():
        raise Ros2WireError(f"a {POSE_STAMPED} with a non-finite position")
    return xyz, _unit_quaternion(msg.pose.orientation, POSE_STAMPED)
