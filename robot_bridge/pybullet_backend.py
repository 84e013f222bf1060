"""The PyBullet backend: HRP-4 (or JVRC-1) simulated under position control at 200 Hz.

One :class:`PyBulletBackend` owns one PyBullet client (DIRECT by default, GUI on request):
ground plane, gravity, the physics step and solver iterations chosen by measurement
(:data:`PHYSICS_STEP_S`: 5 ms by default, any divisor of the period on request), the robot loaded by :func:`motionmesh.robots.registry.load_in_pybullet`
at the origin facing +x (half-sitting, or the scene's initial posture), and the scene
(:mod:`robot_bridge.scene`). All actuated joints are under ``POSITION_CONTROL`` with the
URDF's effort limits as the motor force limits, like the real robot's position servos.

Base pose convention: PyBullet's ``getBasePositionAndOrientation`` reports the root link's
centre-of-mass (inertial) frame, while pinocchio's free-flyer (and ``loadURDF``'s
``basePosition``) is the root link's own URDF frame. :meth:`PyBulletBackend.read` converts:
``T_world_link = T_world_com * inverse(T_link_com)`` with ``T_link_com`` the URDF
``<inertial><origin>`` (``getDynamicsInfo(body, -1)[3:5]``); for HRP-4's WAIST_LINK that is
a (-0.01, 0, 0.06) m offset. So ``RobotKinematics.configuration(state.base_position,
state.base_quaternion_xyzw, state.joint_positions)`` gives the simulated link positions.

Commands go through :class:`robot_bridge.safety.SafetyFilter` (clamps, rejections, hold,
watchdog, estop), which keeps the targets :data:`POSITION_MARGIN_RAD` inside the joint limits:
a servo driven onto its limit overshoots it by its tracking error (3e-4 rad seen on the chest
pitch), and a finger pressed by the box gives a few 1e-3 rad. ``lockstep=True`` (default):
:meth:`step` advances the simulation at once, so tests are deterministic however loaded the
machine is. ``lockstep=False``: :meth:`step` also waits for the period's wall-clock deadline
(real-time pacing, as a robot's clock).
"""

from __future__ import annotations

import time

import numpy as np
import pybullet as p
import pybullet_data

from motionmesh.errors import MotionMeshError
from motionmesh.robots.registry import RobotDescription, load_in_pybullet, pybullet_joint_indices
from robot_bridge.backend import DEFAULT_PERIOD_S, BackendDescription, RobotBackend, RobotState
from robot_bridge.safety import SafetyFilter
from robot_bridge.scene import Scene, SceneInstance

GRAVITY_M_S2 = 9.81
#: The simulation's time step, s: the 5 ms control period (one physics step per period).
#: Chosen by measurement on the box scene (quiet 2-core machine): the real-time factor with
#: the robot standing by the table is 4.6 at 5 ms / 100 solver iterations, and at 1 ms (five
#: physics steps per period) 2.71 / 2.35 / 2.23 / 1.57 with 1 / 10 / 20 / 40 iterations: a step
#: costs 0.29 ms before any iteration (the 36-link multibody and its motors; collision
#: detection is 0.01 ms), so 1 kHz tops out near 3.4. At 1 ms / 20 iterations `reproduce`
#: carried the box (lifted 11-13 cm, feet within 6 mm), and so does the services' lockstep run
#: since the settle ramps from the standing posture (lifted 12.4 cm, feet 6 mm; before, its
#: start's jerk left it 0.6 cm off and it slid its soles 3 cm at the grasp). But in a real-time
#: ``up`` the other services' load stretched the 1 kHz step to 3.0-3.6 ms per 5 ms period
#: (factor 1.4-1.7): the bridge missed 36-108 states in 12 s, against 0-2 at 5 ms / 100 (soles
#: within 3 mm, factor 4.6 quiet). So 5 ms is the default on 2 cores, and 1 kHz a config value
#: (``physics_step_s``, ``solver_iterations``; ``motionmesh up --physics-step 0.001``).
#: With the friction-bounded sponge (2026-12-19, lockstep up, the 5-demo model, 4 box places)
#: 5 ms / 100 carried all four with 0-3 limit samples and none fell; 1 ms / 20 carried them with
#: 10-19 limit samples each and one tilted its base past 20 degrees (the fall line then); 1 ms / 10 had 72-325.
#: With the soles anchored (:func:`anchor_soles`, 2026-12-19) 1 ms / 20 carries all four and
#: none falls, but the measured arms overshoot their speed limits by 0.01-0.07 rad/s (10-22
#: samples a run; 0 at 5 ms / 100). Carrying the box in a lockstep ``reproduce``, the whole
#: backend step per 5 ms period costs (p50) 1.98 ms at 5 ms / 100 (real-time factor 2.5),
#: 3.57 ms at 1 ms / 20 (1.4) and 2.77 ms at 1 ms / 10 (1.8): ``stepSimulation`` alone takes
#: 0.59 / 0.46 ms per 1 ms step with the box's contacts, so no iteration count reaches a factor
#: of 2 at 1 kHz on these 2 cores.
PHYSICS_STEP_S = None
#: Constraint-solver iterations per physics step; 50 (PyBullet's default) already stands, 100
#: keeps the position servos stiff under the box's load (see :data:`PHYSICS_STEP_S`).
SOLVER_ITERATIONS = 100
#: Soft joint limits of this backend: targets are kept this far inside the URDF limits, rad.
POSITION_MARGIN_RAD = 0.005
#: A link this close to the floor at load stands on it (gets a friction anchor), m.
SOLE_CONTACT_M = 0.005


