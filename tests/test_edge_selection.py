"""Distance-mesh element selection (paper sec. II-E, eq. 23-28)."""

import dataclasses
import time

import numpy as np
import pytest

from learning import pipeline
from learning.demos.generate import generate_demonstrations
from controller.edge_selection import (
    DEFAULT_REGULARISATION,
    greedy_spring_removal,
    mean_points_from_prototype,
    n_selected,
    select_edges,
    select_simple,
    select_spring,
    selected_weights,
    spring_cost,
    spring_directions,
    spring_stiffness,
    spring_volumes,
)
from learning.settings import load_learn_settings
from motionmesh.distance_mesh import all_edges, edge_lengths
from motionmesh.errors import MotionMeshError


@pytest.fixture(scope="module")
def box_model(tmp_path_factory):
    files = generate_demonstrations("box", tmp_path_factory.mktemp("box_demos"), count=3, seed=0)
    return pipeline.learn(files, "box", "hrp4", load_learn_settings())


def _random_mesh(n_points, n_frames=5, seed=0, n_fixed=2):
    rng = np.random.default_rng(seed)
    edges = all_edges(n_points)
    points = rng.normal(size=(n_frames, n_points, 3))
    prototype = edge_lengths(points, edges)
    weights = rng.uniform(0.1, 3.0, (n_frames, len(edges)))
    fixed = np.zeros(len(edges), dtype=bool)
    fixed[rng.choice(len(edges), n_fixed, replace=False)] = True
    weights[:, fixed] = 0.0
    return edges, points.mean(axis=0), prototype, weights, fixed


# -- fraction and counts ----------------------------------------------------------------------
@pytest.mark.parametrize("bad", [0, 0.0, -0.1, 1.0001, 2, float("nan"), float("inf"), True, "0.5", None])
def test_bad_fractions_are_rejected(bad):
    edges, mean_points, prototype, weights, fixed = _random_mesh(6)
    with pytest.raises(MotionMeshError, match="fraction"):
        select_simple(weights, bad, fixed)
    with pytest.raises(MotionMeshError, match="fraction"):
        select_spring(weights, prototype, edges, mean_points, bad, fixed)


@pytest.mark.parametrize("method", ["simple", "spring"])
@pytest.mark.parametrize("fraction", [1.0, 0.7, 0.5, 0.2, 0.1, 0.05, 1e-6])
def test_exact_count_and_fixed_edges_never_selected(method, fraction):
    edges, mean_points, prototype, weights, fixed = _random_mesh(8, n_fixed=4)
    n_cand = int((~fixed).sum())
    if method == "simple":
        mask = select_simple(weights, fraction, fixed)
    else:
        mask = select_spring(weights, prototype, edges, mean_points, fraction, fixed)
    # the fraction is of the whole mesh (as the paper counts), kept among the candidates
    expected = min(n_cand, max(1, int(np.floor(fraction * len(edges) + 0.5))))
    assert mask.dtype == bool and mask.shape == (len(edges),)
    assert mask.sum() == expected == n_selected(fraction, n_cand, len(edges))
    assert not np.any(mask & fixed)
    if fraction == 1.0:
        np.testing.assert_array_equal(mask, ~fixed)


def test_fractions_count_the_whole_mesh_as_the_paper_does():
    # the box: 496 edges, 58 of them fixed: 5 % is 25 edges (the paper's count), not 22 of 438
    assert n_selected(0.05, 438, 496) == 25 and n_selected(0.05, 438) == 22
    assert n_selected(1.0, 438, 496) == 438  # never more than the candidates
    assert n_selected(1e-6, 438, 496) == 1


def test_nothing_to_select_is_an_error():
    edges, mean_points, prototype, weights, _ = _random_mesh(5)
    with pytest.raises(MotionMeshError, match="every edge"):
        select_simple(weights, 0.5, np.ones(len(edges), dtype=bool))
    with pytest.raises(MotionMeshError, match="edge_fixed"):
        select_simple(weights, 0.5, np.ones(3, dtype=bool))
    with pytest.raises(MotionMeshError, match="zero weight"):
        select_spring(np.zeros_like(weights), prototype, edges, mean_points, 0.5)


# -- simple method ----------------------------------------------------------------------------
def test_simple_is_the_top_k_of_the_summed_weights():
    edges, _, _, weights, fixed = _random_mesh(8, n_frames=7, seed=4)
    summed = weights.sum(axis=0)
    mask = select_simple(weights, 0.25, fixed)
    k = int(mask.sum())
    cand = np.flatnonzero(~fixed)
    top = cand[np.argsort(summed[cand])[::-1][:k]]
    np.testing.assert_array_equal(np.flatnonzero(mask), np.sort(top))
    assert summed[mask].min() >= summed[~mask & ~fixed].max()
    # one frame (E,) works the same
    np.testing.assert_array_equal(select_simple(summed, 0.25, fixed), mask)


