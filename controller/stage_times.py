"""Where a state's time goes inside the controller's process, stage by stage (issue 25).

The tick thread stamps each state it answers with ``time.perf_counter_ns`` (CLOCK_MONOTONIC on
Linux, one clock for every process of the machine, so a peer's own stamps line up with them):

* ``received``: the state's sample out of the subscriber's ring (``recv`` returned);
* ``decoded``: the state decoded (:func:`motionmesh.wire.decode_state`);
* ``ticked``: :meth:`controller.core.ControllerCore.tick` returned its command;
* ``encoded``: the command encoded;
* ``put``: Zenoh's ``put`` of the command returned.

It only appends one tuple per state to a bounded deque (no lock, no I/O); the side thread counts
them into a histogram per stage (:class:`motionmesh.realtime.LatenessHistogram`: an O(1) add, no
sort, over the whole run), and the telemetry carries their percentiles (``stages_ms``) and the
newest stamps (``stamps``, for a peer that joins them with its own send and receive times by seq).
"""

from __future__ import annotations

import collections

from motionmesh.realtime import LatenessHistogram

#: The stages, each from the stamp before it: (name, index of its start stamp, of its end stamp)
#: in a stamp tuple (seq, received, decoded, ticked, encoded, put).
STAGES = (("decode", 1, 2), ("tick", 2, 3), ("encode", 3, 4), ("put", 4, 5), ("in_process", 1, 5))
#: The newest stamp tuples a telemetry message carries at most (10 Hz telemetry, 200 Hz states).
STAMPS_PER_MESSAGE = 40


class StageTimes:
    """Each stage's durations over the run, and the newest stamps (the side thread's)."""

    def __init__(self):
        self.histograms = {name: LatenessHistogram(bin_s=2e-6, max_s=0.02) for name, _, _ in STAGES}
        self.newest: collections.deque = collections.deque(maxlen=STAMPS_PER_MESSAGE)

    def add(self, stamps: tuple) -> None:
        """One state's ``(seq, received, decoded, ticked, encoded, put)``, ns."""
        for name, start, end in STAGES:
            self.histograms[name].add((stamps[end] - stamps[start]) * 1e-9)
        self.newest.append(stamps)

    def summary(self) -> dict:
        """``{stage: {"p50", "p99", "max", "n", ...}}`` in ms (to within 2 µs; past 20 ms, the max seen)."""
        return {name: histogram.summary_ms() for name, histogram in self.histograms.items() if histogram.n}

    def take_newest(self) -> list[list[int]]:
        """The stamps added since the last call (at most :data:`STAMPS_PER_MESSAGE`), oldest first."""
        taken = [list(stamps) for stamps in self.newest]
        self.newest.clear()
        return taken
