"""The certified arrival-time search of non-nilpotent models in Python, for the serialized
fallback.

The same algorithm, step for step, as the generated C ``kr_batch_<kind>_opt`` (see
codegen/walk.py for the method and what it proves), over the serialized ``<kind>_probe``
function (cost, dcost, p0, p1, gamma) and the table probes; the parameters and tables come
from the artifact's manifest. With the scaled frame of a model with unstable modes
(codegen/walk_frame.py, SCALED_FRAME; its C: codegen/walk_frame_c.py; `walk_frame` here) the probe
returns the model-only row at t, the table holds the rows, and the right side adds the frame's
bound. A candidate whose search is not certified (a limit reached) gets a NaN cost, as in C. Slow (one CasADi call per exact probe): the compiled route is the
one to use."""
from __future__ import annotations

import math

import numpy as np

from kinorrt.steering.cells import Cells
from kinorrt.steering.reach import (FALSI_REACH, REACH_FTOL, REACH_TOL,  # noqa: F401
                                    _cubic_reach, _level, _norm, _reach_over,
                                    scan_levels)
from kinorrt.steering.walk_frame import (_FTable, _frame_left, _frame_reach,  # noqa: F401
                                         _reach_frame)
from kinorrt.steering.walk_ramp import Ramp, lam_rows
from kinorrt.steering.walk_second import NSO, reach_second
from kinorrt.steering.walk_small import graded_data, snap_floor, snap_ok, t_graded
from kinorrt.steering.walk_tail import Tail

POLISH = 4      # secant steps of the final polish (the same in codegen/walk.py)
SECOND = True   # the scaled frame's second-order bound (walk_second; off: measurements)
RAMP = True     # the scaled frame's ramp bound (walk_ramp; off: measurements)
TAIL = True     # the scaled frame's long-tf tail bound (walk_tail; off: measurements)


def _reach_at(anc, side, need, a0, p, nv0, k, h=None, r0=0.0):
    """The reach with N at one growth-table level k (at most h, by default min(2^k, need)), or
    a value <= r0 when it cannot exceed the reach r0 found already."""
    b, J, g, r1, n0, n1, n2, gam, m0, m1 = anc[:10]
    brb = p["brb_norm"]
    if h is None:
        h = min(math.ldexp(1.0, k + p["kmin"]), need)
    # the growth bound of that side (ntab_r: forwards, right of b; ntab: backwards, or both
    # ways when there is no ntab_r)
    N = p["ntab_r"][k] if side > 0 and "ntab_r" in p else p["ntab"][k]
    if not math.isfinite(N):
        return 0.0
    # the largest of the three reaches (and r0): the linear one, the first-order cubic, the
    # second-order cubic (a cubic is skipped when it is already non-positive at the reach
    # found: its first root is then below it; reach._reach_over)
    if side < 0:
        slope = 1.0 + 2.0 * N * n0 * nv0
    else:
        slope = -(1.0 - 2.0 * N * n0 * nv0 - N * N * brb * n0 * n0)
    r = h if slope <= 0 else min(h, a0 / slope)
    r = max(r, r0)
    M = 2.0 * N * (n2 * nv0 + N * brb * (n2 * n0 + n1 * n1))
    # J'(b) lowered by its rounding (probe_rel in p0)
    if "frame" in p:               # (n0 is raised by e0 = anc[-1] in the frame's anchors)
        a1 = side * g - anc[-1] * (2.0 * nv0 + 2.0 * brb * n0)
    else:
        a1 = side * g - p.get("probe_rel", 0.0) * n0 * (2.0 * nv0 + brb * n0)
    r = _reach_over(r, a0, a1, 0.5 * r1, M / 6.0, h)
    Mz = N * m1 * (nv0 + brb * N * n0) + N * N * brb * m0 * n1
    a2 = 0.5 * r1 + gam
    a3 = M / 6.0 + Mz + (brb * N * N * m0 * m0 if side > 0 else 0.0)
    return _reach_over(r, a0, a1, a2, a3, h)

