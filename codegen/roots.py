"""Global minimisation of the arrival time, as CasADi graphs that code-generate to C.

Upper bound. Every cost has the form c(t) = t + (something >= 0), so the global minimiser
t* satisfies t* <= c(t*) <= c(t0) for every t0 > 0. We evaluate c (a cost-only function,
the cheapest closed form) on a coarse geometric grid, take T = the smallest value, and
search (0, T] only; t0 itself stays a candidate.

Nilpotent A (polynomial stationarity condition p(t) of degree n). With s = t / T, the
polynomial q(s) = p(T s) is normalised (max |b_k| = 1) and its real roots in [0, 1] are
isolated in two tiers, chosen at run time (only the chosen branch runs):

* Certified pieces (kinorrt.codegen.pieces). The Bernstein coefficients of q on the four pieces
  [0, 1/20], [1/20, 1/5], [1/5, 1/2], [1/2, 1] come from exact rational matrices; a
  coefficient within its rounding bound counts as a sign change on both sides, so rounding
  can only raise the counts. When every piece has at most one sign change, every root is
  certified isolated: no change anywhere means no root (t0 wins); otherwise each piece with
  a change holds exactly one root, found by one safeguarded Newton solve started where the
  control polygon crosses zero, and costed once. RRT*-like pairs take the one-piece branch
  about 99% of the time.
* Derivative cascades otherwise: the single root of q^(n-1) splits [0, 1] into brackets on
  which q^(n-2) is monotone, so each bracket holds at most one of its roots, found by
  safeguarded Newton; those roots bracket q^(n-3), and so on down to q itself. The cascade
  starts at the lowest derivative whose Bernstein coefficients on [0, 1] change sign at most
  once. No root can hide between grid points; several positive roots and narrow coasting
  minima are all found.

Safeguarded Newton: steps kept inside the shrinking sign-change bracket, bisection when a
step leaves it or does not halve the step before last; a converged point is kept, and a
bracket end nearer to a root by its Newton distance |f / f'| than the last point is
returned instead (a root on an end, where bisection converges only linearly).

The winner (smallest cost among the root candidates and t0) gets one secant step on the
closed-form dc/dt (kept only if cheaper; the expanded polynomial loses accuracy when
coasting), then one full evaluation (cost, running, penalty, costate, final state) directly
from the closed form (t + delta^T G^-1 delta, not the expanded polynomial).

Other A (exponentials, no polynomial): see kinorrt.codegen.walk.
"""
from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from kinorrt.codegen import pieces

BOUND_GRID = tuple(10.0 ** k for k in range(-4, 7, 2))   # t0 candidates for the upper bound
INNER_ITER = 10     # safeguarded Newton steps per bracket on derivative levels
TOP_ITER = 16      # ... on q itself (the arrival-time roots)
DEEP_ITER = 10      # ... on levels more than NEAR_LEVELS below the top
NEAR_LEVELS = 2
S_MIN = 1e-12      # s below this is treated as "no interior root" (t would be ~0)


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
    geo = ca.sqrt(ca.if_else(lo > 1e-9 * hi, lo, 1e-9 * hi) * hi)
    return ca.if_else(hi > 8 * lo, geo, (lo + hi) / 2)


def _newton_distance(fx, dfx):
    """|f / f'|: the estimated distance to the root (0 where f vanishes)."""
    return ca.if_else(fx == 0, 0, ca.fabs(fx / dfx))


def _safeguarded(f, df, a, b, fa, fb, iters, x=None, geometric=True):
    """Root of a monotone f on [a, b] when f(a) f(b) <= 0; otherwise the end nearer to a
    root by its Newton distance |f / f'|.

    Newton steps kept inside the shrinking sign-change bracket, with a bisection whenever the
    Newton step would leave it or would not halve the step before last (Numerical Recipes'
    rtsafe rule), so slow convergence near clustered roots still shrinks the bracket; the
    bisection is geometric on wide brackets (see _split) unless geometric is False. A
    converged point (Newton step below rounding) is kept, not bisected away; an end with a
    smaller Newton distance than the last point is returned instead (a root on a bracket
    end, where Newton steps overshoot and bisection converges only linearly).
    x: start (default: split)."""
    has = fa * fb <= 0
    split = _split if geometric else (lambda lo_, hi_: (lo_ + hi_) / 2)
    da, db = _newton_distance(fa, df(a, fa)), _newton_distance(fb, df(b, fb))
    end_a = da <= db
    lo, hi, flo = a, b, fa
    x = split(lo, hi) if x is None else x
    dxold = b - a
    dx = dxold
    for i in range(iters + 1):
        fx = f(x)
        dfx = df(x, fx)
        if i == iters:
            break
        same = fx * flo > 0
        lo, hi, flo = ca.if_else(same, x, lo), ca.if_else(same, hi, x), \
            ca.if_else(same, fx, flo)
        step = fx / dfx
        xn = x - step
        ok = ca.logic_and(ca.logic_and(xn >= lo, xn <= hi), ca.fabs(2 * fx) <= ca.fabs(dxold * dfx))
        dxold = dx
        dx = ca.if_else(ok, step, (hi - lo) / 2)
        keep = ca.logic_or(fx == 0, xn == x)      # converged: the step is below rounding
        x = ca.if_else(keep, x, ca.if_else(ok, xn, split(lo, hi)))
    end, dend = ca.if_else(end_a, a, b), ca.if_else(end_a, da, db)
    return ca.if_else(ca.logic_and(has, _newton_distance(fx, dfx) <= dend), x, end)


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


