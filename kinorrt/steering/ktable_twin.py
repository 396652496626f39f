"""The numpy twin of ``kinorrt/kernels/csrc/ktable.c``: the three passes of the K(t) table
search (`kinorrt.steering.ktable` has the method and what it proves) over a loaded
`ktable.KTable`. The same floating-point operations in the same order as the C (no fused
multiply-adds, libm's exp), so the two agree bit for bit; the twin computes every cell's
coefficients at once where the C computes them per cell on demand (the same values: each is a
sum over m in ascending order from 0.0).

- `bounds(tab, raw)` -> (q (K, M), e (K, nc), lb (K, nc)): the pair's quadratic monomials,
  each cell's error e_c and its proven lower bound lb_c (from the cell's first three
  Chebyshev coefficients, the tail bound and the tangent of t; ``ktable`` step 1).
- `locate(tab, q, e, lb)` -> (K, 5): (tau, cell, t, F', F'') of the candidate per pair.
- `certify(tab, q, e, lb, thr)` -> (K,) 1 where every cell is proven >= thr.
"""
from __future__ import annotations

import math

import numpy as np

EPS = 2.0 ** -52
HMIN = 2.0 ** -40       # the narrowest piece of the branch and bound (tau units)
MAX_EVALS = 4000        # evaluations of F per pair in pass 2
SAMPLES = 9             # the locate pass's samples per cell
NEWTON = 30
LOW = 3                 # the Chebyshev coefficients of the cheap cell bound (degree 2)
RQ = 32.0 * EPS         # the quadratic minimum's rounding, relative to its terms' magnitude


def zcoords(tab, raw):
    """(z, za): z = zmap @ raw (K, N) as the C rounds it, and za >= |z_true| componentwise
    (za = |z| for a table whose zmap rows are exact in floating point: tab.exact_z)."""
    K, N = raw.shape[0], tab.N
    z = np.zeros((K, N))
    for l in range(N):
        z += raw[:, l:l + 1] * tab.zmap[:, l]
    if tab.exact_z:
        return z, np.abs(z)
    s = np.zeros((K, N))
    for l in range(N):
        s += np.abs(raw[:, l:l + 1]) * tab.zabs[:, l]
    return z, np.abs(z) + s * tab.gz


def bounds(tab, raw):
    """Pass 1: (q, e, lb) of raw rows [x0, target, 1] (module docstring)."""
    K, N, nc = raw.shape[0], tab.N, tab.nc
    z, za = zcoords(tab, raw)
    q = np.empty((K, tab.M))
    for m in range(tab.M):
        q[:, m] = z[:, tab.iu0[m]] * z[:, tab.iu1[m]]
    low = np.zeros((K, nc * (LOW + 1)))
    for m in range(tab.M):
        low += q[:, m:m + 1] * tab.TL[m]
    low = low.reshape(K, nc, LOW + 1)
    e = np.zeros((K, nc))
    s1 = np.zeros((K, nc))
    for i in range(N):
        e += (za[:, i] * za[:, i])[:, None] * tab.Wd[:, i]
    for i in range(N):
        s1 += za[:, i][:, None] * tab.Sc[:, i]
    e += (tab.cab * s1) * s1
    tail = low[:, :, LOW] + (tab.gsm * s1) * s1
    if not tab.exact_z:
        sd = np.zeros((K, nc))
        for i in range(N):
            sd += (za[:, i] - np.abs(z[:, i]))[:, None] * tab.Sc[:, i]
        e += tab.cabs * ((2.0 * s1 + sd) * sd)
        tail += tab.smax * ((2.0 * s1 + sd) * sd)
    e[:, tab.bad.astype(bool)] = math.inf
    f0, f1, f2 = low[:, :, 0], low[:, :, 1], low[:, :, 2]
    a2 = 2.0 * f2
    b = f1 + tab.tm1
    c0 = (f0 - f2) + tab.tm0
    gm, gp = (c0 - b) + a2, (c0 + b) + a2
    v = np.where(gm < gp, gm, gp)
    with np.errstate(all="ignore"):
        vert = (a2 > 0) & (np.abs(b) < 2.0 * a2)
        gv = c0 - (b * b) / (4.0 * a2)
    v = np.where(vert & (gv < v), gv, v)
    mag = ((np.abs(f0) + np.abs(f1)) + np.abs(f2)) + (tab.tm0 + np.abs(tab.tm1))
    lb2 = (v - (tail + e) * tab.infl) - RQ * mag
    lb = np.where(lb2 > tab.lo, lb2, tab.lo)
    # a pair's cells stop at the first c with lo_c >= U, U the least UB_c = t_mid + f_0 - f_2 +
    # tail + e_c (J(t_mid) <= UB_c) of its cells before c; the rest: J >= t only (e = inf)
    ub = ((tab.tm0 + (f0 - f2)) + tail) + e
    for k in range(K):
        U = math.inf
        for c in range(nc):
            if tab.lo[c] >= U:
                e[k, c:] = math.inf
                lb[k, c:] = tab.lo[c:]
                break
            if ub[k, c] < U:
                U = ub[k, c]
    return q, e, lb


def full(tab, q):
    """Every cell's Chebyshev coefficients f (K, nc, d+1) of the pairs' polynomials."""
    acc = np.zeros((q.shape[0], tab.T.shape[1]))
    for m in range(tab.M):
        acc += q[:, m:m + 1] * tab.T[m]
    return acc.reshape(q.shape[0], tab.nc, tab.d + 1)


