"""The per-tick kinematics snapshot (motionmesh.kinematics): every position and Jacobian the
tasks read from the fetched joint placements and pinocchio's joint Jacobians equals the one
pinocchio computes for the frame itself."""

import numpy as np
import pinocchio as pin
import pytest

from controller.tasks import MeshResidualTask
from motionmesh.distance_mesh import all_edges, edge_lengths
from motionmesh.kinematics import RobotKinematics, frame_rows, place_points, point_jacobians

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
POINTS = ["pelvis", "l_hand", "r_hand", "head", "l_knee", "r_toe", "l_elbow"]


@pytest.fixture(scope="module")
def kin(robot):
    return RobotKinematics(robot, POINTS)


def _configurations(kin, count=4, seed=3):
    rng = np.random.default_rng(seed)
    return [kin.random_configuration(rng) for _ in range(count)]


def test_mesh_points_and_their_jacobians_are_pinocchios(kin):
    for q in _configurations(kin):
        kin.update(q)
        positions = np.array([kin.data.oMf[f].translation for f in kin.point_frame_ids])
        jacobians = np.array([pin.getFrameJacobian(kin.model, kin.data, int(f), _LWA)[:3] for f in kin.point_frame_ids])
        np.testing.assert_allclose(kin.point_positions(), positions, atol=1e-12)
        np.testing.assert_allclose(kin.point_jacobians(), jacobians, atol=1e-12)


def test_points_anywhere_on_any_frame_follow_their_frame(kin):
    """Offsets in link frames (capsule ends, sole sampling points) and whole frame Jacobians."""
    rng = np.random.default_rng(5)
    frames = np.array([kin.model.getFrameId(c.link) for c in kin.robot.cylinders[:12]] + list(kin.sole_frame_ids))
    offsets = rng.uniform(-0.2, 0.2, (len(frames), 3))
    joints, local = kin.anchor(frames, offsets)
    for q in _configurations(kin, seed=8):
        kin.update(q)
        placed = np.empty((len(frames), 3))
        place_points(kin.joint_placements, joints, local, placed)
        expected = np.array([kin.data.oMf[int(f)].act(p) for f, p in zip(frames, offsets)])
        np.testing.assert_allclose(placed, expected, atol=1e-12)
        jac = np.empty((len(frames), 3, kin.nv))
        point_jacobians(kin.joint_jacobians, kin.support, joints, placed, jac)
        for k, (f, p) in enumerate(zip(frames, offsets)):
            frame = pin.getFrameJacobian(kin.model, kin.data, int(f), _LWA)
            # a point p (frame coordinates) on the frame: J_v - [R p]_x J_w
            lever = kin.data.oMf[int(f)].rotation @ p
            np.testing.assert_allclose(jac[k], frame[:3] - pin.skew(lever) @ frame[3:], atol=1e-12)
            origin = kin.data.oMf[int(f)].translation
            rows = np.empty((6, kin.nv))
            frame_rows(kin.joint_jacobians, kin.support, int(kin.frame_joint[f]), origin, rows)
            np.testing.assert_allclose(rows, frame, atol=1e-12)


def test_the_universe_moves_with_no_column(kin):
    assert not kin.support[0].any()
    # and the base's six columns move every joint
    assert kin.support[1:, :6].all()


@pytest.mark.parametrize("columns", [None, np.arange(6, 40)])
def test_mesh_normal_equations_are_those_of_its_rows(kin, columns):
    """J^T J and J^T r from the weighted edge Laplacian equal the rows' own, with zero-weight
    edges and object points (no Jacobian) among them, over all columns or a subset."""
    objects = np.array([[0.4, 0.1, 0.8], [0.4, -0.1, 0.8]])
    edges = all_edges(len(POINTS) + len(objects))
    task = MeshResidualTask(kin, edges, len(objects), gain=0.2, lm_damping=0.5)
    rng = np.random.default_rng(11)
    q = _configurations(kin, 1, seed=11)[0]
    kin.update(q)
    proto = edge_lengths(np.vstack([kin.point_positions(), objects]), edges) * rng.uniform(0.8, 1.2, len(edges))
    weights = rng.uniform(0.5, 2.0, len(edges))
    weights[::5] = 0.0
    task.set_target(proto, weights, objects)
    command, rows = (a.copy() for a in task.compute(kin, q))
    value = task.value
    if columns is not None:
        rows = rows[:, columns]
    jtj, jtr, residual = task.compute_normal_equations(kin, q, columns)
    np.testing.assert_allclose(jtj, rows.T @ rows, atol=1e-10 * np.abs(rows.T @ rows).max())
    np.testing.assert_allclose(jtr, rows.T @ command, atol=1e-12 * max(1.0, np.abs(rows.T @ command).max()))
    assert residual == pytest.approx(np.linalg.norm(command))
    assert task.value == pytest.approx(value)
