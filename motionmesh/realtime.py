"""How a 200 Hz loop runs (the controller service's, and the benchmark's, which measures the tick
the way the service runs it): one BLAS thread, the garbage collector frozen so that no
collection lands in a tick, both restored afterwards."""

from __future__ import annotations

import contextlib
import gc

from threadpoolctl import threadpool_limits


@contextlib.contextmanager
def realtime_loop():
    """One BLAS thread (a second one only contends with the other services on 2 cores) and no
    garbage collection during the block."""
    with threadpool_limits(limits=1):
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            yield
        finally:
            gc.enable()
            gc.unfreeze()


def percentiles_ms(seconds) -> dict:
    """{"p50", "p99", "max", "n"} of durations given in seconds, in ms."""
    import numpy as np

    ms = np.asarray(seconds, dtype=float) * 1e3
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max()),
            "n": int(len(ms))}
