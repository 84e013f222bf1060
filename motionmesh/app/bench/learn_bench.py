"""Learning's speed: the whole ``motionmesh learn`` from files to the model file, its peak
memory, and the learning step alone (distance-mesh sequences -> HMM/GMR -> weights, eq. 1-4)
beside a bare hmmlearn fit of the same data with the same number of states."""

from __future__ import annotations

import logging
import statistics
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np


def _median_time(run, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def bench_learning(scenario: str, repeats: int = 3, count: int = 5) -> dict:
    """{"pipeline_s", "learn_peak_mb", "learn_s", "hmmlearn_s", "n_states", "frames", "edges"}."""
    from hmmlearn.hmm import GaussianHMM

    from learning import pipeline
    from learning.demos.generate import generate_demonstrations
    from learning.hmm_gmr import SpatioTemporalHMM
    from motionmesh.config import load_scenario
    from learning.settings import load_learn_settings
    from learning.weighting import precision_to_weight
    from motionmesh.robots.registry import load_robot

    settings = load_learn_settings()
    with tempfile.TemporaryDirectory() as tmp:
        files = generate_demonstrations(scenario, Path(tmp) / "demos", count=count, seed=0)
        out = Path(tmp) / "model.mmm"
        pipeline_s = _median_time(lambda: pipeline.learn_to_file(out, files, scenario, "hrp4", settings), repeats)
        tracemalloc.start()
        try:
            model = pipeline.learn_to_file(out, files, scenario, "hrp4", settings)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        task = load_scenario(scenario)
        _, demos, _, sequences = pipeline.mesh_sequences(files, task, load_robot("hrp4"), settings)
    rate = pipeline.LEARNING_RATE_HZ
    n_states = model.hmm.n_states  # the count learn chose

    def learning_step():
        hmm = SpatioTemporalHMM(n_states=n_states, n_iter=settings.n_iter, min_covar=settings.min_covar,
                                time_base=settings.time_base)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            hmm.fit(sequences, rate)
        _, variance = hmm.predict(hmm.reproduction_times(rate))
        precision_to_weight(variance, exponent=settings.weight_exponent, dynamic_range=settings.weight_dynamic_range)

    # the same data as hmmlearn sees it: time, then the distances, standardised
    data = np.concatenate([np.column_stack([np.arange(len(s)) / rate, s]) for s in sequences])
    data = (data - data.mean(axis=0)) / np.maximum(data.std(axis=0), 1e-12)
    lengths = [len(s) for s in sequences]

    def bare_hmmlearn():
        model = GaussianHMM(n_components=n_states, covariance_type="diag", n_iter=settings.n_iter, random_state=0)
        quiet = logging.getLogger("hmmlearn.base")
        level = quiet.level
        quiet.setLevel(logging.ERROR)  # "Model is not converging" at the last digits: noise here
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(data, lengths)
        finally:
            quiet.setLevel(level)

    return {"pipeline_s": pipeline_s, "learn_peak_mb": peak / 2**20,
            "learn_s": _median_time(learning_step, repeats), "hmmlearn_s": _median_time(bare_hmmlearn, repeats),
            "n_states": int(n_states), "frames": int(sum(lengths)), "edges": int(sequences[0].shape[1])}
