"""The certified arrival-time search of non-nilpotent models in Python, for the serialized
fallback.

The same algorithm, step for step, as the generated C ``kr_batch_<kind>_opt`` (see
codegen/walk.py for the method and what it proves), over the serialized ``<kind>_probe``
function (cost, dcost, p0); the parameters come from the artifact's manifest. Slow (one
CasADi call per probe): the compiled route is the one to use."""
from __future__ import annotations

import math

import numpy as np

BISECT = 16     # bisection steps of a reach (codegen/walk.py emits the same count)
POLISH = 4      # secant steps of the final polish (the same in codegen/walk.py)


def _norm(v) -> float:
    return math.sqrt(sum(x * x for x in v))


def _level(h: float, kmin: int, nt: int) -> int:
    """Smallest k with 2^(k + kmin) >= h (clamped to the table)."""
    if not h > 0:
        return 0
    m, e = math.frexp(h)          # h = m 2^e, 0.5 <= m < 1
    k = (e - 1 if m == 0.5 else e) - kmin
    return min(max(k, 0), nt - 1)


def _cubic_reach(a0, a1, a2, a3, h):
    """Largest s in [0, h] with a0 + a1 x + a2 x^2 - a3 x^3 > 0 on [0, s] (a0 > 0, a3 >= 0);
    monotone pieces between the critical points, bisection inside the first that ends
    non-positive."""
    f = lambda x: a0 + x * (a1 + x * (a2 - x * a3))
    ends = []
    if a3 > 0:
        disc = a2 * a2 + 3.0 * a3 * a1
        if disc > 0:
            r = math.sqrt(disc)
            for x in ((a2 - r) / (3.0 * a3), (a2 + r) / (3.0 * a3)):
                if 0 < x < h:
                    ends.append(x)
    elif a2 != 0:
        x = -a1 / (2.0 * a2)
        if 0 < x < h:
            ends.append(x)
    ends.append(h)
    lo = 0.0
    for e in ends:
        if not f(e) > 0:
            hi = e
            for _ in range(BISECT):
                mid = 0.5 * (lo + hi)
                if f(mid) > 0:
                    lo = mid
                else:
                    hi = mid
            return lo
        lo = e
    return h


def _reach(anc, side, need, thr, p, nv0):
    """Largest s <= need such that the anchor's lower bound of the cost stays above thr on
    [b, b + s] (side +1) or [b - s, b] (side -1)."""
    b, J, g, r1, n0, n1, n2, gam, m0, m1 = anc
    if not need > 0:
        return 0.0
    a0 = J - thr
    if not (a0 > 0 and math.isfinite(J) and math.isfinite(g) and math.isfinite(r1)):
        return 0.0
    ntab, kmin, nt, brb = p["ntab"], p["kmin"], len(p["ntab"]), p["brb_norm"]
    best = 0.0
    k = _level(need, kmin, nt)
    first = True
    while k >= 0:
        h = min(math.ldexp(1.0, k + kmin), need)
        if not first and h <= best:
            break
        first = False
        N = ntab[k]
        if math.isfinite(N):
            M = 2.0 * N * (n2 * nv0 + N * brb * (n2 * n0 + n1 * n1))
            r = _cubic_reach(a0, side * g, 0.5 * r1, M / 6.0, h)
            Mz = N * m1 * (nv0 + brb * N * n0) + N * N * brb * m0 * n1
            a3 = M / 6.0 + Mz + (brb * N * N * m0 * m0 if side > 0 else 0.0)
            r = max(r, _cubic_reach(a0, side * g, 0.5 * r1 + gam, a3, h))
            if side < 0:
                slope = 1.0 + 2.0 * N * n0 * nv0
            else:
                slope = -(1.0 - 2.0 * N * n0 * nv0 - N * N * brb * n0 * n0)
            rl = h if slope <= 0 else min(h, a0 / slope)
            r = max(r, rl)
            if r > best:
                best = r
            if r >= need:
                return need
        # levels between this one and the reach found cannot give more than the level above it
        k = min(k - 1, _level(best, kmin, nt) + 1) if best > 0 else k - 1
    return best