def _branch(name, cost, n_x0, n_target, degree, start) -> ca.Function:
    """(x0, target, b, T) -> (t, cost) at the best root candidate of a cascade."""
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    b, big_t = ca.MX.sym("b", degree + 1), ca.MX.sym("T")
    s = cascade_from(b, degree, start) if start < degree - 1 else polynomial_roots(b, degree)
    t = ca.if_else(s > S_MIN, s, 1) * big_t
    k = t.numel()
    c = cost.map(k)(ca.repmat(x0, 1, k), ca.repmat(xt, 1, k), t.T)
    return ca.Function(f"{name}_from{start}", [x0, xt, b, big_t], select_min(c, [t.T, c]))


def cascade_function(name, cost, n_x0, n_target, degree) -> ca.Function:
    """(x0, target, [b; beta], T) -> (t, cost): the cheapest certified derivative cascade,
    chosen at run time (beta, the piece coefficients, unused). Starting level = the lowest derivative order k < MAX_START whose Bernstein
    coefficients on [0, 1] change sign at most once (so q^(k) has at most one root there and
    the cascade may start there); otherwise the full derivative cascade."""
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    bb, big_t = ca.MX.sym("b", (degree + 1) * (pieces.COUNT + 1)), ca.MX.sym("T")
    b = bb[:degree + 1]
    top = min(MAX_START, degree - 1)
    start = ca.MX(degree - 1)
    for k in range(top - 1, -1, -1):
        count = sign_changes(_derivative_coeffs(b, k, degree), degree - k)
        start = ca.if_else(count <= 1, k, start)
    branches = [_branch(name, cost, n_x0, n_target, degree, k) for k in range(top)]
    full = _branch(name, cost, n_x0, n_target, degree, degree - 1)
    if branches:
        out = ca.Function.conditional(f"{name}_cascade_switch", branches, full)(
            ca.fmin(start, top), x0, xt, b, big_t)
    else:
        out = full(x0, xt, b, big_t)
    return ca.Function(f"{name}_cascade", [x0, xt, bb, big_t], out)


def select_min(costs: ca.MX, values: list[ca.MX]) -> list[ca.MX]:
    """For columns i, pick values[:, i] of the smallest finite cost (first on ties)."""
    best = costs[0]
    chosen = [v[:, 0] for v in values]
    for i in range(1, costs.numel()):
        better = costs[i] < best
        best = ca.if_else(better, costs[i], best)
        chosen = [ca.if_else(better, v[:, i], c) for v, c in zip(values, chosen)]
    return chosen


def _pick(cands):
    """(cost, t) of the smallest cost among [(cost, t), ...] (first on ties)."""
    best, tb = cands[0]
    for c, t in cands[1:]:
        better = c < best
        best, tb = ca.if_else(better, c, best), ca.if_else(better, t, tb)
    return best, tb


def upper_bound(cost, x0, xt):
    """Cost on a geometric grid (factor 100), then at the best point times 10^(+-1),
    10^(+-1/2) and 10^(+-1/4); the smallest value T bounds the search, and its t0 stays a
    candidate. Returns (t0, T)."""
    best, t0 = _pick([(cost(x0, xt, g), g) for g in BOUND_GRID])
    for f in (10.0, 10 ** 0.5, 10 ** 0.25):
        ts = (t0 / f, t0 * f)
        best, t0 = _pick([(best, t0)] + [(cost(x0, xt, t), t) for t in ts])
    return t0, best


def _sx_max(vals):
    out = vals[0]
    for v in vals[1:]:
        out = ca.if_else(v > out, v, out)
    return out


def _prep_function(name, fns, coeff_fn, degree, n_x0, n_target) -> ca.Function:
    """(x0, target) -> (t0, T, [b; beta], branch): bound, normalised q(s) = p(T s) / max|b|,
    its Bernstein coefficients on every piece and the branch index of the piece
    certification (see pieces.branch_index)."""
    x0, xt = ca.SX.sym("x0", n_x0), ca.SX.sym("target", n_target)
    t0, big_t = upper_bound(fns.cost, x0, xt)
    a = coeff_fn(x0, xt)
    b, pw = [], 1
    for k in range(degree + 1):
        b.append(a[k] * pw)
        pw = pw * big_t
    inv = 1 / (_sx_max([ca.fabs(v) for v in b]) + 1e-300)
    b = [v * inv for v in b]
    index, beta = pieces.branch_index(b, degree)
    return ca.Function(f"{name}_prep", [x0, xt],
                       [t0, big_t, ca.vertcat(*b, *beta), index], {"cse": True})


