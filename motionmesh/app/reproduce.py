"""Reproducing a learned task on the robot (paper sec. II-C..E, III), kinematic or in PyBullet.

One driver, the services' own: the controller service's core (:class:`controller.core.ControllerCore`,
built from the run's :class:`~controller.config.ControllerConfig`) answers each state of a robot
backend in lockstep, in process, as the service answers the bridge's in ``up --lockstep``. The
backend is the PyBullet robot the bridge serves (``--physics on``: the box a real body carried
by the hands, which may touch it but not push it until it is held: the object guard,
``IKSettings.d_min_object``), or an ideal position-controlled robot
(:class:`robot_bridge.kinematic_backend.KinematicBackend`: the box follows its demonstrated path
shifted by ``object_offset``). The robot stands for :data:`START_AT_S`, takes ``settle_s`` to
move onto the model's first frame, then the controller runs one model frame per 5 ms tick.

The run is read off the robot's states (configurations, mesh points, COM, soles) by
:func:`recording_from_states`, as ``up``'s summary reads its run, and summarised by
:func:`metrics` into what ``metrics.json`` holds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from controller.build import check_model_fits as check_controller_fits
from controller.config import CONSTRAINTS_OFF_NEEDS_KINEMATIC, ControllerConfig
from controller.core import PHASE_HOLDS, ControllerCore
from controller.cost import DistanceMeshCost
from controller.object_points import ObjectPoints
from controller.metrics import (
    box_task,
    base_tilt_deg,
    c_cf_mean,
    capsule_segments,
    com_margin_min,
    fell,
    feet_drift_max,
    hand_object_error_mean,
    hand_object_prototype,
    joint_error_cumulative,
    limit_violations,
    peak_joint_speed,
    point_error_mean,
    self_collisions,
    sole_tilt_max_deg,
    urdf_self_collisions,
)
from controller.settings import IKSettings
from controller.solve_ik import lockstep_clock
from motionmesh.postures import sitting_configuration
from motionmesh.errors import MotionMeshError
from motionmesh.kinematics import RobotKinematics
from motionmesh.model_artifact import MeshModel
from motionmesh.robots.registry import half_sitting_configuration, load_robot
from robot_bridge.backend import DEFAULT_PERIOD_S

#: The controller's defaults, written once (:class:`controller.config.ControllerConfig`).
_CONTROLLER = ControllerConfig()
#: Robot time at which a run starts the motion, s: the robot stands on its feet first (``up``'s
#: too, so that a reproduction and a run of the services see the same states).
START_AT_S = 0.5

#: A base below this fraction of its starting height has fallen (a fallen humanoid's waist
#: is near the ground; a deep squat keeps it above ~0.7 of its half-sitting height).
FALL_HEIGHT_FRACTION = 0.6
#: A sole tilted beyond this from flat has left the floor: the robot rocks over its edge, degrees.
#: Standing soles stay within 1.3 degrees in the box runs; the one run whose soles slid 8.6 cm
#: tilted one 5 degrees. (The base's own tilt is no measure of a fall: at 10 cm along the table
#: the kinematic plan itself ends bowed at 21-23 degrees, which a 20-degree line called a fall.)
FALL_SOLE_TILT_DEG = 3.0
#: Soles slid farther than this from where they stood: the robot has fallen (or is about to), m.
FALL_FEET_SLID_M = 0.02
#: Largest box shift accepted on any axis, m: HRP-4's arms reach well under this from a fixed stance.
MAX_OBJECT_OFFSET_M = 1.0


@dataclass(frozen=True)
class ReproductionSettings:
    """What ``motionmesh reproduce`` varies (each maps to one command-line option).

    The method's options are :class:`~controller.config.ControllerConfig`'s, under its names and
    with its defaults and checks (:meth:`controller_config`); a reproduction adds where the
    object is and whether the robot is simulated.

    Attributes:
        method, posture, edges_fraction, selection, manipulability, manipulability_scaling,
            constraints, settle_s, speed: :class:`~controller.config.ControllerConfig`'s.
        object_offset: (dx, dy, dz) m added to the box's demonstrated pose (Fig. 5).
        physics: run in PyBullet (box a real body) instead of kinematically.
    """

    method: str = _CONTROLLER.method
    posture: str = _CONTROLLER.posture
    object_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    edges_fraction: float = _CONTROLLER.edges_fraction
    selection: str = _CONTROLLER.selection
    manipulability: bool = _CONTROLLER.manipulability
    manipulability_scaling: str = _CONTROLLER.manipulability_scaling
    constraints: bool = _CONTROLLER.constraints
    physics: bool = False
    settle_s: float = _CONTROLLER.settle_s
    speed: float | None = _CONTROLLER.speed

    def __post_init__(self):
        self.controller_config()  # the method's checks, said once
        if len(self.object_offset) != 3 or not np.all(np.isfinite(self.object_offset)):
            raise MotionMeshError("object offset must be three finite numbers DX,DY,DZ (m)")
        if np.max(np.abs(self.object_offset)) > MAX_OBJECT_OFFSET_M:
            raise MotionMeshError(f"object offset must be within +-{MAX_OBJECT_OFFSET_M:g} m on each axis (the "
                                  f"robot's reach), got {tuple(self.object_offset)}")
        if self.physics and not self.constraints:
            raise MotionMeshError(CONSTRAINTS_OFF_NEEDS_KINEMATIC)

    @classmethod
    def of(cls, config: ControllerConfig, object_offset=(0.0, 0.0, 0.0), physics: bool = False) -> "ReproductionSettings":
        """The settings of a run of ``config``'s method (its ``ik`` apart)."""
        return cls(method=config.method, posture=config.posture, object_offset=tuple(object_offset),
                   edges_fraction=config.edges_fraction, selection=config.selection,
                   manipulability=config.manipulability, manipulability_scaling=config.manipulability_scaling,
                   constraints=config.constraints, physics=physics, settle_s=config.settle_s, speed=config.speed)

    def controller_config(self, ik: IKSettings | None = None, **fields) -> ControllerConfig:
        """The controller's settings of this run (``ik``: its gains; default the paper's)."""
        return ControllerConfig(method=self.method, posture=self.posture, constraints=self.constraints,
                                manipulability=self.manipulability, manipulability_scaling=self.manipulability_scaling,
                                edges_fraction=self.edges_fraction, selection=self.selection, settle_s=self.settle_s,
                                speed=self.speed, ik=ik or IKSettings(), **fields)