def walk(probe, x0, p: dict) -> float:
    """Best arrival time for one pair; probe(t) -> (cost, dcost, p0, p1, gamma) (the certified
    search)
    or (cost, dcost, curv) (the adaptive walk of models with unstable modes)."""
    if p.get("method") == "adaptive":
        return _adaptive(probe, p)
    n = p["n"]
    A, BRB, c = np.asarray(p["A"]), np.asarray(p["BRB"]), np.asarray(p["c"])
    v0 = A @ np.asarray(x0, float) + c
    nv0 = _norm(v0)
    eps, cap = p["eps_rel"], p["t_cap"]
    state = {"best": math.inf, "bt": p["t_seed"], "bg": 0.0, "probes": 0}

    def anchor(t):
        J, g, p0, p1, gam = probe(t)
        state["probes"] += 1
        if not J == J:
            J = math.inf
        if J < state["best"]:
            state["best"], state["bt"], state["bg"] = J, t, g
        p0 = np.asarray(p0, float).reshape(n)
        p1 = np.asarray(p1, float).reshape(n)
        Ap = A.T @ p0
        A2p = A.T @ Ap
        r1 = -2.0 * float(Ap @ (v0 + BRB @ p0))
        return (t, J, g, r1, _norm(p0), _norm(Ap), _norm(A2p), float(np.asarray(gam).flat[0]),
                _norm(p1), _norm(A.T @ p1))

    a = anchor(min(p["t_seed"], cap))
    stack = []

    def split(anc, lo, hi, tl, gl, tr, gr):
        b, g = anc[0], anc[2]
        thr = state["best"] * (1.0 - eps)
        if all(math.isfinite(v) for v in anc[1:]):
            rl = _reach(anc, -1, b - lo, thr, p, nv0)
            rr = _reach(anc, +1, hi - b, thr, p, nv0)
        else:                      # not evaluable here: nor below (see codegen/walk.py)
            rl, rr = b - lo, 0.0
        left = (lo, b - rl, tl, gl, b, g) if b - rl > lo else None
        right = (b + rr, hi, b, g, tr, gr) if b + rr < hi else None
        # the left part is searched first (pushed last)
        for item in (right, left):
            if item is not None:
                stack.append(item)
    split(a, 0.0, min(state["best"], cap), 0.0, math.nan, math.inf, math.nan)
    while stack and state["probes"] < p["max_probes"] and len(stack) < p["stack"]:
        lo, hi, tl, gl, tr, gr = stack.pop()
        hi = min(hi, state["best"], cap)
        if not hi - lo > p["width_rel"] * hi:
            continue
        if lo <= 0 or hi > 4.0 * lo:
            b = math.sqrt(max(lo, hi * p["geo_floor"]) * hi)
        elif gl < 0 < gr:
            b = tl - gl * (tr - tl) / (gr - gl)
            w = hi - lo
            b = min(max(b, lo + p["clamp"] * w), hi - p["clamp"] * w)
        else:
            b = 0.5 * (lo + hi)
        split(anchor(b), lo, hi, tl, gl, tr, gr)
    # polish: secant steps on J' from the best point (the cost only decreases: each probe is
    # a candidate), so tf is the stationary point, not only within EPS_REL in cost
    t, g = state["bt"], state["bg"]
    if math.isfinite(state["best"]) and math.isfinite(g) and g != 0:
        t2 = t * (1.0 + 1e-7)
        g2 = anchor(t2)[2]
        for _ in range(POLISH):
            if not (math.isfinite(g2) and g2 != g):
                break
            tn = t2 - g2 * (t2 - t) / (g2 - g)
            if not (0 < tn < cap and abs(tn - t2) <= 1e-3 * t2):
                break
            t, g = t2, g2
            t2 = tn
            g2 = anchor(t2)[2]
            if abs(t2 - t) <= 1e-13 * t2:
                break
    return state["bt"]


def _adaptive(probe, p: dict) -> float:
    """The adaptive walk (models with unstable modes); probe(t) -> (cost, dcost, curv)."""
    cap, hmax = p["t_cap"], p["h_max"]

    def value(t):
        c, g, K = probe(t)
        K = float(np.asarray(K, dtype=float).reshape(-1)[0])
        return (c if c == c else math.inf), g, K
    best, bt = math.inf, 1.0
    for g0 in p["bound_grid"]:
        t = min(g0, cap)
        c = value(t)[0]
        if c < best:
            best, bt = c, t
    for f in (10 ** 0.5, 10 ** 0.25):
        for t in (bt / f, min(bt * f, cap)):
            c = value(t)[0]
            if c < best:
                best, bt = c, t
    tend = min(best, cap)
    t = p["s_min"] * tend
    c, g, K = value(t)
    if c < best:
        best, bt = c, t
    steps = 0
    while t < tend and steps < p["max_steps"]:
        d = min(p["ratio"] * t, hmax)
        if K > 0:
            d = min(d, max(p["safe"] * abs(g) / K, min(p["min_rel"] * t, p["h_floor"])))
        tn = min(t + d, tend)
        cn, gn, Kn = value(tn)
        if cn < best:
            best, bt = cn, tn
        if g < 0 and gn >= 0:
            a, b, fa, fb, side = t, tn, g, gn, 0
            for _ in range(p["falsi"]):
                x = (a * fb - b * fa) / (fb - fa)
                if not (a < x < b):
                    x = 0.5 * (a + b)
                cx, gx, _ = value(x)
                if cx < best:
                    best, bt = cx, x
                if gx < 0:
                    a, fa = x, gx
                    if side == -1:
                        fb *= 0.5
                    side = -1
                else:
                    b, fb = x, gx
                    if side == 1:
                        fa *= 0.5
                    side = 1
                if b - a <= p["tol"] * b:
                    break
        t, c, g, K = tn, cn, gn, max(Kn, abs(gn - g) / (tn - t))
        tend = min(tend, best)
        steps += 1
    return bt
