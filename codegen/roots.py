"""Global minimisation of the arrival time, as CasADi graphs that code-generate to C.

Upper bound. Every cost has the form c(t) = t + (something >= 0), so the global minimiser
t* satisfies t* <= c(t*) <= c(t0) for every t0 > 0. We evaluate c on a coarse geometric grid,
take T = the smallest value, and search (0, T] only; t0 itself stays a candidate.

Nilpotent A (polynomial stationarity condition p(t) of degree n). With s = t / T, the
polynomial q(s) = p(T s) is normalised and all its real roots in [0, 1] are isolated by the
*derivative cascade*: the single root of q^(n-1) splits [0, 1] into brackets on which q^(n-2)
is monotone, so each bracket holds at most one of its roots, found by safeguarded Newton
(Newton steps kept inside the shrinking sign-change bracket, bisection otherwise); those roots
bracket q^(n-3), and so on down to q itself. No root can hide between grid points, and
several positive roots (common) and narrow coasting minima are all found. The cost is then
evaluated directly (t + delta^T G^-1 delta, not the expanded polynomial) at every root and at
t0, and the smallest wins.

Other A (exponentials, no polynomial). dc/dt is evaluated in closed form on a geometric grid
in s over [1e-9, 1] (96 points; when the control energy dominates, t* can be many decades
below T), every sign-change bracket is refined (false position alternating with bisection on
dc/dt), and costs are compared as above. This finds every minimum separated from the next
stationary point by at least one grid cell (a factor 1.25 in t); a pair of roots closer than
that can be missed.
"""
from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

BOUND_GRID = tuple(10.0 ** k for k in range(-4, 7, 2))   # t0 candidates for the upper bound
INNER_ITER = 10     # safeguarded Newton steps per bracket on derivative levels
TOP_ITER = 16      # ... on q itself (the arrival-time roots)
DEEP_ITER = 10      # ... on levels more than NEAR_LEVELS below the top
NEAR_LEVELS = 2
S_MIN = 1e-12      # s below this is treated as "no interior root" (t would be ~0)
EXP_GRID = 96     # geometric grid in s = t / T over [EXP_S_MIN, 1] (ratio 1.25 per cell)
EXP_S_MIN = 1e-9
FALSI_ITER = 12   # alternating bisection / false-position steps per grid cell


def horner(coeffs, x):
    """sum_k coeffs[k] x^k (ascending), coeffs an SX/MX vector or list."""
    out = coeffs[len(coeffs) - 1] if isinstance(coeffs, list) else coeffs[coeffs.numel() - 1]
    size = len(coeffs) if isinstance(coeffs, list) else coeffs.numel()
    for k in range(size - 2, -1, -1):
        out = out * x + coeffs[k]
    return out


def _split(lo, hi):
    """Bisection point: geometric when the bracket spans more than a factor 8 (roots in t
    spread over decades, and s = t / T puts many close to 0), arithmetic otherwise."""
    geo = ca.sqrt(ca.fmax(lo, 1e-9 * hi) * hi)
    return ca.if_else(hi > 8 * lo, geo, (lo + hi) / 2)


def _safeguarded(f, df, a, b, fa, fb, iters):
    """Root of a monotone f on [a, b] when f(a) f(b) <= 0; otherwise return a.

    Newton steps kept inside the shrinking sign-change bracket, with a bisection whenever the
    Newton step would leave it or would not halve the step before last (Numerical Recipes'
    rtsafe rule), so slow convergence near clustered roots still shrinks the bracket; the
    bisection is geometric on wide brackets (see _split)."""
    has = fa * fb <= 0
    lo, hi, flo = a, b, fa
    x = _split(lo, hi)
    dxold = b - a
    dx = dxold
    for _ in range(iters):
        fx = f(x)
        dfx = df(x, fx)
        same = fx * flo > 0
        lo, hi, flo = ca.if_else(same, x, lo), ca.if_else(same, hi, x), \
            ca.if_else(same, fx, flo)
        xn = x - fx / dfx
        ok = ca.logic_and(ca.logic_and(xn > lo, xn < hi), ca.fabs(2 * fx) <= ca.fabs(dxold * dfx))
        dxold = dx
        dx = ca.if_else(ok, fx / dfx, (hi - lo) / 2)
        x = ca.if_else(fx == 0, x, ca.if_else(ok, xn, _split(lo, hi)))
    return ca.if_else(has, x, a)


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