@dataclass
class Recording:
    """Per-frame record of a reproduction (T = the model's frames).

    Attributes:
        times_s (T,), q (T, nq), joint_angles (T, n) rad, points (T, n_points, 3) m (the
        mesh's robot points, then object points), c_cf (T,) eq. 6 with the model's full
        weights, com_xy (T, 2) m, soles (T, 2, 3) m, sole_normals (T, 2, 3) (the soles' z axes),
        base_height (T,) m, support (k, 2)
        polygon m, solver_failures, step_time_s (T,) s, and the settings and IK settings it ran with;
        commanded (T, n) rad: the joint targets the controller sent, in answer to the state
        before each frame's (the robot's safety filter may cut them: the measured joints are
        ``joint_angles``);
        edges_kept (E,) bool: the edges the controller's cost weighted (sec. II-E), or None.
    """

    times_s: np.ndarray
    q: np.ndarray
    joint_angles: np.ndarray
    points: np.ndarray
    c_cf: np.ndarray
    com_xy: np.ndarray
    soles: np.ndarray
    sole_normals: np.ndarray
    base_height: np.ndarray
    support: np.ndarray | None
    solver_failures: int
    step_time_s: np.ndarray
    settings: ReproductionSettings
    extra: dict = field(default_factory=dict)
    ik_settings: IKSettings = field(default_factory=IKSettings)
    commanded: np.ndarray | None = None
    edges_kept: np.ndarray | None = None


def check_model_fits(model: MeshModel, settings: ReproductionSettings, ik_settings: IKSettings | None = None) -> None:
    """Raise :class:`MotionMeshError` (one line, for the user) where the settings ask what the
    model cannot do; the controllers' own checks are for library callers."""
    dt = (ik_settings or IKSettings()).dt
    if abs(model.rate_hz * dt - 1.0) > 1e-9:
        raise MotionMeshError(f"the model runs at {model.rate_hz:g} Hz but the reproduction ticks at "
                              f"{1 / dt:g} Hz: a reproduction records one model frame per tick (the controller "
                              f"itself runs at any rate)")
    check_controller_fits(model, settings.controller_config(ik_settings))
    if np.any(settings.object_offset) and model.object_trajectory is None:
        raise MotionMeshError(f"the {model.scenario} model has no object to move: drop the object offset")


