"""Reproducing a learned task on the robot (paper sec. II-C..E, III), kinematic or in PyBullet.

One run: the robot starts in half-sitting (or seated), takes ``settle_s`` to move onto the
model's first frame, then the controller runs one model frame per 5 ms tick. Object points
come from the object's current pose every tick (environment adaption): in the kinematic
mode the box follows its demonstrated path shifted by ``object_offset``; with physics it is
a real PyBullet body carried by the hands, and until it is held the hands may touch it but
not push it (the controller's object guard, ``IKSettings.d_min_object``).

The run is recorded (configurations, mesh points, COM, soles) and summarised by
:func:`metrics` into what ``metrics.json`` holds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from controller.build import build_controller, check_model_fits as check_controller_fits
from controller.config import ControllerConfig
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
from controller.whole_body import settle_fraction
from motionmesh.postures import sitting_configuration
from motionmesh.errors import MotionMeshError
from motionmesh.kinematics import RobotKinematics
from motionmesh.model_artifact import MeshModel
from motionmesh.robots.registry import half_sitting_configuration, load_robot

#: The controller's defaults, written once (:class:`controller.config.ControllerConfig`).
_CONTROLLER = ControllerConfig()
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
            constraints, settle_s: :class:`~controller.config.ControllerConfig`'s.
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

    def __post_init__(self):
        self.controller_config()  # the method's checks, said once
        if len(self.object_offset) != 3 or not np.all(np.isfinite(self.object_offset)):
            raise MotionMeshError("object offset must be three finite numbers DX,DY,DZ (m)")
        if np.max(np.abs(self.object_offset)) > MAX_OBJECT_OFFSET_M:
            raise MotionMeshError(f"object offset must be within +-{MAX_OBJECT_OFFSET_M:g} m on each axis (the "
                                  f"robot's reach), got {tuple(self.object_offset)}")
        if self.physics and not self.constraints:
            raise MotionMeshError("constraints off holds the robot's base in place (Fig. 6, left), which only a "
                                  "kinematic run can do: a simulated robot stands on its own feet (use physics off)")

    def controller_config(self, ik: IKSettings | None = None, **fields) -> ControllerConfig:
        """The controller's settings of this run (``ik``: its gains; default the paper's)."""
        return ControllerConfig(method=self.method, posture=self.posture, constraints=self.constraints,
                                manipulability=self.manipulability, manipulability_scaling=self.manipulability_scaling,
                                edges_fraction=self.edges_fraction, selection=self.selection, settle_s=self.settle_s,
                                ik=ik or IKSettings(), **fields)


@dataclass
class Recording:
    """Per-frame record of a reproduction (T = the model's frames).

    Attributes:
        times_s (T,), q (T, nq), joint_angles (T, n) rad, points (T, n_points, 3) m (the
        mesh's robot points, then object points), c_cf (T,) eq. 6 with the model's full
        weights, com_xy (T, 2) m, soles (T, 2, 3) m, sole_normals (T, 2, 3) (the soles' z axes),
        base_height (T,) m, support (k, 2)
        polygon m, solver_failures, step_time_s (T,) s, and the settings and IK settings it ran with;
        commanded (T, n) rad: the joint targets the IK sent (the same as ``joint_angles``
        kinematically; in physics the robot's measured joints differ from them).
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
    mean_points: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
    backend_factory: Callable | None = None,
) -> Recording:
    """Run one reproduction; see the module docstring.

    Args:
        model: the learned task (its robot must be a known robot).
        settings: what to vary.
        ik_settings: gains; default the paper's (K_cf 0.2, K_com = K_f 0.3, K_ca 0.5).
        mean_points: (n, 3) mean mesh-point positions for the spring selection's directions;
            None (what the CLI and the report use) rebuilds them from the prototype.
        progress: called with 1 per tick.
        backend_factory: ``(robot, model, settings) -> RobotBackend`` for physics runs
            (the CLI passes the PyBullet backend; the controller never knows which).
    """
    check_model_fits(model, settings, ik_settings)
    robot = load_robot(model.robot)
    ik = ik_settings or IKSettings()
    config = settings.controller_config(ik)

    def make_controller(obstacles=None, guard_object=False):
        # lockstep: no tick is late, so a run's result never depends on the machine's load
        return build_controller(robot, model, config, obstacles=obstacles, guard_object=guard_object,
                                clock=lockstep_clock, mean_points=mean_points)

    offset = np.asarray(settings.object_offset, dtype=float)
    objects_script = (model.object_trajectory + offset) if model.object_trajectory is not None else None

    start = RobotKinematics(robot, ())
    q = sitting_configuration(start) if settings.posture == "sitting" else half_sitting_configuration(robot, start.model)
    backend, obstacles, guard, object_points = None, [], False, []
    if settings.physics:
        if backend_factory is None:
            raise MotionMeshError("a physics run needs a robot backend")
        backend = backend_factory(robot, model, settings, q)
        # The environment's static geometry as the backend knows it (the table slabs): the
        # controller keeps the hands off it (an extension beyond the paper, whose runs are
        # kinematic without a table). Kinematic runs have no obstacles.
        description = backend.description()
        obstacles = description.obstacles
        # While the object is not held, the hands may touch it but not push it (the object
        # guard, IKSettings.d_min_object); kinematic runs push nothing and have no guard.
        guard = bool(description.objects) and model.object_trajectory is not None
        # the object points the mesh sees: measured while free, planned and anchored while held
        # (the controller's policy, as the controller service runs it)
        object_points = [ObjectPoints(points) for points in description.objects.values()][:1]
    controller = make_controller(obstacles, guard_object=guard)
    kin = controller.kin
    if backend is not None:
        q = _measured_q(kin, backend.read())
    controller.reset(q)

    cost = DistanceMeshCost(model.edges, kin.nv)
    n_frames = model.n_frames
    settle = int(round(settings.settle_s / ik.dt))
    rec = {k: [] for k in ("q", "points", "c_cf", "com", "soles", "sole_normals", "base_z", "step_time", "commanded")}
    failures = 0
    state = backend.read() if backend is not None else None
    for tick in range(settle + n_frames):
        frame = max(0, tick - settle)
        held = bool(state is not None and state.objects_held)
        objects = _objects(state, object_points if backend is not None else [], objects_script, frame, held)
        q_next, info = controller.step(q, frame, objects, object_free=backend is not None and not held,
                                       settle=settle_fraction(tick * ik.dt, settings.settle_s))
        failures += not info.ok
        q = q_next
        measured = q
        target = kin.joint_angles(q)
        if backend is not None:
            # Open loop on the reference, as position-controlled humanoids run (mc_rtc's
            # default): feeding the measured floating base back into the differential IK
            # would let the contact dynamics excite it; the robot's joints track q.
            backend.write(target)
            backend.step()
            state = backend.read()
            measured = _measured_q(kin, state)
            if object_points and len(objects):  # record the real box
                objects = object_points[0].measured(np.concatenate(next(iter(state.object_poses.values()))))
        if tick < settle:
            continue
        q_rec = measured
        rec["commanded"].append(target)
        kin.update(q_rec, jacobians=False)
        points = np.vstack([kin.point_positions(), objects]) if len(objects) else kin.point_positions()
        rec["q"].append(q_rec.copy())
        rec["points"].append(points)
        rec["c_cf"].append(cost.compute_cost(points, model.prototype[frame], model.weights[frame]))
        rec["com"].append(kin.center_of_mass(q_rec)[:2])
        rec["soles"].append([kin.frame_placement(f).translation.copy() for f in kin.sole_frame_ids])
        rec["sole_normals"].append([kin.frame_placement(f).rotation[:, 2].copy() for f in kin.sole_frame_ids])
        rec["base_z"].append(q_rec[2])
        rec["step_time"].append(info.step_time_s)
        if progress is not None:
            progress(1)
    if backend is not None:
        backend.shutdown()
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
        support=getattr(controller, "support", None),
        solver_failures=failures,
        step_time_s=np.array(rec["step_time"]),
        settings=settings,
        ik_settings=ik,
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


def _objects(state, object_points, script, frame, held) -> np.ndarray:
    """This tick's object points: the measured object's, by the controller's policy
    (:class:`controller.object_points.ObjectPoints`) against the ``script``'s plan, or the plan
    itself in a kinematic run."""
    planned = None if script is None else script[min(frame, len(script) - 1)]
    if state is not None and object_points and state.object_poses:
        pose = np.concatenate(next(iter(state.object_poses.values())))
        return object_points[0](pose, held, planned)
    if planned is None:
        return np.zeros((0, 3))
    return planned


def _measured_q(kin, state) -> np.ndarray:
    return kin.configuration(state.base_position, state.base_quaternion_xyzw, state.joint_positions)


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
    limit_violations (samples), base_tilt_max_deg, sole_tilt_max_deg, fell (with physics :func:`fallen`: sank, a sole tilted, COM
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


def pybullet_backend_factory(robot, model: MeshModel, settings: ReproductionSettings, q0: np.ndarray):
    """A PyBullet backend with the scenario's scene (box on a table, seat, or nothing)."""
    from robot_bridge.pybullet_backend import PyBulletBackend
    from robot_bridge.scene import Scene

    if settings.posture == "sitting":
        scene = Scene.sitting()
    elif model.object_trajectory is not None:
        scene = Scene.reproduction_box(model.object_trajectory[0], settings.object_offset,
                                       end_corners=model.object_trajectory[-1])
    else:
        scene = Scene.free()
    scene.check(robot)  # a box inside the robot is refused before anything moves
    backend = PyBulletBackend(robot, scene)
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
    from robot_bridge.scene import BOX_CORNER_OFFSETS, box_pose_from_corners

    robot = load_robot(model.robot)
    kin = RobotKinematics(robot, ())
    n_objects = sum(k == "object" for k in model.point_kinds)
    recording = RunRecording(path, robot)
    recording.set_meta({"objects": [{"name": "box", "points": BOX_CORNER_OFFSETS.tolist()}] if n_objects == 8 else []})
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
