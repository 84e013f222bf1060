"""Where a controller that joins a running motion picks it up (a restarted controller).

A controller restarted mid-motion finds the robot where its predecessor left it (the bridge held
the last command while no controller answered) and the motion's clock seconds further on.
Joining at the clock's phase asks for a posture the robot is not in: killed with the learning
service before the grasp, the restarted controller of a box run went on with the carry of a box
it had never grasped, pushed it off the table and left it 41 cm from its place.

So it rejoins at the frame whose learned distance mesh matches the measured scene best, among
the frames up to the clock's (the motion never skips ahead):

    t* = argmin_{t <= t_clock}  sum_e W_t,e (d_e(q, o) - d^_t,e)^2 / sum_e W_t,e

with d(q, o) the measured mesh (the robot's points at the measured configuration, the object's
at its measured pose), d^_t the prototype (eq. 1) and W_t the weights the cost uses (eq. 4).
Normalising by each frame's total weight compares frames whose weights differ in scale. The
robot-object edges tell a grasp that happened from one that did not, the robot's own edges
the posture; the motion then goes on from what the robot has actually done.

Where the motion stands still (the human waiting before the reach) many frames match alike:
of the frames whose weighted RMS error is within :data:`TIE_M` of the best one's, the earliest
is taken, so the motion replays what it may have skipped rather than skip what was not done
(killed during the settle, a controller rejoined a second into the motion by a millimetre's
difference, and its hands caught up with the running frames fast enough to knock a wrist
past its speed limit at the grasp).
"""

from __future__ import annotations

import numpy as np

#: The ways a late join picks its phase (``ControllerConfig.rejoin``).
REJOINS = ("matched", "clock")
#: Frames whose weighted RMS distance error is within this of the best one's match as well, m:
#: on HRP-4's box the still first second matches within 1.5 mm throughout, and 5 mm rewinds a
#: moving part by at most 0.3 s.
TIE_M = 0.005


def rejoin_frame(distances: np.ndarray, prototype: np.ndarray, weights: np.ndarray, latest_frame: float) -> int:
    """The frame t* of the module docstring (0 <= t* <= ``latest_frame``, clipped to the model;
    the earliest of those within :data:`TIE_M` of the best).

    Args:
        distances: (E,) the measured distance mesh, m.
        prototype: (T, E) the model's d^_t, m.
        weights: (T, E) the cost's W_t (>= 0); frames weighting no edge are never chosen.
        latest_frame: the clock's frame (fractional frames floor).
    """
    last = int(min(max(float(latest_frame), 0.0), prototype.shape[0] - 1))
    window_w = weights[: last + 1]
    total = window_w.sum(axis=1)
    error = ((prototype[: last + 1] - distances) ** 2 * window_w).sum(axis=1)
    cost = np.where(total > 0, error / np.where(total > 0, total, 1.0), np.inf)
    if not np.isfinite(cost).any():
        return last
    rms = np.sqrt(cost)
    return int(np.argmax(rms <= rms.min() + TIE_M))  # the first within the tie of the best
