"""The scaled frame's second-order bound (kinorrt/steering/walk_second.py, codegen/
walk_frame.py) against the independent reference's cost on dense grids, on the cart-pole
and on unstable models not in the repository: the bound never exceeds J, on either side of
an anchor, at every growth level; its curvature is J''(b)."""
import math
import warnings

import numpy as np
import pytest

from kinorrt.steering import walk, walk_second
from kinorrt.steering.reach import _level
from frame_models import frame_search, random_pairs

FAST = [("cartpole_upright", "fixed"), ("pendulum_up", "pff"), ("mixed6", "fixed")]
SLOW = [("cartpole_upright", "pff"), ("pendulum_up", "fixed"), ("spiral_up", "fixed"),
        ("mixed6", "pff")]
CASES = FAST + [pytest.param(*c, marks=pytest.mark.slow) for c in SLOW]


def _anchor(p, ft, row, t, x0, xt):
    A, BRB, c = (np.asarray(p[k]) for k in ("A", "BRB", "c"))
    v0 = A @ x0 + c
    J, g, P, p1, gam, ext, e0, e1 = ft.probe(row(t)[0], t, x0, xt, v0, ft.Vi @ v0, BRB)
    return J, g, (t, J, g, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) + tuple(ext) + (e0,)


def _minimum(ref, kind, x0, xt):
    """The reference's global minimum over a dense log grid (refined by golden section)."""
    grid = np.geomspace(0.05, 200.0, 1200)
    c = ref.costs(kind, x0[None], xt[None], grid)[0]
    j = int(np.nanargmin(c))
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
    f = lambda t: ref.costs_at(kind, x0[None], xt[None], np.array([t]))[0]   # noqa: E731
    g = (math.sqrt(5) - 1) / 2
    for _ in range(40):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        if f(a) < f(b):
            hi = b
        else:
            lo = a
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("name,kind", CASES)
def test_second_order_bound_is_below_the_cost(name, kind):
    """phi0 + c1 s + c2 s^2 - c3 s^3 <= J(b +- s) for s in [0, h] (400 points per level and
    side), with anchors at the global minimum, near it and far from it."""
    ref, p, row = frame_search(name, kind)
    ft = walk._FTable(p)
    rng = np.random.default_rng(21)
    x0, tg = random_pairs(ref, kind, 2, rng)
    kmin, nt = p["kmin"], len(p["frame"]["ntab_s"])
    checked = 0
    for i in range(2):
        xt = np.asarray(tg[i], float)
        tm = _minimum(ref, kind, x0[i], xt)
        for b in (tm, tm * 1.01, tm * 0.97, tm * 1.3, tm * 0.5, 0.3 * tm + 0.05):
            J, g, anc = _anchor(p, ft, row, b, x0[i], xt)
            phi0 = anc[30]
            assert phi0 <= J * (1 + 1e-12)
            for side in (1, -1):
                hs = [h for h in (1e-3 * b, 1e-2 * b, 0.05 * b, 0.3 * b)
                      if side > 0 or h < b]
                ss = [np.linspace(0.0, h, 150) for h in hs]
                truth = ref.costs(kind, x0[i][None], xt[None], b + side * np.concatenate(ss))[0]
                for j, h in enumerate(hs):
                    c = walk_second._coeffs(anc, side, h, p)
                    if c is None or not all(math.isfinite(v) for v in c):
                        continue
                    s = ss[j]
                    bound = phi0 + s * (c[0] + s * (c[1] - s * c[2]))
                    tr = truth[150 * j:150 * (j + 1)]
                    ok = np.isfinite(tr)
                    assert np.all(bound[ok] <= tr[ok] + 1e-9 * np.abs(tr[ok])), \
                        (b, side, h, float(np.max(bound[ok] - tr[ok])))
                    checked += 1
    assert checked > 30


@pytest.mark.parametrize("name,kind", CASES)
def test_second_order_curvature_is_the_cost_s(name, kind):
    """The bound's quadratic coefficient is J''(b) / 2 (finite differences of the reference):
    e = W (w1 + YG^T kappa) is the derivative of the scaled costate."""
    ref, p, row = frame_search(name, kind)
    # the raw curvature (no rounding allowance: frame_rel 0)
    p = dict(p, frame=dict(p["frame"], frame_rel=0.0))
    ft = walk._FTable(p)
    rng = np.random.default_rng(5)
    x0, tg = random_pairs(ref, kind, 2, rng)
    for i in range(2):
        xt = np.asarray(tg[i], float)
        b = _minimum(ref, kind, x0[i], xt)
        _, _, anc = _anchor(p, ft, row, b, x0[i], xt)
        d = 0.01 * b
        c = ref.costs(kind, x0[i][None], xt[None], b + d * np.arange(-2.0, 3.0))[0]
        # Richardson on the steps d and 2 d (fourth order; the reference's 1e-10 rounding
        # over d^2 is ~1e-6 of the curvature)
        f1 = (c[1] - 2 * c[2] + c[3]) / d ** 2
        f2 = (c[0] - 2 * c[2] + c[4]) / (2 * d) ** 2
        fd = (4 * f1 - f2) / 3
        assert abs(anc[32] - fd) <= 1e-5 * abs(fd) + 1e-8 * c[2] / d ** 2, (anc[32], fd)