def _reach(anc, side, need, thr, p, nv0):
    """Largest s <= need such that the anchor's lower bound of the cost stays above thr on
    [b, b + s] (side +1) or [b - s, b] (side -1): N at the level of the second-order
    quadratic's first root, and at the level of need when that saturates (as in C)."""
    b, J, g, r1, n0, n1, n2, gam, m0, m1 = anc[:10]
    if not need > 0:
        return 0.0
    a0 = J - thr
    if not (a0 > 0 and math.isfinite(J) and math.isfinite(g) and math.isfinite(r1)):
        return 0.0
    kmin, nt = p["kmin"], len(p["ntab"])
    rf = 0.0
    if "frame" in p:                   # the scaled frame's bound (unstable modes)
        rf = _frame_reach(anc, need, a0, p) if side > 0 else \
            _frame_left(anc, need, thr, p)
        if rf >= need:
            return need
    if "frame" in p and SECOND:        # ... and its second-order bound, both sides
        rf = max(rf, reach_second(anc, side, need, thr, p, rf))
        if rf >= need:
            return need
    a1, a2 = side * g, 0.5 * r1 + gam
    disc = a1 * a1 - 4.0 * a0 * a2
    d = -a1 + math.sqrt(disc) if disc >= 0 else 0.0
    rq = 2.0 * a0 / d if d > 0 else math.inf
    kn = _level(need, kmin, nt)
    k1 = _level(rq, kmin, nt) if rq < need else kn
    if "frame" in p:
        # the levels from need's down while a level's h exceeds the reach found (N grows
        # like e^{mu h} with the unstable modes: the quadratic's level may be far too high)
        r = scan_levels(need, kmin, nt,
                        lambda k, h, r: _reach_at(anc, side, need, a0, p, nv0, k, h, r), rf)
        return min(r, need)
    r = max(rf, _reach_at(anc, side, need, a0, p, nv0, k1))
    if r >= need:
        return need
    if k1 < kn and r >= math.ldexp(1.0, k1 + kmin):
        r = max(r, _reach_at(anc, side, need, a0, p, nv0, kn, r0=r))
    return min(r, need)


class _Table:
    """The table probe and the grid lookup of the generated C (``kr_<kind>_tprobe``,
    ``kr_<kind>_snap``; codegen/walk.py)."""

    def __init__(self, tab: dict, n: int, frame: bool = False):
        self.grid = tab["grid"]
        self.ng = len(self.grid)
        self.t0, self.t_u, self.h = tab["t0"], tab["t_u"], tab["h"]
        self.ratio, self.j0 = tab["ratio"], tab["j0"]
        # the scaled frame's far part (codegen/walk_tables.py: time_grid(far=True))
        self.t_e, self.ratio2, self.j1 = tab.get("t_e", math.inf), tab.get("ratio2"), \
            tab.get("j1")
        if frame:                  # the rows are read by _FTable
            return
        nr = len(tab["rows"])
        T = np.asarray(tab["table"], dtype=float)
        self.F = T[:, :nr * n].reshape(self.ng, nr, n)
        self.g = T[:, nr * n:nr * n + nr]
        self.W = T[:, nr * n + nr:].reshape(self.ng, nr, nr)
        self.t0, self.t_u, self.h = tab["t0"], tab["t_u"], tab["h"]
        self.ratio, self.j0 = tab["ratio"], tab["j0"]

    def snap(self, lo: float, hi: float, b: float) -> int:
        """The grid point nearest b (clamped to the grid) strictly inside (lo, hi), or -1."""
        grid, ng = self.grid, self.ng
        if b > grid[-1]:
            b = grid[-1]
        if not b >= grid[0]:
            b = grid[0]
        if b <= self.t_u:
            u = math.log(b / self.t0) / math.log(self.ratio)
        elif b <= self.t_e:
            u = self.j0 + (b - self.t_u) / self.h
        else:
            u = self.j1 + math.log(b / self.t_e) / math.log(self.ratio2)
        j = min(max(int(math.floor(u + 0.5)), 0), ng - 1)
        if grid[j] <= lo:
            j += 1
        elif grid[j] >= hi:
            j -= 1
        if j < 0 or j > ng - 1 or not (lo < grid[j] < hi):
            return -1
        return j

    def energy(self, j: int, x0, xt) -> float:
        """The energy t_j's table probe has, r^T W_r r (inf when not finite)."""
        a = xt - self.g[j] - self.F[j] @ x0
        E = float(a @ (self.W[j] @ a))
        return E if E == E else math.inf

    def probe(self, j: int, x0, xt, v0, BRB):
        """(cost, dcost, p0, p1, gamma) at grid time j (the same data as the exact probe)."""
        F, W = self.F[j], self.W[j]
        a = xt - self.g[j] - F @ x0
        k = W @ a
        J = float(self.grid[j] + a @ k)
        p0 = F.T @ k
        Bp = BRB @ p0
        g = 1.0 - float(p0 @ (2.0 * v0 + Bp))
        w1 = -(F @ (v0 + Bp))
        e = W @ w1
        return (J if J == J else math.inf), g, p0, F.T @ e, float(w1 @ e)