def reproduce(
    model: MeshModel,
    settings: ReproductionSettings,
    ik_settings: IKSettings | None = None,
    progress: Callable[[int], None] | None = None,
    backend_factory: Callable | None = None,
) -> Recording:
    """Run one reproduction; see the module docstring.

    Args:
        model: the learned task (its robot must be a known robot).
        settings: what to vary.
        ik_settings: gains; default the paper's (K_cf 0.2, K_com = K_f 0.3, K_ca 0.5).
        progress: called with 1 per model frame recorded.
        backend_factory: ``(robot, model, settings) -> RobotBackend``, configured and active
            (default: :func:`pybullet_backend_factory` with physics, else
            :func:`kinematic_backend_factory`; the controller never knows which).
    """
    check_model_fits(model, settings, ik_settings)
    robot = load_robot(model.robot)
    ik = ik_settings or IKSettings()
    config = settings.controller_config(ik, start_at_s=START_AT_S, task=model.scenario, robot=model.robot)
    if backend_factory is None:
        backend_factory = pybullet_backend_factory if settings.physics else kinematic_backend_factory
    backend = backend_factory(robot, model, settings)
    try:
        with threadpool_limits(limits=1):  # one BLAS thread, as the service's tick: the same numbers
            return _drive(model, settings, config, robot, backend, progress)
    finally:
        backend.shutdown()


def _drive(model, settings, config, robot, backend, progress) -> Recording:
    """The one driver: :meth:`ControllerCore.tick` answers each of ``backend``'s states in
    lockstep, as the controller service answers the bridge's (``up --lockstep``); the run is
    then read off the states as ``up``'s summary reads it (:func:`recording_from_states`)."""
    from robot_bridge.in_process import run_lockstep
    from robot_bridge.service import robot_meta

    core = ControllerCore(config, clock=lockstep_clock)
    meta = robot_meta(backend, robot, settings.posture, lockstep=True)
    core.configure(meta)
    core.activate()
    core.offer(model)
    times = MotionTimes(model, config.settle_s, core.speed, backend.period_s)
    commands, failures, step_time = {}, 0, []

    def answer(state):
        nonlocal failures
        command, record = core.tick(state)
        commands[state.seq] = np.array(command.joint_positions, dtype=float)
        failures += record.outcome == "hold" and record.reason not in PHASE_HOLDS  # the solver's, or a bad state
        if times.frame_of(state.seq + 1) is not None:
            step_time.append(record.compute_s)
            if progress is not None:
                progress(1)
        return command.joint_positions

    states = run_lockstep(backend, answer, [o["name"] for o in meta["objects"]], times.last_seq)
    object_points = meta["objects"][0]["points"] if meta["objects"] else None
    rec = recording_from_states(model, settings, states, commands, times, object_points, config.ik,
                                solver_failures=failures, step_time_s=np.array(step_time))
    rec.edges_kept = core.controller.weights.any(axis=0)
    return rec


class MotionTimes:
    """When a run's model frames are, in the robot's states (``reproduce`` and ``up`` alike).

    The motion starts at :data:`START_AT_S` (that state's tick only resets), settles for
    ``settle_s``, then frame k's command answers the state at START_AT_S + (settle_s + k /
    rate) / speed; the state after it, one period later, is how the robot measured frame k.

    Args:
        model: the task (its frames and rate).
        settle_s, speed: the controller's settle and playback speed.
        period_s: the robot's period, s.
    """

    def __init__(self, model: MeshModel, settle_s: float, speed: float, period_s: float):
        self.n_frames, self.period_s = model.n_frames, period_s
        first = START_AT_S + settle_s / speed
        self.seqs = np.array([int(round((first + k / (model.rate_hz * speed)) / period_s)) + 1
                              for k in range(model.n_frames)])
        self._frame = {int(seq): k for k, seq in enumerate(self.seqs)}
        self.last_seq = int(self.seqs[-1])

    def frame_of(self, seq: int) -> int | None:
        """The frame the state ``seq`` measured, or None (standing, settling, between frames)."""
        return self._frame.get(int(seq))