@functools.lru_cache(maxsize=None)
def bracket_root_function(degree: int, iters: int) -> ca.Function:
    """SX function (q[degree+1], a, b) -> root of q in [a, b] (q monotone there)."""
    q = ca.SX.sym("q", degree + 1)
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    dq = [k * q[k] for k in range(1, degree + 1)]
    qs = [q[k] for k in range(degree + 1)]
    f = lambda x: horner(qs, x)
    df = lambda x, fx: horner(dq, x) if dq else ca.SX(1)
    r = _safeguarded(f, df, a, b, f(a), f(b), iters)
    return ca.Function(f"root_deg{degree}", [q, a, b], [r])


def _derivative_coeffs(b: ca.MX, order: int, degree: int) -> ca.MX:
    """Coefficients of the order-th derivative of sum_k b_k s^k, normalised."""
    scale_ = np.array([math.factorial(j + order) / math.factorial(j)
                       for j in range(degree - order + 1)])
    q = b[order:] * ca.DM(scale_)
    return q / (ca.mmax(ca.fabs(q)) + 1e-300)


def iterations(d: int, degree: int) -> int:
    """Newton steps for the bracket roots of the derivative level of degree d."""
    if d == degree:
        return TOP_ITER
    return INNER_ITER if d >= degree - NEAR_LEVELS else DEEP_ITER


def _descend(b: ca.MX, degree: int, pts: ca.MX, top_order: int) -> ca.MX:
    """Bracketed solves from derivative order top_order down to q itself: the sorted points
    pts (0, the roots of the level above, 1) bracket each level's roots. Returns the roots
    of q (pts without its ends when there is no level to solve)."""
    roots = pts[1:-1]
    for order in range(top_order, -1, -1):
        d = degree - order
        q = _derivative_coeffs(b, order, degree)
        nb = pts.numel() - 1
        fn = bracket_root_function(d, iterations(d, degree))
        roots = fn.map(nb)(ca.repmat(q, 1, nb), pts[:-1].T, pts[1:].T).T
        pts = ca.vertcat(0, roots, 1)
    return roots


def polynomial_roots(b: ca.MX, degree: int) -> ca.MX:
    """All real roots in [0, 1] of sum_k b_k s^k via the derivative cascade.

    Returns a column of `degree` points; a bracket without a root contributes its left end,
    so every returned point is a valid candidate and every root is among them."""
    return _descend(b, degree, ca.vertcat(0, 1), degree - 1)


SINGLE_ITER = 40   # safeguarded Newton steps when [0, 1] holds at most one root
TINY = 1e-12       # Bernstein coefficients this small (relative) count as sign changes
MAX_START = 4      # derivative orders tried as the cascade's starting level


def bernstein_matrix(degree: int) -> np.ndarray:
    """beta = M b: Bernstein coefficients on [0, 1] of sum_k b_k s^k."""
    return np.array([[math.comb(j, k) / math.comb(degree, k) if k <= j else 0.0
                      for k in range(degree + 1)] for j in range(degree + 1)])


def sign_changes(q: ca.MX, degree: int) -> ca.MX:
    """Descartes bound in Bernstein form: the number of roots of q in [0, 1] is at most the
    number of sign changes of its Bernstein coefficients. A coefficient within TINY of zero
    counts as a change on both sides, so rounding can only raise the count."""
    beta = ca.mtimes(ca.DM(bernstein_matrix(degree)), q)
    pos = beta >= 0
    tiny = ca.fabs(beta) <= TINY * ca.mmax(ca.fabs(beta))
    return ca.sum1(ca.fmax(ca.fabs(pos[1:] - pos[:-1]), ca.fmax(tiny[1:], tiny[:-1])))


