"""The lifecycle every service core and robot backend shares (ros2_control's managed nodes):

    unconfigured --configure()--> inactive --activate()--> active
    active --deactivate()--> inactive --shutdown()--> finalized   (shutdown() from any state)
"""

from __future__ import annotations

import enum

from motionmesh.errors import MotionMeshError


class LifecycleError(MotionMeshError):
    """A call that the lifecycle state does not allow (e.g. ``step()`` before ``activate()``)."""


class LifecycleState(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FINALIZED = "finalized"


def require(owner, state: LifecycleState, allowed, what: str) -> None:
    """Raise :class:`LifecycleError` unless ``state`` is one of ``allowed``."""
    allowed = allowed if isinstance(allowed, tuple) else (allowed,)
    if state not in allowed:
        names = " or ".join(s.value for s in allowed)
        raise LifecycleError(f"{type(owner).__name__}.{what}() needs state {names}, not {state.value}")