def recording_from_states(model: MeshModel, settings: ReproductionSettings, states, commands: dict,
                          times: MotionTimes, object_points=None, ik_settings: IKSettings | None = None,
                          solver_failures: int = 0, step_time_s=None) -> Recording:
    """The :class:`Recording` of a run from the robot's states (:class:`~motionmesh.wire.StateMessage`,
    in seq order) and the joint targets commanded in answer to each (``commands``: seq -> (n,)):
    at each of ``times``' frames the measured configuration, mesh points (the object's from its
    measured pose and ``object_points``, its (k, 3) points in its own frame), COM and soles.
    The support polygon is the soles' as the robot stood when the motion started."""
    from motionmesh.support import support_polygon

    robot = load_robot(model.robot)
    kin = RobotKinematics(robot, model.point_names[:sum(k == "robot" for k in model.point_kinds)])
    cost = DistanceMeshCost(model.edges, kin.nv)
    by_seq = {int(s.seq): s for s in states}
    missing = [int(seq) for seq in times.seqs if int(seq) not in by_seq or int(seq) - 1 not in commands]
    if missing:
        raise MotionMeshError(f"the run has no state or command for {len(missing)} of the model's {times.n_frames} "
                              f"frames (the first at seq {missing[0]})")
    local = None if object_points is None else ObjectPoints(object_points)
    rec = {k: [] for k in ("q", "points", "c_cf", "com", "soles", "sole_normals", "base_z", "commanded")}
    for frame, seq in enumerate(times.seqs):
        state = by_seq[int(seq)]
        q = kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions)
        kin.update(q, jacobians=False)
        points = kin.point_positions()
        if local is not None and len(state.object_poses):
            points = np.vstack([points, local.measured(state.object_poses[0])])
        rec["commanded"].append(commands[int(seq) - 1])
        rec["q"].append(q)
        rec["points"].append(points)
        rec["c_cf"].append(cost.compute_cost(points, model.prototype[frame], model.weights[frame]))
        rec["com"].append(kin.center_of_mass(q)[:2])
        rec["soles"].append([kin.frame_placement(f).translation.copy() for f in kin.sole_frame_ids])
        rec["sole_normals"].append([kin.frame_placement(f).rotation[:, 2].copy() for f in kin.sole_frame_ids])
        rec["base_z"].append(q[2])
    support = None
    if settings.posture == "standing":
        start = by_seq.get(int(round(START_AT_S / times.period_s)), states[0])
        kin.update(kin.configuration(start.base_position, start.base_quaternion_xyzw, start.joint_positions),
                   jacobians=False)
        support = support_polygon([kin.frame_placement(f).homogeneous for f in kin.sole_frame_ids], robot.sole_size)
    q_all = np.array(rec["q"])
    return Recording(
        times_s=model.times_s.copy(),
        q=q_all,
        joint_angles=kin.joint_angles(q_all),
        points=np.array(rec["points"]),
        c_cf=np.array(rec["c_cf"]),
        com_xy=np.array(rec["com"]),
        soles=np.array(rec["soles"]),
        sole_normals=np.array(rec["sole_normals"]),
        base_height=np.array(rec["base_z"]),
        support=support,
        solver_failures=solver_failures,
        step_time_s=np.zeros(times.n_frames) if step_time_s is None else np.asarray(step_time_s, dtype=float),
        settings=settings,
        ik_settings=ik_settings or IKSettings(),
        commanded=np.array(rec["commanded"]),
    )


#: How far past a position limit a measured joint of a physics run may sit before it counts as
#: a violation, rad: PyBullet's joint-limit constraints let a joint pressed by contact sit past
#: its limit by the solver's error (the box on HRP-4's finger L_HAND_J0: up to 1.1 mrad, its
#: command at 5 mrad inside); a controller's own violation goes further. Commands are checked
#: against the limits exactly (kinematic runs, the safety filter).
MEASURED_LIMIT_TOL_RAD = 0.002


