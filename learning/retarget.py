"""Retargeting a human demonstration onto the robot (paper sec. III).

The paper maps the human's free-space motion onto HRP-4 to get the link-link distances
("overcoming the problem of different link lengths between human and robot") and measures
the link-object distances on the human directly, keeping the modelling error between human and
robot. This module does the first part, per frame:

1. Heading: the demonstration is turned about z so that the human faces +x at the first frame
   and shifted so that the feet's midpoint starts at the origin (objects move with it).
2. Targets scaled to the robot: the torso keeps the robot's shape, turned as the human's pelvis
   and chest turn; every arm segment and the head keep the human's direction with the robot's
   own length, so arm directions are the human's whatever the proportions (HRP-4's torso is
   relatively longer and its legs shorter than a human's).
   The pelvis height maps the human's standing height onto the robot's half-sitting height
   (the robot keeps its knees bent, away from the knee singularity).
3. Feet flat on the ground: each sole frame has a 6-D target, flat (z up), on z = 0 unless the
   human lifts that foot, moving as the human's foot moves (planted feet stay planted).
4. Damped least squares IK over the floating base and all joints, warm-started from the previous
   frame, joints clamped inside their limits after every step (so no limit is ever exceeded),
   with a light pull toward half-sitting that resolves redundancy (e.g. the free wrist yaw).
5. Hands on objects (an extension beyond the paper, after its ref. [10]'s spatial constraints):
   where the human's hand is near an object, its robot target moves onto the human's own hand
   position (the object is where the human's was), blended in smoothly by the hand's distance
   to the object's convex hull. Scaled arms alone put HRP-4's palms 0.21 m apart on a 0.30 m
   box whose link-object distances are the human's; the mesh then holds two inconsistent
   demands, the "inevitable modeling errors" of sec. III.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull, QhullError

from learning.demonstration import Demonstration
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import RobotDescription, half_sitting_configuration

#: Parent of every canonical keypoint in the human tree (None for the root).
KEYPOINT_PARENT: dict[str, str | None] = {
    "pelvis": None, "spine": "pelvis", "chest": "spine", "neck": "chest", "head": "neck",
    **{f"{s}_{child}": f"{s}_{parent}" if parent not in ("chest", "pelvis") else parent
       for s in ("l", "r")
       for child, parent in (("shoulder", "chest"), ("elbow", "shoulder"), ("wrist", "elbow"),
                             ("hand", "wrist"), ("thumb", "wrist"), ("hip", "pelvis"),
                             ("knee", "hip"), ("ankle", "knee"), ("heel", "ankle"), ("toe", "ankle"))},
}

#: Points placed by human direction and robot length from their parent (the limbs).
LIMB_POINTS = ("head", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hand", "r_hand",
               "l_thumb", "r_thumb")
#: Weight of each IK target (dimensionless, relative to the feet's 6-D task).
POINT_WEIGHTS = {"l_hand": 3.0, "r_hand": 3.0, "l_wrist": 2.0, "r_wrist": 2.0, "l_elbow": 1.5,
                 "r_elbow": 1.5, "head": 1.0, "l_thumb": 0.5, "r_thumb": 0.5}


@dataclass(frozen=True)
class RetargetSettings:
    """Retargeting IK parameters.

    Attributes:
        iterations_first_frame: IK steps from half-sitting to the first frame (it starts far).
        iterations_per_frame: IK steps per later frame; warm-started, 200 Hz frames move little.
        damping: Levenberg-Marquardt damping (m^2), keeps steps bounded near singularities.
        feet_weight: weight of the sole tasks relative to the point targets; feet dominate.
        posture_weight: pull toward half-sitting (per rad), small: it only settles redundancy.
        limit_margin_rad: joints are kept this far inside their limits.
        object_relative_hands: put the robot's hands where the human's are while they are near
            an object (module docstring, step 5); on, so that the link-link distances learned
            from the robot agree with the link-object distances measured on the human.
        hand_contact_m, hand_free_m: human hand-object distances (m, to the object's convex
            hull) at and below which the hand target is the human's hand, and at and above which
            it is the scaled arm's; smoothstep in between. 5 cm covers a palm on a face (its
            centre 2-3 cm off it); 20 cm starts the blend during the reach, not at the touch.
    """

    iterations_first_frame: int = 60
    iterations_per_frame: int = 3
    damping: float = 1e-3
    feet_weight: float = 1000.0
    posture_weight: float = 0.03
    limit_margin_rad: float = 1e-3
    object_relative_hands: bool = True
    hand_contact_m: float = 0.05
    hand_free_m: float = 0.20

    def __post_init__(self):
        if not 0 <= self.hand_contact_m < self.hand_free_m:
            raise ValueError("retarget settings: need 0 <= hand_contact_m < hand_free_m")


@dataclass(frozen=True)
class RetargetResult:
    """A demonstration on the robot.

    Attributes:
        q: (T, nq) robot configurations (pinocchio free-flyer convention).
        joint_angles: (T, n_joints) rad, in ``RobotDescription.joint_names`` order.
        robot_points: (T, P, 3) world positions of ``point_names`` on the robot, m.
        human_points: (T, P, 3) the same keypoints on the human (heading-normalised, unscaled).
        object_points: (T, O, 3) object points in the same frame as ``human_points``.
        point_names: the P canonical keypoints.
        target_error_rms_m: RMS distance between robot points and their scaled targets.
    """

    q: np.ndarray
    joint_angles: np.ndarray
    robot_points: np.ndarray
    human_points: np.ndarray
    object_points: np.ndarray
    point_names: tuple[str, ...]
    target_error_rms_m: float


def normalise_heading(demo: Demonstration) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints and object points turned so the human faces +x at frame 0, feet at the origin."""
    kp = demo.keypoints
    left = demo.keypoint("l_hip")[0] - demo.keypoint("r_hip")[0]
    yaw = np.arctan2(-left[0], left[1])  # forward = left x z
    c, s = np.cos(-yaw), np.sin(-yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    feet = 0.5 * (demo.keypoint("l_ankle")[0] + demo.keypoint("r_ankle")[0])
    origin = np.array([feet[0], feet[1], 0.0])
    return (kp - origin) @ rot.T, (demo.object_points - origin) @ rot.T


class Retargeter:
    """Maps demonstrations onto one robot; reusable across demonstrations."""

    def __init__(self, robot: RobotDescription, settings: RetargetSettings | None = None):
        self.robot = robot
        self.settings = settings or RetargetSettings()
        self.point_names = tuple(name for name in KEYPOINT_PARENT if name in robot.points)
        self.kin = RobotKinematics(robot, self.point_names)
        self.q_home = half_sitting_configuration(robot, self.kin.model)
        self.kin.update(self.q_home, jacobians=False)
        home = self.kin.point_positions()
        self._home_points = {n: home[i] for i, n in enumerate(self.point_names)}
        self._soles_home = [self.kin.frame_placement(f).copy() for f in self.kin.sole_frame_ids]
        self._index = {n: i for i, n in enumerate(self.point_names)}

    def _robot_length(self, child: str) -> float:
        parent = KEYPOINT_PARENT[child]
        return float(np.linalg.norm(self._home_points[child] - self._home_points[parent]))

    def targets(self, human: np.ndarray, names: tuple[str, ...],
                objects: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Robot-scaled targets (T, 3) per keypoint from human keypoints (T, K, 3).

        ``objects`` (T, O, 3), the object points in the same frame, pull the hands onto the
        human's hand positions near the object (:meth:`hand_object_blend`).

        The torso keeps the robot's own shape: the pelvis group (spine, hips) and the chest
        group (chest, neck, shoulders) are the robot's half-sitting offsets turned by the
        human's pelvis and chest orientations. Limbs hang from them with the human's segment
        directions and the robot's segment lengths. Knees get no target: with the pelvis and
        both soles given, a 6-joint leg has no freedom left, and a target computed for the
        human's straight legs would fight the robot's bent ones.
        """
        h = {n: human[:, i] for i, n in enumerate(names)}
        home = self._home_points
        height_scale = home["pelvis"][2] / max(float(np.max(h["pelvis"][:, 2])), 1e-6)
        pelvis = np.column_stack([h["pelvis"][:, :2] * height_scale, h["pelvis"][:, 2] * height_scale])
        out = {"pelvis": pelvis}
        groups = (
            ("pelvis", ("l_hip", "r_hip"), ("pelvis", "spine"), ("spine", "l_hip", "r_hip")),
            ("spine", ("l_shoulder", "r_shoulder"), ("spine", "neck"), ("chest", "neck", "l_shoulder", "r_shoulder")),
        )
        for anchor, (left, right), (low, high), members in groups:
            turn = _frames(h[left] - h[right], h[high] - h[low]) @ _frames(
                home[left] - home[right], home[high] - home[low]).transpose(0, 2, 1)
            for name in members:
                if name in home:
                    out[name] = out[anchor] + turn @ (home[name] - home[anchor])
        for name in LIMB_POINTS:
            parent = KEYPOINT_PARENT[name]
            if name in h and name in home and parent in out:
                seg = h[name] - h[parent]
                unit = seg / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
                out[name] = out[parent] + self._robot_length(name) * unit
        if objects is not None and self.settings.object_relative_hands:
            for side in ("l", "r"):
                hand = f"{side}_hand"
                if hand not in h or hand not in out:
                    continue
                blend = self.hand_object_blend(h[hand], objects)
                shift = blend[:, None] * (h[hand] - out[hand])
                # The hand's neighbours move with it so the hand keeps its scaled orientation;
                # the elbow half as far, leaving the IK room to bend the arm.
                for name, share in ((hand, 1.0), (f"{side}_wrist", 1.0), (f"{side}_thumb", 1.0),
                                    (f"{side}_elbow", 0.5)):
                    if name in out:
                        out[name] = out[name] + share * shift
        return out

    def hand_object_blend(self, hand: np.ndarray, objects: np.ndarray) -> np.ndarray:
        """(T,) in [0, 1]: 1 where the human's hand (T, 3) is within ``hand_contact_m`` of the
        objects' convex hull (T, O, 3), 0 beyond ``hand_free_m``, a smoothstep between.

        Objects of fewer than four non-coplanar points use the nearest point's distance.
        """
        st = self.settings
        dist = np.array([_hull_distance(p, pts) for p, pts in zip(hand, objects)])
        s = np.clip((st.hand_free_m - dist) / (st.hand_free_m - st.hand_contact_m), 0.0, 1.0)
        return s * s * (3.0 - 2.0 * s)

    def sole_targets(self, human: np.ndarray, names: tuple[str, ...]) -> list[np.ndarray]:
        """Per foot, (T, 4) [x, y, z, yaw]: flat soles that follow the human's feet."""
        h = {n: human[:, i] for i, n in enumerate(names)}
        home = self._home_points
        scale = np.linalg.norm(home["l_hip"] - home["l_ankle"]) / max(
            float(np.linalg.norm(h["l_hip"][0] - h["l_ankle"][0])), 1e-6)
        out = []
        for side, sole in zip(("l", "r"), self._soles_home):
            ankle = h[f"{side}_ankle"]
            rest_z = float(np.min(ankle[:, 2]))
            moved = scale * (ankle[:, :2] - ankle[0, :2])
            lift = scale * np.maximum(ankle[:, 2] - rest_z - 0.02, 0.0)  # 2 cm: mocap noise, not a step
            toe = h.get(f"{side}_toe", ankle + np.array([0.1, 0.0, 0.0]))
            foot_dir = toe - ankle
            yaw = np.unwrap(np.arctan2(foot_dir[:, 1], foot_dir[:, 0]))
            yaw = yaw - yaw[0]
            home_yaw = np.arctan2(sole.rotation[1, 0], sole.rotation[0, 0])
            out.append(np.column_stack([sole.translation[0] + moved[:, 0], sole.translation[1] + moved[:, 1],
                                        sole.translation[2] + lift, home_yaw + yaw]))
        return out

    def retarget(self, demo: Demonstration, progress: Callable[[int], None] | None = None) -> RetargetResult:
        """Per-frame IK of the whole demonstration (see the module docstring)."""
        human, objects = normalise_heading(demo)
        names = demo.keypoint_names
        targets = self.targets(human, names, objects if objects.shape[1] else None)
        soles = self.sole_targets(human, names)
        kin, st = self.kin, self.settings
        active = [n for n in targets if n in self._index]
        idx = np.array([self._index[n] for n in active])
        weights = np.array([POINT_WEIGHTS.get(n, 1.0) for n in active])
        target_arr = np.stack([targets[n] for n in active], axis=1)  # (T, A, 3)
        lower = self.robot.lower + st.limit_margin_rad
        upper = self.robot.upper - st.limit_margin_rad
        jq, jv = kin.joint_q_index, kin.joint_v_index
        home_joints = kin.joint_angles(self.q_home)

        n_frames = demo.frames
        q_all = np.empty((n_frames, kin.nq))
        robot_pts = np.empty((n_frames, len(self.point_names), 3))
        sq_err = 0.0
        q = self.q_home.copy()
        for t in range(n_frames):
            iters = st.iterations_first_frame if t == 0 else st.iterations_per_frame
            sole_goal = [_flat_placement(s[t]) for s in soles]
            for _ in range(iters):
                kin.update(q)
                pts = kin.point_positions()
                jac = kin.point_jacobians()
                err = (target_arr[t] - pts[idx]) * np.sqrt(weights)[:, None]
                rows = [jac[idx].reshape(-1, 3, kin.nv) * np.sqrt(weights)[:, None, None]]
                rows = [rows[0].reshape(-1, kin.nv)]
                errs = [err.reshape(-1)]
                for fid, goal in zip(kin.sole_frame_ids, sole_goal):
                    cur = kin.frame_placement(fid)
                    e_pos = goal.translation - cur.translation
                    e_rot = pin.log3(goal.rotation @ cur.rotation.T)
                    rows.append(np.sqrt(st.feet_weight) * kin.frame_jacobian(fid))
                    errs.append(np.sqrt(st.feet_weight) * np.concatenate([e_pos, e_rot]))
                posture = np.zeros((len(jv), kin.nv))
                posture[np.arange(len(jv)), jv] = np.sqrt(st.posture_weight)
                rows.append(posture)
                errs.append(np.sqrt(st.posture_weight) * (home_joints - q[jq]))
                a = np.vstack(rows)
                b = np.concatenate(errs)
                dv = np.linalg.solve(a.T @ a + st.damping * np.eye(kin.nv), a.T @ b)
                q = kin.integrate(q, dv)
                q[jq] = np.clip(q[jq], lower, upper)
            kin.update(q, jacobians=False)
            robot_pts[t] = kin.point_positions()
            sq_err += float(np.sum((robot_pts[t][idx] - target_arr[t]) ** 2)) / len(idx)
            q_all[t] = q
            if progress is not None:
                progress(1)
        name_idx = [names.index(n) for n in self.point_names if n in names]
        present = [n for n in self.point_names if n in names]
        human_pts = np.full((n_frames, len(self.point_names), 3), np.nan)
        human_pts[:, [self._index[n] for n in present]] = human[:, name_idx]
        return RetargetResult(
            q=q_all,
            joint_angles=kin.joint_angles(q_all),
            robot_points=robot_pts,
            human_points=human_pts,
            object_points=objects,
            point_names=self.point_names,
            target_error_rms_m=float(np.sqrt(sq_err / n_frames)),
        )


def _hull_distance(point: np.ndarray, points: np.ndarray) -> float:
    """Distance (m) from ``point`` to the convex hull of ``points`` (O, 3); <= 0 inside.

    The largest facet-plane distance: exact off a face, a slight underestimate off an edge or
    corner, which only starts a hand's blend a little early.
    """
    if len(points) >= 4:
        try:
            planes = ConvexHull(points).equations  # unit outward normals n, offsets b: n.x + b
            return float(np.max(planes[:, :3] @ point + planes[:, 3]))
        except QhullError:
            pass
    return float(np.min(np.linalg.norm(points - point, axis=1)))


def _frames(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) with y along ``lateral`` and z along ``up`` made orthogonal."""
    lateral = np.atleast_2d(lateral)
    y = lateral / np.linalg.norm(lateral, axis=-1, keepdims=True)
    up = np.atleast_2d(up)
    z = up - np.sum(up * y, axis=-1, keepdims=True) * y
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _flat_placement(target: np.ndarray) -> pin.SE3:
    """A flat (z up) placement at [x, y, z] with the given yaw."""
    c, s = np.cos(target[3]), np.sin(target[3])
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pin.SE3(rot, np.asarray(target[:3], dtype=float))
