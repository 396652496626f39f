"""`kinorrt bench planner --cpu-marks`: best cost at process-CPU-time marks, and the list
flag it parses."""
import argparse

import pytest

from kinorrt.bench.planner import cpu_anytime
from kinorrt.flags import float_list


def test_cpu_marks_give_non_increasing_costs():
    lines = []
    rows = cpu_anytime(["di2d"], ["kino"], 2, [0.1, 0.05], out=lines.append)
    early, late = rows[("di2d", "kino")]        # marks sorted: 0.05 then 0.1 CPU-s
    assert len(early) == len(late) == 2
    assert all(b <= a for a, b in zip(early, late))
    assert "0.05 CPU-s" in lines[0] and lines[1].startswith("di2d")


def test_float_list():
    assert float_list("1, 3,10") == [1.0, 3.0, 10.0]
    for bad in ("1,-3", "a", ","):
        with pytest.raises(argparse.ArgumentTypeError, match="expected"):
            float_list(bad)


def test_progress_sampler_keeps_a_new_best_within_its_bin():
    """One sample per bin: the first call, replaced by a later one in the bin with a lower
    best cost (a new best must not wait for the next bin)."""
    from kinorrt.bench.run import ProgressSampler
    s = ProgressSampler(3600.0)                  # every call lands in the first bin
    s(1, 1, float("inf"))
    s(2, 2, 5.0)
    s(3, 3, 6.0)                                 # not lower: kept out
    assert len(s.samples) == 1 and s.samples[0][1:] == (5.0, 2, 2)


def test_scale_rows_and_the_cpu_time_to_n():
    """`scale` of the converging planner: one row per size (marginal us/node, radius,
    candidates, best cost, CPU us/node, CPU-s from the start to n), the CPU time growing
    with n, and a memory figure."""
    from kinorrt.bench.planner import scale
    lines = []
    rows, rss = scale([200, 400], planner_name="kino-informed", out=lines.append)
    assert [r[0] for r in rows] == [200, 400]
    assert all(r[1] > 0 and r[5] > 0 and r[2] > 0 for r in rows)
    assert 0 < rows[0][6] < rows[1][6]
    assert "CPU-s from the start to n" in lines[0] and "B/node" in lines[-2]