def fallen(base_heights, sole_tilt_max_deg: float, com_margin_min: float | None, feet_drift_max: float) -> bool:
    """The robot fell: its base sank below :data:`FALL_HEIGHT_FRACTION` of its start height, or
    a sole tilted beyond :data:`FALL_SOLE_TILT_DEG`, or its COM left the support polygon, or its
    soles slid beyond :data:`FALL_FEET_SLID_M`."""
    heights = np.asarray(base_heights, dtype=float)
    return bool(fell(heights, FALL_HEIGHT_FRACTION * heights[0]) or sole_tilt_max_deg > FALL_SOLE_TILT_DEG
                or (com_margin_min is not None and com_margin_min < 0) or feet_drift_max > FALL_FEET_SLID_M)


def lap_phase(model: MeshModel) -> np.ndarray:
    """Frames where the demonstrations had the hands on the lap: in the first half, where the
    prototype's hand-thigh score d(hand, hip) + d(hand, knee) - d(hip, knee) (zero on the thigh's
    axis) is within 3 cm of its minimum."""
    names = list(model.point_names)
    edge_index = {tuple(sorted((int(i), int(j)))): e for e, (i, j) in enumerate(model.edges)}

    def proto(a, b):
        return model.prototype[:, edge_index[tuple(sorted((names.index(a), names.index(b))))]]

    score = np.mean([proto(f"{s}_hand", f"{s}_hip") + proto(f"{s}_hand", f"{s}_knee") - proto(f"{s}_hip", f"{s}_knee")
                     for s in ("l", "r")], axis=0)
    half = len(score) // 2
    return np.flatnonzero(score[:half] <= score[:half].min() + 0.03)


def lap_gap_mean(model: MeshModel, rec: Recording) -> float:
    """Mean gap between the hands and their thighs (m) while the demonstrations had them on the
    lap: the exact distance between the URDF's hand shapes (palm, gripper, thumb) and thigh
    cylinder (:func:`controller.metrics.hand_thigh_gap`), over :func:`lap_phase`."""
    from controller.metrics import hand_thigh_gap
    from motionmesh.robots.registry import load_robot

    phase = lap_phase(model)
    return float(hand_thigh_gap(load_robot(model.robot), rec.q[phase]).mean())


def ik_summary(ik: IKSettings) -> dict:
    """The IK's gains (eq. 12, 15-17, 29; per tick) and the forms its tasks take, for metrics.json."""
    return {"k_cf": ik.k_cf, "k_com": ik.k_com, "k_feet": ik.k_feet, "k_ca": ik.k_ca, "k_theta": ik.k_theta,
            "mesh_form": ik.mesh_form, "collision_form": ik.collision_form, "tick_s": ik.dt}