# -- spring method ----------------------------------------------------------------------------
def test_spring_quantities_follow_eq_26_and_28():
    edges = np.array([[0, 1], [0, 2], [0, 3]])
    mean_points = np.array([[0, 0, 0], [2, 0, 0], [0, 3, 0], [0, 0, 1.0]])
    prototype = np.array([[1.9, 2.9, 1.0], [2.1, 3.1, 1.0]])
    weights = np.array([[4.0, 9.0, 1.0], [4.0, 9.0, 3.0]])
    stiffness = spring_stiffness(weights, prototype)
    np.testing.assert_allclose(stiffness, [4 / 4, 9 / 9, 2 / 1])  # mean W / (mean d^)^2
    u = spring_directions(mean_points, edges)
    np.testing.assert_allclose(u, np.eye(3))
    eps = 1e-3
    v = spring_volumes(stiffness, u, edges, 4, isotropic=eps)
    # K_0 = diag(1, 1, 2) + eps I; each other point has one spring along its axis
    np.testing.assert_allclose(v[0], 1 / np.sqrt((1 + eps) * (1 + eps) * (2 + eps)))
    np.testing.assert_allclose(v[3], 1 / np.sqrt((2 + eps) * eps * eps))
    np.testing.assert_allclose(spring_cost(stiffness, u, edges, 4, isotropic=eps), v.sum())
    # a point with no spring: (eps^3)^-1/2, large but finite
    np.testing.assert_allclose(spring_volumes(stiffness, u, edges, 5, isotropic=eps)[4], eps**-1.5)


def _brute_force_greedy(stiffness, directions, edges, n_points, candidates, n_keep, isotropic):
    active = candidates.copy()
    order, costs = [], [spring_cost(stiffness, directions, edges, n_points, active, isotropic)]
    while active.sum() > n_keep:
        best, best_cost = None, np.inf
        for j in np.flatnonzero(active):
            trial = active.copy()
            trial[j] = False
            c = spring_cost(stiffness, directions, edges, n_points, trial, isotropic)
            if c < best_cost:
                best, best_cost = j, c
        active[best] = False
        order.append(best)
        costs.append(best_cost)
    return np.array(order), np.array(costs)


@pytest.mark.parametrize("n_points, seed", [(6, 0), (7, 1), (8, 2), (8, 3)])
def test_greedy_equals_brute_force(n_points, seed):
    edges, mean_points, prototype, weights, fixed = _random_mesh(n_points, seed=seed)
    stiffness = spring_stiffness(weights, prototype)
    stiffness /= np.median(stiffness[~fixed])
    directions = spring_directions(mean_points, edges)
    cand = ~fixed
    for isotropic in (DEFAULT_REGULARISATION, 1e-2):
        fast = greedy_spring_removal(stiffness, directions, edges, n_points, cand, 1, isotropic)
        order, costs = _brute_force_greedy(stiffness, directions, edges, n_points, cand, 1, isotropic)
        np.testing.assert_array_equal(fast.order, order)
        np.testing.assert_allclose(fast.cost, costs, rtol=1e-9)
        assert np.all(np.diff(fast.cost) >= -1e-12 * fast.cost[1:])
        np.testing.assert_array_equal(fast.kept, cand & ~np.isin(np.arange(len(edges)), order))


def test_selection_does_not_depend_on_the_frame_of_the_mean_points():
    edges, mean_points, prototype, weights, fixed = _random_mesh(8, seed=7)
    mask = select_spring(weights, prototype, edges, mean_points, 0.3, fixed)
    rot, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))  # may include a reflection
    moved = mean_points @ rot.T + np.array([1.0, -2.0, 0.5])
    np.testing.assert_array_equal(select_spring(weights, prototype, edges, moved, 0.3, fixed), mask)
    # and a common factor on the weights (sum vs mean over time) changes nothing
    np.testing.assert_array_equal(select_spring(weights * 37.0, prototype, edges, mean_points, 0.3, fixed), mask)


def test_mean_points_from_an_exact_mesh():
    rng = np.random.default_rng(2)
    points = rng.normal(size=(10, 3))
    edges = all_edges(10)
    recovered = mean_points_from_prototype(edge_lengths(points, edges)[None], edges, 10)
    np.testing.assert_allclose(edge_lengths(recovered, edges), edge_lengths(points, edges), atol=1e-8)
    with pytest.raises(MotionMeshError, match="complete"):
        mean_points_from_prototype(np.ones(3), edges[:3], 10)


# -- on a learned box model -------------------------------------------------------------------
def _unattached(model, mask):
    degree = np.bincount(model.edges[mask].ravel(), minlength=model.n_points)
    return int((degree == 0).sum())