@functools.lru_cache(maxsize=None)
def single_root_function(degree: int) -> ca.Function:
    """SX (q) -> the root of q in [0, 1] when there is at most one (else 0)."""
    q = ca.SX.sym("q", degree + 1)
    qs, dq = [q[k] for k in range(degree + 1)], [k * q[k] for k in range(1, degree + 1)]
    r = _safeguarded(lambda x: horner(qs, x), lambda x, fx: horner(dq, x), ca.SX(0), ca.SX(1),
                     q[0], ca.sum1(q), SINGLE_ITER)
    return ca.Function(f"single_root_deg{degree}", [q], [r])


def cascade_from(b: ca.MX, degree: int, start: int) -> ca.MX:
    """Roots in [0, 1] of sum b_k s^k when its start-th derivative has at most one root
    there: one single-root solve at that level, then bracketed solves down to q itself
    (start + 1 candidates; start = degree - 1 is the full derivative cascade)."""
    q = _derivative_coeffs(b, start, degree)
    pts = ca.vertcat(0, single_root_function(degree - start)(q), 1)
    return _descend(b, degree, pts, start - 1)


def _branch(name, cost_fn, n_x0, n_target, degree, start) -> ca.Function:
    """(x0, target, b, T) -> cost outputs (with tf first) at the best root candidate."""
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    b, big_t = ca.MX.sym("b", degree + 1), ca.MX.sym("T")
    s = cascade_from(b, degree, start) if start < degree - 1 else polynomial_roots(b, degree)
    t = ca.if_else(s > S_MIN, s, 1) * big_t
    k = t.numel()
    res = cost_fn.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), t.T)
    chosen = select_min(res[0], [t.T] + list(res))
    return ca.Function(f"{name}_from{start}", [x0, xt, b, big_t], chosen)


def roots_switch(name, cost_fn, x0, xt, b, big_t, degree) -> list[ca.MX]:
    """Best root candidate, choosing at run time the cheapest certified cascade.

    Starting level = the lowest derivative order k < MAX_START whose Bernstein coefficients
    change sign at most once (so q^(k) has at most one root in [0, 1] and the cascade may
    start there); otherwise the full derivative cascade. Only the chosen branch runs."""
    n_x0, n_t = x0.numel(), xt.numel()
    top = min(MAX_START, degree - 1)
    start = ca.MX(degree - 1)
    for k in range(top - 1, -1, -1):
        count = sign_changes(_derivative_coeffs(b, k, degree), degree - k)
        start = ca.if_else(count <= 1, k, start)
    branches = [_branch(name, cost_fn, n_x0, n_t, degree, k) for k in range(top)]
    full = _branch(name, cost_fn, n_x0, n_t, degree, degree - 1)
    if not branches:
        return full(x0, xt, b, big_t)
    switch = ca.Function.conditional(f"{name}_switch", branches, full)
    return switch(ca.fmin(start, top), x0, xt, b, big_t)


def select_min(costs: ca.MX, values: list[ca.MX]) -> list[ca.MX]:
    """For columns i, pick values[:, i] of the smallest finite cost (first on ties)."""
    best = costs[0]
    chosen = [v[:, 0] for v in values]
    for i in range(1, costs.numel()):
        better = costs[i] < best
        best = ca.if_else(better, costs[i], best)
        chosen = [ca.if_else(better, v[:, i], c) for v, c in zip(values, chosen)]
    return chosen


def optimal_time_polynomial(name, cost_fn: ca.Function, coeff_fn: ca.Function, degree: int,
                            n_x0: int, n_target: int) -> ca.Function:
    """(x0, target) -> cost_fn outputs at the global minimiser of cost over t > 0."""
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    tf_grid, outs = _bound(cost_fn, x0, xt)
    big_t = outs[0][0]
    a = coeff_fn(x0, xt)
    b = a * ca.power(big_t, ca.DM(np.arange(degree + 1)))
    b = b / (ca.mmax(ca.fabs(b)) + 1e-300)
    chosen = roots_switch(name, cost_fn, x0, xt, b, big_t, degree)
    return _finish(name, cost_fn, x0, xt, None, tf_grid, outs, chosen=chosen)