def metrics(model: MeshModel, rec: Recording, reference: Recording | None = None) -> dict:
    """The reproduction's ``metrics.json`` content (units in the key names' docs below).

    c_cf_mean (eq. 6, dimensionless), joint_error_cumulative (rad, sum over frames of the
    L1 joint error against the baseline prototype), hand_object_error_mean (m),
    peak_joint_speed (rad/s), point_error_mean (m, against ``reference``: the full-mesh run;
    0 when this is the full mesh), com_margin_min (m, positive inside), feet_drift_max (m),
    self_collisions (frames with two enclosing capsules of a checked pair interpenetrating),
    self_collisions_urdf (checked frames with two of the URDF's real collision shapes interpenetrating:
    every frame on HRP-4, every 20th on a mesh-shaped robot such as JVRC-1),
    limit_violations (samples), base_tilt_max_deg, sole_tilt_max_deg, lap_gap_mean (m, sitting runs
    of a model with hands, hips and knees: :func:`lap_gap_mean`; None otherwise), fell (with physics :func:`fallen`: sank, a sole tilted, COM
    outside the support polygon or soles slid; kinematic: sank), and the settings (with the IK's gains and forms; null for
    an option that had no effect).
    """
    robot = load_robot(model.robot)
    dt = 1.0 / model.rate_hz
    n_robot = sum(k == "robot" for k in model.point_kinds)
    out = {"c_cf_mean": c_cf_mean(rec.c_cf)}
    out["joint_error_cumulative"] = None  # no baseline prototype to compare with
    if model.joint_baseline is not None:
        order = [model.joint_baseline.joint_names.index(n) for n in robot.joint_names]
        out["joint_error_cumulative"] = joint_error_cumulative(model.joint_baseline.prototype[:, order],
                                                               rec.joint_angles)
    names = list(model.point_names)
    objects = [i for i, k in enumerate(model.point_kinds) if k == "object"]
    if objects and "l_hand" in names and "r_hand" in names:
        hands = rec.points[:, [names.index("l_hand"), names.index("r_hand")]]
        out["hand_object_error_mean"] = hand_object_error_mean(hands, rec.points[:, objects],
                                                               hand_object_prototype(model))
    else:
        out["hand_object_error_mean"] = None
    out["peak_joint_speed"] = peak_joint_speed(rec.joint_angles, dt)
    out["point_error_mean"] = 0.0 if reference is None else point_error_mean(rec.points[:, :n_robot],
                                                                             reference.points[:, :n_robot])
    out["com_margin_min"] = com_margin_min(rec.com_xy, rec.support) if rec.support is not None else None
    out["feet_drift_max"] = feet_drift_max(rec.soles) if rec.settings.posture == "standing" else 0.0
    kin = RobotKinematics(robot, names[:n_robot])
    radii = np.array([c.radius for c in robot.cylinders])
    segments = np.array([capsule_segments(robot, kin, q) for q in rec.q])
    out["self_collisions"] = self_collisions(segments, radii, np.array(robot.collision_pairs))
    out["self_collisions_urdf"] = urdf_self_collisions(robot, rec.q)
    out["limit_violations"] = limit_violations(
        rec.joint_angles, robot.lower, robot.upper, robot.velocity_limit, dt,
        position_tol=MEASURED_LIMIT_TOL_RAD if rec.settings.physics else None)
    out["base_tilt_max_deg"] = float(base_tilt_deg(rec.q).max())
    out["sole_tilt_max_deg"] = sole_tilt_max_deg(rec.sole_normals)
    if rec.settings.physics:
        out["fell"] = fallen(rec.base_height, out["sole_tilt_max_deg"], out["com_margin_min"], out["feet_drift_max"])
    else:  # a kinematic robot cannot topple: only a sunk base is a fall (its waist may bow, its base be held)
        out["fell"] = bool(fell(rec.base_height, FALL_HEIGHT_FRACTION * rec.base_height[0]))
    if rec.settings.physics and objects and model.object_trajectory is not None:
        # the box's centre: the mean of its measured corners (the model's object points)
        planned_end = model.object_trajectory[-1].mean(axis=0) + np.asarray(rec.settings.object_offset, dtype=float)
        out["task"] = box_task(rec.points[:, objects].mean(axis=1), planned_end)
    hands_and_legs = {f"{side}_{part}" for side in "lr" for part in ("hand", "hip", "knee")}
    out["lap_gap_mean"] = (lap_gap_mean(model, rec) if rec.settings.posture == "sitting"
                           and hands_and_legs <= set(names) else None)
    out["solver_failures"] = rec.solver_failures
    out["step_time_median_ms"] = float(np.median(rec.step_time_s) * 1e3)
    settings = asdict(rec.settings)
    if not rec.settings.manipulability:
        settings["manipulability_scaling"] = None  # had no effect
    if rec.settings.edges_fraction >= 1.0:
        settings["selection"] = None  # every edge kept: nothing selected
    out["settings"] = {**settings, "object_offset": list(rec.settings.object_offset),
                       "robot": model.robot, "scenario": model.scenario, "ik": ik_summary(rec.ik_settings)}
    return out


def run_with_reference(model: MeshModel, settings: ReproductionSettings, progress=None,
                       backend_factory: Callable | None = None,
                       ik_settings: IKSettings | None = None) -> tuple[Recording, Recording | None]:
    """The run, and for a reduced mesh also the full-mesh run it is scored against (Fig. 7).

    ``progress`` ticks through both runs. The spring method takes its directions from the model
    alone (the mean prototype's points, the paper's "summed d^"), not from the run it is scored
    against.
    """
    if settings.physics and backend_factory is None:
        backend_factory = pybullet_backend_factory
    reference = None
    if settings.edges_fraction < 1.0:
        from dataclasses import replace

        reference = reproduce(model, replace(settings, edges_fraction=1.0), ik_settings, progress=progress,
                              backend_factory=backend_factory)
    rec = reproduce(model, settings, ik_settings, progress=progress, backend_factory=backend_factory)
    return rec, reference