def _hermite_root(L, R, b):
    """The root of the cubic Hermite interpolant of J' between two anchors (their J' and
    curvatures), by Newton from b; b when it leaves the cell or a curvature is missing."""
    tl, tr = L[0], R[0]
    cl, cr = L[3] + 2.0 * L[7], R[3] + 2.0 * R[7]
    if not (math.isfinite(cl) and math.isfinite(cr) and math.isfinite(tr)):
        return b
    h = tr - tl
    x = b
    for _ in range(3):
        u = (x - tl) / h
        # (the C's operation order, as written in codegen/walk_c.py)
        H = (2 * u * u * u - 3 * u * u + 1) * L[2] + (u * u * u - 2 * u * u + u) * h * cl \
            + (-2 * u * u * u + 3 * u * u) * R[2] + (u * u * u - u * u) * h * cr
        dH = ((6 * u * u - 6 * u) * L[2] + (-6 * u * u + 6 * u) * R[2]) / h \
            + (3 * u * u - 4 * u + 1) * cl + (3 * u * u - 2 * u) * cr
        if not dH > 0:
            return b
        x -= H / dH
        if not tl < x < tr:
            return b
    return x


def _key(cell) -> float:
    """The order of the deferred cells (as kr_<kind>_key in C): the parabola's minimum from
    the anchors' J and J' when J' changes sign, else the smaller J (only an order)."""
    _, _, L, R = cell
    if L[2] < 0 < R[2] and math.isfinite(L[1]) and math.isfinite(R[1]):
        cv = (R[2] - L[2]) / (R[0] - L[0])
        return min(L[1] - L[2] * L[2] / (2.0 * cv), R[1] - R[2] * R[2] / (2.0 * cv))
    vals = [v for v in (L[1], R[1]) if v == v]
    return min(vals) if vals else math.nan


