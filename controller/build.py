"""The one builder of the tick's controller: a model and a :class:`ControllerConfig` in, a
ready :class:`~controller.whole_body.MeshIKController` or
:class:`~controller.whole_body.JointIKController` out.

Everything done once per model happens here, off the tick (the controller service calls it on
its model thread, ``reproduce`` before its run): the edge selection of sec. II-E (eq. 23-28)
restricts the weights once for the whole motion, as the paper does (selecting per time step
would make the mesh, and so the motion, discontinuous). What depends on the configuration is
left to the tick: the manipulability weighting of eq. 21 reweights every tick, after the
forward kinematics (:class:`~controller.manipulability.ManipulabilityReweighting`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from controller.config import ControllerConfig
from controller.edge_selection import select_edges, selected_weights
from controller.manipulability import ManipulabilityReweighting
from controller.whole_body import JointIKController, MeshIKController
from motionmesh.errors import MotionMeshError
from motionmesh.model_artifact import MeshModel
from motionmesh.robots.registry import RobotDescription


def check_model_fits(model: MeshModel, config: ControllerConfig) -> None:
    """Raise :class:`MotionMeshError` (one line, for the user) where ``config`` asks what the
    model cannot do."""
    if config.method == "joint" and model.joint_baseline is None:
        raise MotionMeshError("the model has no joint-angle baseline (eq. 29) for the joint method: "
                              "learn it again with the baseline")


def controller_weights(model: MeshModel, config: ControllerConfig, mean_points: np.ndarray | None = None) -> np.ndarray:
    """The (T, E) weights the controller uses: the model's, restricted to the edges that
    ``config.edges_fraction`` and ``config.selection`` keep (sec. II-E). ``mean_points``: the
    spring selection's directions (None: from the prototype, the paper's "summed d^")."""
    if config.edges_fraction >= 1.0:
        return model.weights
    mask = select_edges(model, config.edges_fraction, method=config.selection, mean_points=mean_points)
    return selected_weights(model.weights, mask)


def build_controller(robot: RobotDescription, model: MeshModel, config: ControllerConfig, *, obstacles=None,
                     guard_object: bool = False, clock: Callable[[], float] = time.perf_counter,
                     mean_points: np.ndarray | None = None) -> MeshIKController | JointIKController:
    """The controller of ``config`` for ``model`` on ``robot`` (module docstring).

    Args:
        robot, model: the robot (``load_robot``) and the learned task for it.
        config: the method's options and ``config.ik``'s gains and budget.
        obstacles: static boxes the hands and forearms keep off (the bridge's table), or None.
        guard_object: keep the hands off the object until it is held (physics runs).
        clock: the tick budget's clock (``lockstep_clock`` where the robot waits).
        mean_points: the spring selection's directions (:func:`controller_weights`).
    """
    check_model_fits(model, config)
    weights = controller_weights(model, config, mean_points)
    cls = MeshIKController if config.method == "mesh" else JointIKController
    controller = cls(robot, model, config.ik, posture=config.posture,
                     weights_override=None if weights is model.weights else weights,
                     constraints=config.constraints, obstacles=obstacles, guard_object=guard_object, clock=clock)
    if config.manipulability:  # mesh only (ControllerConfig checks)
        controller.weighting = ManipulabilityReweighting(controller.kin, model.edges, len(controller.kin.point_names),
                                                         config.manipulability_scaling)
    return controller
