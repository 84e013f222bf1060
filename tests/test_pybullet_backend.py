"""The PyBullet backend and the experiment scenes: lifecycle, standing, frames, safety, box, grasp."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as p
import pybullet_data
import pytest

from motionmesh.kinematics import RobotKinematics
from motionmesh.robots.registry import load_robot
from robot_bridge.backend import LifecycleError, LifecycleState, RobotBackend
from robot_bridge.pybullet_backend import PyBulletBackend
from robot_bridge.safety import HOLDING, STOPPED
from robot_bridge.scene import (
    BOX_CORNER_OFFSETS,
    BOX_SIZE_M,
    GraspAssist,
    Scene,
    box_corners,
    box_pose_from_corners,
    hand_links,
)


@pytest.fixture(scope="module")
def hrp4():
    return load_robot("hrp4")


@pytest.fixture()
def backend(hrp4):
    be = PyBulletBackend(hrp4)
    be.configure()
    be.activate()
    yield be
    be.shutdown()


def _links(be) -> dict[str, int]:
    cid = dict(physicsClientId=be.client_id)
    out = {p.getBodyInfo(be.body_id, **cid)[0].decode(): -1}
    out.update({p.getJointInfo(be.body_id, j, **cid)[12].decode(): j for j in range(p.getNumJoints(be.body_id, **cid))})
    return out


def _max_link_error(be, robot, kin) -> float:
    """Largest |PyBullet link frame - pinocchio frame| over all links, m, for the read() state."""
    s = be.read()
    kin.update(kin.configuration(s.base_position, s.base_quaternion_xyzw, s.joint_positions), jacobians=False)
    worst = 0.0
    for name, j in _links(be).items():
        if j < 0:
            continue
        bullet = np.array(p.getLinkState(be.body_id, j, computeForwardKinematics=True, physicsClientId=be.client_id)[4])
        pino = kin.data.oMf[kin.model.getFrameId(name, pin.FrameType.BODY)].translation
        worst = max(worst, float(np.linalg.norm(bullet - pino)))
    return worst


# -- lifecycle ------------------------------------------------------------------------------------
def test_lifecycle(hrp4):
    be = PyBulletBackend(hrp4)
    assert isinstance(be, RobotBackend)
    assert be.kind == "pybullet" and be.period_s == 0.005 and be.joint_names == hrp4.joint_names
    assert be.lifecycle_state is LifecycleState.UNCONFIGURED
    with pytest.raises(LifecycleError):
        be.read()
    be.configure()
    assert be.lifecycle_state is LifecycleState.INACTIVE
    state = be.read()
    assert state.joint_positions.shape == (len(hrp4.joint_names),)
    with pytest.raises(LifecycleError):
        be.step()
    with pytest.raises(LifecycleError):
        be.write(hrp4.half_sitting)
    be.activate()
    assert be.read().seq == 0
    assert be.write(hrp4.half_sitting)
    be.step()
    s = be.read()
    assert s.seq == 1 and s.time_s == pytest.approx(0.005)
    be.deactivate()
    with pytest.raises(LifecycleError):
        be.write(hrp4.half_sitting)
    be.activate()  # again: seq restarts
    assert be.read().seq == 0 and be.write(hrp4.half_sitting, seq=0)
    be.shutdown()
    be.shutdown()  # idempotent
    assert be.lifecycle_state is LifecycleState.FINALIZED and be.client_id is None
    with pytest.raises(LifecycleError):
        be.read()


def test_context_manager(hrp4):
    with PyBulletBackend(hrp4) as be:
        assert be.lifecycle_state is LifecycleState.ACTIVE
        client = be.client_id
    assert be.lifecycle_state is LifecycleState.FINALIZED
    assert not p.isConnected(client)


# -- standing ---------------------------------------------------------------------------------------
def test_stands_two_seconds_holding_the_last_command(backend, hrp4):
    s0 = backend.read()
    soles0 = [backend.link_position(f) for f in hrp4.sole_frames]
    assert backend.write(hrp4.half_sitting)
    for _ in range(400):  # 2 s, one command: the watchdog holds it
        backend.step()
    s1 = backend.read()
    assert s1.seq == 400 and s1.time_s == pytest.approx(2.0)
    assert np.linalg.norm(s1.base_position - s0.base_position) < 0.01
    roll, pitch, _ = p.getEulerFromQuaternion(s1.base_quaternion_xyzw)
    assert abs(roll) < np.radians(1) and abs(pitch) < np.radians(1)
    assert np.abs(s1.joint_positions - hrp4.half_sitting).max() < 0.01
    assert np.abs(s1.joint_velocities).max() < 0.05
    for f, before in zip(hrp4.sole_frames, soles0):
        assert np.linalg.norm(backend.link_position(f) - before) < 0.003
    status = backend.safety.status()
    assert status["mode"] == HOLDING and status["counts"]["watchdog"] == 1


def test_standing_soles_do_not_creep_under_a_swaying_upper_body(backend, hrp4):
    """The friction anchors on the soles (``anchor_soles``): 6 s of chest and shoulders
    swinging, then 1 s still; without the anchors the soles creep 0.1-0.2 mm here."""
    cid = dict(physicsClientId=backend.client_id)
    anchored = [p.getJointInfo(backend.body_id, link, **cid)[12].decode() for link in backend.anchored_links]
    assert sorted(anchored) == ["L_ANKLE_R_LINK", "R_ANKLE_R_LINK"]
    names = list(hrp4.joint_names)
    swaying = [names.index(n) for n in ("R_SHOULDER_Y", "L_SHOULDER_Y", "CHEST_Y")]
    soles0 = [backend.link_position(f) for f in hrp4.sole_frames]
    posture = np.array(hrp4.half_sitting, dtype=float)
    for k in range(1400):
        target = posture.copy()
        if k < 1200:
            target[swaying] += 0.15 * np.sin(2 * np.pi * k * backend.period_s)
        assert backend.write(target, backend.read().seq)
        backend.step()
    for f, before in zip(hrp4.sole_frames, soles0):
        assert np.linalg.norm(backend.link_position(f) - before) < 5e-5


# -- frames ------------------------------------------------------------------------------------------
def test_base_pose_is_the_root_link_frame(backend, hrp4):
    """read()'s base pose is pinocchio's free-flyer: link positions agree to < 1 mm."""
    kin = RobotKinematics(hrp4, list(hrp4.points))
    assert _max_link_error(backend, hrp4, kin) < 1e-6  # as loaded
    # A general state: tilted, yawed and translated base (PyBullet's base = its COM frame),
    # random joints within limits.
    rng = np.random.default_rng(3)
    cid = dict(physicsClientId=backend.client_id)
    p.resetBasePositionAndOrientation(backend.body_id, [0.3, -0.2, 1.1],
                                      p.getQuaternionFromEuler([0.3, -0.2, 0.8]), **cid)
    for j, lo, hi in zip(backend.joint_indices, hrp4.lower, hrp4.upper):
        p.resetJointState(backend.body_id, int(j), rng.uniform(lo, hi), **cid)
    error = _max_link_error(backend, hrp4, kin)
    assert error < 1e-3
    # Mesh points too (a frame offset from a link).
    s = backend.read()
    kin.update(kin.configuration(s.base_position, s.base_quaternion_xyzw, s.joint_positions), jacobians=False)
    links = _links(backend)
    link, offset = hrp4.points["l_hand"]
    pos, orn = p.getLinkState(backend.body_id, links[link], computeForwardKinematics=True, **cid)[4:6]
    bullet_hand = np.array(p.multiplyTransforms(pos, orn, offset.tolist(), [0, 0, 0, 1])[0])
    np.testing.assert_allclose(kin.point_positions()[list(hrp4.points).index("l_hand")], bullet_hand, atol=1e-6)


def test_link_positions_agree_while_simulating(backend, hrp4):
    kin = RobotKinematics(hrp4, ["l_hand"])
    target = np.array(hrp4.half_sitting)
    target[list(hrp4.joint_names).index("L_SHOULDER_P")] -= 0.5
    for k in range(100):
        backend.write(target)
        backend.step()
    assert _max_link_error(backend, hrp4, kin) < 1e-3


# -- safety through the backend ---------------------------------------------------------------------
def test_write_goes_through_the_safety_filter(backend, hrp4):
    n = len(hrp4.joint_names)
    assert not backend.write(np.full(n, np.nan))
    assert not backend.write(np.zeros(n - 1))
    assert backend.safety.counts["non_finite"] == 1 and backend.safety.counts["wrong_length"] == 1
    far = np.array(hrp4.half_sitting)
    k = list(hrp4.joint_names).index("L_ELBOW_P")
    far[k] = hrp4.lower[k] - 1.0  # beyond the limit, and far away
    assert backend.write(far)
    assert not backend.write(far)  # same seq again
    assert backend.safety.counts["repeated_seq"] == 1
    backend.step()
    applied = backend.safety.hold_target
    # from standstill: the acceleration bound's step (under the velocity bound's)
    assert applied[k] == pytest.approx(hrp4.half_sitting[k] - hrp4.acceleration_limit[k] * 0.005 ** 2, abs=1e-8)
    assert backend.safety.counts["position_limit"] == 1 and backend.safety.counts["velocity_limit"] == 1
    assert backend.safety.counts["acceleration_limit"] == 1
    s = backend.read()
    assert backend.write(far, seq=s.seq)
    assert not backend.write(far, seq=s.seq + 1)  # a state not yet published
    backend.estop()
    backend.step()
    assert backend.safety.mode == STOPPED
    assert not backend.write(far)
    backend.reset_estop()
    assert backend.write(hrp4.half_sitting)


# -- scenes ------------------------------------------------------------------------------------------
def test_box_geometry_helpers():
    assert BOX_SIZE_M == (0.20, 0.30, 0.20)
    np.testing.assert_allclose(BOX_CORNER_OFFSETS[0], [-0.10, -0.15, -0.10])
    np.testing.assert_allclose(BOX_CORNER_OFFSETS[1], [0.10, -0.15, -0.10])
    np.testing.assert_allclose(BOX_CORNER_OFFSETS[2], [-0.10, 0.15, -0.10])
    np.testing.assert_allclose(BOX_CORNER_OFFSETS[7], [0.10, 0.15, 0.10])
    quat = p.getQuaternionFromEuler([0, 0, 0.1])
    corners = box_corners([0.3, -0.2, 0.85], quat)
    np.testing.assert_allclose(corners[4] - corners[0], [0, 0, 0.2], atol=1e-12)  # c(k+4) above c(k)
    noisy = corners + np.random.default_rng(0).normal(scale=3e-4, size=corners.shape)
    pos, q = box_pose_from_corners(noisy)
    np.testing.assert_allclose(pos, [0.3, -0.2, 0.85], atol=1e-3)
    assert abs(p.getEulerFromQuaternion(q)[2] - 0.1) < 5e-3
    assert p.getEulerFromQuaternion(q)[:2] == pytest.approx((0, 0), abs=1e-12)  # levelled


def test_box_rests_on_the_table(hrp4):
    corners = box_corners([0.30, -0.18, 0.70], p.getQuaternionFromEuler([0, 0, 0.05]))
    scene = Scene.box_from_corners(corners, object_offset=(0.02, -0.01, 0.0))
    centre, half = scene.table_geometry()
    assert centre[2] + half[2] == pytest.approx(0.60)  # table top at the box's bottom
    with PyBulletBackend(hrp4, scene) as be:
        inst = be.scene_instance
        assert inst.table_body is not None and inst.box_body is not None and inst.grasp is not None
        s0 = be.read()
        pos0, _ = s0.object_poses["box"]
        np.testing.assert_allclose(pos0, [0.32, -0.19, 0.70], atol=1e-9)
        np.testing.assert_allclose(be.object_corner_positions(), corners + [0.02, -0.01, 0.0], atol=1e-9)
        for _ in range(200):
            be.write(hrp4.half_sitting)
            be.step()
        pos1, q1 = be.read().object_poses["box"]
        assert np.linalg.norm(pos1 - pos0) < 1e-3
        assert p.getContactPoints(inst.box_body, inst.table_body, physicsClientId=be.client_id)
        assert not inst.grasp.engaged and inst.grasp.engagements == 0  # the hands are far away
        # The hands: the palm link first, then the fingers.
        left, right = hand_links(be.client_id, hrp4, be.body_id)
        names = {j: n for n, j in _links(be).items()}
        assert [names[j] for j in left] == ["L_WRIST_R_LINK", "L_HAND_J0_LINK", "L_HAND_J1_LINK"]
        assert names[right[0]] == "R_WRIST_R_LINK" and len(right) == 3
        # The robot does not touch the table.
        assert not p.getContactPoints(be.body_id, inst.table_body, physicsClientId=be.client_id)


def test_sitting_scene(hrp4):
    with PyBulletBackend(hrp4, Scene.sitting()) as be:
        inst = be.scene_instance
        s0 = be.read()
        assert s0.base_position[2] < 0.6  # lower than standing (0.75 m)
        k = list(hrp4.joint_names).index("L_HIP_P")
        # the controller's seated posture (motionmesh.postures): hip pitch 1 deg inside its -77 deg limit
        assert s0.joint_positions[k] == pytest.approx(np.radians(-76), abs=1e-6)
        seat_lo, seat_hi = p.getAABB(inst.seat_body, physicsClientId=be.client_id)
        assert seat_lo[0] < s0.base_position[0] < seat_hi[0] and seat_hi[2] < s0.base_position[2]
        for f in hrp4.sole_frames:
            assert abs(be.link_position(f)[2]) < 2e-3
        for _ in range(200):
            be.write(s0.joint_positions)
            be.step()
        s1 = be.read()
        assert np.linalg.norm(s1.base_position - s0.base_position) < 1e-3  # welded to the world
        assert np.abs(s1.joint_positions - s0.joint_positions).max() < 0.01


def test_free_scene_has_no_objects(backend):
    assert backend.read().object_poses == {}
    assert backend.object_corner_positions().shape == (0, 3)


# -- grasp assist ------------------------------------------------------------------------------------
@pytest.fixture()
def palms_and_box():
    """A box on a table and two kinematic spheres (mass 0) standing in for the palms."""
    cid = p.connect(p.DIRECT)
    kw = dict(physicsClientId=cid)
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), **kw)
    p.setGravity(0, 0, -9.81, **kw)
    p.setTimeStep(0.005, **kw)
    p.loadURDF("plane.urdf", **kw)
    table = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.3, 0.5, 0.02], **kw),
                              basePosition=[0.4, 0, 0.58], **kw)
    box = p.createMultiBody(0.5, p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 0.15, 0.1], **kw),
                            basePosition=[0.4, 0, 0.70], **kw)
    sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=0.03, **kw)
    palms = [p.createMultiBody(0, sphere, basePosition=[0.4, y, 0.72], **kw) for y in (0.3, -0.3)]
    for _ in range(50):
        p.stepSimulation(**kw)
    yield cid, table, box, palms
    p.disconnect(cid)


def _move(cid, body, pos):
    p.resetBasePositionAndOrientation(body, pos, [0, 0, 0, 1], physicsClientId=cid)


def test_grasp_engages_only_with_both_palms_and_releases(palms_and_box):
    cid, table, box, (left, right) = palms_and_box
    grasp = GraspAssist(cid, box, [[(left, -1)], [(right, -1)]], engage_m=0.01, release_m=0.02)
    assert not grasp.update()
    # One palm touching (surface 5 mm from the box's +y face): not enough.
    _move(cid, left, [0.4, 0.15 + 0.03 + 0.005, 0.72])
    assert not grasp.update() and grasp.distances[0] == pytest.approx(0.005, abs=1e-3)
    # Both palms: engaged.
    _move(cid, right, [0.4, -0.15 - 0.03 - 0.003, 0.72])
    assert grasp.update() and grasp.engagements == 1
    z0 = p.getBasePositionAndOrientation(box, physicsClientId=cid)[0][2]
    # Lift both palms 8 cm: the box comes along.
    for k in range(1, 81):
        _move(cid, left, [0.4, 0.185, 0.72 + 0.001 * k])
        _move(cid, right, [0.4, -0.183, 0.72 + 0.001 * k])
        p.stepSimulation(physicsClientId=cid)
        assert grasp.update()
    for _ in range(40):
        p.stepSimulation(physicsClientId=cid)
        grasp.update()
    z_lifted = p.getBasePositionAndOrientation(box, physicsClientId=cid)[0][2]
    assert z_lifted - z0 == pytest.approx(0.08, abs=0.01)
    # A palm 1.5 cm off (between the thresholds): still held (hysteresis).
    _move(cid, right, [0.4, -0.195, 0.80])
    p.stepSimulation(physicsClientId=cid)
    assert grasp.update()
    # The right palm leaves: released, the box drops back onto the table.
    _move(cid, right, [0.4, -0.25, 0.80])
    assert not grasp.update()
    for _ in range(200):
        p.stepSimulation(physicsClientId=cid)
        grasp.update()
    assert not grasp.engaged and grasp.engagements == 1
    z_end = p.getBasePositionAndOrientation(box, physicsClientId=cid)[0][2]
    assert z_end == pytest.approx(z0, abs=2e-3)
    assert p.getContactPoints(box, table, physicsClientId=cid)


def test_robot_palms_grasp_lift_and_release_the_box(hrp4):
    """Teleport-free: joint targets close both arms on the box, lift it, open again."""
    joints = list(hrp4.joint_names)
    # Arms stretched forward at -80 deg put the palms at z ~1.05 m, their inner faces at
    # y = +-0.15 m for shoulder roll 0 (pinocchio); the box sits in between, ahead of the elbows.
    scene = Scene.box((0.59, 0.0, 1.054), table_width_m=0.4)
    with PyBulletBackend(hrp4, scene) as be:
        grasp = be.scene_instance.grasp
        current = np.array(hrp4.half_sitting)
        base_start = be.read().base_position.copy()

        def move(seconds, **angles):
            nonlocal current
            target = current.copy()
            for key, value in angles.items():
                for side, sign in (("L", 1.0), ("R", -1.0)):
                    target[joints.index(f"{side}_{key}")] = sign * value if key == "SHOULDER_R" else value
            start, n = current.copy(), int(round(seconds / be.period_s))
            engaged = []
            for i in range(1, n + 1):
                current = start + (1 - np.cos(np.pi * i / n)) / 2 * (target - start)
                assert be.write(current)
                be.step()
                engaged.append(grasp.engaged)
            return engaged

        deg = np.radians
        assert not any(move(0.6, SHOULDER_R=deg(30), ELBOW_P=0.0))  # open arms
        assert not any(move(1.0, SHOULDER_P=deg(-80)))  # raise them beside the box
        z_table = be.read().object_poses["box"][0][2]
        closing = move(0.8, SHOULDER_R=deg(-2))  # squeeze
        assert closing[-1] and not closing[0] and grasp.engagements == 1
        assert max(grasp.distances) <= grasp.release_m
        assert all(move(0.8, SHOULDER_P=deg(-100)))  # lift: held throughout
        assert be.read().object_poses["box"][0][2] - z_table > 0.15
        opening = move(0.5, SHOULDER_R=deg(30))
        assert not opening[-1] and grasp.engagements == 1
        for _ in range(100):
            be.write(current)
            be.step()
        box_z = be.read().object_poses["box"][0][2]
        assert box_z == pytest.approx(z_table, abs=5e-3)  # back on the table
        assert be.safety.counts["rejected"] == 0
        base = be.read().base_position
        # the robot stood throughout: its base within 2 cm of where it stood when activated
        assert np.linalg.norm(base[:2] - base_start[:2]) < 0.02 and abs(base[2] - base_start[2]) < 0.02


def test_real_time_pacing(hrp4):
    import time

    with PyBulletBackend(hrp4, lockstep=False) as be:
        start = time.monotonic()
        for _ in range(20):
            be.write(hrp4.half_sitting)
            be.step()
        elapsed = time.monotonic() - start
    assert elapsed >= 19 * 0.005


def test_jvrc1_base_pose_convention():
    robot = load_robot("jvrc1")
    with PyBulletBackend(robot) as be:
        kin = RobotKinematics(robot, ["l_hand"])
        for _ in range(50):
            be.write(robot.half_sitting)
            be.step()
        assert _max_link_error(be, robot, kin) < 1e-3
        cid = dict(physicsClientId=be.client_id)
        p.resetBasePositionAndOrientation(be.body_id, [0.1, 0.2, 1.0], p.getQuaternionFromEuler([0.2, 0.4, -1.0]), **cid)
        assert _max_link_error(be, robot, kin) < 1e-3
