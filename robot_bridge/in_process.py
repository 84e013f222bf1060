"""A robot backend driven in process, in lockstep: the bridge's cycle without the wire.

The backend owns the clock, as on the wire (mc_udp's loop): each period its state goes to the
controller as the bridge publishes it (:func:`robot_bridge.service.state_message`), the answer's
joint targets are written stamped with that state's seq, and the backend steps one period. A
``reproduce`` run and a run of the services in ``up --lockstep`` so see the same states and
apply the same commands.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from motionmesh.wire import StateMessage
from robot_bridge.service import state_message


def run_lockstep(backend, answer: Callable[[StateMessage], np.ndarray], object_names, until_seq: int) -> list[StateMessage]:
    """Drive an active ``backend`` until its state ``until_seq`` has been answered and stepped.

    Args:
        backend: a configured and active :class:`~robot_bridge.backend.RobotBackend`.
        answer: ``state -> joint position targets`` (rad, the backend's joint order): the controller.
        object_names: the objects in the order of the states' ``object_poses`` (the meta's).
        until_seq: the last state answered.

    Returns:
        Every state read, seq 0 to ``until_seq + 1``.
    """
    states = []
    state = state_message(backend.read(), object_names)
    while state.seq <= until_seq:
        backend.write(answer(state), state.seq)
        states.append(state)
        backend.step()
        state = state_message(backend.read(), object_names)
    states.append(state)
    return states
