"""``motionmesh robot check DIR``: is a robot folder (``robot.toml`` and its URDF, as
``motionmesh/robots/<name>/``) fit to learn and run on?

Each check is a line, ``[ok]`` or ``[FAIL]`` with what it measured:

1. it loads: ``robot.toml`` and its URDF in pinocchio (joints, limits, the start posture, the
   sole frames, the points' and capsules' links; a broken folder is one line here);
2. the start posture's soles are level;
3. the distance-mesh points and the capsules sit on their links (within
   :data:`NEAR_LINK_M` of the link's origin: an offset in the wrong unit or frame lands far
   off the robot);
4. no listed self-collision pair penetrates at the start posture but the contact pairs;
5. PyBullet stands it: placed on its sole frames, the feet's real shapes meet the floor (two
   links, neither in it nor above it), and 2 s holding the start posture leave the base and the
   soles still.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: A point or capsule end this far from its link's origin is off the robot, m.
NEAR_LINK_M = 0.5
#: The start posture's soles tilted at most, degrees; its feet's shapes this far from the floor
#: at most (into it or above it), m: JVRC-1's mesh feet, tilted 0.6 degrees, start 2.1 mm in;
#: sole frames on the wrong link are centimetres off.
SOLE_LEVEL_TOL_DEG, FEET_ON_FLOOR_M = 2.0, 0.005
#: Standing in PyBullet: base moved at most, m; tilted at most, degrees; a sole slid at most, m.
STAND_BASE_M, STAND_TILT_DEG, STAND_SOLE_M = 0.01, 2.0, 0.003
STAND_S = 2.0


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def check_robot(folder: str | Path, physics: bool = True) -> tuple[str, list[Check]]:
    """(the robot's name, its checks); a folder that does not load is a :class:`ConfigError`."""
    from motionmesh.kinematics import RobotKinematics
    from motionmesh.robots.registry import half_sitting_configuration, load_robot_folder

    robot = load_robot_folder(folder)
    checks = [Check("loads", True, f"{len(robot.joint_names)} actuated joints, {robot.mass:.1f} kg, "
                                   f"{len(robot.points)} points, {len(robot.cylinders)} capsules, "
                                   f"URDF {robot.urdf_path.name}")]
    kin = RobotKinematics(robot, ())
    q = half_sitting_configuration(robot, kin.model)
    kin.update(q, jacobians=False)
    checks.append(_soles_level(kin))
    checks.append(_on_their_links(robot, kin))
    checks.append(_no_self_collision(robot, kin, q))
    if physics:
        checks.append(_stands_in_pybullet(robot))
    return robot.name, checks


def _soles_level(kin) -> Check:
    """(The start posture is placed with the soles' midpoint on the floor: whether the feet's
    real shapes meet the floor there is PyBullet's check.)"""
    tilts = [float(np.degrees(np.arccos(np.clip(kin.frame_placement(f).rotation[2, 2], -1.0, 1.0))))
             for f in kin.sole_frame_ids]
    return Check("soles level", max(tilts) <= SOLE_LEVEL_TOL_DEG,
                 f"start posture: soles tilted {max(tilts):.1f} degrees (<= {SOLE_LEVEL_TOL_DEG:g})")


def _on_their_links(robot, kin) -> Check:
    worst, where = 0.0, ""
    ends = [(f"point {name}", link, offset) for name, (link, offset) in robot.points.items()]
    ends += [(f"capsule {k} on {c.link}", c.link, end) for k, c in enumerate(robot.cylinders) for end in (c.p0, c.p1)]
    for label, link, offset in ends:
        distance = float(np.linalg.norm(offset))  # from the link's origin, in the link's frame
        if distance > worst:
            worst, where = distance, label
    ok = worst <= NEAR_LINK_M
    return Check("points and capsules on their links", ok,
                 f"farthest from its link: {where} at {worst:.2f} m (<= {NEAR_LINK_M:g})")


def _no_self_collision(robot, kin, q) -> Check:
    from controller.metrics import capsule_distance, capsule_segments

    pairs = [p for p in robot.collision_pairs if p not in set(robot.contact_pairs)]
    if not pairs:
        return Check("no self-collision at the start", True, "no collision pairs listed")
    segments = capsule_segments(robot, kin, q)
    radii = np.array([c.radius for c in robot.cylinders])
    i, k = np.array(pairs).T
    distance = capsule_distance(segments[i, 0], segments[i, 1], radii[i], segments[k, 0], segments[k, 1], radii[k])
    worst = int(np.argmin(distance))
    a, b = robot.cylinders[i[worst]], robot.cylinders[k[worst]]
    return Check("no self-collision at the start", bool(distance.min() >= 0.0),
                 f"{len(pairs)} capsule pairs; closest: {a.body or a.link} - {b.body or b.link} at "
                 f"{distance.min() * 100:.1f} cm")


def _stands_in_pybullet(robot) -> Check:
    import pybullet as p

    from robot_bridge.pybullet_backend import PyBulletBackend

    backend = PyBulletBackend(robot)
    backend.configure()
    try:
        cid = dict(physicsClientId=backend.client_id)
        gap = min((c[8] for c in p.getClosestPoints(backend.body_id, backend.plane_id, 0.05, **cid)), default=np.inf)
        on_floor = len(backend.anchored_links)
        backend.activate()
        start = backend.read()
        soles = [backend.link_position(f) for f in robot.sole_frames]
        for _ in range(int(round(STAND_S / backend.period_s))):
            backend.write(robot.half_sitting, backend.read().seq)
            backend.step()
        end = backend.read()
        moved = float(np.linalg.norm(end.base_position - start.base_position))
        roll, pitch, _ = p.getEulerFromQuaternion(end.base_quaternion_xyzw)
        tilt = float(np.degrees(max(abs(roll), abs(pitch))))
        slid = max(float(np.linalg.norm(backend.link_position(f) - s)) for f, s in zip(robot.sole_frames, soles))
    finally:
        backend.shutdown()
    ok = (abs(gap) <= FEET_ON_FLOOR_M and on_floor == 2 and moved <= STAND_BASE_M and tilt <= STAND_TILT_DEG
          and slid <= STAND_SOLE_M)
    return Check("stands in PyBullet", ok, f"placed: {on_floor} links on the floor (2), the feet "
                                           f"{gap * 1e3:+.1f} mm from it (within {FEET_ON_FLOOR_M * 1e3:g}); "
                                           f"{STAND_S:g} s at the start posture: base moved {moved * 1e3:.1f} mm "
                                           f"(<= {STAND_BASE_M * 1e3:g}), tilted {tilt:.1f} degrees "
                                           f"(<= {STAND_TILT_DEG:g}), soles slid {slid * 1e3:.1f} mm "
                                           f"(<= {STAND_SOLE_M * 1e3:g})")


def cmd_robot_check(args) -> int:
    name, checks = check_robot(args.folder, physics=not args.no_physics)
    print(f"robot {name} ({args.folder}):")
    for check in checks:
        print(f"  [{'ok' if check.ok else 'FAIL'}] {check.name}: {check.detail}")
    failed = [c for c in checks if not c.ok]
    if failed:
        print(f"robot check: {len(failed)} of {len(checks)} checks failed")
        return 2
    print("robot check: all passed")
    return 0