def check_physics(period_s: float, physics_step_s: float | None, solver_iterations: int | None) -> int:
    """The substeps per period; a :class:`MotionMeshError` (a ``ValueError``) for a physics
    step that does not divide the period or fewer than one solver iteration."""
    step = period_s if physics_step_s is None else float(physics_step_s)
    substeps = period_s / step if step > 0 else 0.0
    if not step > 0 or abs(substeps - round(substeps)) > 1e-9:
        raise PhysicsSettingsError(f"the physics step must divide the {period_s * 1e3:g} ms period, got {step:g} s")
    if solver_iterations is not None and int(solver_iterations) < 1:
        raise PhysicsSettingsError(f"the solver iterations must be at least 1, got {solver_iterations}")
    return int(round(substeps))


class PhysicsSettingsError(MotionMeshError, ValueError):
    """Physics settings the backend cannot run."""


def anchor_soles(body_id: int, floor_id: int, client_id: int, within_m: float = SOLE_CONTACT_M) -> list[int]:
    """Give friction anchors to the links standing on the floor (those within ``within_m`` of it
    at load); return their indices.

    PyBullet's friction is solved at the velocity level, so a sole that stands still under a
    moving body creeps: measured 0.1 mm per clap motion, 3 cm over a 10-minute real-time loop
    (a ``sole_slip`` trip). An anchor holds the contact point where it first touched; the hands
    and the box keep plain friction.
    """
    cid = dict(physicsClientId=client_id)
    links = sorted({point[3] for point in p.getClosestPoints(body_id, floor_id, within_m, **cid)})
    for link in links:
        p.changeDynamics(body_id, link, frictionAnchor=1, **cid)
    return links


