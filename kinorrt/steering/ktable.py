"""The certified arrival-time search over a K(t) table (``generated/<m>/ktable_<kind>.npz``),
batched: the loader (`KTable`) and the search (`TableSearch`).

What the table proves
---------------------
For a linear model and kind the optimal cost at horizon t is J(t) = t + z^T K(t) z, z = zmap @
[x0; target; 1], K(t) independent of the pair. On cell c = [a_c, b_c] with
tau = (2 ln t - ln a_c - ln b_c) / (ln b_c - ln a_c) the table holds a Chebyshev polynomial
P_c(tau) = sum_j coef[c, j] T_j(tau) and a PROVEN bound: for every t in the cell and every z,
|z^T K(t) z - z~^T P_c z~| <= delta_c sum_i weight_ci z~_i^2, z~ = scale_c * z. Nothing is
claimed outside [t_lo, t_hi] = [edges[0], edges[-1]].

The search (one pair; batched, the passes are one C call each over the pairs)
----------------------------------------------------------------------------
1. Bounds (pass 1, `ktable_twin.bounds`): the pair's quadratic monomials q (z = zmap @ [x0;
   target; 1]), and per cell the error e_c = delta_c sum_i weight_ci z~_i^2 + gamma cab_c
   (sum_i |z~_i|)^2 (the second term bounds the rounding of the product, the folded scale and
   z's difference coordinates: cab_c = sum_j max |coef[c, j]|; a zmap whose rows are not
   exact in floating point (`KTable.exact_z`) uses |z_i| + gz sum_l |zmap_il| |raw_l| >=
   |z_true,i| throughout and adds the change of the product, cabs_c (2 s1 + sd) sd). So J(t)
   >= F_c(tau) - e_c with F_c = t(tau) + sum_j f_j T_j, f_j = z~^T coef[c, j] z~. The cheap
   cell bound computes only f_0, f_1, f_2 and a tail z~^T S_c z~ >= sum_{j>=3} |f_j| (S_c from
   each coefficient's eigendecomposition with its residuals: `_tail_matrix`), with t(tau) >=
   t_mid (1 + L tau) (convexity): lb_c = max(a_c, min_tau [quadratic] - (tail + e_c) (1 + ...)
   - rounding), 4 of the (d+1) columns per cell. A pair's cells stop at the first c with a_c
   >= U, U the least upper bound t_mid + f_0 - f_2 + tail + e of its cells so far (J >= t >= U
   there); the rest get e = inf (a cell the threshold reaches there: not certified).
2. Locate (`ktable_twin.locate`): the cells in increasing lb while lb is below the best value
   found get their d+1 coefficients (on demand, in C) and are sampled at 9 points; Newton
   (with backtracking) on F from each one's best sample, then in the neighbouring cell when
   the best stops at a cell edge. The candidate tf; one Newton step on the EXACT dJ/dt of the
   generated ``<kind>_cost`` (curvature from the table) is tried where it predicts a gain above
   POLISH_GAIN J (the table's minimiser is exact to rounding on the bench pairs), in one call
   with the probe at t_lo below.
3. The incumbent J_inc is the generated EXACT cost at the returned tf (never the table's).
   thr = J_inc (1 - eps_rel), eps_rel the walk's (1e-8).
4. Certify (pass 2): every part of (0, T] has a proven lower bound >= thr:
   - t >= max(thr, ...): J(t) >= t; so t_hi >= thr is required (above it nothing is known) and
     cells with a_c >= thr need nothing;
   - a cell with lb_c >= thr is done; otherwise its d+1 coefficients, the crude bound a_c + f_0 -
     sum_{j>=1} |f_j| - e_c >= thr, else branch and bound in tau on [-1, 1]: on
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
minimiser of the table polynomial, polished by one exact Newton step where that predicts a gain
(not certified itself, as in the walk: the certified quantity is the cost).

The twin (`kinorrt.steering.ktable_twin`) and the C kernel (``kinorrt/kernels/csrc/ktable.c``,
registered by `kinorrt.kernels.ktable`, which ``kinorrt/__init__.py`` imports) do the same
floating-point operations in the same order (no fused multiply-adds, libm's exp), so they agree
bit for bit.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from kinorrt.errors import ArtifactError, env_switch
from kinorrt.steering import ktable_twin
from kinorrt.steering.ktable_twin import EPS, HMIN, LOW, MAX_EVALS, NEWTON, SAMPLES  # noqa: F401

LEFT_REL = 1e-6         # the generated cost's rounding allowed at t_lo (the sweep: 1e-13;
                        # J(t_lo) is far above the threshold when the bound serves at all)
POLISH_GAIN = 1e-12     # the exact Newton polish's least predicted gain, relative to J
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
                or coef.shape[1] < LOW \
                or not np.isfinite(coef).all() or (coef != coef.transpose(0, 1, 3, 2)).any():
            _bad(path, "coef", f"(cells, degree + 1 >= {LOW}, {N}, {N}) finite, symmetric")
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
        # the cheap cell bound (module docstring, step 1): per cell the columns of the first
        # LOW coefficients and of the tail matrix S_c (`_tail_matrix`), and the tangent of t
        # at the cell's middle
        S = np.stack([_tail_matrix(coef[c, LOW:], N, d) for c in range(nc)])
        TS = (S * scale[:, :, None]) * scale[:, None, :]
        TS = TS[:, iu[0], iu[1]] * np.where(iu[0] == iu[1], 1.0, 2.0)      # (nc, M)
        low = np.concatenate([T.transpose(2, 0, 1)[:, :, :LOW], TS.T[:, :, None]], axis=2)
        self.TL = np.ascontiguousarray(low.reshape(self.M, nc * (LOW + 1)))
        self.smax = np.ascontiguousarray(np.abs(S).max(axis=(1, 2)) * (1.0 + 8.0 * EPS))
        self.gsm = np.ascontiguousarray(2.0 * (self.M + 2 * N + 8) * EPS * self.smax)
        tmid = np.exp(self.lm)
        self.tm0, self.tm1 = tmid * (1.0 - 1e-11), tmid * self.lh
        self.infl = 1.0 + 8.0 * (N + 8) * EPS
        # z's rounding: a zmap whose rows have at most two nonzero entries, each a signed
        # power of two (difference coordinates), gives z to one rounding (within gamma);
        # any other zmap adds |z_true - z| <= gz sum_l |zmap_il| |raw_l| to the bounds
        nz = zmap != 0
        mant = np.frexp(np.abs(zmap))[0]
        self.exact_z = bool((nz.sum(1) <= 2).all() and (mant[nz] == 0.5).all())
        self.zabs = np.ascontiguousarray(np.abs(zmap))
        self.gz = (N + 2) * EPS
        self.cabs = np.ascontiguousarray(np.abs(coef).max(axis=(2, 3)).sum(1)
                                         * (1.0 + 4.0 * (d + 2) * EPS))

    # the passes of the twin (ktable_twin.py; the C kernel has the same three)
    def bounds(self, raw):
        return ktable_twin.bounds(self, raw)

    def locate(self, q, e, lb):
        return ktable_twin.locate(self, q, e, lb)

    def certify(self, q, e, lb, thr):
        return ktable_twin.certify(self, q, e, lb, thr)


def _tail_matrix(C, N: int, d: int) -> np.ndarray:
    """S with |z^T C_j z| <= z^T S_j z for every z and j, S = sum_j S_j (so sum_{j >= LOW}
    |f_j| <= z~^T S z~): S_j = V |L| V^T + r_j I from C_j's eigendecomposition C_j ~ V L V^T.
    S_j -+ C_j = V (|L| -+ L) V^T (positive semi-definite for any V) plus the residuals
    E1 = C_j - V L V^T and E2 = fl(V |L| V^T) - V |L| V^T, whose 2-norms r_j bounds by Frobenius
    norms: |fl(E1) - E1| and |E2| are below g (V |L| |V|^T + |C_j|) elementwise; the sum's
    rounding adds g_d |sum| to the diagonal."""
    g = 2.0 * (N + 4) * EPS
    S, Sabs = np.zeros((N, N)), np.zeros((N, N))
    for Cj in C:
        lam, V = np.linalg.eigh(Cj)
        B = (V * np.abs(lam)) @ V.T
        B = 0.5 * (B + B.T)
        G = (np.abs(V) * np.abs(lam)) @ np.abs(V).T
        R1 = Cj - (V * lam) @ V.T
        r = (np.linalg.norm(R1) + g * (3.0 * np.linalg.norm(G) + np.linalg.norm(Cj))) \
            * (1.0 + 1e-10) + 1e-300
        Bj = B + r * np.eye(N)
        S += Bj
        Sabs += np.abs(Bj)
    S += (2.0 * (d + 2) * EPS * np.linalg.norm(Sabs) * (1.0 + 1e-10)) * np.eye(N)
    return 0.5 * (S + S.T)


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
        n = x0.shape[1]
        raw = np.empty((K, tab.N))
        raw[:, :n] = x0
        raw[:, n:-1] = tg
        raw[:, -1] = 1.0
        q, e, lb = impl.bounds(raw)
        loc = impl.locate(q, e, lb)
        has = loc[:, 1] >= 0
        tf = np.where(has, loc[:, 2], tab.t_lo)
        outs = cost(x0, tg, tf)
        J, dJ = outs[0], outs[5]
        # one Newton step on the exact dJ/dt (curvature from the table), tried where it
        # predicts a gain dJ^2 / (2 J'') above POLISH_GAIN J (the table's minimiser is
        # usually exact to rounding: the bench pairs gain <= 3e-12 J) and kept when cheaper;
        # evaluated in one call with (0, t_lo]'s probe at t_lo
        lh = tab.lh[np.where(has, loc[:, 1], 0).astype(int)]
        with np.errstate(all="ignore"):
            jtt = (loc[:, 4] - lh * loc[:, 3]) / (tf * lh) ** 2
            cand = has & (dJ * dJ / (2.0 * jtt) > POLISH_GAIN * np.abs(J))
            if cand.any():
                t2 = tf - dJ / jtt
                cand &= (jtt > 0) & np.isfinite(t2) & (np.abs(t2 - tf) <= 1e-3 * tf) \
                    & (t2 >= tab.t_lo) & (t2 <= tab.t_hi) & (t2 != tf)
        sel = np.flatnonzero(cand)
        if sel.size:
            both = cost(np.concatenate([x0[sel], x0]), np.concatenate([tg[sel], tg]),
                        np.concatenate([t2[sel], np.full(K, tab.t_lo)]))
            o2, lo = [o[:sel.size] for o in both], [o[sel.size:] for o in both]
            better = np.flatnonzero(o2[0] < J[sel])
            if better.size:
                rows = sel[better]
                tf = tf.copy()
                tf[rows] = t2[rows]
                outs = [o.copy() for o in outs]
                for o, v in zip(outs, o2):
                    o[rows] = v[better]
                J = outs[0]
        else:
            lo = cost(x0, tg, np.full(K, tab.t_lo))
        thr = J * (1.0 - self.eps)
        # (0, t_lo]: the dual bound from the exact cost at t_lo (module docstring)
        v0 = x0 @ self.A.T + self.c
        nlam, nv0 = np.sqrt((lo[3] ** 2).sum(1)), np.sqrt((v0 ** 2).sum(1))
        b = tab.t_lo
        with np.errstate(all="ignore"):
            X = 1.0 + (lo[3] * v0).sum(1) + nlam * nv0 * (math.expm1(self.a_norm * b) + 1e-12)
            left = lo[0] * (1.0 - LEFT_REL) - b * np.maximum(X, 0.0) * (1.0 + LEFT_REL)
        good = has & np.isfinite(J) & (left >= thr) & (tab.t_hi >= thr) & (tf <= self.t_cap)
        ok = impl.certify(q, e, lb, np.where(good, thr, math.nan)).astype(bool) & good
        if stats is not None:
            stats.update(pairs=K, certified=int(ok.sum()), left_fail=int((has & ~(left >= thr)).sum()),
                         right_fail=int((tab.t_hi < thr).sum()))
        return tf, ok, outs
