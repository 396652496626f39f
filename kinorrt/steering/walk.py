"""The arrival-time walk of non-nilpotent models in Python, for the serialized fallback.

The same loop as the generated C ``kr_batch_<kind>_opt`` (see codegen/walk.py for the method
and what it proves), over the serialized ``<kind>_probe`` and ``<kind>_cost`` functions; the
parameters come from the artifact's manifest. Slow (one CasADi call per probe): the compiled
route is the one to use."""
from __future__ import annotations

import math


def walk(probe, x0, xt, p: dict) -> float:
    """Best arrival time found for one pair; probe(t) -> (cost, dcost, curv)."""
    cap, hmax = p["t_cap"], p["h_max"]

    def value(t):
        c, g, K = probe(t)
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
