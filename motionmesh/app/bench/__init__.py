"""``motionmesh bench``: how fast the controller tick, learning and the physics run, measured
side by side in one run on this machine, with pink's IK as the peer of the tick.

Figures are medians and percentiles of many repeats, never single timings, and never
asserted in tests. What is compared (our tick and pink's; the scaling's sizes) runs interleaved,
in round-robin blocks within one loop, so that the shared machine's changing load hits them
alike: compare only within one run.
:func:`run_bench` returns the JSON document; :func:`format_table` prints it for a person.
"""

from __future__ import annotations

from motionmesh.app.bench.suite import format_table, run_bench

__all__ = ["format_table", "run_bench"]
