"""Issue 24 (Low): the idle panel's CPU creep.  Each stream frame asked ``Panel.since`` for
the rows after the client's last one and got them from a copy of the whole FIFO (up to
10 000 rows, filling over the first 50 s at 200 rows/s); now only the new rows are touched,
so a frame's work stays bounded by what it sends."""

from __future__ import annotations

from collections import deque

from hydromodal.config import RigConfig
from hydromodal.ui.panel import FIFO_SIZE, Panel


class CountingDeque(deque):
    """A deque that counts the rows any iteration hands out."""

    touched = 0

    def __iter__(self):
        for r in super().__iter__():
            CountingDeque.touched += 1
            yield r

    def __reversed__(self):
        for r in super().__reversed__():
            CountingDeque.touched += 1
            yield r


def _panel(tmp_path, rows):
    p = Panel(RigConfig(), runs_dir=tmp_path, realtime=False)
    p.fifo = CountingDeque(maxlen=FIFO_SIZE)
    for k in range(1, rows + 1):
        p.fifo.append((k, 0.0, k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
    p.seq = rows
    return p


def test_a_frame_touches_only_the_new_rows(tmp_path):
    p = _panel(tmp_path, FIFO_SIZE)  # the FIFO full: an hour's idle panel
    CountingDeque.touched = 0
    rows, last, remaining, lost = p.since(FIFO_SIZE - 8)
    assert [r[1] for r in rows] == [k * 1e-3 for k in range(FIFO_SIZE - 7, FIFO_SIZE + 1)]
    assert (last, remaining, lost) == (FIFO_SIZE, 0, False)
    assert CountingDeque.touched <= 8 + 64  # not the 10 000 rows of a copy
    CountingDeque.touched = 0
    assert p.since(FIFO_SIZE)[0] == []  # nothing new: next to nothing touched
    assert CountingDeque.touched <= 64


def test_since_keeps_its_answers(tmp_path):
    p = _panel(tmp_path, FIFO_SIZE + 500)  # 500 rows overwritten
    rows, last, remaining, lost = p.since(100, max_n=1000)  # fell behind the FIFO
    assert lost and len(rows) == 1000 and rows[0][1] == 501e-3 and last == 1500
    assert remaining == FIFO_SIZE + 500 - 1500
    rows, last, remaining, lost = p.since(0)  # a new client: from the oldest row kept
    assert not lost and rows[0][1] == 501e-3 and len(rows) == 5000 and last == 5500
    rows, last, remaining, lost = p.since(FIFO_SIZE + 400)
    assert not lost and len(rows) == 100 and remaining == 0
    empty = Panel(RigConfig(), runs_dir=tmp_path, realtime=False)
    assert empty.since(0) == ([], 0, 0, False)
