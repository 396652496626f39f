"""The cell bound of the certified tf search (stable and oscillating models with table
probes; codegen/walk_cells.py has the proof): a lower bound of the cost on a span of the
table's grid from one table energy at its upper end, and the trim of an interval's ends by
it. The same steps as the generated C ``kr_trim`` (codegen/walk_cells_c.py)."""
from __future__ import annotations

import bisect
import math

import numpy as np

from kinorrt.steering.reach import _level, _norm

EPS = 2.0 ** -52


class Cells:
    """The cell bound of one candidate (x0, xt) over the table `tab` (a walk._Table) with the
    walk parameters p (its "tab" has "cells": s1_m, s2_m per grid time, and "cell_run")."""

    def __init__(self, tab, p: dict, x0, xt, v0, stats: dict):
        self.tab, self.x0, self.xt, self.v0, self.stats = tab, x0, xt, v0, stats
        self.cs, self.run = p["tab"]["cells"], p["tab"]["cell_run"]
        self.second = bool(p["tab"].get("cell_second", False))
        self.nl, self.nr, self.kmin = p["ntab"], p["ntab_r"], p["kmin"]
        self.pr = p.get("probe_rel", 0.0)
        A, na = np.asarray(p["A"], dtype=float), p["a_norm"]
        # |A v0| raised by its rounding
        self.av0 = A @ v0
        self.nav0 = _norm(self.av0) + 1e-14 * na * _norm(v0)
        # the second-order remainder's data: |A^2 v0| raised by its rounding, and the
        # allowance of u2 = F_r A v0 for the rounding of A v0 (times s2)
        self.na2 = _norm(A @ self.av0) + 1e-14 * na * self.nav0
        self.dav0 = 1e-14 * na * _norm(v0)
        # ... and of u2's own rounding (times s1 >= sqrt(lmax(W)) ||F_r||_2)
        self.du2 = 2.0 * len(v0) ** 1.5 * EPS * self.nav0

    def data(self, m: int) -> tuple:
        """(E, be, ga, sigma*, q*, n2) at grid time m: E = ||r||_W^2, be = u^T W r,
        ga = u^T W u (r the residual, u = F_r v0, W = W_r there), the unconstrained minimum
        q* of E + 2 sigma be + sigma^2 ga at sigma* (inf: none at sigma > 0) and n2 >=
        ||F_r A v0||_W (inf without cell_second)."""
        self.stats["cells"] = self.stats.get("cells", 0) + 1
        tab = self.tab
        F, W = tab.F[m], tab.W[m]
        r = self.xt - tab.g[m] - F @ self.x0
        u = F @ self.v0
        kr, ku = W @ r, W @ u
        E, be, ga = float(r @ kr), float(u @ kr), float(u @ ku)
        n2 = self._n2(F, W, m) if self.second else math.inf
        if ga > 0 and be < 0:
            return E, be, ga, -be / ga, E - be * be / ga, n2
        return E, be, ga, math.inf, E, n2

    def _n2(self, F, W, m: int) -> float:
        """||F_r A v0||_W raised by its rounding (an upper bound of the exact one)."""
        u2 = F @ self.av0
        g2 = float(u2 @ (W @ u2))
        s1, s2 = self.cs[m]
        nr = len(u2)
        g2 = g2 if g2 > 0 else 0.0
        err = 2.0 * (nr + 2) * EPS * math.sqrt(nr) * s1 * s1 * float(u2 @ u2)
        return math.sqrt(g2 + err) * (1.0 + 1e-12) + s2 * self.dav0 + self.du2 * s1

    def bound(self, dat: tuple, j: int, m: int) -> float:
        """The lower bound of J on [t_j, t_m] (j < m) from grid time m's data:
        t_j + (1 - PROBE_REL) max(0, sqrt(q) - rem)^2, q = min_{0 <= sigma <= D}
        ||r + sigma u||_W^2 lowered by its rounding, rem = D^2 / 2 min(s1 N_r(D),
        s2 N_l(D)) |A v0|, D = t_m - t_j; with cell_second also rem = D^2 (||u2||_W / 2 +
        D / 6 s2 N_l(D) |A^2 v0|) where that is smaller (codegen/walk_cells.py)."""
        grid = self.tab.grid
        E, be, ga, smin, qmin, n2 = dat
        d = grid[m] - grid[j]
        z = 0.0
        if E == E:
            q = qmin if smin < d else min(E, E + 2.0 * d * be + d * d * ga)
            q -= 16.0 * EPS * (E + 2.0 * d * abs(be) + d * d * abs(ga))
            if q > 0:
                s1, s2 = self.cs[m]
                k = _level(d, self.kmin, len(self.nl))
                sq = math.sqrt(q)
                z = max(0.0, sq - 0.5 * d * d * min(s1 * self.nr[k],
                                                    s2 * self.nl[k]) * self.nav0)
                # the second-order remainder: the exact sigma^2 term, a cubic remainder
                if self.second:
                    z2 = sq - d * d * (0.5 * n2 + d / 6.0 * s2 * self.nl[k] * self.na2)
                    if z2 > z:         # (not when NaN: a row without a bound)
                        z = z2
        return grid[j] + (1.0 - self.pr) * z * z

    def _back(self, dat, m: int, dmax: int, hint: int, thr: float) -> int:
        """The largest D <= dmax with the span [t_m-D, t_m] above thr (0: none): doubling up
        from the hint (the side's last span) while it holds, else bisection below it (the
        bound only decreases as the span grows)."""
        ok = lambda D: self.bound(dat, m - D, m) > thr      # noqa: E731
        d = min(max(hint, 1), dmax)
        if d < 1:
            return 0
        if ok(d):
            good, bad = d, dmax + 1
            while 2 * good <= dmax:
                if not ok(2 * good):
                    bad = 2 * good
                    break
                good *= 2
            if bad == dmax + 1 and good < dmax:
                if ok(dmax):
                    return dmax
                bad = dmax
        else:
            good, bad = 0, d
        while bad - good > 1:
            mid = (good + bad) // 2
            if ok(mid):
                good = mid
            else:
                bad = mid
        return good

    def trim(self, lo: float, hi: float, thr: float) -> tuple:
        """(lo, hi, lo moved, hi moved): the interval without the spans at its ends that the
        bound proves above thr. The lower end tries the span up to the grid time a step of
        cells above it (the step doubled after each success; a failure ends that side), the
        upper end steps down span by span, each the longest one grid time's data proves,
        until one is shorter than cell_run cells (the anchors then take over)."""
        grid, last = self.tab.grid, self.tab.ng - 1
        mlo = mhi = False
        jf = last + 1                                   # the lower side's failed cell
        j = bisect.bisect_right(grid, lo) - 1          # grid[j] <= lo < grid[j + 1]
        if 0 <= j < last:
            top = min(bisect.bisect_left(grid, hi), last)   # grid[top] >= hi (or the last)
            step = 1
            while lo < hi and j < top:
                m = min(j + step, top)
                if self.bound(self.data(m), j, m) > thr:
                    lo, j, step, mlo = grid[m], m, 2 * step, True
                else:
                    jf = j if step == 1 else jf
                    break
        m = bisect.bisect_left(grid, hi)                # grid[m - 1] < hi <= grid[m]
        if 0 < m <= last:
            # spans from at least grid[bot] <= lo, above the lower side's failed cell
            bot = max(bisect.bisect_right(grid, lo) - 1, 0, jf + 1 if jf <= last else 0)
            D = 1
            while lo < hi and m > bot:
                D = self._back(self.data(m), m, m - bot, D, thr)
                if D == 0:
                    break
                hi, m, mhi = grid[m - D], m - D, True
                if D < self.run:       # a short span: the anchors take over
                    break
        return lo, hi, mlo, mhi
