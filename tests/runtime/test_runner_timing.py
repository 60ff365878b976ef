"""Issue 24 (Low): ``hydromodal serve`` CPU crept 11 -> 18 % over 3 min with the panel
open and idle.  Every status frame (25 per second per stream, and each ``/api/status``)
took the loop timing's summary: a list of up to 20 000 block wall times, sliced, copied
and sorted for its p99, so a frame's cost grew with the blocks run (100 per second).
Now the timing keeps a fixed ring and computes its summary once per block."""

from __future__ import annotations

import numpy as np
import pytest

from hydromodal.runtime import runner
from hydromodal.runtime.runner import LoopTiming


def test_block_times_are_a_bounded_ring_and_the_mean_is_over_the_whole_run():
    t = LoopTiming()
    for k in range(60_000):  # 10 minutes of 100 blocks/s
        t.add_block(50, 1e-3 if k < 30_000 else 2e-3)
    assert np.asarray(t.block_wall_s).size <= 1000  # bounded whatever the run's length
    s = t.summary()
    assert s["blocks"] == 60_000 and s["ticks"] == 3_000_000
    # 1.5 ms per block of 50 ticks on average over the run (it read 6.7 us: the sum of
    # the last 10 000 blocks over every tick)
    assert s["mean_tick_us"] == pytest.approx(30.0, rel=1e-9)
    assert s["p99_block_ms"] == pytest.approx(2.0)  # the recent blocks


def test_summary_is_computed_once_per_block(monkeypatch):
    calls = []
    real = np.percentile

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(runner.np, "percentile", counting)
    t = LoopTiming()
    t.add_block(50, 1e-3)
    first = t.summary()
    for _ in range(100):  # every client's frame between two blocks
        assert t.summary() == first
    assert len(calls) == 1
    t.add_block(50, 3e-3)
    assert t.summary()["p99_block_ms"] > first["p99_block_ms"] and len(calls) == 2
    t.late(1.0, 0.01)  # an overrun is seen at once, not at the next block
    assert t.summary()["overruns"] == 1
