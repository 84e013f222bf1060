"""The benchmark's task: the box model (3 generated demonstrations, 10 states; 24 robot points
and 8 box corners, 496 edges) on HRP-4, and a frame sequence that plays it back and forth."""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import numpy as np

from motionmesh.model_artifact import MeshModel


@functools.lru_cache(maxsize=4)
def learned_model(scenario: str = "box", robot: str = "hrp4") -> MeshModel:
    """The scenario's model, learned once per process from generated demonstrations."""
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings

    with tempfile.TemporaryDirectory() as tmp:
        demos = generate_demonstrations(scenario, Path(tmp), count=3, seed=0)
        return learn(demos, scenario, robot, load_learn_settings(n_states=10))


def ping_pong(n_frames: int, ticks: int, start: int = 0) -> np.ndarray:
    """Frame indices 0, 1, ..., n-1, n-2, ..., 1, 0, 1, ... (ticks ``start`` to ``start + ticks``):
    a long run without jumps."""
    period = max(2 * n_frames - 2, 1)
    phase = np.arange(start, start + ticks) % period
    return np.where(phase < n_frames, phase, period - phase).astype(np.int64)