def optimal_time_polynomial(name, fns, coeff_fn: ca.Function, degree: int, n_x0: int,
                            n_target: int) -> ca.Function:
    """(x0, target) -> fns.full outputs at the global minimiser of cost over t > 0."""
    prep = _prep_function(name, fns, coeff_fn, degree, n_x0, n_target)
    branches = piece_functions(name, fns.cost, degree, n_x0, n_target)
    cascade = cascade_function(name, fns.cost, n_x0, n_target, degree)
    switch = ca.Function.conditional(f"{name}_switch", branches, cascade)
    x0, xt = ca.MX.sym("x0", n_x0), ca.MX.sym("target", n_target)
    t0, big_t, b, index = prep(x0, xt)
    tr, cr = switch(index, x0, xt, b, big_t)
    return assemble(name, fns, x0, xt, t0, big_t, tr, cr)


PIECE_ITER = 14    # safeguarded Newton steps on a certified piece (8 sufficed in tests)


def _piece_root(bb, degree: int, j: int):
    """Root in s of q on piece j when it holds one (else the better end), started where the
    control polygon crosses zero. bb = [b; beta of every piece]."""
    lo, hi = pieces.bounds()[j]
    qs = [bb[k] for k in range(degree + 1)]
    dq = [k * qs[k] for k in range(1, degree + 1)]
    f = lambda x: horner(qs, x)
    df = lambda x, fx: horner(dq, x)
    off = (degree + 1) * (j + 1)
    x = pieces.polygon_crossing([bb[off + i] for i in range(degree + 1)], lo, hi)
    return _safeguarded(f, df, ca.SX(lo), ca.SX(hi), f(ca.SX(lo)), f(ca.SX(hi)), PIECE_ITER,
                        x=x, geometric=(lo == 0))


@functools.lru_cache(maxsize=None)
def certified_function(degree: int) -> ca.Function:
    """SX (b) -> (branch index, the root or an end on each piece): for tests."""
    b = ca.SX.sym("b", degree + 1)
    index, beta = pieces.branch_index([b[k] for k in range(degree + 1)], degree)
    bb = ca.vertcat(b, *beta)
    roots_ = [_piece_root(bb, degree, j) for j in range(pieces.COUNT)]
    return ca.Function(f"certified_deg{degree}", [b], [index, ca.vertcat(*roots_)])


def piece_functions(name, cost, degree, n_x0, n_target) -> list[ca.Function]:
    """Branches (x0, target, [b; beta], T) -> (t, cost) of the certified cases, indexed as
    pieces.branch_index: no root; the one root on piece 0..3; one root on each of several."""
    x0, xt = ca.SX.sym("x0", n_x0), ca.SX.sym("target", n_target)
    b, big_t = ca.SX.sym("b", (degree + 1) * (pieces.COUNT + 1)), ca.SX.sym("T")
    args = [x0, xt, b, big_t]

    def cand(s):
        t = ca.if_else(s > S_MIN, s, 1) * big_t
        return cost(x0, xt, t), t
    out = [ca.Function(f"{name}_none", args, [big_t, ca.SX(np.inf)])]
    for j in range(pieces.COUNT):
        c, t = cand(_piece_root(b, degree, j))
        out.append(ca.Function(f"{name}_piece{j}", args, [t, c], {"cse": True}))
    c, t = _pick([cand(_piece_root(b, degree, j)) for j in range(pieces.COUNT)])
    out.append(ca.Function(f"{name}_pieces", args, [t, c], {"cse": True}))
    return out


def assemble(name, fns, x0, xt, t0, big_t, tr, cr) -> ca.Function:
    outs = _finish(name, fns, x0.numel(), xt.numel())(x0, xt, t0, big_t, tr, cr)
    names = ["tf"] + fns.full.name_out()
    return ca.Function(name, [x0, xt], outs, ["x0", "target"], names)


POLISH = 1   # secant steps on the closed-form dc/dt at the winning candidate


def _finish(name, fns, n_x0, n_target) -> ca.Function:
    """SX (x0, target, t0, T, tr, cr) -> [tf] + fns.full outputs: the better of the root
    candidate (tr, cr) and the bound point (t0, T), polished by secant steps on dc/dt (kept
    only if cheaper), then evaluated once in full."""
    x0, xt = ca.SX.sym("x0", n_x0), ca.SX.sym("target", n_target)
    t0, big_t, tr, cr = (ca.SX.sym(v) for v in ("t0", "T", "tr", "cr"))
    best, t = _pick([(big_t, t0), (cr, tr)])
    ta, ga = t, fns.value(x0, xt, t)[1]
    tb = ta * (1 + 1e-6)
    gb = fns.value(x0, xt, tb)[1]
    for _ in range(POLISH):
        tn = tb - gb * (tb - ta) / (gb - ga)
        tn = ca.if_else(ca.logic_and(tn > 0, tn < 2 * ta), tn, ta)
        cn, gn = fns.value(x0, xt, tn)
        best, t = _pick([(best, t), (cn, tn)])
        ta, ga, tb, gb = tb, gb, tn, gn
    outs = fns.full(x0, xt, t)
    return ca.Function(f"{name}_finish", [x0, xt, t0, big_t, tr, cr], [t] + list(outs),
                       {"cse": True})
