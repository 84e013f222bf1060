"""Binary codecs of the state and the command, JSON for everything else (docs/wire.md).

State and command are a fixed little-endian header followed by float64 arrays: no parsing
beyond ``struct`` and ``numpy.frombuffer``, a few hundred bytes at 200 Hz, readable from any
language. A decoder checks everything it can (size, magic, version, counts, reserved fields)
and raises :class:`WireError` with the reason; what the numbers mean (finite, within limits) is
the receiver's to judge: the bridge's safety filter, the controller's state check.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

from motionmesh.wire.errors import WireError

#: Version of the binary layouts (both) and of the JSON messages' ``schema``.
WIRE_VERSION = 1
STATE_MAGIC = b"MMST"
COMMAND_MAGIC = b"MMCM"
#: magic, version, n_joints, n_objects, flags, reserved, seq, time_s
_STATE_HEADER = struct.Struct("<4sHHHHIQd")
#: magic, version, n_joints, flags, reserved16, reserved32, seq, model id
_COMMAND_HEADER = struct.Struct("<4sHHHHIQ16s")
#: State flags: the backend knows whether the objects are held (bit 0), and they are (bit 1);
#: the robot is stopped (bit 2: an estop or a trip holds it until the operator's reset, and it
#: takes no command meanwhile).
HELD_KNOWN, HELD, STOPPED = 1, 2, 4
#: Command flags: the controller holds (its targets are the posture it holds).
HOLD = 1
_MODEL_ID_BYTES = 16
_POSE = 7  # x y z qx qy qz qw


@dataclass
class StateMessage:
    """What the bridge measured at one period (RobotState on the wire).

    Attributes:
        seq: period counter; the command answering this state echoes it.
        time_s: the backend's time, s.
        joint_positions, joint_velocities: (n,) rad, rad/s, in the meta's joint order.
        base_position: (3,) m; base_quaternion_xyzw: (4,).
        object_poses: (m, 7) position (m) and quaternion x y z w of each object, in the meta's
            object order.
        objects_held: True / False where the backend knows whether the objects are held (a
            grasp sensor), None where it does not.
        stopped: an estop or a trip holds the robot until the operator's reset (the bridge
            takes no command meanwhile; the controller pauses its motion).
    """

    seq: int
    time_s: float
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    base_position: np.ndarray
    base_quaternion_xyzw: np.ndarray
    object_poses: np.ndarray
    objects_held: bool | None = None
    stopped: bool = False


@dataclass
class CommandMessage:
    """Joint position targets answering one state.

    Attributes:
        seq: the seq of the state it answers.
        joint_positions: (n,) rad, the meta's joint order.
        model_id: the first 16 bytes of the model's sha256 as 32 hex digits ("" = no model).
        hold: the controller holds (the targets are the posture it holds).
    """

    seq: int
    joint_positions: np.ndarray
    model_id: str = ""
    hold: bool = False


def _floats(values, count: int, what: str) -> np.ndarray:
    array = np.asarray(values, dtype="<f8").reshape(-1)
    if array.size != count:
        raise WireError(f"{what} has {array.size} values, expected {count}")
    return array


def encode_state(state: StateMessage) -> bytes:
    joints = np.asarray(state.joint_positions).reshape(-1)
    n = joints.size
    poses = np.asarray(state.object_poses, dtype=float).reshape(-1, _POSE)
    m = len(poses)
    if n > 0xFFFF or m > 0xFFFF:
        raise WireError(f"a state carries at most 65535 joints and objects, got {n} and {m}")
    if not 0 <= int(state.seq) < 2**64:
        raise WireError(f"seq {state.seq} does not fit 64 bits")
    flags = 0 if state.objects_held is None else HELD_KNOWN | (HELD if state.objects_held else 0)
    flags |= STOPPED if state.stopped else 0
    header = _STATE_HEADER.pack(STATE_MAGIC, WIRE_VERSION, n, m, flags, 0, int(state.seq), float(state.time_s))
    body = np.concatenate([_floats(joints, n, "joint_positions"),
                           _floats(state.joint_velocities, n, "joint_velocities"),
                           _floats(state.base_position, 3, "base_position"),
                           _floats(state.base_quaternion_xyzw, 4, "base_quaternion_xyzw"),
                           _floats(poses, _POSE * m, "object_poses")])
    return header + body.tobytes()


def _header(data, layout: struct.Struct, magic: bytes, what: str) -> tuple:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError(f"a {what} must be bytes, got {type(data).__name__}")
    if len(data) < layout.size:
        raise WireError(f"a {what} has at least {layout.size} bytes, got {len(data)}")
    fields = layout.unpack_from(data)
    if fields[0] != magic:
        raise WireError(f"not a motionmesh {what} (magic {bytes(fields[0])!r}, expected {magic!r})")
    if fields[1] != WIRE_VERSION:
        raise WireError(f"{what} version {fields[1]}: this build reads version {WIRE_VERSION}")
    return fields


def decode_state(data, expected_joints: int | None = None) -> StateMessage:
    """The state in ``data``; :class:`WireError` with the reason if it is not one."""
    _, _, n, m, flags, reserved, seq, time_s = _header(data, _STATE_HEADER, STATE_MAGIC, "state")
    if reserved or flags & ~(HELD_KNOWN | HELD | STOPPED) or (flags & HELD and not flags & HELD_KNOWN):
        raise WireError(f"state has reserved bits set (flags {flags:#06x}, reserved {reserved:#x})")
    size = _STATE_HEADER.size + 8 * (2 * n + 7 + _POSE * m)
    if len(data) != size:
        raise WireError(f"state declares {n} joints and {m} objects ({size} bytes), got {len(data)} bytes")
    if expected_joints is not None and n != expected_joints:
        raise WireError(f"state has {n} joints, this robot has {expected_joints}")
    values = np.frombuffer(data, dtype="<f8", offset=_STATE_HEADER.size).astype(float)
    held = bool(flags & HELD) if flags & HELD_KNOWN else None
    return StateMessage(int(seq), float(time_s), values[:n], values[n:2 * n], values[2 * n:2 * n + 3],
                        values[2 * n + 3:2 * n + 7], values[2 * n + 7:].reshape(m, _POSE), held,
                        bool(flags & STOPPED))


def _model_id_bytes(model_id: str) -> bytes:
    if not model_id:
        return bytes(_MODEL_ID_BYTES)
    try:
        raw = bytes.fromhex(model_id[:2 * _MODEL_ID_BYTES])
    except ValueError:
        raise WireError(f"model id {model_id!r} is not hexadecimal") from None
    if len(raw) != _MODEL_ID_BYTES:
        raise WireError(f"model id {model_id!r} has fewer than {2 * _MODEL_ID_BYTES} hex digits")
    return raw


def encode_command(command: CommandMessage) -> bytes:
    targets = np.asarray(command.joint_positions, dtype="<f8").reshape(-1)
    if targets.size > 0xFFFF:
        raise WireError(f"a command carries at most 65535 joints, got {targets.size}")
    if not 0 <= int(command.seq) < 2**64:
        raise WireError(f"seq {command.seq} does not fit 64 bits")
    header = _COMMAND_HEADER.pack(COMMAND_MAGIC, WIRE_VERSION, targets.size, HOLD if command.hold else 0, 0, 0,
                                  int(command.seq), _model_id_bytes(command.model_id))
    return header + targets.tobytes()


def decode_command(data, expected_joints: int | None = None) -> CommandMessage:
    """The command in ``data``; :class:`WireError` with the reason if it is not one."""
    _, _, n, flags, reserved16, reserved32, seq, model_id = _header(data, _COMMAND_HEADER, COMMAND_MAGIC, "command")
    if reserved16 or reserved32 or flags & ~HOLD:
        raise WireError(f"command has reserved bits set (flags {flags:#06x})")
    size = _COMMAND_HEADER.size + 8 * n
    if len(data) != size:
        raise WireError(f"command declares {n} joints ({size} bytes), got {len(data)} bytes")
    if expected_joints is not None and n != expected_joints:
        raise WireError(f"command has {n} joints, this robot has {expected_joints}")
    targets = np.frombuffer(data, dtype="<f8", offset=_COMMAND_HEADER.size).astype(float)
    return CommandMessage(int(seq), targets, "" if not any(model_id) else model_id.hex(), bool(flags & HOLD))


def encode_json(message: dict) -> bytes:
    """A JSON message: the dict with ``"schema": WIRE_VERSION`` added, UTF-8."""
    return json.dumps({"schema": WIRE_VERSION, **message}, allow_nan=False, separators=(",", ":")).encode()


def decode_json(data, what: str = "message") -> dict:
    """A JSON message's dict; :class:`WireError` if it is no JSON object of this schema."""
    try:
        message = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise WireError(f"{what} is not JSON: {exc}") from None
    except RecursionError:  # nested past the parser's recursion: a hostile peer's
        raise WireError(f"{what} is not JSON this build reads (nested too deep)") from None
    if not isinstance(message, dict):
        raise WireError(f"{what} must be a JSON object, got {type(message).__name__}")
    if message.get("schema") != WIRE_VERSION:
        raise WireError(f"{what} schema {message.get('schema')!r}: this build reads schema {WIRE_VERSION}")
    return message
