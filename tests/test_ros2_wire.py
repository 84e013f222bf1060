"""The ros2 backend's wire (``robot_bridge/ros2_wire.py``) against encoders that are not ours:
rmw_zenoh's attachment as zenoh's own serializer writes it, and CDR built by hand with
``struct`` from the OMG CDR rules (little-endian, each primitive aligned to its size from the
end of the 4-byte encapsulation header)."""

import struct

import numpy as np
import pytest

from motionmesh.errors import ConfigError
from robot_bridge.ros2_wire import (
    Ros2WireError,
    decode_joint_state,
    encode_float64_multi_array,
    parse_rmw_attachment,
    rmw_attachment,
    topic_key,
)


class Cdr:
    """A minimal little-endian CDR writer, independent of rosbags."""

    def __init__(self):
        self.body = b""

    def _align(self, n):
        self.body += b"\0" * (-len(self.body) % n)

    def prim(self, fmt, value):
        size = struct.calcsize(fmt)
        self._align(size)
        self.body += struct.pack("<" + fmt, value)

    def string(self, text):
        raw = text.encode() + b"\0"
        self.prim("I", len(raw))
        self.body += raw

    def doubles(self, values):
        self.prim("I", len(values))
        if values:
            self._align(8)
        self.body += struct.pack(f"<{len(values)}d", *values)

    def bytes(self):
        return b"\x00\x01\x00\x00" + self.body


def test_key_expressions_are_rmw_zenohs_and_the_bridges():
    # rmw_zenoh's design.md example: 0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c74...1a18
    key = topic_key("/chatter", "std_msgs/msg/String")
    assert key.startswith("0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c74") and key.endswith("1a18")
    assert topic_key("/position_controller/commands", "std_msgs/msg/Float64MultiArray", domain=3).startswith(
        "3/position_controller/commands/std_msgs::msg::dds_::Float64MultiArray_/RIHS01_")
    assert topic_key("/joint_states", "sensor_msgs/msg/JointState", mode="zenoh_bridge") == "joint_states"
    for bad, message in ((dict(mode="dds"), "unknown ROS 2 wire mode"), (dict(domain=300), "domain id")):
        with pytest.raises(ConfigError, match=message):
            topic_key("/joint_states", "sensor_msgs/msg/JointState", **bad)


def test_the_attachment_is_what_zenohs_serializer_writes():
    from zenoh.ext import Int64, z_serialize

    gid = bytes(range(16))
    ours = rmw_attachment(1, 1_700_000_000_000_000_000, gid)
    assert ours == z_serialize((Int64(1), Int64(1_700_000_000_000_000_000), gid)).to_bytes()
    assert len(ours) == 33 and parse_rmw_attachment(ours) == (1, 1_700_000_000_000_000_000, gid)
    with pytest.raises(Ros2WireError, match="33 bytes"):
        parse_rmw_attachment(ours[:-1])
    with pytest.raises(Ros2WireError, match="GID is 16 bytes"):
        parse_rmw_attachment(ours[:16] + b"\x0f" + ours[17:])


def test_a_command_is_the_cdr_of_a_float64_multi_array():
    values = [0.1, -2.5, 3.0]
    cdr = Cdr()
    cdr.prim("I", 0)  # layout.dim: an empty sequence
    cdr.prim("I", 0)  # layout.data_offset
    cdr.doubles(values)
    assert encode_float64_multi_array(values) == cdr.bytes()


