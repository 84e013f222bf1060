"""The physical scenes of the paper's experiments (sec. III) in PyBullet.

* ``free``: the robot standing on the ground plane, nothing else (the clap task).
* ``box``: a table (static slab) and a light box on it (the box task). The box is carried
  "through contact or a grasp constraint that engages only while both palms touch it":
  :class:`GraspAssist` holds the box while BOTH palms are within ``grasp_engage_m`` of it, and
  lets go as soon as either is farther than ``grasp_release_m``. Two hold models:
  ``weld`` (a force-limited fixed constraint to the first palm) and ``sponge`` (a
  spring-damper from each palm to the box, the hand-box contacts off while it holds: the
  compliant pads of the paper's real experiment, see :meth:`Scene.reproduction_box`).
  (The paper's real HRP-4 squeezed a sponge-padded box between position-controlled palms; a
  rigid simulated box slips out of rigid palms, so the assist stands in for the sponge's
  compliance and friction.)
* ``sitting``: the clap on a seated robot with fixed legs (Fig. 4, bottom): hips and knees
  bent so the thighs rest on a seat (static block), the base (root link) welded to the world.

World frame as everywhere: metres, x forward, y left, z up, ground z = 0, the robot's soles
centred on the origin, facing +x. The box frame: origin at the box centre, x depth, y the axis
between the palms, z up; corner ``box_c{k}`` = centre + R (sx 0.10, sy 0.15, sz 0.10) with
sx = +1 if bit 0 of k is set else -1, sy from bit 1, sz from bit 2 (as
:mod:`learning.demos.generate` and ``MeshModel.object_trajectory``). These corners are the
demonstrated box's (the mesh's object points) whatever the size of the simulated box
(``Scene.box_size_m``), which shares their centre and frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import pybullet as p

from motionmesh import postures
from motionmesh.errors import MotionMeshError
from motionmesh.config import DEFAULT_BOX_SIZE_M
from motionmesh.geometry import matrix_quaternion
from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import RobotDescription

#: Box extent along its x (depth), y (between the palms), z, m: the box family's demonstrated box.
BOX_SIZE_M = DEFAULT_BOX_SIZE_M


def box_corner_offsets(size=BOX_SIZE_M) -> np.ndarray:
    """Corner offsets (8, 3) in the box frame of a box of ``size`` (x, y, z) m, ``box_c{k}``
    order: corner k at the signs of bits 0, 1, 2 of k along x, y, z."""
    offsets = np.array([[(1 if k & 1 else -1) * size[0] / 2, (1 if k & 2 else -1) * size[1] / 2,
                         (1 if k & 4 else -1) * size[2] / 2] for k in range(8)])
    offsets.flags.writeable = False
    return offsets


#: Box corner offsets in the box frame (8, 3), ``box_c{k}`` order (the family's box).
BOX_CORNER_OFFSETS = box_corner_offsets()
#: The simulated box of :meth:`Scene.reproduction_box` (x depth, y between the palms, z), m.
REPRODUCTION_BOX_SIZE_M = (0.16, 0.30, 0.20)
#: How much shallower than demonstrated the simulated box is, m (:meth:`Scene.reproduction_box`).
REPRODUCTION_DEPTH_SHRINK_M = 0.04
#: The gap between the right and the left table of :meth:`Scene.reproduction_box`, m.
REPRODUCTION_TABLE_GAP_M = 0.18
GRASP_MODES = ("weld", "sponge")


# -- box geometry ---------------------------------------------------------------------------
def box_corners(position, quaternion_xyzw, size=None) -> np.ndarray:
    """(8, 3) world corners, ``box_c{k}`` order, of a box with its centre at ``position`` (m);
    ``size`` (3,) m, default :data:`BOX_SIZE_M` (the demonstrated box)."""
    rot = np.array(p.getMatrixFromQuaternion(list(map(float, quaternion_xyzw)))).reshape(3, 3)
    offsets = BOX_CORNER_OFFSETS if size is None else box_corner_offsets(size)
    return np.asarray(position, dtype=float) + offsets @ rot.T


def box_pose_from_corners(corners, level: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) m and quaternion xyzw (4,) of the box best fitting ``corners`` (8, 3).

    A least-squares rigid fit (Kabsch) of :data:`BOX_CORNER_OFFSETS` to the corners, so
    marker noise and the prototype's averaging do not matter. ``level`` keeps only the yaw
    (the box stands flat on the table, as at the demonstration's start).
    """
    corners = np.asarray(corners, dtype=float)
    if corners.shape != (8, 3) or not np.all(np.isfinite(corners)):
        raise ValueError(f"corners must be a finite (8, 3) array, got shape {corners.shape}")
    centre = corners.mean(axis=0)
    h = BOX_CORNER_OFFSETS.T @ (corners - centre)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    if level:
        yaw = np.arctan2(rot[1, 0], rot[0, 0])
        rot = pin.rpy.rpyToMatrix(0.0, 0.0, yaw)
    quat = matrix_quaternion(rot)
    return centre, np.array(quat)


