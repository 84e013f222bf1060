"""The 200 Hz loops' clock and the histogram their percentiles come from."""

import numpy as np
import pytest

from motionmesh.realtime import LatenessHistogram, PeriodicClock


def test_the_histogram_percentiles_match_numpys_within_a_bin():
    rng = np.random.default_rng(0)
    values = rng.gamma(2.0, 2e-4, size=20000)  # 0.4 ms mean, a long tail
    histogram = LatenessHistogram(bin_s=1e-5)
    for value in values:
        histogram.add(value)
    summary = histogram.summary_ms()
    assert summary["n"] == 20000 and summary["max"] == pytest.approx(values.max() * 1e3)
    for q in (50, 99):
        assert abs(summary[f"p{q}"] - np.percentile(values, q) * 1e3) <= 0.01 + 1e-9


def test_a_value_beyond_the_histograms_range_is_its_maximum():
    histogram = LatenessHistogram(bin_s=1e-5, max_s=1e-3)
    for value in (1e-4, 5.0):
        histogram.add(value)
    assert histogram.percentile_s(100) == 5.0 and histogram.summary_ms()["max"] == 5000.0
    assert LatenessHistogram().summary_ms() == {"p50": None, "p99": None, "max": None, "n": 0,
                                                "over_1ms": 0, "over_2.5ms": 0}


def test_the_histogram_counts_the_values_over_a_threshold():
    histogram = LatenessHistogram(bin_s=1e-5)
    for value in (1e-4, 9e-4, 1.2e-3, 3e-3, 0.5):
        histogram.add(value)
    summary = histogram.summary_ms()
    assert summary["over_1ms"] == 3 and summary["over_2.5ms"] == 2


class _FakeTime:
    """A monotonic clock that advances only by sleeping (and by ``work``)."""

    def __init__(self):
        self.now = 100.0

    def monotonic(self):
        return self.now

    def sleep(self, seconds):
        self.now += seconds + 2e-5  # every wake-up 20 us late


def test_the_clock_keeps_absolute_deadlines_and_counts_lateness_and_overruns():
    fake = _FakeTime()
    clock = PeriodicClock(0.005, overrun_periods=10)
    clock._now, clock._sleep = fake.monotonic, fake.sleep
    clock.wait()
    for _ in range(100):
        fake.now += 0.001  # a millisecond of work per period
        clock.wait()
    # 20 us late every time, and the deadlines did not drift by the lateness
    assert fake.now == pytest.approx(100.0 + 100 * 0.005 + 2e-5)
    assert clock.lateness.percentile_s(50) == pytest.approx(2e-5, abs=1e-5) and clock.overruns == 0
    fake.now += 0.2  # a stall of 40 periods: one overrun, then it restarts from now
    clock.wait()
    assert clock.overruns == 1
    stalled = fake.now
    clock.wait()
    assert fake.now == pytest.approx(stalled + 0.005 + 2e-5)


def test_a_realtime_loop_freezes_the_collector_and_a_side_thread_yields_the_gil_sooner():
    import gc
    import sys

    from motionmesh.realtime import SWITCH_INTERVAL_S, realtime_loop, yielding_to_the_loop

    before = sys.getswitchinterval()
    with realtime_loop():
        assert not gc.isenabled() and sys.getswitchinterval() == pytest.approx(before)
        with yielding_to_the_loop():
            assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL_S)
        assert sys.getswitchinterval() == pytest.approx(before)
    assert gc.isenabled()
