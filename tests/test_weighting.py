"""Weights from variances (``learning/weighting.py``): eq. 4's f, and the movement basis that keeps
the distances the demonstrations merely held still off the top of the weights."""

import numpy as np
import pytest

from learning.weighting import movement_relative_variance, precision_to_weight
from motionmesh.errors import MotionMeshError


def test_movement_relative_variance_divides_by_each_edges_own_spread():
    prototype = np.column_stack([np.linspace(0.0, 1.0, 11), np.full(11, 0.3)])  # one moves, one is still
    variance = np.full((11, 2), 1e-4)
    relative = movement_relative_variance(variance, prototype, floor=1e-6)
    np.testing.assert_allclose(relative[:, 0], 1e-4 / prototype[:, 0].var())
    np.testing.assert_allclose(relative[:, 1], 1e-4 / 1e-6)  # held still: the floor, a large relative variance
    weights = precision_to_weight(relative)
    assert np.all(weights[:, 0] > weights[:, 1])  # same precision, but only one of them moves
    with pytest.raises(MotionMeshError, match="must be the same"):
        movement_relative_variance(variance, prototype[:, :1])


def _top(model, weights, n=20):
    summed = np.where(model.edge_fixed, -1.0, weights.sum(axis=0))
    return np.argsort(-summed)[:n]


def test_on_the_box_model_the_top_edges_become_the_tasks(box_model):
    """Eq. 3's precision puts distances held nearly constant on top; relative to their own
    movement the top edges reach the box."""
    model = box_model
    prototype = np.asarray(model.prototype)
    movement = np.ptp(prototype, axis=0)
    objects = {k for k, kind in enumerate(model.point_kinds) if kind == "object"}
    on_box = np.array([int(i) in objects or int(j) in objects for i, j in model.edges])
    top_precision = _top(model, np.asarray(model.weights))
    assert np.sum(movement[top_precision] < 0.01) >= 15  # mostly still: feet to feet, head to shoulder, ...
    relative = movement_relative_variance(np.asarray(model.variance), prototype)
    top_movement = _top(model, precision_to_weight(relative, mask=model.edge_fixed))
    assert np.all(movement[top_movement] > 0.05) and on_box[top_movement].sum() >= 15


def test_the_learning_settings_take_the_basis(tmp_path):
    from learning.settings import load_learn_settings
    from motionmesh.errors import ConfigError

    path = tmp_path / "learning.toml"
    path.write_text('[weights]\nbasis = "movement"\n')
    assert load_learn_settings(path).weight_basis == "movement"
    assert load_learn_settings().weight_basis == "precision"  # eq. 3 stays the default
    path.write_text('[weights]\nbasis = "range"\n')
    with pytest.raises(ConfigError, match="weights.basis must be 'precision' or 'movement', not 'range'"):
        load_learn_settings(path)


def test_learn_weights_on_the_movement_basis(tmp_path):
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings

    files = generate_demonstrations("clap", tmp_path, count=3, seed=0)
    model = learn(files, "clap", "hrp4", load_learn_settings(weight_basis="movement"))
    expected = precision_to_weight(movement_relative_variance(model.variance, model.prototype), mask=model.edge_fixed)
    np.testing.assert_allclose(model.weights, expected)
    assert model.metadata["settings"]["weight_basis"] == "movement"
