"""Whole-body controllers: the distance-mesh method (eq. 10-17) and the joint baseline (eq. 29).

Both run the same per-tick cycle (``step``): forward kinematics at the measured q, the
primary task stack (eq. 13-14), the secondary task, the two-stage IK of
:mod:`controller.solve_ik` under the joint limits, and q_next = q (+) dq.

- :class:`MeshIKController` (the paper's method): secondary = the distance mesh, J_2 = J_cf,
  r_2 = -K_cf c_cf (eq. 11-12), with this tick's object points (environment adaption: the
  mesh's link-object distances follow the object wherever it is).
- :class:`JointIKController` (the baseline of sec. III): secondary = K_theta (theta^_t -
  theta_t) on the joints, in the primary's null space (eq. 29).

Posture modes (the paper's two experiments):

- ``standing``: free-flyer base among the variables; primary = COM (eq. 15) + feet (eq. 16)
  + self-collision (eq. 17).
- ``sitting``: the waist is fixed on a seat, so the base's 6 dofs are not variables, and
  the leg joints are locked at their seated angles (:func:`motionmesh.postures.sitting_configuration`); primary
  = self-collision only (nothing to balance). Implemented by keeping only the active columns
  of v in every Jacobian.

Environment collision (an extension beyond the paper, whose robot model has no table): given
``obstacles`` (static boxes, world frame), the primary also keeps the hands and forearms off
them (:class:`~controller.tasks.environment_collision_task.EnvironmentCollisionTask`, eq. 17's
form plus a velocity damper, like self-collision). Without obstacles nothing changes.

Every tick is bounded (``IKSettings.tick_budget_s`` from the start of ``step``) and falls back
as :mod:`controller.solve_ik` says: the full step, else stage 1's step alone, else a hold (q
returned unchanged, ``info.ok = False``: the caller holds). ``StepInfo.outcome`` and
``reason`` say which, and the controller counts them (``outcome_counts``).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.limits import JointLimits
from controller.settings import IKSettings
from controller.solve_ik import PrioritizedIK, primary_row_count, solve_ik
from controller.tasks import (
    ComTask,
    EnvironmentCollisionTask,
    FeetTask,
    MeshResidualTask,
    MeshTask,
    PostureTask,
    SelfCollisionTask,
    SupportMargin,
    support_polygon,
)
from motionmesh.distance_mesh import edge_lengths
from motionmesh.kinematics import RobotKinematics
from motionmesh.config import POSTURES
from motionmesh.postures import leg_joint_names
from motionmesh.model_artifact import MeshModel
from controller.tasks.environment_collision_task import (
    FOREARM_KEYPOINTS,
    HAND_KEYPOINTS,
    box_from_corners,
    keypoint_bodies,
)
from motionmesh.robots.registry import RobotDescription

@dataclass
class StepInfo:
    """What one tick did (all at the measured q, before the step).

    Attributes:
        frame: model frame used (clipped into the model's range).
        ok: the IK solved; False means q was returned unchanged.
        status: the solver's status or failure reason.
        c_cf: imitation cost of eq. 6 (dimensionless).
        com_error_m: |p_com^ref - p_com| on the ground, m (NaN when sitting).
        com_margin_m: signed distance of the COM projection to the support polygon's
            boundary, m (positive inside; NaN when sitting).
        feet_error_m: largest feet sampling-point error, m (NaN when sitting).
        active_pairs: rows of ``collision.body_pairs`` (checked body pairs) closer than their d^min.
        min_distance_m: smallest surface distance over the checked cylinder pairs, m.
        joint_error_rad: RMS of theta^_t - theta over the variables' joints, rad (NaN without
            a joint baseline).
        solve_time_s: time in the two QPs, s.
        step_time_s: time of the whole ``step``, s.
        iterations: OSQP iterations (stage 1, stage 2).
        obstacle_active_pairs: rows of ``environment.body_obstacle_pairs`` closer than d^min
            (empty without obstacles).
        min_obstacle_distance_m: smallest capsule-obstacle surface distance within the
            influence distance, m (inf without obstacles or when none is that close).
        outcome: ``"full"``, ``"primary"`` (stage 1's step alone) or ``"hold"``
            (:mod:`controller.solve_ik`).
        reason: why the tick fell back (``""`` for ``full``), without numbers.
        shortfall_m: how far stage 1 fell short of the inequality rows the bounds did not let it
            meet (m per tick; 0 when all held).
    """

    frame: int
    ok: bool
    status: str
    c_cf: float
    com_error_m: float
    com_margin_m: float
    feet_error_m: float
    active_pairs: tuple[int, ...]
    min_distance_m: float
    joint_error_rad: float
    solve_time_s: float
    step_time_s: float
    iterations: tuple[int, int]
    obstacle_active_pairs: tuple[int, ...] = ()
    min_obstacle_distance_m: float = float("inf")
    outcome: str = "full"
    reason: str = ""
    shortfall_m: float = 0.0


def settle_fraction(elapsed_s: float, settle_s: float) -> float:
    """How far the settle has gone from the start posture's own targets towards the first
    frame's, 0 to 1: a minimum-jerk ramp 10 u^3 - 15 u^4 + 6 u^5 over ``settle_s`` (u =
    elapsed / settle). The paper starts on the first frame; a robot starts where it stands, and
    aiming at the first frame at once drove its hips at 4 rad/s and its ticks to the budget."""
    if settle_s <= 0.0 or elapsed_s >= settle_s:
        return 1.0
    u = max(elapsed_s, 0.0) / settle_s
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


class _PrioritizedController:
    """The shared cycle of both controllers; subclasses choose the secondary task.

    ``weighting``: ``(kin, W_t, object_points) -> W_t``, called every tick after forward
    kinematics at the measured q (e.g. the manipulability weighting of eq. 21, which depends on
    the configuration); None = the weights as given.

    ``obstacles``: static boxes of the environment (world frame; ``BoxObstacle`` or (centre,
    half extents[, rotation]) tuples, m) the hands and forearms keep off; None or empty = no
    environment-collision task (the paper's setting).

    ``guard_object``: for a model whose object is a box (8 corners, ``box_c{k}`` order), the
    hands keep ``IKSettings.d_min_object`` off it while ``step(..., object_free=True)``: they
    may touch the box but not push it before it is held (one more environment-collision task
    whose box follows the object points; an extension beyond the paper, for physics runs).

    ``clock``: the tick budget's clock, s, monotonic (``time.perf_counter``; a lockstep
    simulation or a test injects one); ``StepInfo``'s times are always wall time.
    """

    def __init__(self, robot: RobotDescription, model: MeshModel, settings: IKSettings = IKSettings(),
                 posture: str = "standing", weights_override: np.ndarray | None = None,
                 constraints: bool = True, obstacles=None, weighting=None, guard_object: bool = False,
                 clock: Callable[[], float] = time.perf_counter):
        if posture not in POSTURES:
            raise ValueError(f"posture must be one of {POSTURES}, got {posture!r}")
        if model.robot != robot.name:
            raise ValueError(f"model is for robot {model.robot!r}, not {robot.name!r}")
        kinds = list(model.point_kinds)
        n_robot = kinds.count("robot")
        if kinds != ["robot"] * n_robot + ["object"] * (len(kinds) - n_robot):
            raise ValueError("model points must be robot points first, then object points")
        self.robot, self.model, self.settings, self.posture = robot, model, settings, posture
        self.kin = RobotKinematics(robot, model.point_names[:n_robot])
        kin = self.kin
        self.n_object_points = len(kinds) - n_robot

        if weights_override is not None:
            weights_override = np.asarray(weights_override, dtype=float)
            if weights_override.shape != model.weights.shape:
                raise ValueError(f"weights_override must be {model.weights.shape}, got {weights_override.shape}")
            if not (np.all(np.isfinite(weights_override)) and np.all(weights_override >= 0)):
                raise ValueError("weights_override must be finite and >= 0")
        self.weights = model.weights if weights_override is None else weights_override
        #: edges the cost weights at some frame (the rest were left out or not selected, sec. II-E)
        self.edges_in_cost = int(np.count_nonzero(self.weights.any(axis=0)))
        self.weighting = weighting

        self.constraints = bool(constraints)
        if posture == "standing" and not constraints:
            # Without balance and feet tasks a free-flying base would drift off: as in the
            # paper's constraint-free run (Fig. 6, left) the base is held and every joint is free.
            self.columns = np.array(sorted(int(v) for v in kin.joint_v_index), dtype=np.int64)
            self.locked_joints = ()
        elif posture == "standing":
            self.columns = np.arange(kin.nv)
            self.locked_joints: tuple[str, ...] = ()
        else:
            self.locked_joints = leg_joint_names(kin)
            locked = {kin.joint_v_index[robot.joint_names.index(n)] for n in self.locked_joints}
            self.columns = np.array([v for v in kin.joint_v_index if v not in locked], dtype=np.int64)
        self._all_columns = len(self.columns) == kin.nv

        # gains per tick of dt, dampings on the task error: the same behaviour at any rate
        # (controller.settings); at 200 Hz these are the paper's numbers
        s, mu = settings, settings.lm_damping_primary
        k_ca, k_com, k_feet = s.tick_gain(s.k_ca), s.tick_gain(s.k_com), s.tick_gain(s.k_feet)
        self._damper_gain = s.tick_gain(s.collision_damper_gain)
        self.collision = SelfCollisionTask(kin, robot.cylinders, robot.collision_pairs, k_ca, settings.d_min,
                                           lm_damping=mu * s.damping_scale(s.k_ca),
                                           influence=settings.collision_influence, damper_gain=self._damper_gain,
                                           contact_pairs=robot.contact_pairs, d_min_contact=settings.d_min_contact,
                                           form=settings.collision_form)
        if posture == "standing":
            self.com = ComTask(kin, k_com, lm_damping=mu * s.damping_scale(s.k_com))
            self.feet = FeetTask(kin, k_feet, lm_damping=mu * s.damping_scale(s.k_feet))
            self.primary = [self.com, self.feet, self.collision]
        else:
            self.com = self.feet = None
            self.primary = [self.collision]
        if not constraints:
            # Balance and feet off (the paper's Fig. 6, left); self-collision avoidance stays:
            # a motion that drives the robot into itself is not one to run on hardware.
            self.primary = [self.collision]
        self.environment = None
        self.inequalities = [self.collision]
        if obstacles is not None and len(obstacles):
            self.environment = self._environment_task(
                obstacles, settings.d_min if settings.d_min_environment is None else settings.d_min_environment,
                HAND_KEYPOINTS + FOREARM_KEYPOINTS)
            self.primary.append(self.environment)
            self.inequalities.append(self.environment)
        self.object_guard = None
        if guard_object and self.n_object_points == 8 and model.object_trajectory is not None:
            # The guard's box has the demonstrated extents at the object points' pose: a real box
            # smaller than demonstrated is guarded with that margin (the simulated box is 4 cm
            # shallower, so the fingers stop 2 cm off its front face; its sides, which the palms
            # must touch, are the demonstrated ones).
            self.object_guard = self._environment_task([box_from_corners(model.object_trajectory[0])],
                                                       settings.d_min_object, HAND_KEYPOINTS)
            self.object_guard.enabled = False
            self.primary.append(self.object_guard)
            self.inequalities.append(self.object_guard)
        k_cf, cf_scale = s.tick_gain(s.k_cf), s.damping_scale(s.k_cf)
        if settings.mesh_form == "residual":
            self.mesh = MeshResidualTask(kin, model.edges, self.n_object_points, k_cf,
                                         lm_damping=settings.lm_damping_mesh_residual * cf_scale)
        else:
            self.mesh = MeshTask(kin, model.edges, self.n_object_points, k_cf,
                                 lm_damping=settings.lm_damping_mesh * cf_scale)
        self.secondary = self._secondary_tasks()
        self.limits = JointLimits(kin, settings.dt, self.columns)
        m1 = sum(t.dim for t in self.primary)
        m2 = sum(t.dim for t in self.secondary)
        self.clock = clock
        self.solver = PrioritizedIK(len(self.columns), m1, m2, self.limits.variable_index, settings,
                                    n_inequalities=sum(t.dim for t in self.inequalities), clock=clock,
                                    n_primary_rows=primary_row_count(self.primary))
        #: ticks per (outcome, reason) since construction, e.g. {("full", ""): 1150, ("primary", "budget"): 2}
        self.outcome_counts: Counter = Counter()

        self._baseline = None
        if model.joint_baseline is not None:
            order = [model.joint_baseline.joint_names.index(n) for n in robot.joint_names]
            self._baseline = model.joint_baseline.prototype[:, order]
        joint_of_v = {int(v): k for k, v in enumerate(kin.joint_v_index)}
        self._variable_joints = np.array([joint_of_v[int(c)] for c in self.columns if int(c) in joint_of_v])
        self._dv = np.zeros(kin.nv)
        self.support = None  # (k, 2) support polygon after reset (standing)
        self.q0 = None
        self._start_distances = self._start_joints = None  # the settle's start (see step)

    def _environment_task(self, obstacles, d_min: float, keypoints) -> EnvironmentCollisionTask:
        """Eq. 17's form between the bodies at ``keypoints`` (the robot's own names) and boxes."""
        s = self.settings
        return EnvironmentCollisionTask(self.kin, self.robot.cylinders, obstacles, s.tick_gain(s.k_ca), d_min,
                                        bodies=keypoint_bodies(self.robot, keypoints),
                                        lm_damping=s.lm_damping_primary * s.damping_scale(s.k_ca),
                                        influence=s.collision_influence, damper_gain=self._damper_gain,
                                        form=s.collision_form)

    def _secondary_tasks(self) -> list:
        raise NotImplementedError

    def _set_secondary_targets(self, frame: float, settle: float = 1.0) -> None:
        pass

    def _secondary_start(self, q: np.ndarray):
        """The secondary tasks' own targets at ``q`` (the settle's start); None without any."""
        return None

    # -- the cycle ------------------------------------------------------------------------
    def reset(self, q0: np.ndarray) -> None:
        """Start at q0: hold the feet where they are, aim the COM at the support polygon's centre."""
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (self.kin.nq,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"q0 must be a finite ({self.kin.nq},) configuration")
        self.q0 = q0.copy()
        self._start_distances = self._start_joints = None  # the settle's start: taken at the next step
        self.limits.stop()  # from standstill: the first steps ramp up within the acceleration limits
        self.kin.update(q0)
        if self.posture == "standing":
            self.feet.set_reference(self.kin)
            self.com.set_reference_from_soles(self.kin)
            soles = [self.kin.frame_placement(fid) for fid in self.kin.sole_frame_ids]
            self.support = support_polygon(soles, self.robot.sole_size)
            self._support_margin = SupportMargin(self.support)

    def frame_index(self, frame: float) -> int:
        """The model frame at or before ``frame``, clipped into the model's range."""
        return int(min(max(float(frame), 0.0), self.model.n_frames - 1.0))  # int() floors at >= 0

    def frame_at(self, time_s: float) -> float:
        """The (fractional) model frame at ``time_s`` into the motion: the model's time base
        sampled at the robot's rate (a 100 Hz robot steps two frames per tick)."""
        return float(time_s) * self.model.rate_hz

    def planned_object_points(self, frame: float) -> np.ndarray | None:
        """The model's object points (O, 3) at ``frame`` (interpolated), m; None without an object."""
        if self.model.object_trajectory is None:
            return None
        return self._sample(self.model.object_trajectory, frame)

    def _sample(self, table: np.ndarray, frame: float) -> np.ndarray:
        """``table[frame]`` (T, ...), linearly interpolated between frames, clipped to the range."""
        position = min(max(float(frame), 0.0), self.model.n_frames - 1.0)
        k = int(position)
        share = position - k
        if share == 0.0:
            return table[k]
        return (1.0 - share) * table[k] + share * table[k + 1]

    def step(self, q: np.ndarray, frame: float, object_points: np.ndarray | None = None,
             object_free: bool = False, settle: float = 1.0) -> tuple[np.ndarray, StepInfo]:
        """One tick: the next configuration q (+) dq and what happened.

        Args:
            q: measured configuration (pinocchio q, (nq,)).
            frame: model frame (models are sampled at their ``rate_hz``, 200 Hz; a robot at
                another rate passes fractional frames, ``frame_at(t)``, and the targets are
                interpolated between frames); clipped into the model's range.
            object_points: (O, 3) current object corner positions, m (robot world frame);
                None = the model's prototype object trajectory at this frame.
            object_free: the object is not held yet (a sensor of the bridge): with
                ``guard_object`` the hands may touch it but not push it this tick.
            settle: how far the targets have gone from the start posture's own (the mesh's
                distances, the joint angles, as at the first step after :meth:`reset`) to the
                frame's, 0 to 1 (:func:`settle_fraction`); 1 = the frame's.
        """
        if self.q0 is None:
            raise RuntimeError("call reset(q0) before step()")
        start = time.perf_counter()
        deadline = self.clock() + self.settings.tick_budget_s
        q = np.asarray(q, dtype=float)
        if q.shape != (self.kin.nq,):
            raise ValueError(f"q must be a ({self.kin.nq},) configuration, got shape {q.shape}")
        position = float(frame)
        frame = self.frame_index(position)
        if not np.isfinite(q).all():  # a bad measurement: hold, never feed NaN to the solver
            nan = float("nan")
            self.outcome_counts["hold", "non-finite state"] += 1
            self.limits.stop()
            return q.copy(), StepInfo(frame, False, "non-finite state", nan, nan, nan, nan, (), nan, nan,
                                      0.0, time.perf_counter() - start, (0, 0), outcome="hold", reason="non-finite state")
        if object_points is None:
            object_points = (self._sample(self.model.object_trajectory, position)
                             if self.model.object_trajectory is not None else np.zeros((0, 3)))
        object_points = np.asarray(object_points, dtype=float).reshape(-1, 3)
        if len(object_points) != self.n_object_points:
            raise ValueError(f"expected {self.n_object_points} object points, got {len(object_points)}")
        if self.object_guard is not None:
            self.object_guard.enabled = bool(object_free)
            if object_free:
                box = box_from_corners(object_points)
                self.object_guard.move_obstacle(0, box.centre, box.rotation)
        self.kin.update(q)
        weights = self._sample(self.weights, position)
        if self.weighting is not None:
            weights = self.weighting(self.kin, weights, object_points)
        prototype = self._sample(self.model.prototype, position)
        if settle < 1.0:
            if self._start_distances is None:  # the start posture's own mesh, as first measured
                points = np.vstack([self.kin.point_positions(), object_points]) if len(object_points) else \
                    self.kin.point_positions()
                self._start_distances = edge_lengths(points, self.model.edges)
                self._start_joints = self._secondary_start(q)
            prototype = (1.0 - settle) * self._start_distances + settle * prototype
        self.mesh.set_target(prototype, weights, object_points)
        self._set_secondary_targets(position, settle)

        result = solve_ik(self.kin, q, self.primary, self.secondary, self.limits, self.solver,
                          None if self._all_columns else self.columns, inequality=self.inequalities,
                          deadline=deadline)
        self.outcome_counts[result.outcome, result.reason] += 1
        if self.mesh not in self.secondary:
            self.mesh.compute_error(self.kin, q)  # c_cf for the record
        if result.ok:
            self._dv[:] = 0.0
            self._dv[self.columns] = result.dq
            q_next = self.kin.integrate(q, self._dv)
            self.limits.record_step(result.dq[self.limits.variable_index])
        else:
            q_next = q.copy()
            self.limits.stop()  # held: the resume ramps up from standstill

        if self.posture == "standing" and self.constraints:
            com_xy = self.kin.data.com[0][:2]
            reference = self.com.reference
            com_error = math.hypot(reference[0] - com_xy[0], reference[1] - com_xy[1])
            com_margin = self._support_margin(com_xy)
            feet = self.feet.last_error.reshape(-1, 3)
            feet_error = math.sqrt(float(np.einsum("ij,ij->i", feet, feet).max()))
        else:
            com_error = com_margin = feet_error = float("nan")
        joint_error = float("nan")
        if self._baseline is not None and len(self._variable_joints):
            diff = self._baseline[frame, self._variable_joints] - q[self.kin.joint_q_index[self._variable_joints]]
            joint_error = math.sqrt(float(diff @ diff) / len(diff))
        info = StepInfo(
            frame=frame,
            ok=result.ok,
            status=result.status,
            c_cf=float(self.mesh.value),
            com_error_m=com_error,
            com_margin_m=com_margin,
            feet_error_m=feet_error,
            active_pairs=tuple(self.collision.active_pairs.tolist()),
            min_distance_m=float(self.collision.distances.min()) if self.collision.dim else float("inf"),
            joint_error_rad=joint_error,
            solve_time_s=result.solve_time_s,
            step_time_s=time.perf_counter() - start,
            iterations=result.iterations,
            outcome=result.outcome,
            reason=result.reason,
            shortfall_m=result.shortfall_m,
        )
        if self.environment is not None:
            info.obstacle_active_pairs = tuple(int(i) for i in self.environment.active_pairs)
            info.min_obstacle_distance_m = float(np.min(self.environment.distances, initial=np.inf))
        return q_next, info