@pytest.mark.parametrize("name,kind", FAST[:2] + [pytest.param(*SLOW[0],
                                                               marks=pytest.mark.slow)])
def test_second_order_reach_keeps_the_cost_above_the_threshold(name, kind):
    """Every t within the second-order reach of an anchor, on either side, has J(t) > thr."""
    ref, p, row = frame_search(name, kind)
    ft = walk._FTable(p)
    rng = np.random.default_rng(9)
    x0, tg = random_pairs(ref, kind, 2, rng)
    checked = 0
    for i in range(2):
        xt = np.asarray(tg[i], float)
        tm = _minimum(ref, kind, x0[i], xt)
        for b in (tm, tm * 1.02, tm * 0.9):
            J, g, anc = _anchor(p, ft, row, b, x0[i], xt)
            for frac in (1e-8, 1e-5, 1e-2):
                thr = J * (1 - frac)
                for side in (1, -1):
                    r = walk_second.reach_second(anc, side, 0.5 * b, thr, p)
                    if not r > 0:
                        continue
                    s = b + side * np.linspace(0.0, r, 300)
                    truth = ref.costs(kind, x0[i][None], xt[None], s)[0]
                    assert np.all(truth > thr - 1e-9 * J), (b, frac, side, r)
                    checked += 1
    assert checked > 10


def test_the_far_grid_snaps_to_its_nearest_point():
    """The scaled frame's table continues geometrically beyond the uniform part (the
    cart-pole's minima lie at 1-130 s): the grid lookup finds the nearest point there."""
    _, p, _ = frame_search("cartpole_upright", "fixed")
    tab = walk._Table(p["tab"], p["n"], frame=True)
    grid = np.asarray(tab.grid)
    assert grid[-1] > 130.0 and np.all(np.diff(grid) > 0)
    for b in (8.0, 31.7, 99.9, 130.0, 200.0):
        j = tab.snap(0.0, 1e9, b)
        assert j == int(np.argmin(np.abs(grid - b))), (b, j)
    j = tab.snap(99.0, 99.3, 99.1)          # no grid point strictly inside
    assert j == -1 or 99.0 < grid[j] < 99.3


@pytest.mark.parametrize("name,kind", [("pendulum_up", "pff")] + [
    pytest.param(*c, marks=pytest.mark.slow) for c in
    (("pendulum_up", "fixed"), ("mixed6", "fixed"), ("mixed6", "pff"), ("spiral_up", "fixed"))])
def test_frame_search_finds_the_global_minimum_of_new_models(name, kind):
    """The certified search with the scaled frame (both bounds) returns the reference's
    global minimum on unstable models not in the repository."""
    ref, p, row = frame_search(name, kind)
    rng = np.random.default_rng(31)
    x0, tg = random_pairs(ref, kind, 3, rng)
    for i in range(3):
        tf, certified = walk.walk(row, x0[i], p, tg[i])
        assert certified
        c = ref.costs_at(kind, x0[i:i + 1], tg[i:i + 1], np.array([tf]))[0]
        grid = ref.search_grid(float(c) * 1.01)
        best = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], grid).min(1)[0]
        if not c <= best * (1 + 1e-6):
            best = min(best, ref.brute_force(kind, x0[i:i + 1], tg[i:i + 1], grid=grid)[1][0])
        assert c <= best * (1 + 1e-6) + 1e-12, (i, tf, c, best)


def test_second_order_coefficients_overflow_without_a_warning():
    """A long left cell of the cart-pole: the backward growth e^{Au h} overflows; the
    coefficients are then not finite (the level is skipped), without numpy's overflow
    RuntimeWarning when h and the anchor's values are numpy scalars (the reference's times)."""
    ref, p, row = frame_search("cartpole_upright", "fixed")
    ft = walk._FTable(p)
    x0, tg = random_pairs(ref, "fixed", 1, np.random.default_rng(21))
    b = np.float64(126.78)
    anc = _anchor(p, ft, row, b, x0[0], np.asarray(tg[0], float))[2]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = walk_second._coeffs(anc, -1, np.float64(0.3) * b, p)
    assert c is None or not all(math.isfinite(v) for v in c)
    assert all(math.isfinite(v) for v in walk_second._coeffs(anc, -1, 1e-3 * b, p))
