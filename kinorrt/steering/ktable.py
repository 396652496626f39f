"""The certified arrival-time search over a K(t) table (``generated/<m>/ktable_<kind>.npz``),
batched: the loader and the numpy twin of ``kinorrt/kernels/csrc/ktable.c``.

What the table proves
---------------------
For a linear model and kind the optimal cost at horizon t is J(t) = t + z^T K(t) z, z = zmap @
[x0; target; 1], K(t) independent of the pair. On cell c = [a_c, b_c] with
tau = (2 ln t - ln a_c - ln b_c) / (ln b_c - ln a_c) the table holds a Chebyshev polynomial
P_c(tau) = sum_j coef[c, j] T_j(tau) and a PROVEN bound: for every t in the cell and every z,
|z^T K(t) z - z~^T P_c z~| <= delta_c sum_i weight_ci z~_i^2, z~ = scale_c * z. Nothing is
claimed outside [t_lo, t_hi] = [edges[0], edges[-1]].

The search (one pair; batched, the product is one GEMM over the pairs)
--------------------------------------------------------------------
1. Per cell the coefficients f_j = z~^T coef[c, j] z~ of the pair's polynomial, and its error
   e_c = delta_c sum_i weight_ci z~_i^2 + gamma cab_c (sum_i |z~_i|)^2 (the second term bounds
   the rounding of the product, the folded scale and z's difference coordinates:
   cab_c = sum_j max |coef[c, j]|). So J(t) >= F_c(tau) - e_c with F_c = t(tau) + sum_j f_j T_j.
   The crude cell bound LB_c = a_c + f_0 - sum_{j>=1} |f_j| - e_c.
2. Locate (pass 1): the cells in increasing LB_c while LB_c is below the best sampled value are
   sampled at 9 points; Newton (with backtracking) on F from the best sample, also in the
   neighbouring cell when it stops at a cell edge. The candidate tf; then one Newton step on
   the EXACT dJ/dt of the generated ``<kind>_cost`` (curvature from the table) is tried.
3. The incumbent J_inc is the generated EXACT cost at the returned tf (never the table's).
   thr = J_inc (1 - eps_rel), eps_rel the walk's (1e-8).
4. Certify (pass 2): every part of (0, T] has a proven lower bound >= thr:
   - t >= max(thr, ...): J(t) >= t; so t_hi >= thr is required (above it nothing is known) and
     cells with a_c >= thr need nothing;
   - a cell with LB_c >= thr is done; otherwise branch and bound in tau on [-1, 1]: on
     [u - h, u + h] Taylor's theorem gives F >= F(u) + qmin(F'(u), F''(u), h) - M3 h^3 / 6 with
     M3 = t(b) L^3 + sum_j |f_j| T_j'''(1) >= sup |F'''| (L = (ln b - ln a) / 2), lowered by e_c
     and by the evaluation's rounding (8 (d + 2)^2 eps sum_k (t(b) L^k + sum_j |f_j| T_j^(k)(1)));
     halved until >= thr; a point where F(u) + e_c + rounding < thr (a cost below the incumbent's
     threshold exists) or a piece narrower than 2^-40 or more than MAX_EVALS evaluations: not
     certified;
   - (0, t_lo]: the dual bound of the walk (codegen/walk.py) from the exact cost at b = t_lo:
     J(s) >= J(b) - int_s^b rho, rho(r) <= 1 - 2 d^T e^{A r} v0 (d = -lam_b / 2 the costate of
     the exact probe, q(r) = e^{A^T r} d, v0 = A x0 + c), and |e^{Ar} - I| <= e^{|A| r} - 1, so
     J(s) >= J(b) - b max(0, X), X = 1 + lam_b^T v0 + |lam_b| |v0| (e^{|A| b} - 1 + 1e-12)
     (the 1e-12: the dot product's rounding), with J(b) lowered by LEFT_REL for the generated
     cost's rounding.
   A pair that passes all gets tf and the exact cost's outputs; the rest are not certified here
   (model.py runs the walk ``<kind>_opt`` for them).
So the returned cost is within eps_rel of the global minimum over (0, t_cap] whenever the table's
bound holds (what the generator proves) and the generated cost is exact to LEFT_REL; tf is the
minimiser of the table polynomial, polished by one exact Newton step (not certified itself, as in
the walk: the certified quantity is the cost).

The twin and the C kernel do the same floating-point operations in the same order (no fused
multiply-adds, libm's exp), so they agree bit for bit.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from kinorrt.errors import ArtifactError, env_switch

EPS = 2.0 ** -52
HMIN = 2.0 ** -40       # the narrowest piece of the branch and bound (tau units)
MAX_EVALS = 4000        # evaluations of F per pair in pass 2
LEFT_REL = 1e-6         # the generated cost's rounding allowed at t_lo (the sweep: 1e-13;
                        # J(t_lo) is far above the threshold when the bound serves at all)
SAMPLES = 9             # the locate pass's samples per cell
NEWTON = 30
_KERNEL = {"make": None}


def enabled() -> bool:
    """``KINORRT_KTABLE``: unset, empty or 1 / on / true / yes uses the tables; 0 / off / false
    / no turns them off (the walk only)."""
    return env_switch("KINORRT_KTABLE")


def register_kernel(make) -> None:
    """Called by `kinorrt.kernels.ktable` (a higher layer): make(table) -> the C passes or
    None (kernels off or unavailable)."""
    _KERNEL["make"] = make


def _bad(path, field, want):
    raise ArtifactError(f"{path}: field {field!r}: expected {want}; regenerate the model")


class KTable:
    """One loaded table with the arrays the passes use (module docstring)."""

    def __init__(self, path: Path, kind: str, n: int, target_dim: int):
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                raw = {k: f[k] for k in f.files}
        except (OSError, ValueError) as exc:
            raise ArtifactError(f"{path} is unreadable ({exc}); regenerate the model") from None
        for k in ("edges", "scale", "coef", "delta", "weight", "zmap", "meta"):
            if k not in raw:
                _bad(path, k, "present")
        try:
            meta = json.loads(str(raw["meta"]))
        except (TypeError, ValueError):
            _bad(path, "meta", "a JSON string")
        N = n + target_dim + 1
        edges, scale, coef = (np.asarray(raw[k], float) for k in ("edges", "scale", "coef"))
        delta, weight, zmap = (np.asarray(raw[k], float) for k in ("delta", "weight", "zmap"))
        if meta.get("version") != 1 or meta.get("kind") != kind or meta.get("n") != n \
                or meta.get("target_dim") != target_dim:
            _bad(path, "meta", f"version 1, kind {kind}, n {n}, target_dim {target_dim}")
        if edges.ndim != 1 or len(edges) < 2 or not (np.diff(edges) > 0).all() \
                or not edges[0] > 0 or not np.isfinite(edges).all():
            _bad(path, "edges", "increasing positive finite cell edges")
        nc = len(edges) - 1
        if coef.ndim != 4 or coef.shape[0] != nc or coef.shape[2:] != (N, N) \
                or not np.isfinite(coef).all() or (coef != coef.transpose(0, 1, 3, 2)).any():
            _bad(path, "coef", f"(cells, degree + 1, {N}, {N}) finite, symmetric")
        if scale.shape != (nc, N) or not (scale > 0).all() or not np.isfinite(scale).all():
            _bad(path, "scale", f"({nc}, {N}) positive finite")
        if delta.shape != (nc,) or (delta < 0).any() or np.isnan(delta).any():
            _bad(path, "delta", f"({nc},) >= 0 (inf: not certified)")
        if weight.shape != (nc, N) or not (weight >= 0).all() or not np.isfinite(weight).all():
            _bad(path, "weight", f"({nc}, {N}) finite >= 0")
        if zmap.shape != (N, N) or not np.isfinite(zmap).all():
            _bad(path, "zmap", f"({N}, {N}) finite")
        self.path, self.kind, self.meta = path, kind, meta
        self.N, self.nc, self.d = N, nc, coef.shape[1] - 1
        self.edges, self.zmap = edges, np.ascontiguousarray(zmap)
        self.t_lo, self.t_hi = float(edges[0]), float(edges[-1])
        d, iu = self.d, np.triu_indices(N)
        self.M = len(iu[0])
        sc = (coef * scale[:, None, :, None]) * scale[:, None, None, :]
        T = sc[:, :, iu[0], iu[1]] * np.where(iu[0] == iu[1], 1.0, 2.0)   # (nc, d+1, M)
        self.T = np.ascontiguousarray(T.transpose(2, 0, 1).reshape(self.M, nc * (d + 1)))
        self.iu0, self.iu1 = iu[0].astype(np.int64), iu[1].astype(np.int64)
        fin = np.isfinite(delta)
        self.Wd = np.ascontiguousarray(np.where(fin[:, None], delta[:, None] * weight, 0.0)
                                       * scale * scale)
        self.bad = np.ascontiguousarray((~fin).astype(np.int64))
        self.Sc = np.ascontiguousarray(scale)
        gamma = 2.0 * (self.M + 2 * N + 8) * EPS
        self.cab = np.ascontiguousarray(gamma * np.abs(coef).max(axis=(2, 3)).sum(1))
        la, lb = np.log(edges[:-1]), np.log(edges[1:])
        self.lo, self.hi = edges[:-1].copy(), edges[1:] * (1.0 + 4.0 * EPS)
        self.lm, self.lh = 0.5 * (la + lb), 0.5 * (lb - la)
        j = np.arange(d + 1, dtype=float)
        j2 = j * j
        self.tmax = np.ascontiguousarray(np.stack([np.ones(d + 1), j2, j2 * (j2 - 1) / 3.0,
                                                   j2 * (j2 - 1) * (j2 - 4) / 15.0]))
        self.rnd = 8.0 * (d + 2) ** 2 * EPS

    # ------------------------------------------------------------------ pass 1 (twin)
    def coefficients(self, raw: np.ndarray):
        """(f (K, nc, d+1), e (K, nc), LB (K, nc)) of raw rows [x0, target, 1]."""
        K, N = raw.shape[0], self.N
        z = np.zeros((K, N))
        for l in range(N):
            z += raw[:, l:l + 1] * self.zmap[:, l]
        acc = np.zeros((K, self.T.shape[1]))
        for m in range(self.M):
            acc += (z[:, self.iu0[m]] * z[:, self.iu1[m]])[:, None] * self.T[m]
        f = acc.reshape(K, self.nc, self.d + 1)
        e = np.zeros((K, self.nc))
        s1 = np.zeros((K, self.nc))
        for i in range(N):
            e += (z[:, i] * z[:, i])[:, None] * self.Wd[:, i]
        for i in range(N):
            s1 += np.abs(z[:, i])[:, None] * self.Sc[:, i]
        e += (self.cab * s1) * s1
        e[:, self.bad.astype(bool)] = math.inf
        lb = self.lo + f[:, :, 0]
        for j in range(1, self.d + 1):
            lb = lb - np.abs(f[:, :, j])
        lb = lb - e
        return f, e, lb

    def _eval(self, fc, c, u):
        """(F, F', F'') at tau = u in cell c (F in tau units; fc the cell's coefficients)."""
        lh = self.lh[c]
        t = math.exp(self.lm[c] + lh * u)
        p0, p1, p2 = fc[0], 0.0, 0.0
        a0, a1, a2 = 1.0, 0.0, 0.0          # T_{j-1} and its derivatives
        b0, b1, b2 = u, 1.0, 0.0            # T_j
        for j in range(1, self.d + 1):
            cj = fc[j]
            p0 += cj * b0
            p1 += cj * b1
            p2 += cj * b2
            n0 = 2.0 * u * b0 - a0
            n1 = 2.0 * b0 + 2.0 * u * b1 - a1
            n2 = 4.0 * b1 + 2.0 * u * b2 - a2
            a0, a1, a2, b0, b1, b2 = b0, b1, b2, n0, n1, n2
        return t + p0, t * lh + p1, (t * lh) * lh + p2

    def _value(self, fc, c, u):
        """F at tau = u in cell c (Clenshaw)."""
        b1, b2 = 0.0, 0.0
        for j in range(self.d, 0, -1):
            b1, b2 = fc[j] + (2.0 * u) * b1 - b2, b1
        return math.exp(self.lm[c] + self.lh[c] * u) + (fc[0] + u * b1 - b2)

    def _newton(self, fc, c, u):
        F, F1, F2 = self._eval(fc, c, u)
        for _ in range(NEWTON):
            if not F2 > 0:
                break
            step = F1 / F2
            moved = False
            for _ in range(5):
                un = min(1.0, max(-1.0, u - step))
                if un == u:
                    break
                G = self._eval(fc, c, un)
                if G[0] <= F:
                    u, (F, F1, F2), moved = un, G, True
                    break
                step = 0.5 * step
            if not moved or abs(step) < 1e-14:
                break
        return F, u, F1, F2

    def locate(self, f, lb):
        """Pass 1's candidate per pair: (tau, cell, t, F', F''), cell -1 when none."""
        K = f.shape[0]
        out = np.full((K, 5), math.nan)
        out[:, 1] = -1
        us = [-1.0 + 2.0 * k / (SAMPLES - 1) for k in range(SAMPLES)]
        for k in range(K):
            fk, lk = f[k], lb[k]
            seen = np.zeros(self.nc, bool)
            best, bc, bu = math.inf, -1, 0.0
            while True:
                c, lmin = -1, best
                for i in range(self.nc):
                    if not seen[i] and lk[i] < lmin:
                        c, lmin = i, lk[i]
                if c < 0:
                    break
                seen[c] = True
                for u in us:
                    v = self._value(fk[c], c, u)
                    if v < best:
                        best, bc, bu = v, c, u
            if bc < 0:
                continue
            F, u, F1, F2 = self._newton(fk[bc], bc, bu)
            c = bc
            nb = bc + 1 if u == 1.0 else bc - 1 if u == -1.0 else -1
            if 0 <= nb < self.nc:
                G = self._newton(fk[nb], nb, -u)
                if G[0] < F:
                    (F, u, F1, F2), c = G, nb
            t = min(self.edges[c + 1], max(self.edges[c], math.exp(self.lm[c] + self.lh[c] * u)))
            out[k] = (u, c, t, F1, F2)
        return out

    # ------------------------------------------------------------------ pass 2 (twin)
    def _cell_ok(self, fc, c, e, thr) -> bool:
        lh, tb = self.lh[c], self.hi[c]
        A = [0.0, 0.0, 0.0, 0.0]
        for j in range(self.d + 1):
            aj = abs(fc[j])
            for k in range(4):
                A[k] += aj * self.tmax[k, j]
        M3 = A[3] + ((tb * lh) * lh) * lh
        rf = self.rnd * (((A[0] + tb) + (A[1] + tb * lh)) + (A[2] + (tb * lh) * lh))
        stack, evals = [(0.0, 1.0)], 0
        while stack:
            u, h = stack.pop()
            evals += 1
            if evals > MAX_EVALS:
                return False
            F, F1, F2 = self._eval(fc, c, u)
            if F + e + rf < thr:
                return False
            if F2 > 0 and abs(F1) < F2 * h:
                q = -(F1 * F1) / (2.0 * F2)
            else:
                q = -abs(F1) * h + (0.5 * F2) * h * h
            if F + q - M3 * h * h * h / 6.0 - e - rf >= thr:
                continue
            if not h > HMIN:
                return False
            h = 0.5 * h
            stack.append((u + h, h))
            stack.append((u - h, h))
        return True

    def certify(self, f, e, lb, thr):
        """Pass 2: 1 where every cell is proven >= thr (thr NaN: 0), per pair."""
        K = f.shape[0]
        ok = np.zeros(K, np.int64)
        for k in range(K):
            th = thr[k]
            if not th == th:
                continue
            good = True
            for c in range(self.nc):
                if self.lo[c] >= th or lb[k, c] >= th:
                    continue
                if not math.isfinite(e[k, c]) or not self._cell_ok(f[k, c], c, e[k, c], th):
                    good = False
                    break
            ok[k] = good
        return ok


class TableSearch:
    """A model kind's table with the C passes (when registered and on) or the twin."""

    def __init__(self, table: KTable, A, c, eps_rel: float, t_cap: float):
        self.table = table
        self.A, self.c = np.asarray(A, float), np.asarray(c, float).reshape(-1)
        self.a_norm = float(np.linalg.norm(self.A, 2)) * (1.0 + 1e-12)
        self.eps, self.t_cap = float(eps_rel), float(t_cap)
        self._kernel = None
        self._made = False

    def passes(self):
        """The C passes (an object with coefficients/locate/certify) or the twin."""
        if not self._made and _KERNEL["make"] is not None:
            self._kernel = _KERNEL["make"](self.table)
            self._made = True
        k = self._kernel
        return k if k is not None and k.active() else self.table

    def search(self, x0, tg, cost, stats: dict | None = None):
        """(tf (K,), certified (K,) bool, the cost outputs at tf) for pairs x0, tg; cost(x0, tg,
        tf) -> the generated ``<kind>_cost`` outputs (cost, running, penalty, lam, xf, dcost)."""
        tab, K = self.table, x0.shape[0]
        impl = self.passes()
        raw = np.ascontiguousarray(np.hstack([x0, tg, np.ones((K, 1))]))
        f, e, lb = impl.coefficients(raw)
        loc = impl.locate(f, lb)
        has = loc[:, 1] >= 0
        tf = np.where(has, loc[:, 2], tab.t_lo)
        outs = cost(x0, tg, tf)
        J, dJ = outs[0], outs[5]
        # one Newton step on the exact dJ/dt (curvature from the table), kept when cheaper
        lh = tab.lh[np.where(has, loc[:, 1], 0).astype(int)]
        with np.errstate(all="ignore"):
            jtt = (loc[:, 4] - lh * loc[:, 3]) / (tf * lh) ** 2
            t2 = tf - dJ / jtt
        sel = np.flatnonzero(has & (jtt > 0) & np.isfinite(t2) & (np.abs(t2 - tf) <= 1e-3 * tf)
                             & (t2 >= tab.t_lo) & (t2 <= tab.t_hi) & (t2 != tf))
        if sel.size:
            o2 = cost(x0[sel], tg[sel], t2[sel])
            better = np.flatnonzero(o2[0] < J[sel])
            if better.size:
                rows = sel[better]
                tf = tf.copy()
                tf[rows] = t2[rows]
                outs = [o.copy() for o in outs]
                for o, n in zip(outs, o2):
                    o[rows] = n[better]
                J = outs[0]
        thr = J * (1.0 - self.eps)
        # (0, t_lo]: the dual bound from the exact cost at t_lo (module docstring)
        lo = cost(x0, tg, np.full(K, tab.t_lo))
        v0 = x0 @ self.A.T + self.c
        nlam, nv0 = np.sqrt((lo[3] ** 2).sum(1)), np.sqrt((v0 ** 2).sum(1))
        b = tab.t_lo
        with np.errstate(all="ignore"):
            X = 1.0 + (lo[3] * v0).sum(1) + nlam * nv0 * (math.expm1(self.a_norm * b) + 1e-12)
            left = lo[0] * (1.0 - LEFT_REL) - b * np.maximum(X, 0.0) * (1.0 + LEFT_REL)
        good = has & np.isfinite(J) & (left >= thr) & (tab.t_hi >= thr) & (tf <= self.t_cap)
        ok = impl.certify(f, e, lb, np.where(good, thr, math.nan)).astype(bool) & good
        if stats is not None:
            stats.update(pairs=K, certified=int(ok.sum()), left_fail=int((has & ~(left >= thr)).sum()),
                         right_fail=int((tab.t_hi < thr).sum()))
        return tf, ok, outs