class MeshIKController(_PrioritizedController):
    """The paper's method: secondary task = the distance mesh (eq. 10-17).

    Args:
        robot: the robot description (``load_robot``).
        model: the learned task (its robot points are the kinematics' mesh points).
        settings: gains and solver parameters.
        posture: ``"standing"`` or ``"sitting"`` (module docstring).
        weights_override: (T, E) weights to use instead of ``model.weights`` (manipulability
            weighting eq. 18-22, edge selection eq. 23-28).
    """

    def _secondary_tasks(self) -> list:
        return [self.mesh]


class JointIKController(_PrioritizedController):
    """The joint-angle baseline of eq. 29: secondary = K_theta (theta^_t - theta_t).

    Same arguments as :class:`MeshIKController` (``weights_override`` only changes the
    reported c_cf); the model must carry a joint baseline.
    """

    def _secondary_tasks(self) -> list:
        if self.model.joint_baseline is None:
            raise ValueError("the model has no joint-angle baseline (eq. 29)")
        self.posture_task = PostureTask(self.kin, self.settings.tick_gain(self.settings.k_theta))
        return [self.posture_task]

    def _secondary_start(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q)[self.posture_task.q_index].copy()

    def _set_secondary_targets(self, frame: float, settle: float = 1.0) -> None:
        target = self._sample(self._baseline, frame)
        if settle < 1.0:
            target = (1.0 - settle) * self._start_joints + settle * target
        self.posture_task.set_target(target)