def optimal_time_search(name, cost_fn: ca.Function, dcost_fn: ca.Function, n_x0: int,
                        n_target: int) -> ca.Function:
    """Same contract for non-polynomial costs: grid on dc/dt, then bracketed refinement."""
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    tf_grid, outs = _bound(cost_fn, x0, xt)
    big_t = outs[0][0]
    grid = ca.DM(np.geomspace(EXP_S_MIN, 1.0, EXP_GRID)).T
    # one refinement function: (x0, target, T, sa, sb) -> root of dc/dt(T s) in [sa, sb]
    sx0, sxt = ca.SX.sym("x0", n_x0), ca.SX.sym("target", n_target)
    sT, sa, sb = ca.SX.sym("T"), ca.SX.sym("sa"), ca.SX.sym("sb")
    g = lambda s_: dcost_fn(sx0, sxt, sT * s_)[1]
    r = _falsi(g, sa, sb, g(sa), g(sb), FALSI_ITER)
    refine = ca.Function("refine", [sx0, sxt, sT, sa, sb], [r])
    k = EXP_GRID - 1
    roots = refine.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), big_t,
                          grid[:, :-1], grid[:, 1:]).T
    t = roots * big_t
    return _finish(name, cost_fn, x0, xt, t, tf_grid, outs)


def _bound(cost_fn, x0, xt):
    """Cost on a geometric grid (factor 100), then at the best point times 10^(+-1),
    10^(+-1/2) and 10^(+-1/4); the smallest value T bounds the search, and its t0 stays a
    candidate."""
    k = len(BOUND_GRID)
    grid = ca.DM(BOUND_GRID).T
    res = cost_fn.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), grid)
    best, t0 = select_min(res[0], [res[0], grid])
    for f in (10.0, 10 ** 0.5, 10 ** 0.25):
        ts = ca.horzcat(t0 / f, t0 * f)
        r = cost_fn.map(2)(ca.repmat(x0, 1, 2), ca.repmat(xt, 1, 2), ts)
        best, t0 = select_min(ca.horzcat(best, r[0]), [ca.horzcat(best, r[0]),
                                                       ca.horzcat(t0, ts)])
    return t0, [best]


POLISH = 2   # secant steps on the closed-form dc/dt at the winning candidate


def _finish(name, cost_fn, x0, xt, t, t0, outs, chosen=None):
    """Best of the candidates t (or of a branch's pre-chosen outputs) and t0, polished."""
    res0 = cost_fn(x0, xt, t0)
    if chosen is None:
        k = t.numel()
        res = cost_fn.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), t.T)
        values = [ca.horzcat(t.T, t0)] + [ca.horzcat(r, r0) for r, r0 in zip(res, res0)]
    else:
        values = [ca.horzcat(c, r0) for c, r0 in zip(chosen, [t0] + list(res0))]
    chosen = select_min(values[1], values)
    # polish: secant iterations on dc/dt from the best candidate, kept only if cheaper
    ta, ga = chosen[0], chosen[-1]
    tb = ta * (1 + 1e-6)
    gb = cost_fn(x0, xt, tb)[-1]
    for _ in range(POLISH):
        tn = tb - gb * (tb - ta) / (gb - ga)
        ok = ca.logic_and(tn > 0, tn < 2 * ta)
        tn = ca.if_else(ok, tn, ta)
        rn = cost_fn(x0, xt, tn)
        better = rn[0] < chosen[1]
        chosen = [ca.if_else(better, v, c) for v, c in zip([tn] + list(rn), chosen)]
        ta, ga, tb, gb = tb, gb, tn, rn[-1]
    names = ["tf"] + cost_fn.name_out()
    return ca.Function(name, [x0, xt], [ca.densify(c) for c in chosen], ["x0", "target"],
                       names)