def pybullet_backend_factory(robot, model: MeshModel, settings: ReproductionSettings):
    """The simulated robot the bridge serves (:func:`robot_bridge.service.simulated_backend`):
    the model's scene (the box on its table, the seat, or nothing), in lockstep."""
    from robot_bridge.service import simulated_backend

    return simulated_backend(model, robot, settings.object_offset, settings.posture)


def kinematic_backend_factory(robot, model: MeshModel, settings: ReproductionSettings):
    """An ideal position-controlled robot (:class:`robot_bridge.kinematic_backend.KinematicBackend`)
    in half-sitting or seated, its base on its sole, or held (sitting; constraints off), and the
    box, if the model has one, moving along its demonstrated path shifted by the run's offset: at
    the robot's time, where the motion's frame is that of the controller's last command."""
    from motionmesh.config import model_box_size
    from robot_bridge.kinematic_backend import KinematicBackend
    from robot_bridge.scene import box_corner_offsets, box_pose_from_corners

    kin = RobotKinematics(robot, ())
    sitting = settings.posture == "sitting"
    q = sitting_configuration(kin) if sitting else half_sitting_configuration(robot, kin.model)
    objects, script = None, None
    if model.object_trajectory is not None:
        offset = np.asarray(settings.object_offset, dtype=float)
        poses = [np.concatenate(box_pose_from_corners(corners + offset, level=False))
                 for corners in model.object_trajectory]
        # the state after frame k's command shows the box at frame k (a kinematic robot's
        # velocity scale is 1: the motion plays at the settings' speed, else as demonstrated)
        seqs = MotionTimes(model, settings.settle_s, settings.speed or 1.0, DEFAULT_PERIOD_S).seqs

        def script(time_s: float) -> dict:
            k = int(np.searchsorted(seqs, int(round(time_s / DEFAULT_PERIOD_S)), side="right")) - 1
            pose = poses[min(max(k, 0), len(poses) - 1)]
            return {"box": (pose[:3], pose[3:])}

        objects = {"box": box_corner_offsets(model_box_size(model)).copy()}
    base = "fixed" if sitting or not settings.constraints else "soles"
    backend = KinematicBackend(robot, q, base=base, objects=objects, object_script=script)
    backend.configure()
    backend.activate()
    return backend


def record_reproduction(model: MeshModel, rec: Recording, path) -> Path:
    """Write ``rec`` as the same rerun recording a running system's recorder writes
    (:class:`motionmesh.recording.RunRecording`): the robot at each frame's measured posture,
    the box where its recorded corners were, the joint targets the IK sent beside the measured
    joints, the model's mesh layers at each frame, the per-frame c_cf; returns ``path``."""
    from motionmesh.recording import RunRecording
    from motionmesh.robots.registry import load_robot
    from motionmesh.wire import CommandMessage, StateMessage
    from motionmesh.config import model_box_size
    from robot_bridge.scene import box_corner_offsets, box_pose_from_corners

    robot = load_robot(model.robot)
    kin = RobotKinematics(robot, ())
    n_objects = sum(k == "object" for k in model.point_kinds)
    recording = RunRecording(path, robot)
    recording.set_meta({"objects": [{"name": "box", "points": box_corner_offsets(model_box_size(model)).tolist()}]
                        if n_objects == 8 else []})
    recording.set_model(model)
    model_id = model.model_id  # a hash of the whole model: once
    joints = kin.joint_angles(rec.q)
    for frame, q in enumerate(rec.q):
        recording.add_tick(float(rec.times_s[frame]), frame, "running", model_id)
        if rec.commanded is not None:
            recording.add_command(CommandMessage(frame, rec.commanded[frame], model_id[:32]))
        poses = np.zeros((0, 7))
        if n_objects == 8:
            centre, quat = box_pose_from_corners(rec.points[frame, -8:], level=False)
            poses = np.concatenate([centre, quat])[None]
        recording.add_state(StateMessage(frame, float(rec.times_s[frame]), joints[frame], np.zeros(joints.shape[1]),
                                         q[:3], q[3:7], poses, None))
    recording.add_series("/controller/c_cf", rec.times_s, rec.c_cf)
    recording.add_series("/controller/tick_ms", rec.times_s, rec.step_time_s * 1e3)
    recording.close()
    return Path(path)