# -- scene description ------------------------------------------------------------------------
@dataclass(frozen=True)
class Scene:
    """What to put around the robot (see the module docstring for the three kinds).

    Build one with :meth:`free`, :meth:`box` / :meth:`box_from_corners`, or :meth:`sitting`.

    Attributes:
        kind: ``"free"``, ``"box"`` or ``"sitting"``.
        box_position: box centre (3,) in the world, m, offset already applied (box scene).
        box_quaternion_xyzw: box orientation (box scene).
        box_size_m: extent (x, y, z) of the simulated box, m; None = the demonstrated box
            (:data:`BOX_SIZE_M`). It is centred on ``box_position`` whatever its size, so the
            object points (the demonstrated box's corners, :meth:`SceneInstance.object_corner_positions`)
            stay where the model expects them.
        box_mass_kg, box_friction: the box's mass and lateral friction coefficient.
        table_depth_m, table_width_m, table_thickness_m: table slab extent along x, y, z.
            Its near edge is ``table_clearance_m`` in front of (towards the robot from) the
            simulated box's near face (negative: behind it, the box overhangs the edge; its
            centre of mass must stay 2 cm or more over the table), it is centred on y = 0 (the
            box is carried from one side to the other) and widened if the box lies farther
            out; its top is at the box's bottom. A static body needs no legs, and legs would
            only be in the way of the knees.
        table_gap_m: > 0 splits the table into two slabs (a right and a left table) with a
            gap this wide centred on y = 0; the box must stand 2 cm or more over its slab.
        grasp_assist: add the :class:`GraspAssist` (box scene).
        grasp_engage_m, grasp_release_m: palm-box distances for engaging and releasing, m.
        grasp_max_force_n: the hold's force limit, N (a heavy tug breaks the weld; the sponge
            slips beyond it).
        grasp_mode: ``"weld"`` or ``"sponge"`` (see :class:`GraspAssist`).
        grasp_stiffness_n_m, grasp_damping_n_s_m: the sponge's spring per palm, N/m, N s/m.
        grasp_rot_stiffness_nm_rad, grasp_rot_damping_nms_rad: its torsion spring per palm.
        grasp_max_torque_nm: the sponge's largest torque per palm, N m.
        grasp_friction: the sponge pads' friction coefficient (their grip is at most this
            times their squeeze; about 1 for a sponge on rubber).
        furniture: the task's own static boxes, ((centre (3,), half extents (3,)), ...) in the
            world, m (a scenario file's ``[[furniture]]``: tables, shelves) instead of the table
            derived from the box; the box must stand on one of them.
        demo_box_size_m: the demonstrated box (x, y, z), m, whose corners are the model's object
            points (the task's ``[object] size``; :data:`BOX_SIZE_M` by default).
        seat: the seat (sitting scene), (centre (3,), half extents (3,)) in the world, m (a
            scenario file's ``[seat]``); None: fitted under the thighs of the seated robot.
    """

    kind: str = "free"
    box_position: tuple[float, float, float] | None = None
    box_quaternion_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    box_mass_kg: float = 0.5
    box_friction: float = 1.0
    table_depth_m: float = 0.50
    table_width_m: float = 1.20
    table_thickness_m: float = 0.04
    table_clearance_m: float = 0.05
    table_gap_m: float = 0.0
    box_size_m: tuple[float, float, float] | None = None
    grasp_assist: bool = True
    grasp_engage_m: float = 0.01
    grasp_release_m: float = 0.02
    grasp_max_force_n: float = 200.0
    grasp_mode: str = "weld"
    grasp_stiffness_n_m: float = 600.0
    grasp_damping_n_s_m: float = 15.0
    grasp_rot_stiffness_nm_rad: float = 5.0
    grasp_rot_damping_nms_rad: float = 0.1
    grasp_max_torque_nm: float = 1.0
    grasp_friction: float = 1.0
    furniture: tuple = ()
    demo_box_size_m: tuple[float, float, float] = BOX_SIZE_M
    seat: tuple | None = None

    def __post_init__(self):
        if self.kind not in ("free", "box", "sitting"):
            raise ValueError(f"unknown scene kind {self.kind!r} (free, box, sitting)")
        if self.kind == "box" and self.box_position is None:
            raise ValueError("a box scene needs box_position")
        if not 0 < self.grasp_engage_m < self.grasp_release_m:
            raise ValueError("need 0 < grasp_engage_m < grasp_release_m")
        if self.grasp_mode not in GRASP_MODES:
            raise ValueError(f"unknown grasp mode {self.grasp_mode!r} {GRASP_MODES}")
        if self.box_size_m is not None and (len(self.box_size_m) != 3 or min(self.box_size_m) <= 0):
            raise ValueError("box_size_m must be three positive extents (m)")
        if self.kind == "box" and not self.furniture:
            centre, half = self.table_geometry()
            if self.box_position[0] - (centre[0] - half[0]) < 0.02:
                raise ValueError("the box's centre must be at least 2 cm behind the table's near edge")
            if not 0 <= self.table_gap_m < 2 * half[1] - 0.1:
                raise ValueError("table_gap_m must be >= 0 and leave both slabs 5 cm or wider")
            if self.table_gap_m > 0 and abs(self.box_position[1]) - self.table_gap_m / 2 < 0.02:
                raise ValueError("the box's centre must stand at least 2 cm over a slab, not over the gap")

    # -- constructors ------------------------------------------------------------------------
    @classmethod
    def free(cls) -> "Scene":
        """The robot alone on the ground (clap)."""
        return cls(kind="free")

    @classmethod
    def sitting(cls, seat=None) -> "Scene":
        """The seated robot (clap, sitting): see :func:`sitting_configuration`; ``seat`` (centre
        (3,), half extents (3,)), m, or None to fit it under the thighs."""
        if seat is not None:
            seat = tuple(tuple(float(v) for v in part) for part in seat)
        return cls(kind="sitting", seat=seat)

    @classmethod
    def box(cls, position, quaternion_xyzw=(0.0, 0.0, 0.0, 1.0), object_offset=(0.0, 0.0, 0.0), **kw) -> "Scene":
        """Box centred at ``position + object_offset`` (m), on a table whose top is at its bottom."""
        pos = np.asarray(position, dtype=float) + np.asarray(object_offset, dtype=float)
        quat = np.asarray(quaternion_xyzw, dtype=float)
        quat = quat / np.linalg.norm(quat)
        return cls(kind="box", box_position=tuple(pos.tolist()), box_quaternion_xyzw=tuple(quat.tolist()), **kw)

    @classmethod
    def reproduction_box(cls, corners, object_offset=(0.0, 0.0, 0.0), end_corners=None, **kw) -> "Scene":
        """The box scene for reproducing a learned box task on the robot (paper sec. III).

        The box is placed as :meth:`box_from_corners`; ``kw`` overrides the choices below.
        The learned motion is the human's: its link-object distances are measured on the
        human, its link-link distances on the retargeted robot, whose hands the retargeting
        puts where the human's were while they are on the box
        (:class:`learning.retarget.RetargetSettings`), so both agree on a box of the
        demonstrated width. The paper's real robot used "a smaller box ... and compliant
        elements (sponges) ... attached to each side of the box". So, by default:

        * ``box_size_m`` = :data:`REPRODUCTION_BOX_SIZE_M`: the demonstrated 0.30 m between
          the palms and 0.20 m high, but 0.16 m deep instead of 0.20: the robot's palms sit
          ~2 cm ahead of the human's, and with the full depth the box moved 10 cm farther
          away was pushed off by the fingers and never grasped (hand-object error 16.8 cm,
          against 5.8 cm at 0.16 m). As demonstrated, 10 cm along the table, 5 cm closer and
          8 cm the other way it was carried at either depth, the last with 8 joint-limit
          samples at 0.20 m and none at 0.16 m.
        * ``grasp_mode="sponge"`` (30 N, 2 N m per palm): each palm holds the box through the
          pad's spring once both touch it; a rigid weld would fight the arms' position servos
          wherever the commanded palms are a little closer than the box is wide.
        * ``table_clearance_m`` = 0 and ``table_gap_m`` = :data:`REPRODUCTION_TABLE_GAP_M`:
          the box's near face is flush with the table's near edge, and a right and a left
          table stand 0.18 m apart. HRP-4's hands hang at ~0.65 m, below the demonstrated
          0.75 m table top: reaching for the box they rise in front of the table's near edge,
          and letting go they sink below the table top in front of it and between the two
          places (the mesh has no table points; the controller keeps the hands off the slabs,
          :class:`controller.tasks.environment_collision_task.EnvironmentCollisionTask`). With
          the box overhanging the edge by 3 cm instead, the box moved 10 cm along the table
          was put down on the edge and tipped off it (it ended 2.7 cm low). The gap narrows
          (to none) where the box, at its start or at ``end_corners`` (the task's last box
          corners, e.g. ``model.object_trajectory[-1]``; both moved by ``object_offset``),
          would stand less than 8 cm beside it: the box is put down a few centimetres short
          of its planned place.
        """
        if "table_gap_m" not in kw:
            ys = [box_pose_from_corners(c, level=True)[0][1] + object_offset[1]
                  for c in ([corners] if end_corners is None else [corners, end_corners])]
            opposite = len(ys) == 1 or ys[0] * ys[1] < 0
            gap = min(REPRODUCTION_TABLE_GAP_M, 2 * (min(map(abs, ys)) - 0.08))
            kw["table_gap_m"] = max(0.0, gap) if opposite else 0.0
        demo = tuple(kw.get("demo_box_size_m", BOX_SIZE_M))
        shallower = REPRODUCTION_BOX_SIZE_M if demo == tuple(BOX_SIZE_M) else (
            demo[0] - REPRODUCTION_DEPTH_SHRINK_M, demo[1], demo[2])
        defaults = dict(box_size_m=shallower, grasp_mode="sponge", grasp_max_force_n=30.0,
                        grasp_max_torque_nm=2.0, table_clearance_m=0.0)
        return cls.box_from_corners(corners, object_offset, **{**defaults, **kw})

    @classmethod
    def box_from_corners(cls, corners, object_offset=(0.0, 0.0, 0.0), **kw) -> "Scene":
        """Box placed from its 8 corners (8, 3), e.g. ``model.object_trajectory[0]``, plus an
        offset (dx, dy, dz) m for environment adaption (Fig. 5); levelled (yaw only)."""
        pos, quat = box_pose_from_corners(corners, level=True)
        return cls.box(pos, quat, object_offset, **kw)

    # -- derived geometry --------------------------------------------------------------------
    def table_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre (3,), half extents (3,)) of the table slab, m (box scene)."""
        corners = box_corners(self.box_position, self.box_quaternion_xyzw, self.physical_box_size)
        top = corners[:, 2].min()
        near = corners[:, 0].min() - self.table_clearance_m
        depth = max(self.table_depth_m, corners[:, 0].max() - near + self.table_clearance_m)
        width = max(self.table_width_m, 2 * (np.abs(corners[:, 1]).max() + 0.15))
        half = np.array([depth / 2, width / 2, self.table_thickness_m / 2])
        return np.array([near + half[0], 0.0, top - half[2]]), half

    def table_slabs(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(centre (3,), half extents (3,)), ...] of the table's slabs, m: the task's
        ``furniture``, else the whole :meth:`table_geometry`, or its right and left parts beside
        the ``table_gap_m`` gap."""
        if self.furniture:
            return [(np.asarray(c, dtype=float), np.asarray(h, dtype=float)) for c, h in self.furniture]
        centre, half = self.table_geometry()
        if self.table_gap_m <= 0:
            return [(centre, half)]
        side = (half[1] - self.table_gap_m / 2) / 2  # half width of each slab
        return [(centre + [0.0, sign * (self.table_gap_m / 2 + side), 0.0], np.array([half[0], side, half[2]]))
                for sign in (-1.0, 1.0)]

    def static_obstacles(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """[(centre (3,), half extents (3,), rotation (3, 3)), ...] of the static boxes a
        controller should keep the robot's hands off, world frame, m: the table slabs (none in the
        other scenes; the seat is left out, the robot sits on it on purpose)."""
        if self.kind != "box":
            return []
        return [(np.array(centre, dtype=float), np.array(half, dtype=float), np.eye(3))
                for centre, half in self.table_slabs()]

    @property
    def corner_offsets(self) -> np.ndarray:
        """(8, 3) the demonstrated box's corners in its frame, ``box_c{k}`` order, m."""
        return box_corner_offsets(self.demo_box_size_m)

    @property
    def physical_box_size(self) -> tuple[float, float, float]:
        """Extent (x, y, z) of the simulated box, m."""
        return tuple(self.demo_box_size_m if self.box_size_m is None else self.box_size_m)

    def describe_seat(self) -> str:
        """The seat in words, for a service's start lines (sitting scene)."""
        if self.seat is None:
            return "fitted under the thighs"
        centre, half = (np.asarray(v) for v in self.seat)
        return (f"the task's, centre [{', '.join(f'{v:.3f}' for v in centre)}] m, "
                f"size [{', '.join(f'{v:.3f}' for v in 2 * half)}] m")

    def initial_configuration(self, robot: RobotDescription):
        """(joint angles (n,) rad, base position (3,) m, base quaternion xyzw (4,)) the robot
        starts in, or None for half-sitting standing at the origin."""
        if self.kind == "sitting":
            return sitting_configuration(robot)
        return None

    def check(self, robot: RobotDescription, clearance_m: float = 0.01) -> None:
        """Refuse, with one line, a scene that cannot start safely, before anything moves: the
        box or its table inside the robot standing in its start posture, or the box below the
        floor. The robot's capsules (``robot.cylinders``) at the start posture are tested against
        the box and the table slabs grown by ``clearance_m``. A task's seat is built once in a
        PyBullet client of its own, with the robot seated on it, and refused if it reaches into
        the robot (:meth:`SceneInstance._check_seat`: the robot's own collision shapes)."""
        if self.kind == "sitting" and self.seat is not None:
            from robot_bridge.pybullet_backend import PyBulletBackend

            with PyBulletBackend(robot, self):
                pass
        if self.kind != "box":
            return
        from motionmesh.robots.registry import half_sitting_configuration

        kin = RobotKinematics(robot, ())
        q = half_sitting_configuration(robot, kin.model)
        kin.update(q, jacobians=False)
        rot = np.array(p.getMatrixFromQuaternion(list(map(float, self.box_quaternion_xyzw)))).reshape(3, 3)
        corners = box_corners(self.box_position, self.box_quaternion_xyzw, self.physical_box_size)
        if corners[:, 2].min() < 0.0:
            raise SceneError(f"the box's bottom is {-corners[:, 2].min() * 100:.0f} cm below the floor: "
                             f"move it up (--object-offset)")
        if self.furniture and not any(abs(corners[:, 2].min() - (c[2] + h[2])) < 0.02
                                      and np.all(np.abs(np.asarray(self.box_position)[:2] - c[:2]) <= h[:2])
                                      for c, h in self.table_slabs()):
            raise SceneError("the box stands on none of the task's furniture (its bottom within 2 cm of a top, its "
                             "centre over it): move the furniture or the box's start place")
        boxes = [("the box", np.asarray(self.box_position), np.array(self.physical_box_size) / 2, rot)]
        boxes += [("the table", centre, half, np.eye(3)) for centre, half in self.table_slabs()]
        for name, centre, half, rotation in boxes:
            for cylinder in robot.cylinders:
                placement = kin.frame_placement(kin.model.getFrameId(cylinder.link))
                ends = [placement.act(np.asarray(end, dtype=float)) for end in (cylinder.p0, cylinder.p1)]
                depth = _segment_box_penetration(ends[0], ends[1], cylinder.radius + clearance_m, centre, half, rotation)
                if depth > 0:
                    body = getattr(cylinder, "body", "") or cylinder.link
                    raise SceneError(f"{name} starts inside the robot ({body}, {depth * 100:.0f} cm deep): "
                                     f"move the box away from the robot (--object-offset)")

    def spawn(self, client_id: int, robot: RobotDescription, robot_body: int) -> "SceneInstance":
        """Create the scene's bodies in a PyBullet client (the robot is already loaded)."""
        return SceneInstance(self, client_id, robot, robot_body)


class SceneError(MotionMeshError):
    """A scene that cannot start safely."""


def _segment_box_penetration(a, b, radius, centre, half, rotation, samples: int = 17) -> float:
    """How deep a capsule (segment a-b, radius) reaches into an oriented box, m (<= 0: apart),
    over ``samples`` points along the segment (capsules here are a few cm long)."""
    deepest = -np.inf
    for t in np.linspace(0.0, 1.0, samples):
        local = rotation.T @ (a + t * (b - a) - centre)
        outside = np.abs(local) - half
        gap = np.linalg.norm(np.maximum(outside, 0.0)) + min(outside.max(), 0.0)  # signed distance
        deepest = max(deepest, radius - gap)
    return float(deepest)


# -- sitting ------------------------------------------------------------------------------------
#: How deep a task's seat may reach into the seated robot's collision shapes, m (the fitted seat
#: stands 2 mm clear of them; 1 cm is a soft cushion, more would shove the welded robot).
SEAT_MAX_DEPTH_M = 0.01


def sitting_configuration(robot: RobotDescription):
    """The seated posture shared with the controller (:func:`motionmesh.postures.sitting_configuration`).

    Returns:
        (joint angles (n,) rad, base position (3,) m, base quaternion xyzw (4,)).
    """
    kin = RobotKinematics(robot, ())
    q = postures.sitting_configuration(kin)
    return kin.joint_angles(q), q[:3].copy(), q[3:7].copy()


# -- grasp assist --------------------------------------------------------------------------------
class GraspAssist:
    """Holds the box while both palms touch it; lets go when either leaves.

    Each :meth:`update` (call it once per simulation step, after it) measures, for each hand,
    the smallest distance between the box and the hand's links (``getClosestPoints``; negative
    means penetration). When both are <= ``engage_m`` it takes hold from the palms' and the
    box's current relative pose (a weld exactly so; the sponge then draws the box, through its
    springs, to midway between the palms); when either exceeds ``release_m`` (hysteresis
    against chatter), or when both palms are ``release_m`` out of the box (sponge), it lets go. How it holds (``mode``):

    * ``"weld"``: a ``JOINT_FIXED`` constraint between the first link of hand 0 and the box,
      force-limited to ``max_force_n``. PyBullet constraint frames are relative to the links'
      centre-of-mass frames, which is how the relative pose is expressed.
    * ``"sponge"``: the compliant pads of the paper's real box, squeezed between the palms.
      At the grasp each palm (the first link of each hand) marks a pad point on the box (its
      centre of mass then, both moved along the line between them until the box's centre is
      midway: the two squeezed pads push back equally), the pad's inward normal (along that
      line, towards the other pad) and the box's orientation relative to the palm. Per palm,
      the pad pushes along the normal as a squeezed sponge does, ``stiffness * depth + damping *
      normal velocity`` with ``depth`` how deep the palm is in the box (its collisions with the
      box are off), at most ``max_force_n``, and never pulls (a palm out of the box pushes
      nothing); across the normal a spring-damper between the palm and its pad point grips, at
      most ``friction`` times that push, and beyond it the pad slides (its point follows the
      palm). A torsion spring turns the box towards its grasp orientation relative to the
      palm, at most ``max_torque_nm`` at the full squeeze and less in proportion. So the box
      is held, lifted and dragged only while the palms squeeze it, and a grip that opens
      lets it go wherever the palms move next (a glued pad, which pulled in every direction,
      dragged a box put down 10 cm along the table off its edge while the hands opened and
      retreated). :meth:`before_step` applies each to the box and
      the opposite force and torque, at the same point, to the palm, so the robot carries
      the box's weight and feels its inertia. Springs at the pad points, not at the box's
      centre, let a palm turn (a wrist rolling) without swinging the box around. While it
      holds, the box does not collide with the hands' links (the palms sink into the pads);
      each link collides again as soon as it is clear of the box after the release.

    Args:
        client_id: PyBullet client.
        box_body: the box's body id (a single-link body).
        hands: two hands, each a list of (body id, link index) pairs (link -1 = base); the
            robot's palm link and its fingers, or a stand-in body in tests.
        engage_m, release_m: distance thresholds, m.
        max_force_n: the weld's force limit / the sponge's largest force per palm, N.
        mode: ``"weld"`` or ``"sponge"``.
        stiffness_n_m, damping_n_s_m: the sponge's spring per palm, N/m and N s/m.
        rot_stiffness_nm_rad, rot_damping_nms_rad: its torsion spring per palm, N m/rad, N m s/rad.
        max_torque_nm: the sponge's largest torque per palm, N m.
        friction: the pads' friction coefficient: the sponge's grip across a pad's normal is
            at most this times its squeeze (sponge on a palm's rubber grips at about 1).
    """

    def __init__(self, client_id: int, box_body: int, hands, engage_m=0.01, release_m=0.02, max_force_n=200.0,
                 mode: str = "weld", stiffness_n_m: float = 600.0, damping_n_s_m: float = 15.0,
                 rot_stiffness_nm_rad: float = 5.0, rot_damping_nms_rad: float = 0.1, max_torque_nm: float = 1.0,
                 friction: float = 1.0):
        if len(hands) != 2 or not all(hands):
            raise ValueError("GraspAssist needs two non-empty hands")
        if mode not in GRASP_MODES:
            raise ValueError(f"unknown grasp mode {mode!r} {GRASP_MODES}")
        self.client_id = client_id
        self.box_body = box_body
        self.hands = [list(h) for h in hands]
        self.engage_m = float(engage_m)
        self.release_m = float(release_m)
        self.max_force_n = float(max_force_n)
        self.mode = mode
        self.stiffness = float(stiffness_n_m)
        self.damping = float(damping_n_s_m)
        self.rot_stiffness = float(rot_stiffness_nm_rad)
        self.rot_damping = float(rot_damping_nms_rad)
        self.max_torque_nm = float(max_torque_nm)
        self.friction = float(friction)
        if not self.friction >= 0:
            raise ValueError("the pads' friction must be >= 0")
        if not (self.stiffness > 0 and self.max_force_n > 0):
            raise ValueError("the grasp's stiffness and force limit must be > 0")
        self.constraint_id: int | None = None
        self.distances = (np.inf, np.inf)
        self.engagements = 0
        self._holding = False
        # sponge: per palm [pad point (3,) in the box frame, box rotation in the palm frame,
        # inward normal (3,) in the box frame]; the pad point moves when the pad slides
        self._rest: list = []
        self._no_collision: set = set()  # (body, link) pairs not colliding with the box
        self.forces: list = []  # sponge: force (3,) N on the box from each palm, last step
        self.squeeze_n = (0.0, 0.0)  # sponge: each pad's normal force, N, last step
        self.pads_open = False  # sponge: both palms out of the box by release_m, last step

    @property
    def engaged(self) -> bool:
        return self._holding

    def hand_distance(self, hand: int) -> float:
        """Smallest box-hand distance, m (inf if farther than ``release_m`` + 5 cm)."""
        reach = self.release_m + 0.05
        best = np.inf
        for body, link in self.hands[hand]:
            pts = p.getClosestPoints(self.box_body, body, reach, -1, link, physicsClientId=self.client_id)
            if pts:
                best = min(best, min(c[8] for c in pts))
        return best

    def update(self) -> bool:
        """Engage or release according to the current distances; returns :attr:`engaged`."""
        self.distances = (self.hand_distance(0), self.hand_distance(1))
        if not self._holding:
            if max(self.distances) <= self.engage_m:
                self._engage()
        elif max(self.distances) > self.release_m or self.pads_open:
            self.release()
        if not self._holding and self._no_collision:
            self._restore_collisions()
        return self.engaged

    def before_step(self) -> None:
        """Apply the sponge's forces for the coming step (no-op unless holding in ``sponge`` mode)."""
        if not self._holding or self.mode != "sponge":
            return
        cid = self.client_id
        box_pos, box_orn = p.getBasePositionAndOrientation(self.box_body, physicsClientId=cid)
        box_pos = np.array(box_pos)
        box_rot = np.array(p.getMatrixFromQuaternion(box_orn)).reshape(3, 3)
        box_v, box_w = (np.array(v) for v in p.getBaseVelocity(self.box_body, physicsClientId=cid))
        self.forces, squeeze, opened = [], [], []
        for rest, (body, link) in zip(self._rest, (h[0] for h in self.hands)):
            pad, rel_rot, normal_box = rest
            palm_pos, palm_orn, palm_v, palm_w = self._com_state(body, link)
            pad_pos = box_pos + box_rot @ pad  # the pad point the palm pressed at the grasp
            pad_v = box_v + np.cross(box_w, pad_pos - box_pos)
            normal = box_rot @ normal_box
            stretch, rel_v = palm_pos - pad_pos, palm_v - pad_v
            pressed = float(stretch @ normal)
            depth = self._palm_depth(body, link)
            opened.append(depth < -self.release_m)  # past the release distance: hysteresis against re-engaging
            push = 0.0 if depth <= 0 else \
                float(np.clip(self.stiffness * depth + self.damping * (rel_v @ normal), 0.0, self.max_force_n))
            across = stretch - pressed * normal
            grip = self.stiffness * across + self.damping * (rel_v - (rel_v @ normal) * normal)
            limit = self.friction * push
            if np.linalg.norm(grip) > limit:  # the pad slides: its point follows the palm across
                grip *= limit / np.linalg.norm(grip)
                rest[0] = box_rot.T @ (palm_pos - pressed * normal - grip / self.stiffness - box_pos)
            force = push * normal + grip
            palm_rot = np.array(p.getMatrixFromQuaternion(palm_orn)).reshape(3, 3)
            torque = (self.rot_stiffness * pin.log3(palm_rot @ rel_rot @ box_rot.T)
                      + self.rot_damping * (palm_w - box_w))
            torque_limit = self.max_torque_nm * push / self.max_force_n
            if np.linalg.norm(torque) > torque_limit:
                torque *= torque_limit / max(np.linalg.norm(torque), 1e-12)
            self.forces.append(force)
            squeeze.append(push)
            for target, lnk, sign in ((self.box_body, -1, 1.0), (body, link, -1.0)):
                p.applyExternalForce(target, lnk, (sign * force).tolist(), pad_pos.tolist(), p.WORLD_FRAME,
                                     physicsClientId=cid)
                p.applyExternalTorque(target, lnk, (sign * torque).tolist(), p.WORLD_FRAME, physicsClientId=cid)
        self.squeeze_n = tuple(squeeze)
        self.pads_open = all(opened)

    def _palm_depth(self, body: int, link: int) -> float:
        """How deep the palm is in the box, m (its collisions with the box are off while it holds):
        the pad's squeeze; negative: that far from it (-inf beyond ``release_m``)."""
        pts = p.getClosestPoints(self.box_body, body, self.release_m, -1, link, physicsClientId=self.client_id)
        return -min(c[8] for c in pts) if pts else -np.inf

    def _com_pose(self, body: int, link: int):
        cid = self.client_id
        if link < 0:
            return p.getBasePositionAndOrientation(body, physicsClientId=cid)
        state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=cid)
        return state[0], state[1]

    def _com_state(self, body: int, link: int):
        """Centre-of-mass position, orientation, linear and angular velocity of a link (world)."""
        cid = self.client_id
        if link < 0:
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            v, w = p.getBaseVelocity(body, physicsClientId=cid)
        else:
            state = p.getLinkState(body, link, computeLinkVelocity=True, computeForwardKinematics=True,
                                   physicsClientId=cid)
            pos, orn, v, w = state[0], state[1], state[6], state[7]
        return np.array(pos), orn, np.array(v), np.array(w)

    def _engage(self) -> None:
        cid = self.client_id
        box_pos, box_orn = self._com_pose(self.box_body, -1)
        if self.mode == "weld":
            body, link = self.hands[0][0]
            hand_pos, hand_orn = self._com_pose(body, link)
            inv_pos, inv_orn = p.invertTransform(hand_pos, hand_orn)
            rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, box_pos, box_orn)
            self.constraint_id = p.createConstraint(
                body, link, self.box_body, -1, p.JOINT_FIXED, [0, 0, 0],
                parentFramePosition=rel_pos, childFramePosition=[0, 0, 0],
                parentFrameOrientation=rel_orn, childFrameOrientation=[0, 0, 0, 1],
                physicsClientId=cid,
            )
            p.changeConstraint(self.constraint_id, maxForce=self.max_force_n, physicsClientId=cid)
        else:
            self._rest = []
            box_rot = np.array(p.getMatrixFromQuaternion(box_orn)).reshape(3, 3)
            for hand in self.hands:
                body, link = hand[0]
                palm_pos, palm_orn = self._com_pose(body, link)
                palm_rot = np.array(p.getMatrixFromQuaternion(palm_orn)).reshape(3, 3)
                # the pad point (the palm's centre of mass) in the box frame, and the box's
                # orientation relative to the palm
                self._rest.append([box_rot.T @ (np.array(palm_pos) - np.array(box_pos)), palm_rot.T @ box_rot, None])
                for body, link in hand:
                    p.setCollisionFilterPair(self.box_body, body, -1, link, 0, physicsClientId=cid)
                    self._no_collision.add((body, link))
            # Two squeezed pads push back equally: the box settles midway between the palms along
            # the line joining them, however deep the first palm had pushed in. Rest points at
            # the palms' own penetrations would hold a one-sided grip, which the far palm loses
            # after opening by only a couple of centimetres (a box dropped from 8 cm).
            (pad_a, rot_a, _), (pad_b, rot_b, _) = self._rest
            axis = pad_b - pad_a
            axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-6 else np.array([0.0, 1.0, 0.0])
            shift = axis * (axis @ (pad_a + pad_b) / 2)
            self._rest = [[pad_a - shift, rot_a, axis], [pad_b - shift, rot_b, -axis]]
        self._holding = True
        self.engagements += 1

    def _restore_collisions(self) -> None:
        """Let each hand link collide with the box again once it is clear of it (1 mm)."""
        for body, link in list(self._no_collision):
            if not p.getClosestPoints(self.box_body, body, 0.001, -1, link, physicsClientId=self.client_id):
                p.setCollisionFilterPair(self.box_body, body, -1, link, 1, physicsClientId=self.client_id)
                self._no_collision.discard((body, link))

    def release(self) -> None:
        """Let go (no-op if not holding)."""
        if self.constraint_id is not None:
            p.removeConstraint(self.constraint_id, physicsClientId=self.client_id)
            self.constraint_id = None
        self._rest = []
        self._holding = False
        self.pads_open = False
        self.squeeze_n = (0.0, 0.0)


