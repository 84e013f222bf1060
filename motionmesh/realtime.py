"""How a 200 Hz loop runs (the controller service's, and the benchmark's, which measures the tick
the way the service runs it): one BLAS thread, the garbage collector frozen so that no
collection lands in a tick, both restored afterwards."""

from __future__ import annotations

import contextlib
import gc
import sys

from threadpoolctl import threadpool_limits


#: The interpreter's thread switch interval while a side thread does long Python work beside a
#: 200 Hz loop, s: the loop's thread waits up to this long for the GIL (at the default 5 ms, a
#: model prepared beside the ticks delayed a 200 Hz thread 5.1 ms; at 0.2 ms, 0.7 ms). Only
#: then: kept for the whole run, it slowed the controller's round trip in ``motionmesh bench``
#: (p50 1.30 against 1.09 ms, p99 6.1 against 5.4, three pairs side by side).
SWITCH_INTERVAL_S = 0.0002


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


@contextlib.contextmanager
def yielding_to_the_loop():
    """A short GIL switch interval (:data:`SWITCH_INTERVAL_S`) during the block, for a side
    thread's long work (preparing a model) beside a real-time loop; restored afterwards."""
    switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        yield
    finally:
        sys.setswitchinterval(switch)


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


class LatenessHistogram:
    """Durations counted in fixed bins (``bin_s`` wide up to ``max_s``, one overflow bin), so
    that percentiles over a run of hours cost a fixed few kB and an O(1) add per period."""

    def __init__(self, bin_s: float = 1e-5, max_s: float = 0.1):
        import numpy as np

        self.bin_s = float(bin_s)
        self.counts = np.zeros(int(round(max_s / bin_s)) + 1, dtype=np.int64)
        self.n = 0
        self.max_s = 0.0

    def add(self, seconds: float) -> None:
        index = int(seconds / self.bin_s) if seconds > 0 else 0
        self.counts[min(index, len(self.counts) - 1)] += 1
        self.n += 1
        if seconds > self.max_s:
            self.max_s = seconds

    def percentile_s(self, q: float) -> float:
        """The upper edge of the bin holding the ``q``-th percentile (within ``bin_s``); the
        largest value seen if it falls in the overflow bin."""
        import numpy as np

        if self.n == 0:
            return float("nan")
        index = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.n))
        return self.max_s if index >= len(self.counts) - 1 else min((index + 1) * self.bin_s, self.max_s)

    def count_over(self, seconds: float) -> int:
        """How many values were at least ``seconds`` (to within a bin)."""
        return int(self.counts[min(int(seconds / self.bin_s), len(self.counts) - 1):].sum())

    def summary_ms(self) -> dict:
        """{"p50", "p99", "max", "n"} in ms (None for the percentiles before any count), and
        ``over_1ms`` / ``over_2.5ms``: how many reached 1 and 2.5 ms (half the 5 ms period: a
        stall that long on the command's path makes a miss likely)."""
        over = {"over_1ms": self.count_over(1e-3), "over_2.5ms": self.count_over(2.5e-3)}
        if self.n == 0:
            return {"p50": None, "p99": None, "max": None, "n": 0, **over}
        return {"p50": self.percentile_s(50) * 1e3, "p99": self.percentile_s(99) * 1e3, "max": self.max_s * 1e3,
                "n": self.n, **over}


class PeriodicClock:
    """Wakes every ``period_s`` on the monotonic clock (absolute deadlines: no drift) and counts
    how late each wake-up came (:attr:`lateness`). Fallen more than ``overrun_periods`` behind,
    it restarts from now instead of catching up in a burst (:attr:`overruns`). The robot
    bridge's paced loop and the benchmark's bare loop are this same clock."""

    def __init__(self, period_s: float, overrun_periods: int = 10):
        import time

        self.period_s = float(period_s)
        self.overrun_s = overrun_periods * self.period_s
        self.lateness = LatenessHistogram()
        self.overruns = 0
        self.wakeups = 0
        #: the latest wake-up, s, and which one it was (1 = the first)
        self.worst_s, self.worst_wakeup = 0.0, 0
        self._now = time.monotonic
        self._sleep = time.sleep
        self._next: float | None = None

    def wait(self) -> float:
        """Sleep until the next boundary; returns how late this wake-up is, s (the first call
        returns at once and starts the clock)."""
        now = self._now()
        if self._next is None:
            self._next = now
        elif self._next > now:
            self._sleep(self._next - now)
            now = self._now()
        late = now - self._next
        self.lateness.add(late)
        self.wakeups += 1
        if late > self.worst_s:
            self.worst_s, self.worst_wakeup = late, self.wakeups
        if late > self.overrun_s:
            self.overruns += 1
            self._next = now
        self._next += self.period_s
        return late


def bare_loop_lateness(period_s: float, duration_s: float, priority: bool = True) -> dict:
    """A loop that only sleeps on :class:`PeriodicClock` for ``duration_s``: the floor a
    service's loop is compared to on the same machine at the same time. Returns the lateness
    summary (ms), the overruns and the priority it ran at."""
    # one above the services' loops: the floor is what the machine's timers and load give a
    # sleeping loop, not a wait behind our own real-time threads (at equal SCHED_FIFO priority
    # it queued behind the bridge's physics and the controller's tick: p50 1.3 ms late)
    label = raise_priority(REALTIME_PRIORITY + 1) if priority else "normal"
    clock = PeriodicClock(period_s)
    for _ in range(int(round(duration_s / period_s))):
        clock.wait()
    return {"lateness_ms": clock.lateness.summary_ms(), "overruns": clock.overruns, "priority": label}