def _eval(tab, fc, c, u):
    """(F, F', F'') at tau = u in cell c (F in tau units; fc the cell's coefficients)."""
    lh = tab.lh[c]
    t = math.exp(tab.lm[c] + lh * u)
    p0, p1, p2 = fc[0], 0.0, 0.0
    a0, a1, a2 = 1.0, 0.0, 0.0          # T_{j-1} and its derivatives
    b0, b1, b2 = u, 1.0, 0.0            # T_j
    for j in range(1, tab.d + 1):
        cj = fc[j]
        p0 += cj * b0
        p1 += cj * b1
        p2 += cj * b2
        n0 = 2.0 * u * b0 - a0
        n1 = 2.0 * b0 + 2.0 * u * b1 - a1
        n2 = 4.0 * b1 + 2.0 * u * b2 - a2
        a0, a1, a2, b0, b1, b2 = b0, b1, b2, n0, n1, n2
    return t + p0, t * lh + p1, (t * lh) * lh + p2


def _value(tab, fc, c, u):
    """F at tau = u in cell c (Clenshaw)."""
    b1, b2 = 0.0, 0.0
    for j in range(tab.d, 0, -1):
        b1, b2 = fc[j] + (2.0 * u) * b1 - b2, b1
    return math.exp(tab.lm[c] + tab.lh[c] * u) + (fc[0] + u * b1 - b2)


def _newton(tab, fc, c, u):
    F, F1, F2 = _eval(tab, fc, c, u)
    for _ in range(NEWTON):
        if not F2 > 0:
            break
        step = F1 / F2
        moved = False
        for _ in range(5):
            un = min(1.0, max(-1.0, u - step))
            if un == u:
                break
            G = _eval(tab, fc, c, un)
            if G[0] <= F:
                u, (F, F1, F2), moved = un, G, True
                break
            step = 0.5 * step
        if not moved or abs(step) < 1e-14:
            break
    return F, u, F1, F2


def locate(tab, q, e, lb):
    """Pass 1's candidate per pair: (tau, cell, t, F', F''), cell -1 when none. The cells in
    increasing lb while lb is below the best value found are sampled at SAMPLES points and
    Newton runs from each one's best sample (a minimum narrower than the samples' spacing is
    found in its cell); then Newton in the neighbouring cell when the best stops at an edge."""
    K = q.shape[0]
    f = full(tab, q)
    out = np.full((K, 5), math.nan)
    out[:, 1] = -1
    us = [-1.0 + 2.0 * k / (SAMPLES - 1) for k in range(SAMPLES)]
    for k in range(K):
        fk, lk = f[k], lb[k]
        seen = np.zeros(tab.nc, bool)
        best, bc, bu, b1, b2 = math.inf, -1, 0.0, 0.0, 0.0
        while True:
            c, lmin = -1, best
            for i in range(tab.nc):
                if not seen[i] and lk[i] < lmin:
                    c, lmin = i, lk[i]
            if c < 0:
                break
            seen[c] = True
            sv, su = math.inf, 0.0
            for u in us:
                v = _value(tab, fk[c], c, u)
                if v < sv:
                    sv, su = v, u
            if not sv < best:
                continue
            F, u, F1, F2 = _newton(tab, fk[c], c, su)
            if F < best:
                best, bc, bu, b1, b2 = F, c, u, F1, F2
        if bc < 0:
            continue
        c, u, F, F1, F2 = bc, bu, best, b1, b2
        nb = bc + 1 if u == 1.0 else bc - 1 if u == -1.0 else -1
        if 0 <= nb < tab.nc:
            G = _newton(tab, fk[nb], nb, -u)
            if G[0] < F:
                (F, u, F1, F2), c = G, nb
        t = min(tab.edges[c + 1], max(tab.edges[c], math.exp(tab.lm[c] + tab.lh[c] * u)))
        out[k] = (u, c, t, F1, F2)
    return out


def _cell_ok(tab, fc, c, e, thr) -> bool:
    """Every point of cell c proven >= thr: the crude bound, then the branch and bound."""
    lb = tab.lo[c] + fc[0]
    for j in range(1, tab.d + 1):
        lb = lb - abs(fc[j])
    if lb - e >= thr:
        return True
    lh, tb = tab.lh[c], tab.hi[c]
    A = [0.0, 0.0, 0.0, 0.0]
    for j in range(tab.d + 1):
        aj = abs(fc[j])
        for k in range(4):
            A[k] += aj * tab.tmax[k, j]
    M3 = A[3] + ((tb * lh) * lh) * lh
    rf = tab.rnd * (((A[0] + tb) + (A[1] + tb * lh)) + (A[2] + (tb * lh) * lh))
    stack, evals = [(0.0, 1.0)], 0
    while stack:
        u, h = stack.pop()
        evals += 1
        if evals > MAX_EVALS:
            return False
        F, F1, F2 = _eval(tab, fc, c, u)
        if F + e + rf < thr:
            return False
        if F2 > 0 and abs(F1) < F2 * h:
            qv = -(F1 * F1) / (2.0 * F2)
        else:
            qv = -abs(F1) * h + (0.5 * F2) * h * h
        if F + qv - M3 * h * h * h / 6.0 - e - rf >= thr:
            continue
        if not h > HMIN:
            return False
        h = 0.5 * h
        stack.append((u + h, h))
        stack.append((u - h, h))
    return True


def certify(tab, q, e, lb, thr):
    """Pass 2: 1 where every cell is proven >= thr (thr NaN: 0), per pair."""
    K = q.shape[0]
    f = full(tab, q)
    ok = np.zeros(K, np.int64)
    for k in range(K):
        th = thr[k]
        if not th == th:
            continue
        good = True
        for c in range(tab.nc):
            if tab.lo[c] >= th or lb[k, c] >= th:
                continue
            if not math.isfinite(e[k, c]) or not _cell_ok(tab, f[k, c], c, e[k, c], th):
                good = False
                break
        ok[k] = good
    return ok
