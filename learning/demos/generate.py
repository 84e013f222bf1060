"""Generated human demonstrations of the paper's two tasks (sec. III), written as mocap files.

The paper records five demonstrations per task with a Cortex system at 200 Hz. This module
synthesises such sessions for a human of adult proportions (:mod:`.human_model`) and writes
them the way a mocap pipeline would: the body as a BVH file (CMU/cgspeed joint names, Y up,
centimetres) and, for the box task, the box's 8 corners as a TRC file in the same units and
axes, so generated and recorded demonstrations take the same import path.

Scenarios (world frame: metres, z up, ground z = 0, the human at the origin facing +x, the
human's left = +y):

* ``clap``: standing, palms on the front of the thighs ("hands on the lap while standing"),
  then both hands raised in front of and above the head, three claps (palms meet), and back
  to the thighs.
* ``box``: a 0.20 (x, depth) x 0.30 (y, between the palms) x 0.20 m (z) box stands on a table
  (top 0.75 m for a 1.75 m human, scaled with height) in front of the human, on the right
  (y < 0). The human leans and turns, puts both palms on the box's left and right faces,
  lifts it, carries it to the table's left side (y > 0) with the feet planted, puts it down,
  lets go and stands up again. While held, the box pose is derived from the two palms.

Box corners ``box_c0`` ... ``box_c7``: corner k sits at ``(sx * dx/2, sy * dy/2, sz * dz/2)``
in the box frame (origin at the box centre; x depth, y the grasp axis, z up), where
``sx = +1`` if bit 0 of k is set else -1, ``sy`` likewise from bit 1 and ``sz`` from bit 2:
c0..c3 are the bottom corners, c4..c7 the top ones, and c(k+4) is above c(k).

Variation between repetitions (seeded, so one seed gives the same files byte for byte):
different still phase at the start and end, per-phase durations and a smooth non-linear
monotone time warp, +-10 % amplitude of the excursions, slightly different initial
posture and stance, +-1.5 cm box placement, and smooth (low-pass) noise: a few millimetres
on positions, about 0.5-1 degree on angles, 0.3 mm on the box markers.

Motion is planned in task space (pelvis offset, trunk and head angles, palm targets and hand
orientations, the box pose), interpolated between key poses (minimum-jerk between two stops,
a clamped cubic spline through via poses), and turned into joint angles by analytic limb IK:
the feet stay exactly planted, the palms exactly on their targets.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from learning.demos import human_model as hm
from learning.demos.bvh_writer import write_bvh
from learning.demos.trc_writer import write_trc
from learning.demonstration import CANONICAL_KEYPOINTS, Demonstration
from motionmesh.config import DEFAULT_BOX_SIZE_M, SCENARIO_FAMILIES
from motionmesh.errors import MotionMeshError

SCENARIOS: tuple[str, ...] = SCENARIO_FAMILIES
RATE_HZ = 200.0
DEFAULT_COUNT = 5
#: Box extent along its own x (depth), y (the axis between the palms) and z, metres (the
#: family's; a scenario's ``[object] size`` changes it).
BOX_SIZE_M = DEFAULT_BOX_SIZE_M
BOX_CORNER_NAMES: tuple[str, ...] = tuple(f"box_c{k}" for k in range(8))
#: Table top height for a 1.75 m human; scaled with the human's height.
TABLE_HEIGHT_M = 0.75
#: The box family's places, the centre of the box's bottom at its start and where it is put
#: down, for a 1.75 m human: a table's right and left side (a scenario's ``[object]`` moves them).
DEFAULT_BOX_START = (0.34, -0.21, TABLE_HEIGHT_M)
DEFAULT_BOX_END = (0.34, 0.21, TABLE_HEIGHT_M)
#: A place this high (for a 1.75 m human) needs no bend of the trunk; lower ones bend it more, m
#: (the family's table at 0.75 m takes its full lean).
BEND_FREE_HEIGHT_M = 1.30
REFERENCE_HEIGHT_M = 1.75
MIN_HEIGHT_M, MAX_HEIGHT_M = 1.40, 2.10

_SCENARIO_IDS = {"clap": 1, "box": 2}
_UP = np.array([0.0, 0.0, 1.0])
_FINGERS_REST = np.array([0.0, 0.0, -1.0])  # fingers point down in the rest pose
_KNEE_AXIS = np.array([0.0, 1.0, 0.0])
_ELBOW_AXIS = np.array([0.0, -1.0, 0.0])


@dataclass(frozen=True)
class GeneratedMotion:
    """One generated demonstration, in memory.

    Attributes:
        scenario: ``clap`` or ``box``.
        seed: the session seed; index: the repetition number (1-based, as in the file name).
        skeleton: the demonstrator's skeleton (world frame).
        channels: (T, C) BVH channel values exactly as written (cm in file axes, degrees).
        rate_hz: 200.
        keypoint_names: canonical keypoint names (``learning.demonstration``).
        keypoints: (T, K, 3) their positions, world frame, metres (z up, facing +x).
        palms: (T, 2, 3) left and right palm surface points (the contact points), world.
        object_point_names: ``box_c0`` ... ``box_c7`` for ``box``, empty for ``clap``.
        object_points: (T, O, 3) world, metres (with the marker noise written to the TRC).
        box_pose: (T, 3) centre and (T, 3, 3) rotation of the box (world; without the marker
            noise of ``object_points``), or None for ``clap``.
        events: key instants in seconds (e.g. ``clap_1``, ``grasp``, ``release``).
        metadata: table height, box size, stance, the largest limb reach ratio, ...
    """

    scenario: str
    seed: int
    index: int
    skeleton: hm.HumanSkeleton
    channels: np.ndarray
    rate_hz: float
    keypoint_names: tuple[str, ...]
    keypoints: np.ndarray
    palms: np.ndarray
    object_point_names: tuple[str, ...]
    object_points: np.ndarray
    box_pose: tuple[np.ndarray, np.ndarray] | None
    events: dict[str, float]
    metadata: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.channels.shape[0])

    @property
    def duration_s(self) -> float:
        return (self.frames - 1) / self.rate_hz

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.frames) / self.rate_hz

    def keypoint(self, name: str) -> np.ndarray:
        """(T, 3) trajectory of one keypoint (world, metres)."""
        if name in ("l_palm", "r_palm"):
            return self.palms[:, 0 if name == "l_palm" else 1]
        try:
            return self.keypoints[:, self.keypoint_names.index(name)]
        except ValueError:
            raise MotionMeshError(f"generated {self.scenario}: no keypoint {name!r}") from None

    def to_demonstration(self):
        """This motion as a :class:`learning.demonstration.Demonstration` (no file round trip)."""
        return Demonstration(
            keypoint_names=self.keypoint_names,
            keypoints=self.keypoints,
            object_point_names=self.object_point_names,
            object_points=self.object_points,
            rate_hz=self.rate_hz,
            source=f"generated:{self.scenario}",
            source_format="generated",
            scenario=self.scenario,
            subject_height_m=self.skeleton.height_m,
            metadata={"seed": self.seed, "index": self.index, "events": dict(self.events), **self.metadata},
        )


def generate_demonstrations(
    scenario: str,
    out_dir: Path | str,
    count: int = DEFAULT_COUNT,
    seed: int = 0,
    height_m: float = REFERENCE_HEIGHT_M,
    progress: bool = False,
) -> list[Path]:
    """Write ``count`` demonstrations of ``scenario`` into ``out_dir``.

    ``scenario``: a task's name or a scenario file's path (:func:`motionmesh.config.load_scenario`);
    its ``family`` says which of :data:`SCENARIOS` it is generated as.

    Files: ``<task>_<k:03d>.bvh`` for k = 1..count and, for the box family, the box corners as
    ``<task>_<k:03d>.trc`` beside each. ``out_dir`` is created if missing; existing files
    of the same names are replaced atomically.

    Returns:
        The BVH paths, in order (the TRC of a box demonstration is ``path.with_suffix('.trc')``).

    Raises:
        MotionMeshError: unknown scenario, ``count`` < 1, a bad seed or height.
    """
    name, family, places = _task_family(scenario)
    _check_args(family, seed, height_m)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise MotionMeshError(f"demonstration count must be a whole number >= 1, got {count!r}")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MotionMeshError(f"cannot create output folder {out}: {exc.strerror or exc}") from None
    indices = range(1, int(count) + 1)
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=int(count), desc=f"generating {name}", unit="demo", file=sys.stderr)
        except ImportError:  # progress is a nicety, never a reason to fail
            bar = None
    paths = []
    for k in indices:
        motion = generate_motion(family, seed=seed, index=k, height_m=height_m, places=places)
        paths.append(write_motion(motion, out / f"{name}_{k:03d}.bvh"))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return paths


def _task_family(scenario: str):
    """(the task's name, the family it is generated as, its places) of a task's name or scenario
    file. A task's demonstrations are its family's (the same seed, the same draws) at its own
    places, in files of its name."""
    from motionmesh.config import load_scenario

    task = load_scenario(scenario)
    if not task.family:
        raise MotionMeshError(f"the {task.name} scenario names no generator family (family = "
                              f"{' or '.join(repr(f) for f in SCENARIOS)}): its demonstrations are recorded, not "
                              f"generated")
    return task.name, task.family, task.places


def write_motion(motion: GeneratedMotion, bvh_path: Path | str) -> Path:
    """Write ``motion`` as ``bvh_path`` (+ the box corners as ``.trc`` beside it if any)."""
    bvh_path = Path(bvh_path)
    write_bvh(bvh_path, motion.skeleton.bvh_joints(), motion.channels, 1.0 / motion.rate_hz)
    if motion.object_point_names:
        file_points = hm.world_to_bvh(motion.object_points) / hm.BVH_UNIT_M
        write_trc(bvh_path.with_suffix(".trc"), motion.object_point_names, file_points, motion.rate_hz, units="cm")
    return bvh_path


def generate_motion(
    scenario: str, seed: int = 0, index: int = 1, height_m: float = REFERENCE_HEIGHT_M, places=None
) -> GeneratedMotion:
    """One demonstration in memory of family ``scenario``: repetition ``index`` (1-based) of
    session ``seed``; ``places``: the box family's (:class:`motionmesh.config.ObjectPlaces`)."""
    _check_args(scenario, seed, height_m)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 1:
        raise MotionMeshError(f"repetition index must be a whole number >= 1, got {index!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _SCENARIO_IDS[scenario], int(index)]))
    skeleton = hm.build_human_skeleton(height_m)
    body = _Body(skeleton, rng)
    plan = _plan_clap(body, rng) if scenario == "clap" else _plan_box(body, rng, places)
    return _realise(scenario, int(seed), int(index), body, plan, rng)


def _check_args(scenario, seed, height_m) -> None:
    if scenario not in SCENARIOS:
        raise MotionMeshError(f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise MotionMeshError(f"seed must be a whole number >= 0, got {seed!r}")
    try:
        h = float(height_m)
    except (TypeError, ValueError):
        raise MotionMeshError(f"height must be a number of metres, got {height_m!r}") from None
    if not MIN_HEIGHT_M <= h <= MAX_HEIGHT_M:
        raise MotionMeshError(f"height must be between {MIN_HEIGHT_M} and {MAX_HEIGHT_M} m, got {height_m!r}")


# --- the body: stance, trunk, limbs ---------------------------------------------------------


class _Body:
    """The skeleton with this repetition's stance, and the pose -> joint angles mapping."""

    # How the trunk's pitch / yaw / roll is shared by pelvis, LowerBack, Spine, Spine1 (sums
    # to 1): people bend mostly at the hips and turn mostly in the thoracic spine.
    TRUNK_SHARE = {
        "Hips": (0.45, 0.30, 0.20),
        "LowerBack": (0.20, 0.20, 0.30),
        "Spine": (0.20, 0.25, 0.30),
        "Spine1": (0.15, 0.25, 0.20),
    }
    HEAD_SHARE = {"Neck": 0.4, "Neck1": 0.3, "Head": 0.3}
    STANCE_KNEE_DEG = 18.0  # a relaxed stand: knees never locked, so the legs can follow the pelvis

    def __init__(self, skeleton: hm.HumanSkeleton, rng: np.random.Generator):
        self.sk = skeleton
        H = skeleton.height_m
        self.H = H
        self.s = H / REFERENCE_HEIGHT_M
        f = hm.FRACTIONS
        self.thigh, self.shank = f["thigh"] * H, f["shank"] * H
        self.upper_arm, self.forearm = f["upper_arm"] * H, f["forearm"] * H
        self.half_thick = hm.ESTIMATES["hand_half_thickness"] * H
        self.palm_centre = 0.5 * hm.ESTIMATES["palm_fraction_of_hand"] * f["hand"] * H
        # Stance: feet under the hips, a little wider or narrower, toes out a few degrees.
        half_width = f["hip_breadth"] * H / 2 + rng.uniform(-0.01, 0.01)
        toe_out = np.deg2rad(rng.uniform(5.0, 9.0, size=2))
        setback = rng.uniform(-0.008, 0.008, size=2)
        ankle_z = f["ankle_height"] * H
        self.ankles = {
            "l": np.array([setback[0], half_width, ankle_z]),
            "r": np.array([setback[1], -half_width, ankle_z]),
        }
        self.foot_rot = {"l": hm.axis_angle(_UP, toe_out[0]), "r": hm.axis_angle(_UP, -toe_out[1])}
        hip_below_root = -skeleton.offsets[skeleton.index("LeftUpLeg")][2]
        lateral = abs(skeleton.offsets[skeleton.index("LeftUpLeg")][1])
        knee = np.deg2rad(self.STANCE_KNEE_DEG)
        leg = np.sqrt(self.thigh**2 + self.shank**2 + 2 * self.thigh * self.shank * np.cos(knee))
        dy = half_width - lateral
        root_z = ankle_z + np.sqrt(leg**2 - dy**2) + hip_below_root
        self.stand_root = np.array([np.mean(setback), 0.0, root_z])
        self.reach: dict[str, np.ndarray] = {}

    def pose(self, tr: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Root positions (T, 3) and local rotations (T, J, 3, 3) for interpolated tracks."""
        sk = self.sk
        T = tr["pelvis"].shape[0]
        local = np.broadcast_to(np.eye(3), (T, sk.n_joints, 3, 3)).copy()
        pitch, yaw, roll = np.deg2rad(tr["trunk"]).T
        for joint, (fp, fy, fr) in self.TRUNK_SHARE.items():
            local[:, sk.index(joint)] = _zyx_world(yaw * fy, pitch * fp, roll * fr)
        hp, hy = np.deg2rad(tr["head"]).T
        for joint, share in self.HEAD_SHARE.items():
            local[:, sk.index(joint)] = _zyx_world(hy * share, hp * share, np.zeros_like(hp))
        clav = np.deg2rad(tr["clav"])
        local[:, sk.index("LeftShoulder")] = hm.axis_angle([1.0, 0.0, 0.0], clav[:, 0])
        local[:, sk.index("RightShoulder")] = hm.axis_angle([1.0, 0.0, 0.0], -clav[:, 1])
        root = self.stand_root + tr["pelvis"]
        pos, glob = hm.forward_kinematics(sk, root, local)

        for s, side in (("l", "Left"), ("r", "Right")):
            hip = sk.index(f"{side}UpLeg")
            foot_rot = np.broadcast_to(self.foot_rot[s], (T, 3, 3))
            knee_hint = foot_rot @ np.array([1.0, 0.0, 0.0])
            ankle = np.broadcast_to(self.ankles[s], (T, 3))
            thigh_rot, flex, ratio = hm.two_link_ik(
                pos[:, hip], ankle, self.thigh, self.shank, knee_hint, _FINGERS_REST, _KNEE_AXIS
            )
            self.reach[f"{s}_leg"] = ratio
            local[:, hip] = _t(glob[:, sk.parents[hip]]) @ thigh_rot
            knee_local = hm.axis_angle(_KNEE_AXIS, flex)
            local[:, sk.index(f"{side}Leg")] = knee_local
            local[:, sk.index(f"{side}Foot")] = _t(thigh_rot @ knee_local) @ foot_rot

            arm = sk.index(f"{side}Arm")
            hand_rot = Rotation.from_quat(tr[f"{s}_rot"]).as_matrix()
            fingers = hand_rot @ _FINGERS_REST
            normal = hand_rot @ hm.palm_normal_rest(s)
            wrist = tr[f"{s}_palm"] - self.half_thick * normal - self.palm_centre * fingers
            chest = glob[:, sk.index("Spine1")]
            hint = np.einsum("tij,tj->ti", chest, tr[f"{s}_elbow"])
            ua_rot, flex, ratio = hm.two_link_ik(
                pos[:, arm], wrist, self.upper_arm, self.forearm, hint, _FINGERS_REST, _ELBOW_AXIS
            )
            self.reach[f"{s}_arm"] = ratio
            local[:, arm] = _t(glob[:, sk.parents[arm]]) @ ua_rot
            elbow = hm.axis_angle(_ELBOW_AXIS, flex)
            # Forearm pronation/supination takes the hand's twist about the forearm; the wrist
            # only the remaining swing, as in a human arm.
            twist, swing = hm.swing_twist(_t(ua_rot @ elbow) @ hand_rot, _FINGERS_REST)
            local[:, sk.index(f"{side}ForeArm")] = elbow @ twist
            local[:, sk.index(f"{side}Hand")] = swing
        return root, local

    def thigh_front_point(
        self, side: str, fraction: float, trunk_pitch_deg: float = 0.0, pelvis=(0.0, 0.0, 0.0)
    ) -> tuple[np.ndarray, np.ndarray]:
        """A point on the front of the standing thigh, ``fraction`` of the way hip -> knee,
        and the thigh's downward direction (world), for a trunk pitch and pelvis offset."""
        tr = _rest_tracks(1)
        tr["trunk"][:, 0] = trunk_pitch_deg
        tr["pelvis"][:] = pelvis
        root, local = self.pose(tr)
        pos, glob = hm.forward_kinematics(self.sk, root, local)
        side_name = "Left" if side == "l" else "Right"
        hip = pos[0, self.sk.index(f"{side_name}UpLeg")]
        knee = pos[0, self.sk.index(f"{side_name}Leg")]
        down = (knee - hip) / np.linalg.norm(knee - hip)
        forward = np.cross(down, np.array([0.0, 1.0, 0.0]))  # perpendicular to the thigh, in front
        forward /= np.linalg.norm(forward)
        radius = 0.075 * self.s  # thigh radius near the groin
        return hip + fraction * (knee - hip) + radius * forward, down


def _rest_tracks(T: int) -> dict[str, np.ndarray]:
    q_l = Rotation.identity().as_quat()
    return {
        "pelvis": np.zeros((T, 3)),
        "trunk": np.zeros((T, 3)),
        "head": np.zeros((T, 2)),
        "clav": np.zeros((T, 2)),
        "l_palm": np.tile([0.0, 0.3, 0.8], (T, 1)),
        "r_palm": np.tile([0.0, -0.3, 0.8], (T, 1)),
        "l_rot": np.tile(q_l, (T, 1)),
        "r_rot": np.tile(q_l, (T, 1)),
        "l_elbow": np.tile([-1.0, 0.3, 0.0], (T, 1)),
        "r_elbow": np.tile([-1.0, -0.3, 0.0], (T, 1)),
    }


def _zyx_world(yaw, pitch, roll) -> np.ndarray:
    """Rz(yaw) @ Ry(pitch) @ Rx(roll), world axes, radians arrays (T,) -> (T, 3, 3).

    Positive pitch bends forward, positive yaw turns left, positive roll leans right.
    """
    return Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=-1)).as_matrix()


def _t(m: np.ndarray) -> np.ndarray:
    return np.swapaxes(m, -1, -2)


def _hand_quat(side: str, fingers, palm_normal) -> np.ndarray:
    """Quaternion (x, y, z, w) of a hand whose fingers point along ``fingers`` and whose palm
    faces ``palm_normal`` (world)."""
    m = hm.frame_from_two(_FINGERS_REST, hm.palm_normal_rest(side), np.asarray(fingers, float), np.asarray(palm_normal, float))
    return Rotation.from_matrix(m).as_quat()


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# --- key poses and their interpolation ------------------------------------------------------


@dataclass
class _Key:
    name: str
    dt: float  # nominal seconds after the previous key
    stop: bool  # velocity zero here: ends a stroke (else a via pose inside one)
    pose: dict[str, np.ndarray]


@dataclass
class _Plan:
    keys: list[_Key]
    # Phase in which the palms follow the box (between these two key names), or None.
    hold: tuple[str, str] | None = None
    box_grip: dict | None = None  # grip geometry in the box frame
    start_still_s: float = 0.5
    end_still_s: float = 0.5
    extra: dict = field(default_factory=dict)


class _Keys:
    """Authoring helper: each key changes some parameters of the previous one."""

    def __init__(self, first: dict[str, np.ndarray]):
        self.keys: list[_Key] = [_Key("start", 0.0, True, {k: np.asarray(v, float) for k, v in first.items()})]

    def add(self, name: str, dt: float, stop: bool = True, **changes) -> None:
        pose = dict(self.keys[-1].pose)
        for k, v in changes.items():
            if k not in pose:
                raise KeyError(k)
            pose[k] = np.asarray(v, dtype=float)
        self.keys.append(_Key(name, dt, stop, pose))


_QUAT_PARAMS = ("l_rot", "r_rot", "box_rot")


def _interpolate(times: np.ndarray, values: np.ndarray, stops: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Values (K, D) at key ``times`` -> (N, D) at ``tau``: minimum-jerk between consecutive
    stops, a clamped cubic spline (zero end velocity) through via keys between stops."""
    out = np.empty((len(tau), values.shape[1]))
    stop_idx = np.flatnonzero(stops)
    out[tau <= times[0]] = values[0]
    out[tau >= times[-1]] = values[-1]
    for a, b in zip(stop_idx[:-1], stop_idx[1:]):
        m = (tau >= times[a]) & (tau <= times[b])
        if not m.any():
            continue
        if b == a + 1:
            u = (tau[m] - times[a]) / (times[b] - times[a])
            s = u**3 * (10 - 15 * u + 6 * u**2)
            out[m] = values[a] + s[:, None] * (values[b] - values[a])
        else:
            spline = CubicSpline(times[a : b + 1], values[a : b + 1], axis=0, bc_type="clamped")
            out[m] = spline(tau[m])
    return out


def _smooth_noise(rng: np.random.Generator, n: int, dims: int, std: float, sigma_s: float) -> np.ndarray:
    """(n, dims) low-pass Gaussian noise of standard deviation ``std`` (correlation ~sigma_s)."""
    white = rng.standard_normal((n, dims))
    if std == 0.0:
        return np.zeros((n, dims))
    smooth = gaussian_filter1d(white, sigma=sigma_s * RATE_HZ, axis=0, mode="reflect")
    smooth /= np.maximum(smooth.std(axis=0, keepdims=True), 1e-12)
    return smooth * std


def _time_warp(rng: np.random.Generator, total_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame times t (N,) and the nominal plan time tau(t) (N,): monotone, tau(0) = 0 and
    tau(end) = end, non-linear (two random harmonics)."""
    n = int(round(total_s * RATE_HZ)) + 1
    t = np.arange(n) / RATE_HZ
    end = t[-1]
    u = t / end
    a1, a2 = rng.uniform(-0.30, 0.30), rng.uniform(-0.15, 0.15)
    # d tau / dt = 1 + a1 cos(2 pi u) + a2 cos(4 pi u) >= 0.55 > 0: strictly monotone.
    tau = end * (u + a1 * np.sin(2 * np.pi * u) / (2 * np.pi) + a2 * np.sin(4 * np.pi * u) / (4 * np.pi))
    return t, tau


# --- scenario plans -------------------------------------------------------------------------


def _plan_clap(body: _Body, rng: np.random.Generator) -> _Plan:
    s, H = body.s, body.H
    amp_raise, amp_width, amp_trunk, amp_head = rng.uniform(0.92, 1.08, size=4)
    lap_fraction = rng.uniform(0.08, 0.14)
    lap_pitch = 5.0 + rng.normal(0.0, 1.0)
    head0 = rng.normal(0.0, 2.0)

    lap_pelvis = np.array([-0.01 * s, 0.0, -0.004 * s])
    palms, quats = {}, {}
    for side in ("l", "r"):
        point, down = body.thigh_front_point(side, lap_fraction, lap_pitch * amp_trunk, lap_pelvis)
        inward = np.array([0.0, -1.0 if side == "l" else 1.0, 0.0])
        palms[side] = point + 0.012 * s * inward + rng.normal(0.0, 0.006, size=3)
        # Palm flat on the thigh's front, fingers down along it.
        quats[side] = _hand_quat(side, down, np.array([-1.0, 0.0, 0.0]))
    lap_centre = 0.5 * (palms["l"] + palms["r"])
    clap_centre = np.array([0.165 * H, 0.0, 1.02 * H]) + rng.normal(0.0, 0.01, size=3) * s
    clap_centre = lap_centre + amp_raise * (clap_centre - lap_centre)
    clap_centre[1] = rng.normal(0.0, 0.008)
    gap = 0.11 * s * amp_width
    tilt = np.deg2rad(rng.uniform(8.0, 20.0))
    clap_fingers = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    mid_centre = np.array([0.30 * s, 0.0, 1.22 * s]) + rng.normal(0.0, 0.01, size=3)

    def apart(g: float) -> dict:
        return {
            "l_palm": clap_centre + np.array([0.0, g, 0.0]),
            "r_palm": clap_centre - np.array([0.0, g, 0.0]),
        }

    up_rot = {
        "l_rot": _hand_quat("l", clap_fingers, [0.0, -1.0, 0.0]),
        "r_rot": _hand_quat("r", clap_fingers, [0.0, 1.0, 0.0]),
    }
    mid_pose = {
        "l_palm": mid_centre + np.array([0.0, 0.17 * s, 0.0]),
        "r_palm": mid_centre - np.array([0.0, 0.17 * s, 0.0]),
        "l_rot": _hand_quat("l", _unit([1.0, 0.0, 0.6]), [0.0, -1.0, 0.0]),
        "r_rot": _hand_quat("r", _unit([1.0, 0.0, 0.6]), [0.0, 1.0, 0.0]),
        "l_elbow": [-0.3, 1.0, -0.8],
        "r_elbow": [-0.3, -1.0, -0.8],
    }
    lap_pose = {
        "l_palm": palms["l"],
        "r_palm": palms["r"],
        "l_rot": quats["l"],
        "r_rot": quats["r"],
        "l_elbow": [-1.0, 0.25, 0.0],
        "r_elbow": [-1.0, -0.25, 0.0],
        "trunk": [lap_pitch * amp_trunk, 0.0, 0.0],
        "head": [head0 + 8.0, 0.0],
        "clav": [0.0, 0.0],
        "pelvis": lap_pelvis,
    }
    keys = _Keys(lap_pose)
    j = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731  per-phase durations
    keys.add("lift_off", j(0.55, 0.8), stop=False, **mid_pose, trunk=[0.0, 0.0, 0.0], head=[head0 - 5.0, 0.0], clav=[6.0, 6.0])
    up = {
        **apart(gap),
        **up_rot,
        "l_elbow": [0.1, 1.0, -0.9],
        "r_elbow": [0.1, -1.0, -0.9],
        "trunk": [-4.0 * amp_trunk, 0.0, 0.0],
        "head": [head0 - 22.0 * amp_head, 0.0],
        "clav": [14.0, 14.0],
        "pelvis": [0.012 * s, 0.0, 0.0],
    }
    keys.add("raised", j(0.5, 0.7), **up)
    n_claps = 3
    for c in range(1, n_claps + 1):
        keys.add(f"clap_{c}", j(0.14, 0.19), **apart(0.0))
        keys.add(f"open_{c}", j(0.18, 0.24), **apart(gap * rng.uniform(0.9, 1.05)))
    keys.add("lowering", j(0.55, 0.75), stop=False, **mid_pose, trunk=[0.0, 0.0, 0.0], head=[head0 - 5.0, 0.0], clav=[6.0, 6.0])
    back = dict(lap_pose)
    back["l_palm"] = palms["l"] + rng.normal(0.0, 0.005, size=3)
    back["r_palm"] = palms["r"] + rng.normal(0.0, 0.005, size=3)
    keys.add("lap_again", j(0.5, 0.7), **back)
    return _Plan(
        keys=keys.keys,
        start_still_s=j(0.3, 0.8),
        end_still_s=j(0.3, 0.6),
        extra={"clap_count": n_claps, "lap_fraction": lap_fraction},
    )


def _plan_box(body: _Body, rng: np.random.Generator, places=None) -> _Plan:
    """The box family's plan; ``places`` (:class:`motionmesh.config.ObjectPlaces`, for a 1.75 m
    demonstrator) moves where the box starts and is put down, each the centre of its bottom; None
    or unset: the family's, a table's right and left side (exactly the shipped box's motions)."""
    s, H = body.s, body.H
    dx, dy, dz = BOX_SIZE_M if places is None else places.box_size
    start = DEFAULT_BOX_START if places is None or places.start is None else places.start
    end = DEFAULT_BOX_END if places is None or places.end is None else places.end
    table_z = start[2] * s
    amp_trunk, amp_turn, amp_lift, amp_head = rng.uniform(0.92, 1.08, size=4)

    def box_at(x, y, yaw_deg, bottom_z=table_z):
        return np.array([x, y, bottom_z + dz / 2]), Rotation.from_euler("z", yaw_deg, degrees=True).as_quat()

    start_pos, start_q = box_at(start[0] * s + rng.uniform(-0.015, 0.015), start[1] * s + rng.uniform(-0.015, 0.015),
                                rng.uniform(-3, 3))
    end_pos, end_q = box_at(end[0] * s + rng.uniform(-0.015, 0.015), end[1] * s + rng.uniform(-0.015, 0.015),
                            rng.uniform(-3, 3), end[2] * s)
    # The trunk turns towards each place and bends less over a higher one (1 at the family's).
    turn_r = np.arctan2(start[1], start[0]) / np.arctan2(DEFAULT_BOX_START[1], DEFAULT_BOX_START[0])
    turn_l = np.arctan2(end[1], end[0]) / np.arctan2(DEFAULT_BOX_END[1], DEFAULT_BOX_END[0])
    bend_r, bend_l = (float(np.clip((BEND_FREE_HEIGHT_M - z) / (BEND_FREE_HEIGHT_M - TABLE_HEIGHT_M), 0.3, 1.5))
                      for z in (start[2], end[2]))
    lift = 0.13 * s * amp_lift

    # Grip, box frame: palms on the +-y faces a little above their centres, fingers forward
    # and down along the face.
    finger_tilt = np.deg2rad(rng.uniform(25.0, 40.0))
    grip_fingers = np.array([np.cos(finger_tilt), 0.0, -np.sin(finger_tilt)])
    grip_x, grip_z = rng.uniform(-0.02, 0.01), rng.uniform(0.01, 0.035)
    grip = {
        "l_point": np.array([grip_x, dy / 2, grip_z]),
        "r_point": np.array([grip_x, -dy / 2, grip_z]),
        "l_rot": hm.frame_from_two(_FINGERS_REST, hm.palm_normal_rest("l"), grip_fingers, [0.0, -1.0, 0.0]),
        "r_rot": hm.frame_from_two(_FINGERS_REST, hm.palm_normal_rest("r"), grip_fingers, [0.0, 1.0, 0.0]),
    }

    def hands_on(box_pos, box_q, out: float = 0.0, up: float = 0.0) -> dict:
        """Palm targets on (or ``out`` m off) the box faces for a box pose."""
        R = Rotation.from_quat(box_q).as_matrix()
        pose = {}
        for side, sign in (("l", 1.0), ("r", -1.0)):
            outward = R @ np.array([0.0, sign, 0.0])
            pose[f"{side}_palm"] = box_pos + R @ grip[f"{side}_point"] + out * outward + up * _UP
            pose[f"{side}_rot"] = Rotation.from_matrix(R @ grip[f"{side}_rot"]).as_quat()
        return pose

    rest_palm_z = 0.49 * H
    head0 = rng.normal(0.0, 2.0)
    rest = {
        "pelvis": [0.0, 0.0, 0.0],
        "trunk": [2.0 + rng.normal(0.0, 0.8), 0.0, 0.0],
        "head": [head0 + 10.0, 0.0],
        "clav": [0.0, 0.0],
        "l_palm": np.array([0.035 * s, 0.148 * H, rest_palm_z]) + rng.normal(0.0, 0.006, size=3),
        "r_palm": np.array([0.035 * s, -0.148 * H, rest_palm_z]) + rng.normal(0.0, 0.006, size=3),
        "l_rot": _hand_quat("l", _unit([0.15, 0.0, -1.0]), [0.0, -1.0, 0.0]),
        "r_rot": _hand_quat("r", _unit([0.15, 0.0, -1.0]), [0.0, 1.0, 0.0]),
        "l_elbow": [-1.0, 0.4, 0.0],
        "r_elbow": [-1.0, -0.4, 0.0],
        "box_pos": start_pos,
        "box_rot": start_q,
    }
    elbows = {"l_elbow": [-0.6, 1.0, -0.7], "r_elbow": [-0.6, -1.0, -0.7]}

    def bent(pitch, yaw, roll=0.0) -> dict:
        """Trunk and pelvis for a lean: the hips go back and down as the trunk bends forward."""
        pitch, yaw = pitch * amp_trunk, yaw * amp_turn
        return {
            "trunk": [pitch, yaw, roll],
            "pelvis": [-0.0016 * pitch * s, 0.0006 * yaw * s, -0.0013 * pitch * s],
            "head": [head0 + 22.0 * amp_head, 0.35 * yaw],
        }

    j = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731  per-phase durations
    keys = _Keys(rest)
    lifted_right = start_pos + np.array([-0.03 * s, 0.03 * s, lift])
    lifted_left = end_pos + np.array([-0.03 * s, -0.03 * s, lift])
    middle = np.array([0.30 * s * (min(start[0], end[0]) / DEFAULT_BOX_START[0]), (start[1] + end[1]) / 2 * s,
                       max(table_z, end[2] * s) + dz / 2 + lift + 0.03 * s])
    yaw_r, yaw_l = -26.0 * turn_r, 26.0 * turn_l
    keys.add("reach", j(0.8, 1.0), **bent(30.0 * bend_r, yaw_r, 3.0), **hands_on(start_pos, start_q, out=0.07, up=0.04),
             **elbows)
    keys.add("grasp", j(0.3, 0.4), **bent(33.0 * bend_r, yaw_r, 4.0), **hands_on(start_pos, start_q))
    keys.add("grip", j(0.1, 0.15), clav=[3.0, 3.0])
    carry = {}
    for name, pos, lean, yaw, dt, stop in (
        ("lifted", lifted_right, 24.0 * bend_r, 0.85 * yaw_r, j(0.4, 0.5), False),
        ("middle", middle, 18.0, 0.0, j(0.5, 0.6), False),
        ("over_left", lifted_left, 24.0 * bend_l, 0.85 * yaw_l, j(0.5, 0.6), False),
        ("placed", end_pos, 33.0 * bend_l, yaw_l, j(0.4, 0.5), True),
    ):
        q = {"lifted": start_q, "placed": end_q}.get(name)
        if q is None:  # the box turns gradually from its start to its end yaw
            q = _slerp_quat(start_q, end_q, 0.5 if name == "middle" else 0.9)
        carry[name] = (pos, q)
        keys.add(name, dt, stop=stop, **bent(lean, yaw, -4.0 if name == "placed" else 0.0), box_pos=pos, box_rot=q, **hands_on(pos, q))
    keys.add("release", j(0.1, 0.15), clav=[0.0, 0.0])
    # The palms open before they rise, as a person lets go: palms rising while they still
    # squeeze lift the box and drag it (in PyBullet, off the table's near edge).
    let_go_s = j(0.3, 0.4)  # one draw for both, so the rest of the random stream is unchanged
    keys.add("let_go", let_go_s, **bent(30.0 * bend_l, yaw_l, -3.0), **hands_on(end_pos, end_q, out=0.07))
    keys.add("hands_up", 0.5 * let_go_s, **hands_on(end_pos, end_q, out=0.07, up=0.04))
    back = dict(rest)
    back["l_palm"] = rest["l_palm"] + rng.normal(0.0, 0.005, size=3)
    back["r_palm"] = rest["r_palm"] + rng.normal(0.0, 0.005, size=3)
    back = {k: v for k, v in back.items() if not k.startswith("box")}
    keys.add("stand", j(0.8, 1.0), **back)
    return _Plan(
        keys=keys.keys,
        hold=("grasp", "release"),
        box_grip=grip,
        start_still_s=j(0.3, 0.8),
        end_still_s=j(0.3, 0.6),
        extra={
            "table_height_m": table_z,
            "end_height_m": end[2] * s,
            "box_size_m": (dx, dy, dz),
            "box_start_m": start_pos.tolist(),
            "box_end_m": end_pos.tolist(),
        },
    )


def _slerp_quat(q0, q1, u: float) -> np.ndarray:
    r0 = Rotation.from_quat(q0)
    rel = (r0.inv() * Rotation.from_quat(q1)).as_rotvec()
    return (r0 * Rotation.from_rotvec(u * rel)).as_quat()


# --- from a plan to a motion ----------------------------------------------------------------


def _realise(scenario: str, seed: int, index: int, body: _Body, plan: _Plan, rng: np.random.Generator) -> GeneratedMotion:
    keys = plan.keys
    # Plan (nominal) time of each key: a still phase, then the keys' own durations.
    durations = np.array([plan.start_still_s] + [k.dt for k in keys[1:]] + [plan.end_still_s])
    key_times = np.concatenate([[0.0], np.cumsum(durations)])
    # Key list with the still phase at both ends (start pose held, end pose held).
    all_keys = [keys[0]] + list(keys) + [keys[-1]]
    stops = np.array([True] + [k.stop for k in keys] + [True])
    total = float(key_times[-1])
    t, tau = _time_warp(rng, total)
    key_times = key_times * (t[-1] / total)  # the frame grid rounds the length a little
    n = len(t)

    names = list(keys[0].pose)
    tracks: dict[str, np.ndarray] = {}
    for name in names:
        vals = np.array([np.atleast_1d(k.pose[name]) for k in all_keys], dtype=float)
        if name in _QUAT_PARAMS:
            for i in range(1, len(vals)):  # same hemisphere as the previous key: shortest way
                if np.dot(vals[i], vals[i - 1]) < 0:
                    vals[i] = -vals[i]
        tracks[name] = _interpolate(key_times, vals, stops, tau)
    for name in _QUAT_PARAMS:
        if name in tracks:
            tracks[name] /= np.linalg.norm(tracks[name], axis=1, keepdims=True)

    # Real time of each key (inverse warp) and the held phase.
    key_t = {}
    for k, tk in zip(keys, key_times[1:-1]):
        key_t[k.name] = float(np.interp(tk, tau, t))
    held = np.zeros(n, dtype=bool)
    if plan.hold:
        held = (t >= key_t[plan.hold[0]]) & (t <= key_t[plan.hold[1]])

    # Smooth noise: body and free hands; while held the box pose gets it and the hands follow.
    sig = 0.2
    tracks["pelvis"] = tracks["pelvis"] + _smooth_noise(rng, n, 3, 0.002, 0.3) * [1.0, 1.0, 0.5]
    tracks["trunk"] = tracks["trunk"] + _smooth_noise(rng, n, 3, 0.6, sig)
    tracks["head"] = tracks["head"] + _smooth_noise(rng, n, 2, 1.0, sig)
    tracks["clav"] = tracks["clav"] + _smooth_noise(rng, n, 2, 0.5, sig)
    # Fade the free-hand noise out before the grasp (and in after the release): continuous,
    # and the palms arrive exactly on the box faces.
    free = np.clip(1.0 - 2.0 * gaussian_filter1d(held.astype(float), sigma=0.05 * RATE_HZ), 0.0, 1.0)
    common = _smooth_noise(rng, n, 3, 0.002, sig)
    for side in ("l", "r"):
        tracks[f"{side}_palm"] = tracks[f"{side}_palm"] + free[:, None] * (common + _smooth_noise(rng, n, 3, 0.001, sig))
        rot_noise = Rotation.from_rotvec(np.deg2rad(_smooth_noise(rng, n, 3, 0.8, sig)) * free[:, None])
        tracks[f"{side}_rot"] = (rot_noise * Rotation.from_quat(tracks[f"{side}_rot"])).as_quat()
        tracks[f"{side}_elbow"] = tracks[f"{side}_elbow"] + _smooth_noise(rng, n, 3, 0.03, 0.3)

    box_pose = None
    if plan.hold:
        box_pos, box_rot = _box_track(tracks, held, rng, n)
        grip = plan.box_grip
        for side in ("l", "r"):
            palm = box_pos + np.einsum("tij,j->ti", box_rot, grip[f"{side}_point"])
            hand = Rotation.from_matrix(box_rot @ grip[f"{side}_rot"]).as_quat()
            tracks[f"{side}_palm"] = np.where(held[:, None], palm, tracks[f"{side}_palm"])
            tracks[f"{side}_rot"] = np.where(held[:, None], hand, tracks[f"{side}_rot"])

    body.reach.clear()
    root, local = body.pose(tracks)
    channels = hm.channels_from_pose(body.sk, root, local)
    pos, glob = hm.fk_from_channels(body.sk, channels)
    kp = hm.keypoints_from_fk(body.sk, pos, glob)
    kp_names = tuple(name for name in CANONICAL_KEYPOINTS if name in kp)
    keypoints = np.stack([kp[name] for name in kp_names], axis=1)
    palms = np.stack([kp["l_palm"], kp["r_palm"]], axis=1)

    object_names: tuple[str, ...] = ()
    object_points = np.zeros((n, 0, 3))
    if plan.hold:
        # The box follows the palms while held: its pose comes from the hands actually
        # reached (after IK and the file's angles), so contact is consistent by construction.
        c_from_palms, r_from_palms = _box_from_palms(glob, kp, body.sk, plan.box_grip)
        box_c = np.where(held[:, None], c_from_palms, box_pos)
        box_r = np.where(held[:, None, None], r_from_palms, box_rot)
        box_pose = (box_c, box_r)
        object_names = BOX_CORNER_NAMES
        object_points = (box_corners(box_c, box_r, plan.extra.get("box_size_m", BOX_SIZE_M))
                         + _smooth_noise(rng, n, 24, 0.0003, 0.02).reshape(n, 8, 3))

    events = {name: round(v, 4) for name, v in key_t.items()}
    metadata = {
        **plan.extra,
        "max_reach_ratio": {k: round(float(v.max()), 4) for k, v in body.reach.items()},
        "stance_ankles_m": {k: v.tolist() for k, v in body.ankles.items()},
        "frame": "world: metres, z up, ground z=0, facing +x, left +y; files: cm, Y up, facing +Z",
    }
    return GeneratedMotion(
        scenario=scenario,
        seed=seed,
        index=index,
        skeleton=body.sk,
        channels=channels,
        rate_hz=RATE_HZ,
        keypoint_names=kp_names,
        keypoints=keypoints,
        palms=palms,
        object_point_names=object_names,
        object_points=object_points,
        box_pose=box_pose,
        events=events,
        metadata=metadata,
    )


def _box_track(tracks, held, rng, n) -> tuple[np.ndarray, np.ndarray]:
    """Box centre (T, 3) and rotation (T, 3, 3): planned, plus smooth noise while carried
    (faded in and out, so the box rests exactly on the table when let go)."""
    pos = tracks["box_pos"].copy()
    rot = Rotation.from_quat(tracks["box_rot"])
    window = gaussian_filter1d(held.astype(float), sigma=0.06 * RATE_HZ)
    window = np.clip(2.0 * window - 1.0, 0.0, 1.0) * held  # zero at and near grasp and release
    pos += window[:, None] * _smooth_noise(rng, n, 3, 0.002, 0.2)
    rot = Rotation.from_rotvec(window[:, None] * np.deg2rad(_smooth_noise(rng, n, 3, 0.5, 0.2))) * rot
    return pos, rot.as_matrix()


def _box_from_palms(glob, kp, sk, grip) -> tuple[np.ndarray, np.ndarray]:
    """Box pose implied by the two hands: each hand's pose gives one (its grip is fixed in the
    box frame); the box is their mean (half-way rotation, mean centre)."""
    implied_r, implied_c = [], []
    for side, long in (("l", "Left"), ("r", "Right")):
        hand = glob[:, sk.index(f"{long}Hand")]
        r_box = hand @ grip[f"{side}_rot"].T
        implied_r.append(Rotation.from_matrix(r_box))
        implied_c.append(kp[f"{side}_palm"] - np.einsum("tij,j->ti", r_box, grip[f"{side}_point"]))
    rel = (implied_r[0].inv() * implied_r[1]).as_rotvec()
    r_mean = (implied_r[0] * Rotation.from_rotvec(0.5 * rel)).as_matrix()
    return 0.5 * (implied_c[0] + implied_c[1]), r_mean


def box_corners(centre: np.ndarray, rotation: np.ndarray, size=BOX_SIZE_M) -> np.ndarray:
    """(T, 8, 3) corners ``box_c0..box_c7`` of a box with centre (T, 3) and rotation (T, 3, 3).

    Corner k = centre + R @ (sx dx/2, sy dy/2, sz dz/2), s = +1 where bit 0 / 1 / 2 of k is
    set (x / y / z), else -1.
    """
    half = np.asarray(size, dtype=float) / 2
    local = np.array([[(1 if k & 1 else -1), (1 if k & 2 else -1), (1 if k & 4 else -1)] for k in range(8)]) * half
    return centre[:, None, :] + np.einsum("tij,kj->tki", rotation, local)


# --- command line ---------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    """``python -m learning.demos.generate SCENARIO OUT_DIR [--count N] [--seed S] [--height H]``."""
    parser = argparse.ArgumentParser(prog="python -m learning.demos.generate", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="a task's name or a scenario file's path")
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--count", type=int, default=DEFAULT_COUNT)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--height", type=float, default=REFERENCE_HEIGHT_M, help="demonstrator height, metres")
    args = parser.parse_args(argv)
    try:
        from motionmesh.config import use_scenario

        paths = generate_demonstrations(use_scenario(args.scenario), args.out_dir, args.count, args.seed, args.height,
                                        progress=True)
    except MotionMeshError as exc:
        print(f"motionmesh: error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