def test_a_joint_state_is_read_by_name_from_cdr_built_by_hand():
    cdr = Cdr()
    cdr.prim("i", 12)  # header.stamp.sec
    cdr.prim("I", 345)  # header.stamp.nanosec
    cdr.string("base_link")
    names = ["R_HIP_Y", "R_HIP_R", "NECK_P"]
    cdr.prim("I", len(names))
    for name in names:
        cdr.string(name)
    cdr.doubles([0.1, 0.2, 0.3])
    cdr.doubles([1.0, 2.0, 3.0])
    cdr.doubles([])
    msg = decode_joint_state(cdr.bytes())
    assert msg.names == tuple(names) and msg.stamp_ns == 12 * 10**9 + 345
    np.testing.assert_array_equal(msg.positions, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(msg.velocities, [1.0, 2.0, 3.0])


def test_a_payload_that_is_no_joint_state_is_refused_with_a_reason():
    with pytest.raises(Ros2WireError, match="not a sensor_msgs/msg/JointState"):
        decode_joint_state(b"\x00\x01\x00\x00\x01")
    cdr = Cdr()
    cdr.prim("i", 0)
    cdr.prim("I", 0)
    cdr.string("")
    cdr.prim("I", 2)
    cdr.string("A")
    cdr.string("B")
    cdr.doubles([0.1])  # one position for two names
    cdr.doubles([])
    cdr.doubles([])
    with pytest.raises(Ros2WireError, match="2 names, 1 positions"):
        decode_joint_state(cdr.bytes())


def _header(cdr):
    cdr.prim("i", 1)
    cdr.prim("I", 2)
    cdr.string("odom")


def _fixed(cdr, values):  # a fixed-size array: no length before it
    for value in values:
        cdr.prim("d", value)


def test_an_imus_orientation_and_an_odometrys_pose_are_read_from_cdr_built_by_hand():
    from robot_bridge.ros2_wire import decode_imu_orientation, decode_odometry_pose

    tilt = [0.0, np.sin(0.1), 0.0, np.cos(0.1)]
    imu = Cdr()
    _header(imu)
    _fixed(imu, tilt)  # orientation x y z w
    _fixed(imu, [0.0] * 9)  # its covariance
    _fixed(imu, [0.0, 0.0, 0.0] + [0.0] * 9)  # angular velocity, its covariance
    _fixed(imu, [0.0, 0.0, 9.81] + [0.0] * 9)  # linear acceleration, its covariance
    np.testing.assert_allclose(decode_imu_orientation(imu.bytes()), tilt)
    unknown = Cdr()
    _header(unknown)
    _fixed(unknown, [0.0, 0.0, 0.0, 1.0])
    _fixed(unknown, [-1.0] + [0.0] * 8)  # no orientation estimate, as the message defines it
    for _ in range(2):
        _fixed(unknown, [0.0, 0.0, 0.0])
        _fixed(unknown, [0.0] * 9)
    with pytest.raises(Ros2WireError, match="without an orientation estimate"):
        decode_imu_orientation(unknown.bytes())

    odometry = Cdr()
    _header(odometry)
    odometry.string("base_link")  # child_frame_id
    _fixed(odometry, [0.5, -0.2, 0.75])  # pose.pose.position
    _fixed(odometry, tilt)  # pose.pose.orientation
    _fixed(odometry, [0.0] * 36)  # pose.covariance
    _fixed(odometry, [0.0] * 6)  # twist.twist
    _fixed(odometry, [0.0] * 36)  # twist.covariance
    position, quaternion = decode_odometry_pose(odometry.bytes())
    np.testing.assert_allclose(position, [0.5, -0.2, 0.75])
    np.testing.assert_allclose(quaternion, tilt)
    with pytest.raises(Ros2WireError, match="not a nav_msgs/msg/Odometry"):
        decode_odometry_pose(odometry.bytes()[:40])


def test_a_pose_stamped_is_read_from_cdr_built_by_hand():
    from robot_bridge.ros2_wire import decode_pose_stamped

    cdr = Cdr()
    _header(cdr)
    _fixed(cdr, [0.35, -0.2, 0.85, 0.0, 0.0, np.sin(0.2), np.cos(0.2)])  # position, orientation
    position, quaternion = decode_pose_stamped(cdr.bytes())
    np.testing.assert_allclose(position, [0.35, -0.2, 0.85])
    np.testing.assert_allclose(quaternion, [0.0, 0.0, np.sin(0.2), np.cos(0.2)])
    cdr.body = cdr.body[:-8] + struct.pack("<d", 2.0)  # w = 2: no rotation
    with pytest.raises(Ros2WireError, match="no unit quaternion"):
        decode_pose_stamped(cdr.bytes())
