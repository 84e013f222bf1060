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


#: SCHED_FIFO priority of the control threads (the controller's tick, the bridge's loop): above
#: every normal thread, far below the kernel's own (50+); they block every period, so they
#: cannot starve the rest.
REALTIME_PRIORITY = 10


def raise_priority(priority: int = REALTIME_PRIORITY) -> str:
    """Run the calling thread under SCHED_FIFO at ``priority`` where the system allows it, else
    at a higher nice level, else as it is; returns which (for the service's status). On 2
    shared cores, a normal-priority tick waited up to a few ms behind the other processes: a
    real-time ``up`` missed 36 of 1652 states at normal priority."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError):
        pass
    try:
        os.nice(-5)
        return "nice -5"
    except (AttributeError, OSError):
        return "normal (no permission to raise it)"
