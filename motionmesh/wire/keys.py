"""Key expressions of the wire (docs/wire.md has the table).

Names (robot, task, service, instance) are single key chunks: non-empty, without ``/`` and
without Zenoh's wildcard and special characters, so a name can never widen a key.
"""

from __future__ import annotations

import re

from motionmesh.wire.errors import WireError

ROOT = "motionmesh"
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _chunk(name: str, what: str) -> str:
    if not isinstance(name, str) or not _CHUNK.match(name):
        raise WireError(f"{what} {name!r} is not a valid key chunk (letters, digits, '_', '.', '-')")
    return name


def robot_state(robot: str) -> str:
    """bridge -> controller: the measured state (binary, :func:`~motionmesh.wire.encode_state`)."""
    return f"{ROOT}/robot/{_chunk(robot, 'robot name')}/state"


def robot_command(robot: str) -> str:
    """controller -> bridge: joint position targets answering a state (binary)."""
    return f"{ROOT}/robot/{_chunk(robot, 'robot name')}/command"


def robot_meta(robot: str) -> str:
    """queryable on the bridge: the static facts (joint order, limits, objects, backend; JSON)."""
    return f"{ROOT}/robot/{_chunk(robot, 'robot name')}/meta"


def robot_status(robot: str) -> str:
    """bridge -> all: mode and counters (JSON)."""
    return f"{ROOT}/robot/{_chunk(robot, 'robot name')}/status"


def robot_estop(robot: str) -> str:
    """anyone -> bridge: stop and hold (any payload)."""
    return f"{ROOT}/robot/{_chunk(robot, 'robot name')}/estop"


def robot_reset(robot: str) -> str:
    """operator -> bridge: leave the estop, hold the measured posture (any payload)."""
    return f"{ROOT}/robot/{_chunk(robot, 'robot name')}/reset"


def model(robot: str, task: str) -> str:
    """learning -> all: a new model artifact (the artifact's bytes; attachment: JSON header)."""
    return f"{ROOT}/models/{_chunk(robot, 'robot name')}/{_chunk(task, 'task name')}"


def model_latest(robot: str, task: str) -> str:
    """queryable on the learning service: the newest model, for late joiners."""
    return model(robot, task) + "/latest"


def learning_jobs() -> str:
    """queryable on the learning service: submit a training job (JSON)."""
    return f"{ROOT}/learning/jobs"


def learning_progress() -> str:
    """learning -> all: a job's progress (JSON)."""
    return f"{ROOT}/learning/progress"


def controller_control(name: str) -> str:
    """queryable on the controller: start / pause / resume / restart a motion (JSON)."""
    return f"{ROOT}/controller/{_chunk(name, 'controller name')}/control"


def controller_telemetry(name: str) -> str:
    """controller -> all: per-tick telemetry and running statistics (JSON, from a side thread)."""
    return f"{ROOT}/controller/{_chunk(name, 'controller name')}/telemetry"


def alive(service: str, instance: str) -> str:
    """liveliness token of one running service."""
    return f"{ROOT}/alive/{_chunk(service, 'service name')}/{_chunk(instance, 'instance name')}"


def alive_of(service: str, name: str) -> str:
    """The liveliness tokens of the instances of ``service`` named ``name`` (``<name>-<id>``)."""
    return f"{ROOT}/alive/{_chunk(service, 'service name')}/{_chunk(name, 'instance name')}-$*"


def alive_any(service: str) -> str:
    """The liveliness tokens of every running instance of ``service``."""
    return f"{ROOT}/alive/{_chunk(service, 'service name')}/*"


#: every liveliness token (for ``motionmesh status``)
ALIVE_ALL = f"{ROOT}/alive/**"
#: what the learning service's ``latest`` queryable serves: every robot's and task's
MODELS_LATEST_ALL = f"{ROOT}/models/*/*/latest"
