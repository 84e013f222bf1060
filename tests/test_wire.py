"""The wire's codecs against bytes built from docs/wire.md's layout with struct alone (an
independent encoder), and every malformed message rejected with its reason."""

import struct

import numpy as np
import pytest

from motionmesh.wire import (
    CommandMessage,
    StateMessage,
    WireError,
    decode_command,
    decode_json,
    decode_state,
    encode_command,
    encode_json,
    encode_state,
    keys,
)

N, M = 5, 2


def _state_bytes(seq=42, time_s=0.21, flags=0, n=N, m=M, version=1, magic=b"MMST", reserved=0, extra=b""):
    """A state exactly as docs/wire.md lays it out, without motionmesh's encoder."""
    header = struct.pack("<4sHHHHIQd", magic, version, n, m, flags, reserved, seq, time_s)
    joints = [0.1 * k for k in range(n)]
    speeds = [-0.01 * k for k in range(n)]
    base = [0.0, 0.1, 0.78]
    quat = [0.0, 0.0, 0.0, 1.0]
    objects = [v for k in range(m) for v in (0.4 + k, 0.0, 0.8, 0.0, 0.0, 0.0, 1.0)]
    return header + struct.pack(f"<{2 * n + 7 + 7 * m}d", *joints, *speeds, *base, *quat, *objects) + extra


def _command_bytes(seq=42, n=N, flags=0, model=bytes(range(16)), version=1, magic=b"MMCM", extra=b""):
    header = struct.pack("<4sHHHHIQ16s", magic, version, n, flags, 0, 0, seq, model)
    return header + struct.pack(f"<{n}d", *[0.5 - 0.1 * k for k in range(n)]) + extra


def test_a_state_laid_out_by_hand_decodes_field_by_field():
    state = decode_state(_state_bytes(flags=0b11), expected_joints=N)
    assert state.seq == 42 and state.time_s == 0.21
    np.testing.assert_array_equal(state.joint_positions, [0.0, 0.1, 0.2, 0.30000000000000004, 0.4])
    np.testing.assert_array_equal(state.joint_velocities, [-0.0, -0.01, -0.02, -0.03, -0.04])
    np.testing.assert_array_equal(state.base_position, [0.0, 0.1, 0.78])
    np.testing.assert_array_equal(state.base_quaternion_xyzw, [0, 0, 0, 1])
    np.testing.assert_array_equal(state.object_poses[:, 0], [0.4, 1.4])
    assert state.object_poses.shape == (2, 7) and state.objects_held is True
    assert decode_state(_state_bytes(flags=0b01)).objects_held is False
    assert decode_state(_state_bytes(flags=0)).objects_held is None
    assert decode_state(_state_bytes(flags=0b100)).stopped is True and decode_state(_state_bytes()).stopped is False


def test_our_state_encoder_writes_the_documented_bytes():
    state = decode_state(_state_bytes(flags=0b01))
    assert encode_state(state) == _state_bytes(flags=0b01)
    assert encode_state(decode_state(_state_bytes(flags=0b111))) == _state_bytes(flags=0b111)  # stopped, bit 2
    assert len(encode_state(state)) == 32 + 8 * (2 * N + 7 + 7 * M)


def test_a_command_laid_out_by_hand_decodes_and_ours_matches_it():
    command = decode_command(_command_bytes(flags=1), expected_joints=N)
    assert command.seq == 42 and command.hold is True
    assert command.model_id == bytes(range(16)).hex()
    np.testing.assert_allclose(command.joint_positions, [0.5, 0.4, 0.3, 0.2, 0.1])
    ours = encode_command(CommandMessage(42, command.joint_positions, bytes(range(16)).hex(), hold=True))
    assert ours == _command_bytes(flags=1)
    no_model = decode_command(_command_bytes(model=bytes(16)))
    assert no_model.model_id == "" and encode_command(no_model) == _command_bytes(model=bytes(16))


def test_a_full_sha256_hex_id_is_cut_to_its_first_16_bytes():
    digest = "ab" * 32
    raw = encode_command(CommandMessage(1, np.zeros(2), digest))
    assert struct.unpack_from("<16s", raw, 24)[0] == bytes.fromhex("ab" * 16)


@pytest.mark.parametrize("data, reason", [
    (b"", "at least 32 bytes"),
    (_state_bytes()[:31], "at least 32 bytes"),
    (_state_bytes(magic=b"MMCM"), "not a motionmesh state"),
    (_state_bytes(version=2), "version 2"),
    (_state_bytes(flags=0b1000), "reserved bits"),
    (_state_bytes(flags=0b10), "reserved bits"),  # held without "known"
    (_state_bytes(reserved=1), "reserved bits"),
    (_state_bytes(extra=b"\0" * 8), "declares 5 joints and 2 objects"),
    (_state_bytes()[:-8], "declares 5 joints and 2 objects"),
    ("MMST", "must be bytes"),
])
def test_a_malformed_state_is_rejected_with_its_reason(data, reason):
    with pytest.raises(WireError, match=reason):
        decode_state(data)


def test_a_state_of_another_robot_is_rejected():
    with pytest.raises(WireError, match="state has 5 joints, this robot has 34"):
        decode_state(_state_bytes(), expected_joints=34)


@pytest.mark.parametrize("data, reason", [
    (_command_bytes()[:39], "at least 40 bytes"),
    (_command_bytes(magic=b"MMST"), "not a motionmesh command"),
    (_command_bytes(version=0), "version 0"),
    (_command_bytes(flags=2), "reserved bits"),
    (_command_bytes(extra=b"\0"), "declares 5 joints"),
])
def test_a_malformed_command_is_rejected_with_its_reason(data, reason):
    with pytest.raises(WireError, match=reason):
        decode_command(data)
    with pytest.raises(WireError, match="command has 5 joints, this robot has 4"):
        decode_command(_command_bytes(), expected_joints=4)


def test_the_encoders_refuse_what_does_not_fit():
    with pytest.raises(WireError, match="joint_velocities has 2 values, expected 3"):
        encode_state(StateMessage(0, 0.0, np.zeros(3), np.zeros(2), np.zeros(3), [0, 0, 0, 1], np.zeros((0, 7))))
    with pytest.raises(WireError, match="does not fit 64 bits"):
        encode_command(CommandMessage(-1, np.zeros(3)))
    with pytest.raises(WireError, match="not hexadecimal"):
        encode_command(CommandMessage(0, np.zeros(3), "zz" * 16))


def test_json_messages_carry_their_schema_and_reject_others():
    assert decode_json(encode_json({"mode": "running"})) == {"schema": 1, "mode": "running"}
    for data, reason in [(b"{", "not JSON"), (b"[1]", "JSON object"), (b'{"schema": 2}', "schema 2"),
                         (b"\xff", "not JSON")]:
        with pytest.raises(WireError, match=reason):
            decode_json(data)


def test_names_cannot_widen_a_key():
    assert keys.robot_state("hrp4") == "motionmesh/robot/hrp4/state"
    assert keys.model_latest("hrp4", "box") == "motionmesh/models/hrp4/box/latest"
    for bad in ("", "a/b", "*", "**", "x$y", "a?b", "a#b", "a b"):
        with pytest.raises(WireError, match="not a valid key chunk"):
            keys.robot_state(bad)