def walk(probe, x0, p: dict, xt=None, stats: dict | None = None,
         cost=None) -> tuple[float, bool]:
    """(best arrival time, certified) for one pair; probe(t) -> (cost, dcost, p0, p1, gamma)
    (the certified search), (row,) (the certified search in the scaled frame: p["frame"]) or
    (cost, dcost, curv) (the adaptive walk of models with unstable modes, never certified: it
    returns True, see codegen/walk.py). xt: the target, for the table probes (and every
    probe of the scaled frame). stats: filled with counts (anchors from the table and
    exact, cell bounds evaluated), for measurements; stats["incumbent"]: the best probed
    cost (the safety net's, walk_small). cost(t) -> (J, dJ/dt): the graded closed form, the
    probe's J below p["t_graded"] (walk_small)."""
    if p.get("method") == "adaptive":
        return _adaptive(probe, p), True
    n = p["n"]
    A, BRB, c = np.asarray(p["A"]), np.asarray(p["BRB"]), np.asarray(p["c"])
    x0 = np.asarray(x0, float).reshape(n)
    v0 = A @ x0 + c
    nv0 = _norm(v0)
    eps, cap = p["eps_rel"], p["t_cap"]
    pr, na, brb = p.get("probe_rel", 0.0), p.get("a_norm", 0.0), p["brb_norm"]
    state = {"best": math.inf, "bt": p["t_seed"], "bg": 0.0, "bc": math.nan, "probes": 0,
             "dropped": False}
    ft = _FTable(p) if "frame" in p else None
    if ft is not None:
        v0z = ft.Vi @ v0
        tab = _Table(p["tab"], n, frame=True) if p.get("tab") is not None and xt is not None \
            else None
    else:
        tab = _Table(p["tab"], n) if p.get("tab") is not None and xt is not None else None
    if xt is not None:
        xt = np.asarray(xt, float).reshape(-1)
    stats = {} if stats is None else stats
    for key in ("tab", "exact", "cells", "ramp"):
        stats.setdefault(key, 0)
    # the cell bound (codegen/walk_cells.py; tables without it: none)
    cells = Cells(tab, p, x0, xt, v0, stats) \
        if tab is not None and ft is None and "cells" in p["tab"] else None
    # the scaled frame's ramp bound (walk_ramp; artifacts without it: none)
    ramp = Ramp(p, x0, xt, v0) if ft is not None and "ramp" in p["frame"] and RAMP \
        and xt is not None else None
    nlam = len(p["frame"]["ramp"]["rows"]) if ramp is not None else 0
    tgr = t_graded(p)          # below it: J and J' from the graded cost (walk_small)
    # the snap's floor: table anchors below t_s take J and J' from the graded cost too
    # (walk_small.snap_floor; without cost none is taken there)
    tsn = snap_floor(p, cost is not None)
    # the scaled frame's tail bound (walk_tail; artifacts without it: none)
    tail = Tail(p, x0, xt) if ft is not None and p["frame"].get("tail") and TAIL \
        and xt is not None else None

    def from_data(t, J, g, p0, p1, gam, ext=(), e0=None, e1=None, lam=()):
        state["probes"] += 1
        if not J == J:
            J = math.inf
        p0 = np.asarray(p0, float).reshape(n)
        p1 = np.asarray(p1, float).reshape(n)
        Ap = A.T @ p0
        A2p = A.T @ Ap
        n0, m0 = _norm(p0), _norm(p1)
        # the probe's rounding in p0, p1: relative probe_rel (codegen/walk.py), or with the
        # scaled frame absolute e0, e1 (p0 = Pi^T m, p1 = Pi^T e: the bound holds for the m
        # and e used, only these products round)
        if e0 is None:
            e0, e1 = pr * n0, pr * m0
            r1 = -2.0 * float(Ap @ (v0 + BRB @ p0)) - 2.0 * pr * na * n0 * (nv0 + brb * n0)
        else:
            r1 = -2.0 * float(Ap @ (v0 + BRB @ p0)) - 2.0 * na * e0 * (nv0 + brb * (n0 + e0))
            # (the ramp bound's row costate before e0, the anchor's last value)
            ext = tuple(ext) + tuple(float(v) for v in lam) + (e0,)
        gam = float(np.asarray(gam).flat[0])
        if J < state["best"]:
            state["best"], state["bt"], state["bg"] = J, t, g
            # the polish's curvature: r1 + 2 gamma is the fixed final state's J''; the
            # scaled frame's second-order data carry J''(b) of either kind (H1, anc[32]):
            # for PFF r1 + 2 gamma can exceed it by 1e7 and the Newton step stall in g's noise
            state["bc"] = r1 + 2.0 * gam if ft is None else float(ext[22])
        if len(ext):               # the scaled frame: norms raised by the rounding
            n0, m0 = n0 + e0, m0 + e1
        return (t, J, g, r1, n0, _norm(Ap) + na * e0, _norm(A2p) + na * na * e0, gam, m0,
                _norm(A.T @ p1) + na * e1) + tuple(ext)

    def lam_of(row, t):
        if ramp is None:
            return ()
        return lam_rows(ft, row, x0, xt) if t <= ramp.t_max else np.zeros(nlam)

    def anchor(t):
        stats["exact"] += 1
        if ft is not None:
            row = np.asarray(probe(t)[0], float).reshape(-1)
            return from_data(t, *graded_data(ft.probe(row, t, x0, xt, v0, v0z, BRB), t, tgr,
                                             cost), lam=lam_of(row, t))
        return from_data(t, *probe(t))

    def tab_anchor(j):
        stats["tab"] += 1
        if ft is not None:
            t = tab.grid[j]
            return from_data(t, *graded_data(ft.probe(ft.rows[j], t, x0, xt, v0, v0z, BRB), t,
                                             tgr, cost), lam=lam_of(ft.rows[j], t))
        return from_data(tab.grid[j], *tab.probe(j, x0, xt, v0, BRB))

    def anchor_near(lo, hi, b):
        j = snap_ok(tab, tab.snap(lo, hi, b), tsn) if tab is not None else -1
        if j < 0:
            return anchor(b)
        return tab_anchor(j)

    a = anchor_near(0.0, cap, min(p["t_seed"], cap))
    if tab is not None:            # the prescan: an early incumbent (no bound from it)
        j = p["tab"]["j0"]
        while j < tab.ng and tab.grid[j] < state["best"]:
            if tab.grid[j] < tgr:
                j += p["tab"]["prescan"]
                continue
            if ft is not None:
                J, g = ft.probe(ft.rows[j], tab.grid[j], x0, xt, v0, v0z, BRB)[:2]
            else:
                F, W = tab.F[j], tab.W[j]
                r = xt - tab.g[j] - F @ x0
                J = float(tab.grid[j] + r @ (W @ r))
            state["probes"] += 1
            if J < state["best"]:
                if ft is None:
                    p0 = F.T @ (W @ r)
                    g = 1.0 - float(p0 @ (2.0 * v0 + BRB @ p0))
                state["best"], state["bt"], state["bg"], state["bc"] = J, tab.grid[j], g, \
                    math.nan
            j += p["tab"]["prescan"]
    stack, deferred = [], []
    defer = p.get("defer", 0)
    ok = lambda anc: all(math.isfinite(v) for v in anc[1:])     # noqa: E731

    def push(item):
        if len(stack) < p["stack"]:
            stack.append(item)
        else:
            state["dropped"] = True

    def split(anc, lo, hi, L, R):
        b = anc[0]
        thr = state["best"] * (1.0 - eps)
        if ok(anc):
            rl = rr = 0.0
            # the ramp bound first, where it can reach far: J(b) above its gate times the
            # threshold (it is at most J(b) at b; near a minimum its data cost more than the
            # little it proves)
            if ramp is not None and b <= ramp.t_max and anc[1] > ramp.gate * thr:
                stats["ramp"] += 1
                i = len(anc) - 1 - nlam
                d = ramp.data(np.asarray(anc[i:i + nlam], float), b)
                if d is not None:
                    rl = ramp.reach(d, b, -1, b - lo, thr)
                    rr = ramp.reach(d, b, +1, hi - b, thr)
            if rl < b - lo:
                rl = max(rl, _reach(anc, -1, b - lo, thr, p, nv0))
            if rr < hi - b:
                rr = max(rr, _reach(anc, +1, hi - b, thr, p, nv0))
        else:                      # not evaluable here: nor below (see codegen/walk.py)
            rl, rr = b - lo, 0.0
        # the left part is searched first (pushed last)
        if b + rr < hi:
            push((b + rr, hi, anc, R))
        if b - rl > lo:
            push((lo, b - rl, L, anc))

    def run(phase):
        while stack and state["probes"] < p["max_probes"]:
            lo, hi, L, R = stack.pop()
            hi = min(hi, state["best"], cap)
            if tail is not None:
                hi = min(hi, tail.cut(state["best"] * (1.0 - eps)))
            if not hi - lo > p["width_rel"] * hi:
                continue
            slo, shi = lo, hi               # the snap's interval
            if cells is not None:
                lo, hi, mlo, mhi = cells.trim(lo, hi, state["best"] * (1.0 - eps))
                if not hi - lo > p["width_rel"] * hi:
                    continue
                # a trimmed end is a grid time: its table anchor may be taken (it reaches
                # into the interval from its end; the next trim there moves nothing)
                slo = math.nextafter(lo, -math.inf) if mlo else lo
                shi = math.nextafter(hi, math.inf) if mhi else hi
            tl, gl, tr, gr = L[0], L[2], R[0], R[2]
            if lo <= 0 or hi > 4.0 * lo:
                b = math.sqrt(max(lo, hi * p["geo_floor"]) * hi)
            elif gl < 0 < gr:
                # a minimum inside: Newton from the anchor of smaller |J'| (curvature
                # J'' = r1 + 2 gamma, the fixed final state's), else the secant
                an = L if -gl < gr else R
                cv = an[3] + 2.0 * an[7]
                if cv > 0 and math.isfinite(cv):
                    b = an[0] - an[2] / cv
                    cl = p.get("clamp_newton", p["clamp"])
                    if p.get("hermite"):
                        b = _hermite_root(L, R, b)
                else:
                    b = tl - gl * (tr - tl) / (gr - gl)
                    cl = p["clamp"]
                w = hi - lo
                b = min(max(b, lo + cl * w), hi - cl * w)
            else:
                b = 0.5 * (lo + hi)
            j = snap_ok(tab, tab.snap(slo, shi, b), tsn) if tab is not None else -1
            if j >= 0:
                anc = tab_anchor(j)
            elif phase == 1 and len(deferred) < defer:
                deferred.append((lo, hi, L, R))
                continue
            else:
                anc = anchor(b)
            split(anc, lo, hi, L, R)

    nan = math.nan
    none_l = (0.0,) + (nan,) * (9 if ft is None else 30 + NSO)
    none_r = (math.inf,) + none_l[1:]
    split(a, 0.0, min(state["best"], cap), none_l, none_r)
    run(1)
    # phase 2: the deferred cells, the most promising first, each narrowed by its two
    # anchors at the current best, then searched with exact probes
    while deferred and not stack and state["probes"] < p["max_probes"]:
        ib, kbest = 0, math.inf
        for i, d in enumerate(deferred):
            key = _key(d)
            if key < kbest:
                ib, kbest = i, key
        lo, hi, L, R = deferred[ib]
        deferred[ib] = deferred[-1]
        deferred.pop()
        thr = state["best"] * (1.0 - eps)
        hi = min(hi, state["best"])
        if tail is not None:
            hi = min(hi, tail.cut(thr))
        if ok(L):
            lo = max(lo, L[0] + _reach(L, +1, hi - L[0], thr, p, nv0))
        if ok(R):
            hi = min(hi, R[0] - _reach(R, -1, R[0] - lo, thr, p, nv0))
        if hi > lo:
            push((lo, hi, L, R))
            run(2)
    # not certified: an interval left unsearched (the probe limit) or dropped (the stack)
    certified = not stack and not deferred and not state["dropped"]
    # polish: Newton (the best anchor's curvature), then secant steps on J' from the best
    # point (each probe is a candidate, so the cost only decreases), until the step is below
    # 1e-12 t: tf is the stationary point, not only within EPS_REL in cost
    t, g, cv = state["bt"], state["bg"], state["bc"]
    if math.isfinite(state["best"]) and math.isfinite(g) and g != 0 and cv > 0 \
            and math.isfinite(cv):
        t2 = t - g / cv
        for _ in range(p.get("polish_probes", POLISH)):
            if not (0 < t2 < cap and abs(t2 - t) <= 1e-3 * t):
                break
            if abs(t2 - t) <= 1e-12 * t:
                break
            g2 = anchor(t2)[2]
            if not (math.isfinite(g2) and g2 != g):
                break
            tn = t2 - g2 * (t2 - t) / (g2 - g)
            t, g, t2 = t2, g2, tn
        # polish_last: the last point unprobed, taken when its cost is within polish_accept
        # of the best probed one (in C the final <kind>_cost call decides)
        if p.get("polish_last") and 0 < t2 < cap and abs(t2 - t) <= 1e-3 * t \
                and t2 != state["bt"]:
            best = state["best"]
            if anchor(t2)[1] <= best * (1.0 + p["polish_accept"]):
                stats["incumbent"] = state["best"]
                return t2, certified
    stats["incumbent"] = state["best"]
    return state["bt"], certified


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


