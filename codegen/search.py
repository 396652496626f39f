"""Arrival-time search for models whose A is not nilpotent (no stationarity polynomial).

dc/dt is evaluated in closed form on a geometric grid in s = t / T over [1e-9, 1] (96
points; when the control energy dominates, t* can be many decades below T; T is the bound of
codegen.roots). The cells where dc/dt goes from negative to non-negative hold the local
minima of c: when there are at most EXP_FEW of them only those are refined (false position
alternating with bisection), otherwise every cell. This finds every minimum separated from
the next stationary point by at least one grid cell (a factor 1.25 in t); a pair of roots
closer than that can be missed.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from codegen.roots import assemble, select_min, upper_bound

EXP_GRID = 96     # geometric grid in s = t / T over [EXP_S_MIN, 1] (ratio 1.25 per cell)
EXP_S_MIN = 1e-9
FALSI_ITER = 12   # alternating bisection / false-position steps per grid cell
EXP_FEW = 3        # local minima of c refined without the all-cells fallback


def _falsi(f, a, b, fa, fb, iters):
    """Root of f in [a, b] if f(a) f(b) <= 0 (else a): false position alternating with
    bisection, so the bracket at least halves every two steps."""
    has = fa * fb <= 0
    lo, hi, flo, fhi = a, b, fa, fb
    for i in range(iters):
        x = (lo + hi) / 2
        if i % 2:
            xs = (lo * fhi - hi * flo) / (fhi - flo)
            x = ca.if_else(ca.logic_and(xs > lo, xs < hi), xs, x)
        fx = f(x)
        same = fx * flo > 0
        lo, flo = ca.if_else(same, x, lo), ca.if_else(same, fx, flo)
        hi, fhi = ca.if_else(same, hi, x), ca.if_else(same, fhi, fx)
    x = ca.if_else(ca.fabs(flo) < ca.fabs(fhi), lo, hi)
    return ca.if_else(has, x, a)


def _refine_function(dcost_fn, n_x0, n_target) -> ca.Function:
    """SX (x0, target, T, sa, sb, ga, gb) -> root in s of dc/dt(T s) in [sa, sb] (values
    ga, gb at the ends), or sa."""
    x0, xt = ca.SX.sym("x0", n_x0), ca.SX.sym("target", n_target)
    big_t, sa, sb, ga, gb = (ca.SX.sym(v) for v in ("T", "sa", "sb", "ga", "gb"))
    g = lambda s_: dcost_fn(x0, xt, big_t * s_)[1]
    return ca.Function("refine", [x0, xt, big_t, sa, sb, ga, gb],
                       [_falsi(g, sa, sb, ga, gb, FALSI_ITER)])


def _search_branch(name, fns, refine, n_x0, n_target, few: bool) -> ca.Function:
    """(x0, target, T, g) -> (t, cost), g = dc/dt on the grid. few: refine only the first
    EXP_FEW cells where dc/dt goes from negative to non-negative (the local minima of c);
    otherwise every cell."""
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    big_t, g = ca.MX.sym("T"), ca.MX.sym("g", 1, EXP_GRID)
    grid = ca.DM(np.geomspace(EXP_S_MIN, 1.0, EXP_GRID)).T
    ga, gb, sa, sb = g[:, :-1], g[:, 1:], grid[:, :-1], grid[:, 1:]
    if few:
        cross = ca.logic_and(ga < 0, gb >= 0)
        rank = ca.cumsum(cross, 1)
        picks = [ca.logic_and(cross, rank == k + 1) for k in range(EXP_FEW)]
        valid = [ca.sum2(m) > 0 for m in picks]
        pick = lambda v, m, ok: ca.if_else(ok, ca.sum2(m * v), 1)
        sa, sb = (ca.horzcat(*[pick(v, m, ok) for m, ok in zip(picks, valid)])
                  for v in (sa, sb))
        ga, gb = (ca.horzcat(*[ca.sum2(m * v) for m in picks]) for v in (ga, gb))
    k = sa.numel()
    s = refine.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), big_t, sa, sb, ga, gb)
    t = s * big_t
    c = fns.cost.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), t)
    return ca.Function(f"{name}_{'few' if few else 'all'}", [x0, xt, big_t, g],
                       select_min(c, [t, c]))


def optimal_time_search(name, fns, dcost_fn: ca.Function, n_x0: int,
                        n_target: int) -> ca.Function:
    """Same contract for non-polynomial costs: dc/dt on a geometric grid in s = t / T, then
    bracketed refinement of the cells holding local minima of c (see the module doc)."""
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    t0, big_t = upper_bound(fns.cost, x0, xt)
    grid = ca.DM(np.geomspace(EXP_S_MIN, 1.0, EXP_GRID)).T
    k = EXP_GRID
    g = fns.value.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), grid * big_t)[1]
    count = ca.sum2(ca.logic_and(g[:, :-1] < 0, g[:, 1:] >= 0))
    refine = _refine_function(dcost_fn, n_x0, n_target)
    few, full = (_search_branch(name, fns, refine, n_x0, n_target, f) for f in (True, False))
    switch = ca.Function.conditional(f"{name}_switch", [few], full)
    tr, cr = switch(count > EXP_FEW, x0, xt, big_t, g)
    return assemble(name, fns, x0, xt, t0, big_t, tr, cr)