# -- the live scene -------------------------------------------------------------------------------
def _link_indices(client_id: int, body: int) -> dict[str, int]:
    return {p.getJointInfo(body, j, physicsClientId=client_id)[12].decode(): j
            for j in range(p.getNumJoints(body, physicsClientId=client_id))}


def hand_links(client_id: int, robot: RobotDescription, body: int) -> tuple[list[int], list[int]]:
    """PyBullet link indices of the (left, right) hands: the link of the ``l_hand`` /
    ``r_hand`` point (the palm) first, then every link below it (fingers)."""
    links = _link_indices(client_id, body)
    parents = {j: p.getJointInfo(body, j, physicsClientId=client_id)[16] for j in links.values()}
    out = []
    for point in ("l_hand", "r_hand"):
        palm = links[robot.points[point][0]]
        group = [palm]
        for j in sorted(parents):
            a = parents[j]
            while a >= 0 and a != palm:
                a = parents[a]
            if a == palm:
                group.append(j)
        out.append(group)
    return out[0], out[1]


@dataclass(eq=False)
class SceneInstance:
    """A :class:`Scene`'s bodies in one PyBullet client (created by :meth:`Scene.spawn`).

    Attributes:
        box_body, table_body, seat_body: body ids or None (``table_body``: the slab the box
            starts on).
        table_bodies: all table slabs (one, or two beside a gap).
        base_constraint: the constraint welding the robot's root to the world (sitting) or None.
        grasp: the :class:`GraspAssist` or None.
    """

    scene: Scene
    client_id: int
    robot: RobotDescription
    robot_body: int
    box_body: int | None = None
    table_body: int | None = None
    table_bodies: list = field(default_factory=list)
    seat_body: int | None = None
    base_constraint: int | None = None
    grasp: GraspAssist | None = None
    _bodies: list = field(default_factory=list)
    #: (rotation, shift) planned -> real box, from the grasp (without a grasp assist: the first touch)
    _anchor: tuple | None = None

    def __post_init__(self):
        if self.scene.kind == "box":
            self._make_box_scene()
        elif self.scene.kind == "sitting":
            self._make_seat()

    def _static_box(self, centre, half, rgba) -> int:
        cid = dict(physicsClientId=self.client_id)
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(map(float, half)), **cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(map(float, half)), rgbaColor=rgba, **cid)
        body = p.createMultiBody(0.0, col, vis, basePosition=list(map(float, centre)), **cid)
        self._bodies.append(body)
        return body

    def _make_box_scene(self) -> None:
        s, cid = self.scene, dict(physicsClientId=self.client_id)
        for centre, half in s.table_slabs():
            slab = self._static_box(centre, half, [0.55, 0.4, 0.25, 1])
            p.changeDynamics(slab, -1, lateralFriction=s.box_friction, **cid)
            self.table_bodies.append(slab)
            if abs(s.box_position[1] - centre[1]) <= half[1]:
                self.table_body = slab
        half_box = np.array(s.physical_box_size) / 2
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_box.tolist(), **cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_box.tolist(), rgbaColor=[0.9, 0.7, 0.2, 1], **cid)
        self.box_body = p.createMultiBody(s.box_mass_kg, col, vis, basePosition=list(s.box_position),
                                          baseOrientation=list(s.box_quaternion_xyzw), **cid)
        self._bodies.append(self.box_body)
        p.changeDynamics(self.box_body, -1, lateralFriction=s.box_friction, spinningFriction=0.001, **cid)
        if s.grasp_assist:
            left, right = hand_links(self.client_id, self.robot, self.robot_body)
            self.grasp = GraspAssist(
                self.client_id, self.box_body,
                [[(self.robot_body, j) for j in left], [(self.robot_body, j) for j in right]],
                s.grasp_engage_m, s.grasp_release_m, s.grasp_max_force_n, s.grasp_mode,
                s.grasp_stiffness_n_m, s.grasp_damping_n_s_m, s.grasp_rot_stiffness_nm_rad, s.grasp_rot_damping_nms_rad,
                s.grasp_max_torque_nm, s.grasp_friction,
            )

    def _make_seat(self) -> None:
        cid = dict(physicsClientId=self.client_id)
        if self.scene.seat is not None:
            self.seat_body = self._static_box(*self.scene.seat, [0.3, 0.3, 0.35, 1])
            self._check_seat()
        else:
            self.seat_body = self._fitted_seat()
        com_pos, com_orn = p.getBasePositionAndOrientation(self.robot_body, **cid)
        self.base_constraint = p.createConstraint(
            self.robot_body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], com_pos,
            childFrameOrientation=com_orn, **cid)
        p.changeConstraint(self.base_constraint, maxForce=1e5, **cid)

    def _check_seat(self) -> None:
        """Refuse, in one line, a task's seat that reaches more than :data:`SEAT_MAX_DEPTH_M` into
        any link of the robot seated on it (its collision shapes, as PyBullet would push them
        apart: a seat in the shanks or above the thighs would shove the welded robot)."""
        cid = dict(physicsClientId=self.client_id)
        contacts = p.getClosestPoints(self.robot_body, self.seat_body, 0.0, **cid)
        if not contacts:
            return
        deepest = min(contacts, key=lambda c: c[8])
        if -deepest[8] > SEAT_MAX_DEPTH_M:
            link = p.getJointInfo(self.robot_body, deepest[3], **cid)[12].decode() if deepest[3] >= 0 else \
                p.getBodyInfo(self.robot_body, **cid)[0].decode()
            raise SceneError(f"the task's seat reaches {-deepest[8] * 100:.1f} cm into the seated robot's {link}: "
                             f"move or shrink [seat] (its top under the waist and thighs, clear of the shanks and feet)")

    def _fitted_seat(self) -> int:
        """A seat under the seated robot's waist and thighs, its top 2 mm below them, its front
        8 cm short of the knees and 1 cm clear of the shanks and feet."""
        cid = dict(physicsClientId=self.client_id)
        links = _link_indices(self.client_id, self.robot_body)
        parents = {j: p.getJointInfo(self.robot_body, j, **cid)[16] for j in links.values()}
        thighs = [parents[links[self.robot.points[k][0]]] for k in ("l_knee", "r_knee")]
        knees = [p.getLinkState(self.robot_body, links[self.robot.points[k][0]], computeForwardKinematics=True,
                                **cid)[4] for k in ("l_knee", "r_knee")]
        boxes = [p.getAABB(self.robot_body, j, **cid) for j in (-1, *thighs)]
        lo = np.min([b[0] for b in boxes], axis=0)
        hi = np.max([b[1] for b in boxes], axis=0)
        # Below the thighs: shanks and feet (the heels reach back under the seat's front).
        below = [j for j in parents if self._descends(parents, j, thighs)]
        lower_legs_x = min(p.getAABB(self.robot_body, j, **cid)[0][0] for j in below)
        top = lo[2] - 0.002
        x0, x1 = lo[0], min(min(k[0] for k in knees) - 0.08, lower_legs_x - 0.01)
        half = np.array([(x1 - x0) / 2, (hi[1] - lo[1]) / 2 + 0.02, top / 2])
        return self._static_box([(x0 + x1) / 2, (lo[1] + hi[1]) / 2, top / 2], half, [0.3, 0.3, 0.35, 1])

    @staticmethod
    def _descends(parents: dict, link: int, ancestors) -> bool:
        a = parents[link]
        while a >= 0:
            if a in ancestors:
                return True
            a = parents[a]
        return False

    # -- per step ---------------------------------------------------------------------------
    def before_step(self) -> None:
        """Call before every ``stepSimulation``: the grasp assist's forces for the step."""
        if self.grasp is not None:
            self.grasp.before_step()

    def after_step(self) -> None:
        """Call after every ``stepSimulation``: updates the grasp assist."""
        if self.grasp is not None:
            self.grasp.update()

    # -- state ------------------------------------------------------------------------------
    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """name -> (position (3,) m, quaternion xyzw (4,)) of the movable objects (``"box"``)."""
        if self.box_body is None:
            return {}
        pos, orn = p.getBasePositionAndOrientation(self.box_body, physicsClientId=self.client_id)
        return {"box": (np.array(pos), np.array(orn))}

    def object_corner_positions(self) -> np.ndarray:
        """(8, 3) world positions of the box corners, ``box_c{k}`` order, m; (0, 3) if no box.

        The demonstrated box's corners (:attr:`Scene.corner_offsets`) at the simulated box's
        pose, whatever the simulated box's size."""
        poses = self.object_poses()
        if "box" not in poses:
            return np.zeros((0, 3))
        return box_corners(*poses["box"], size=self.scene.demo_box_size_m)

    def static_obstacles(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The scene's static boxes (:meth:`Scene.static_obstacles`)."""
        return self.scene.static_obstacles()

    def put_objects_back(self) -> str | None:
        """The box back at the scene's pose, at rest, any grasp released; None when done, else why
        not (no box, or the robot touches it: it would be knocked or pulled)."""
        if self.box_body is None:
            return "the scene has no object"
        if self.robot_touches_box():
            return "the robot touches the box: it is put back only once the robot has let go"
        cid = dict(physicsClientId=self.client_id)
        if self.grasp is not None:
            self.grasp.release()
        p.resetBasePositionAndOrientation(self.box_body, list(self.scene.box_position),
                                          list(self.scene.box_quaternion_xyzw), **cid)
        p.resetBaseVelocity(self.box_body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], **cid)
        return None

    def robot_touches_box(self) -> bool:
        """The robot is in contact with the box or holds it (after the last step)."""
        if self.box_body is None:
            return False
        if self.grasp is not None and self.grasp.engaged:
            return True
        return bool(p.getContactPoints(self.robot_body, self.box_body, physicsClientId=self.client_id))

    def remove(self) -> None:
        """Delete the scene's bodies and constraints from the client."""
        cid = dict(physicsClientId=self.client_id)
        if self.grasp is not None:
            self.grasp.release()
        if self.base_constraint is not None:
            p.removeConstraint(self.base_constraint, **cid)
            self.base_constraint = None
        for body in self._bodies:
            p.removeBody(body, **cid)
        self._bodies.clear()