class PyBulletBackend(RobotBackend):
    """A simulated robot behind the :class:`~robot_bridge.backend.RobotBackend` interface.

    Args:
        robot: the robot description.
        scene: what to place around the robot (default :meth:`Scene.free`).
        gui: open the PyBullet GUI instead of DIRECT.
        lockstep: see the module docstring.
        period_s: control period, s.
        physics_step_s: the simulation's time step, s, dividing the period (None: the period;
            default :data:`PHYSICS_STEP_S`).
        solver_iterations: PyBullet's constraint-solver iterations per physics step.
        safety: keyword arguments for :class:`SafetyFilter` (e.g. ``watchdog_periods``);
            ``position_margin_rad`` defaults to :data:`POSITION_MARGIN_RAD`.
        position_gain, velocity_gain: PyBullet's position-servo gains (None = PyBullet's
            defaults, which hold HRP-4's half-sitting within millimetres).

    Attributes (after :meth:`configure`): ``client_id``, ``body_id``, ``joint_indices``
    (PyBullet index per joint, joint order), ``scene_instance``, ``safety``.
    """

    kind = "pybullet"

    def __init__(
        self,
        robot: RobotDescription,
        scene: Scene | None = None,
        gui: bool = False,
        lockstep: bool = True,
        period_s: float = DEFAULT_PERIOD_S,
        safety: dict | None = None,
        position_gain: float | None = None,
        velocity_gain: float | None = None,
        physics_step_s: float | None = PHYSICS_STEP_S,
        solver_iterations: int = SOLVER_ITERATIONS,
    ):
        super().__init__(robot.joint_names, period_s)
        physics_step_s = period_s if physics_step_s is None else float(physics_step_s)
        substeps = check_physics(period_s, physics_step_s, solver_iterations)
        self.physics_step_s = physics_step_s
        self.substeps = substeps
        self.solver_iterations = int(solver_iterations)
        self.robot = robot
        self.scene = scene if scene is not None else Scene.free()
        self.gui = bool(gui)
        self.lockstep = bool(lockstep)
        self.safety = SafetyFilter(robot, period_s, **{"position_margin_rad": POSITION_MARGIN_RAD, **(safety or {})})
        self.position_gain = position_gain
        self.velocity_gain = velocity_gain
        self.client_id: int | None = None
        self.body_id: int | None = None
        self.plane_id: int | None = None
        self.joint_indices: np.ndarray | None = None
        self.scene_instance: SceneInstance | None = None
        self._efforts: list[float] = []
        self._seq = 0
        self._deadline: float | None = None
        self._com_to_link = None  # (pos, orn): inverse of the root link's inertial frame
        self.anchored_links: list[int] = []  # the links standing on the floor (anchor_soles)

    # -- lifecycle ------------------------------------------------------------------------
    def _on_configure(self) -> None:
        self.client_id = p.connect(p.GUI if self.gui else p.DIRECT)
        cid = dict(physicsClientId=self.client_id)
        try:
            p.setAdditionalSearchPath(pybullet_data.getDataPath(), **cid)
            p.setGravity(0, 0, -GRAVITY_M_S2, **cid)
            p.setPhysicsEngineParameter(fixedTimeStep=self.physics_step_s, numSolverIterations=self.solver_iterations,
                                        numSubSteps=0, **cid)
            self.plane_id = p.loadURDF("plane.urdf", **cid)
            initial = self.scene.initial_configuration(self.robot)
            if initial is None:
                self.body_id = load_in_pybullet(self.robot, self.client_id)
            else:
                joints, base_pos, base_quat = initial
                self.body_id = load_in_pybullet(self.robot, self.client_id, base_pos, base_quat)
            self.joint_indices = pybullet_joint_indices(self.robot, self.body_id, self.client_id)
            if initial is not None:
                for j, angle in zip(self.joint_indices, initial[0]):
                    p.resetJointState(self.body_id, int(j), float(angle), 0.0, **cid)
            self._efforts = [p.getJointInfo(self.body_id, int(j), **cid)[10] for j in self.joint_indices]
            inertial_pos, inertial_orn = p.getDynamicsInfo(self.body_id, -1, **cid)[3:5]
            self._com_to_link = p.invertTransform(inertial_pos, inertial_orn)
            self.scene_instance = self.scene.spawn(self.client_id, self.robot, self.body_id)
            self.anchored_links = anchor_soles(self.body_id, self.plane_id, self.client_id)
            # Hold the loaded posture from the first step on, even before activation.
            self._apply(self._measured_joints())
        except Exception:
            p.disconnect(self.client_id)
            self.client_id = None
            raise

    def _on_activate(self) -> None:
        self._seq = 0
        self.safety.reset(posture=self._measured_joints(), restart_seq=True)
        self.safety.observe_state(self._seq)
        self._apply(self.safety.hold_target)
        self._deadline = None

    def _on_shutdown(self) -> None:
        if self.client_id is not None:
            p.disconnect(self.client_id)
        self.client_id = None

    # -- cycle ------------------------------------------------------------------------------
    def _read(self) -> RobotState:
        cid = dict(physicsClientId=self.client_id)
        states = p.getJointStates(self.body_id, self.joint_indices.tolist(), **cid)
        com_pos, com_orn = p.getBasePositionAndOrientation(self.body_id, **cid)
        pos, orn = p.multiplyTransforms(com_pos, com_orn, *self._com_to_link)
        return RobotState(
            seq=self._seq,
            time_s=self._seq * self.period_s,
            joint_positions=np.array([s[0] for s in states]),
            joint_velocities=np.array([s[1] for s in states]),
            base_position=np.array(pos),
            base_quaternion_xyzw=np.array(orn),
            object_poses=self.scene_instance.object_poses(),
            objects_held=self._objects_held(),
        )

    def _objects_held(self) -> bool | None:
        """The grasp holds the box, or (without a grasp assist) the robot touches it; None
        without a box."""
        instance = self.scene_instance
        if instance.box_body is None:
            return None
        if instance.grasp is not None:
            return bool(instance.grasp.engaged)
        return instance.robot_touches_box()

    def _write(self, joint_position_targets, seq: int | None) -> bool:
        verdict = self.safety.check(joint_position_targets, self._seq if seq is None else seq)
        return verdict.accepted

    def _step(self) -> None:
        self._apply(self.safety.tick())  # the servos hold each target for the whole period
        for _ in range(self.substeps):
            self.scene_instance.before_step()  # the grasp's pad forces last one physics step
            p.stepSimulation(physicsClientId=self.client_id)
        self.scene_instance.after_step()
        self._seq += 1
        self.safety.observe_state(self._seq)
        if not self.lockstep:
            now = time.monotonic()
            self._deadline = now if self._deadline is None else self._deadline + self.period_s
            if self._deadline > now:
                time.sleep(self._deadline - now)
            elif now - self._deadline > 10 * self.period_s:
                self._deadline = now  # fell far behind: do not try to catch up in a burst

    # -- estop (the bridge's estop key) ----------------------------------------------------
    def estop(self) -> None:
        """Latch the emergency stop: hold the current target until :meth:`reset_estop`."""
        self.safety.estop()

    def reset_estop(self) -> None:
        """Leave the estop (or a trip): hold the measured posture until the next valid command."""
        self.safety.reset(posture=self._measured_joints())

    def put_objects_back(self) -> str | None:
        """The box back where the scene placed it (:meth:`robot_bridge.scene.SceneInstance.put_objects_back`)."""
        return self.scene_instance.put_objects_back()

    # -- helpers ----------------------------------------------------------------------------
    def object_corner_positions(self) -> np.ndarray:
        """(8, 3) box corners from the box's current pose, ``box_c{k}`` order, m."""
        return self.scene_instance.object_corner_positions()

    def static_obstacles(self) -> list:
        """The scene's static boxes (centre, half extents, rotation; world frame, m) for the
        controller's environment-collision task
        (:meth:`robot_bridge.scene.SceneInstance.static_obstacles`)."""
        return self.scene_instance.static_obstacles()

    def description(self) -> BackendDescription:
        """The box (its demonstrated corners in its frame) when the scene has one, the table's
        slabs as obstacles, and the base pose measured."""
        objects = {"box": self.scene.corner_offsets.copy()} if self.scene_instance.box_body is not None else {}
        return BackendDescription(objects, self.static_obstacles(), base_pose=True)

    def link_position(self, link_name: str) -> np.ndarray:
        """World position (3,) of a link's URDF frame, m (tests, debugging)."""
        cid = dict(physicsClientId=self.client_id)
        if p.getBodyInfo(self.body_id, **cid)[0].decode() == link_name:
            return self.read().base_position
        for j in range(p.getNumJoints(self.body_id, **cid)):
            if p.getJointInfo(self.body_id, j, **cid)[12].decode() == link_name:
                return np.array(p.getLinkState(self.body_id, j, computeForwardKinematics=True, **cid)[4])
        raise KeyError(link_name)

    def _measured_joints(self) -> np.ndarray:
        states = p.getJointStates(self.body_id, self.joint_indices.tolist(), physicsClientId=self.client_id)
        return np.array([s[0] for s in states])

    def _apply(self, targets: np.ndarray) -> None:
        kw = {}
        if self.position_gain is not None:
            kw["positionGains"] = [self.position_gain] * len(self._efforts)
        if self.velocity_gain is not None:
            kw["velocityGains"] = [self.velocity_gain] * len(self._efforts)
        p.setJointMotorControlArray(
            self.body_id, self.joint_indices.tolist(), p.POSITION_CONTROL,
            targetPositions=np.asarray(targets, dtype=float).tolist(), forces=self._efforts,
            physicsClientId=self.client_id, **kw,
        )