def test_spring_keeps_points_attached_longer_than_simple(box_model):
    model = box_model
    mean_points = mean_points_from_prototype(model.prototype, model.edges, model.n_points)
    fit = edge_lengths(mean_points, model.edges) - model.prototype.mean(axis=0)
    print(f"\nmean-point fit of the mean prototype: rms {np.sqrt(np.mean(fit ** 2)) * 100:.1f} cm")
    report = []
    for fraction in (0.5, 0.2, 0.1, 0.05):
        start = time.perf_counter()
        spring = select_edges(model, fraction, "spring", mean_points=mean_points)
        elapsed = time.perf_counter() - start
        simple = select_edges(model, fraction, "simple")
        assert spring.sum() == simple.sum()
        report.append((fraction, _unattached(model, simple), _unattached(model, spring)))
        print(f"fraction {fraction:4.2f}: {int(spring.sum()):3d} edges, points without a spring: "
              f"simple {report[-1][1]:2d}, spring {report[-1][2]:2d}; spring selection {elapsed * 1e3:.0f} ms")
    for fraction, n_simple, n_spring in report:
        assert n_spring <= n_simple, (fraction, n_simple, n_spring)
    # a point with no spring left is free (its stiffness singular): while the kept edges can
    # still reach every point (k >= n / 2), the spring method leaves none unattached
    for fraction, _, n_spring in report:
        if n_selected(fraction, int((~model.edge_fixed).sum()), model.n_edges) >= model.n_points / 2:
            assert n_spring == 0, fraction


def test_cost_is_monotone_on_the_box_model(box_model):
    model = box_model
    mean_points = mean_points_from_prototype(model.prototype, model.edges, model.n_points)
    stiffness = spring_stiffness(model.weights, model.prototype)
    cand = ~model.edge_fixed
    stiffness = np.where(cand, stiffness / np.median(stiffness[cand]), 0.0)
    directions = spring_directions(mean_points, model.edges)
    n_keep = n_selected(0.05, int(cand.sum()), len(cand))
    start = time.perf_counter()
    result = greedy_spring_removal(stiffness, directions, model.edges, model.n_points, cand, n_keep)
    print(f"\ngreedy removal {int(cand.sum())} -> {n_keep} springs: {(time.perf_counter() - start) * 1e3:.0f} ms")
    assert np.all(np.diff(result.cost) >= -1e-12 * result.cost[1:])
    np.testing.assert_allclose(result.cost[-1], spring_cost(stiffness, directions, model.edges, model.n_points,
                                                            result.kept), rtol=1e-9)
    np.testing.assert_array_equal(result.kept, select_edges(model, 0.05, "spring", mean_points=mean_points))


def test_select_edges_and_selected_weights(box_model):
    model = box_model
    mask = select_edges(model, 0.1)
    free = ~model.edge_fixed
    assert mask.sum() == round(0.1 * model.n_edges) and not (mask & ~free).any()  # 10 % of all 496: 50
    summed = model.weights.sum(axis=0)
    assert summed[mask].min() >= summed[free & ~mask].max()  # "simple": the heaviest free edges over the motion
    w = selected_weights(model.weights, mask)
    assert w.shape == model.weights.shape
    assert np.all(w[:, ~mask] == 0)
    np.testing.assert_array_equal(w[:, mask], model.weights[:, mask])
    np.testing.assert_array_equal(selected_weights(model.weights[0], mask), w[0])
    # a model without mean points (an older file): the spring method places them from the
    # prototype and keeps as many edges, every point attached
    spring = select_edges(dataclasses.replace(model, mean_points=None), 0.1, "spring")
    assert spring.sum() == mask.sum() and _unattached(model, spring) == 0 and not (spring & ~free).any()
    with pytest.raises(MotionMeshError, match="method"):
        select_edges(model, 0.1, "delaunay")
    with pytest.raises(MotionMeshError, match="mask"):
        selected_weights(model.weights, mask[:-1])


def test_learning_records_the_points_where_it_saw_them_and_the_spring_method_uses_them(box_model):
    model = box_model
    points = model.mean_points
    assert points.shape == (model.n_points, 3)
    names = dict(zip(model.point_names, points))
    # where a person would look for them: soles on the floor, head above the chest above the
    # pelvis, the box between the hands' heights and in front of the robot
    for sole in ("l_heel", "l_toe", "r_heel", "r_toe"):
        assert abs(names[sole][2]) < 0.01, sole
    assert names["head"][2] > names["chest"][2] > names["pelvis"][2] > names["l_knee"][2] > 0.2
    box = np.array([p for n, p in names.items() if n.startswith("box_")])
    assert box[:, 0].min() > names["pelvis"][0] + 0.1
    # the object points' mean is the mean of the model's object trajectory (same demonstrations)
    np.testing.assert_allclose(box, model.object_trajectory.mean(axis=0), atol=0.01)
    # the spring selection reads them: moved rigidly, the same selection; points swapped, another
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved = dataclasses.replace(model, mean_points=points @ rot.T + 1.0)
    swapped = dataclasses.replace(model, mean_points=points[::-1].copy())
    mask = select_edges(model, 0.05, "spring")
    np.testing.assert_array_equal(select_edges(moved, 0.05, "spring"), mask)
    assert (select_edges(swapped, 0.05, "spring") != mask).any()
    np.testing.assert_array_equal(select_edges(model, 0.05, "spring", mean_points=points[::-1].copy()),
                                  select_edges(swapped, 0.05, "spring"))

