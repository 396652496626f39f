"""The value function's quadratic form K(t) as a table of Chebyshev cells (generation side).

For a linear model x' = A x + c + B u with energy u^T R u and a kind (`fixed`, `pff`,
`pffs`), the optimal cost at horizon t is J(t) = t + z^T K(t) z, z = [x0; target; 1], and
K does not depend on the pair. This module tabulates K on cells of t, uniform in log t:
cell c is [a, b] = [edges[c], edges[c+1]], tau = (2 ln t - ln a - ln b) / (ln b - ln a),
and z^T K(t) z ~= z~^T P_c(tau) z~, z~ = scale[c] * (zmap @ z), P_c = sum_j coef[c, j] T_j.
`ktable_cert.certify` proves a two-sided bound per cell (the Riccati comparison theorem);
the file format is `table_arrays`.

How K is computed (no ODE solver, nothing that grows like e^{mu t}):
  * the two-point form C_t over [x0; x1; 1] (the minimum energy from x0 to x1 in time t,
    (x1 - Phi x0 - g)^T G^-1 (x1 - Phi x0 - g)) from Van Loan's exponential at a SHORT
    horizon u <= `t_direct` (rate u <= 2: no cancellation), then doubled,
    C_2u(x0, x2) = min_m C_u(x0, m) + C_u(m, x2), a Schur complement of positive
    semi-definite terms (the stable doubling of the Riccati flow);
  * the PFF kinds from C_t by minimising over the free final state (terminal penalty
    x2^T S x2 / 2 for `pffs`, the convention of codegen's PFF closed forms);
  * in float64 for the fit (accurate to ~1e-15 of each entry's scale), and in mpmath
    (`digits`) for the certificate's cell starts.

Coordinates: zmap = [Zs x0; Zt (target - C x0); 1] (C selects the target's rows of x): the
difference coordinates (a pair's displacement is one block, translation-invariant
directions are exact zero rows) composed with rows adapted to K's small-t grading
(`ktable_coords`: the identity where each input drives its own chain; the cart-pole's finest
row is p + th / 2). Scaling: per cell, scale_i = 2^round(log2 sqrt K_ii(mid)) (a power of
two, so the certificate's scaled matrices are exact), 1 for exact-zero rows. In these
coordinates a diagonal scale follows K's grading, so sqrt-2 cells of degree 16 certify down to
1e-4 s (the cart-pole: delta ~2e-11 of K's scale there, where K's entries span 30 decades);
in the physical coordinates the cart-pole's cells below ~1 s could not be proven.

Cells and degree (documented in each file's meta): `RATIO` = sqrt 2 per cell, degree
`DEGREE` = 16 (the PFF kinds' coefficients reach rounding at 16; 12 left 1e-11), nodes
Chebyshev-Lobatto (the cell's ends are nodes: P(-1) = K(a) to rounding), from t_lo to t_hi
(`default_range`). Measured on the cart-pole (fixed): delta ~3e-12 of K's scale at 2 s to
~1e-10 at 100 s, growing with the cell's stiffness (g |Acl| ~ t |rate|) beyond.

TABLE FILE FORMAT (`build`, `npz_bytes`): edges (nc+1,), scale (nc, N) > 0, coef (nc, d+1,
N, N) symmetric, delta (nc,) with |z^T K z - z~^T P z~| <= delta[c] sum_i weight[c, i] z~_i^2
PROVEN on cell c (inf: not certified), weight (nc, N) >= 0, zmap (N, N), meta (JSON string:
kind, degree, n, target_dim, t_lo, t_hi, method, version 1).
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import zipfile
from fractions import Fraction

import mpmath as mp
import numpy as np
from scipy.linalg import expm

from kinorrt.codegen import ktable_coords
from kinorrt.codegen.ktable_cert import certify

DEGREE = 16
DIGITS = 40
RATIO = 2.0 ** 0.5
VERSION = 1


class Facts:
    """The float model a table is built for: A, B, R, c, sampled/free rows, S."""

    def __init__(self, A, B, R, c, sampled, free, S=None):
        self.A = np.asarray(A, float)
        self.B = np.asarray(B, float).reshape(self.A.shape[0], -1)
        self.R = np.asarray(R, float).reshape(self.B.shape[1], self.B.shape[1])
        self.c = np.asarray(c, float).reshape(-1)
        self.n = self.A.shape[0]
        self.sampled = [int(i) for i in sampled]
        self.free = [int(i) for i in free]
        self.S = None if S is None else np.asarray(S, float)
        self.M = self.B @ np.linalg.solve(self.R, self.B.T)
        self.M = (self.M + self.M.T) / 2
        ev = np.linalg.eigvals(self.A)
        self.rate = float(np.abs(ev.real).max()) if ev.size else 0.0
        self.freq = float(np.abs(ev).max()) if ev.size else 0.0

    @classmethod
    def of(cls, model):
        """From a codegen LinearModel (sympy matrices) or anything with float A, B, R, c."""
        conv = lambda M: None if M is None else np.array(
            M.evalf() if hasattr(M, "evalf") else M, dtype=float)
        return cls(conv(model.A), conv(model.B), conv(model.R),
                   np.array([float(v) for v in model.c], float), model.sampled, model.free,
                   conv(getattr(model, "S", None)))

    def rows(self, kind):
        return list(range(self.n)) if kind == "fixed" else list(self.sampled)

    def t_direct(self):
        """The longest horizon of one Van Loan exponential: |A| u <= 1."""
        return 1.0 / max(self.freq, 1e-3)


# -- the two-point form, float64 and mpmath ---------------------------------------------

def _van_loan(f: Facts, u):
    n = f.n
    H = np.zeros((2 * n + 1, 2 * n + 1))
    H[:n, :n], H[:n, n:2 * n], H[n:2 * n, n:2 * n], H[:n, -1] = f.A, f.M, -f.A.T, f.c
    E = expm(H * u)
    phi, g = E[:n, :n], E[:n, -1]
    G = E[:n, n:2 * n] @ phi.T
    return phi, (G + G.T) / 2, g


def _two_point(phi, G, g, inv):
    """C over [x0; x1; 1]: L^T G^-1 L with L = [-Phi, I, -g]."""
    n = len(g)
    L = np.zeros((n, 2 * n + 1), dtype=phi.dtype)
    L[:, :n], L[:, -1] = -phi, -g
    L[:, n:2 * n] = np.eye(n, dtype=phi.dtype) if phi.dtype != object else _eye_obj(n)
    Cm = L.T @ inv(G) @ L
    return (Cm + Cm.T) / 2


def _eye_obj(n):
    E = np.empty((n, n), dtype=object)
    for i in range(n):
        for j in range(n):
            E[i, j] = mp.mpf(1 if i == j else 0)
    return E


def compose(C1, C2, solve):
    """C_{t1+t2} from C_{t1}, C_{t2} (both over [x_start; x_end; 1]): min over the middle."""
    n = (C1.shape[0] - 1) // 2
    T = np.zeros((3 * n + 1, 3 * n + 1), dtype=C1.dtype)
    if C1.dtype == object:
        T[:] = C1[0, 0] * 0
    i1 = list(range(n)) + list(range(n, 2 * n)) + [3 * n]        # x0, m, 1
    i2 = list(range(n, 2 * n)) + list(range(2 * n, 3 * n)) + [3 * n]   # m, x2, 1
    T[np.ix_(i1, i1)] += C1
    T[np.ix_(i2, i2)] += C2
    u = list(range(n)) + list(range(2 * n, 3 * n)) + [3 * n]
    v = list(range(n, 2 * n))
    Quu, Quv, Qvv = T[np.ix_(u, u)], T[np.ix_(u, v)], T[np.ix_(v, v)]
    out = Quu - Quv @ solve(Qvv, Quv.T)
    return (out + out.T) / 2


def _mp_context(C, digits=DIGITS):
    """mpmath at digits + 10 for object arrays (mpmath's default 15 digits would round the
    Schur complement and the coordinate change), nothing for floats."""
    if C.dtype != object:
        return contextlib.nullcontext()
    return mp.workdps(digits + 10)


def kind_form(f: Facts, C, kind, digits=DIGITS):
    """K over [x0; y; 1] (raw coordinates) from the fixed two-point form C."""
    with _mp_context(C, digits):
        return _kind_form(f, C, kind)


def _kind_form(f: Facts, C, kind):
    n = f.n
    if kind == "fixed":
        return C
    rows = f.rows(kind)
    free = f.free
    z = list(range(n)) + [n + i for i in rows] + [2 * n]
    x2 = [n + i for i in free]
    H = C[np.ix_(x2, x2)]
    if kind == "pffs" and f.S is not None:
        H = H + (f.S / 2 if C.dtype != object else _obj(f.S) / 2)
    Czx = C[np.ix_(z, x2)]
    solve = _mp_solve if C.dtype == object else np.linalg.solve
    out = C[np.ix_(z, z)] - Czx @ solve(H, Czx.T)
    return (out + out.T) / 2


def _obj(M):
    M = np.asarray(M, float)
    out = np.empty(M.shape, dtype=object)
    for idx in np.ndindex(M.shape):
        out[idx] = mp.mpf(float(M[idx]))
    return out


def _mp_solve(H, Rhs):
    X = mp.inverse(mp.matrix(H.tolist())) * mp.matrix(Rhs.tolist())
    return np.array(X.tolist(), dtype=object).reshape(Rhs.shape)


def _mp_inv(G):
    return np.array(mp.inverse(mp.matrix(G.tolist())).tolist(), dtype=object)


def _split(f: Facts, t):
    """t = u 2^j with u <= t_direct (j >= 0)."""
    j = max(0, math.ceil(math.log2(t / f.t_direct()))) if t > f.t_direct() else 0
    return t / 2.0 ** j, j


def fixed_form(f: Facts, t):
    """C_t in float64 (direct exponential at u, then j doublings)."""
    u, j = _split(f, t)
    C = _two_point(*_van_loan(f, u), np.linalg.inv)
    for _ in range(j):
        C = compose(C, C, np.linalg.solve)
    return C


def fixed_form_mp(f: Facts, t, digits=60):
    """C_t in mpmath at `digits` (plus what e^{|A| u} costs at the short step), as an
    object array. The same recursion as `fixed_form`; t is taken exactly as the float t."""
    u, j = _split(f, t)
    with mp.workdps(digits + 10):
        n = f.n
        H = mp.zeros(2 * n + 1, 2 * n + 1)
        for i in range(n):
            H[i, 2 * n] = mp.mpf(float(f.c[i]))
            for k in range(n):
                H[i, k], H[n + i, n + k] = mp.mpf(float(f.A[i, k])), -mp.mpf(float(f.A[k, i]))
        Bm, Ri = mp.matrix(f.B.tolist()), mp.inverse(mp.matrix(f.R.tolist()))
        Mm = Bm * Ri * Bm.T
        for i in range(n):
            for k in range(n):
                H[i, n + k] = (Mm[i, k] + Mm[k, i]) / 2
        E = mp.expm(H * (mp.mpf(t) / mp.mpf(2) ** j))
        E = np.array(E.tolist(), dtype=object)
        phi, g = E[:n, :n], E[:n, -1]
        G = E[:n, n:2 * n] @ phi.T
        C = _two_point(phi, (G + G.T) / 2, g, _mp_inv)
        for _ in range(j):
            C = compose(C, C, _mp_solve)
        return C


# -- coordinates, cells, fit ------------------------------------------------------------

def zmap(f: Facts, kind):
    """z_table = zmap @ [x0; target; 1]: [Zs x0; Zt (target - C x0); 1], the rows adapted to
    K's small-t grading (`ktable_coords`; the identity blocks where the physical coordinates
    already are: then the plain difference coordinates [x0; target - C x0; 1])."""
    return ktable_coords.zmap(f.A, f.B, f.rows(kind))


def _zinv(Z, obj):
    """Z^-1 exactly (dyadic: `ktable_coords`), as mpf (exact at the working precision:
    asserted) or as floats."""
    Zi = ktable_coords.inverse(Z)
    if not obj:
        return np.array([[float(v) for v in row] for row in Zi])
    out = np.empty(Zi.shape, dtype=object)
    for idx in np.ndindex(Zi.shape):
        v = Zi[idx]
        out[idx] = mp.mpf(v.numerator) / v.denominator
        assert Fraction(int(out[idx] * v.denominator)) == v.numerator, "zmap inverse rounded"
    return out


def to_table(K, Z, digits=DIGITS):
    """K in table coordinates: z^T K z = zt^T Zi^T K Zi zt (Zi = Z^-1, exact)."""
    with _mp_context(K, digits):
        Zi = _zinv(Z, K.dtype == object)
        out = Zi.T @ K @ Zi
        return (out + out.T) / 2


def default_range(f: Facts):
    """[t_lo, t_hi] = [min(1 s, 5 / |A|), 1e4 s] unless the spec's [ktable] says otherwise.
    Cells below 1 s certify as well (the flag-adapted coordinates: `zmap`), but cost
    generation time (about 5 s of mpmath per cell and kind); the runtime covers (0, t_lo] with
    the walk's dual bound from t_lo, which needs a small t_lo on unstable models (the
    cart-pole's specs set t_lo = 1e-4). t_hi: the runtime needs t_hi >= the incumbent's cost
    (J >= t above it): the cart-pole's bench costs reach 4.7e4, so its specs set 1e5."""
    t_lo = float(max(0.05, min(1.0, 5.0 / max(f.freq, 1e-3))))
    return t_lo, 1e4


def cell_edges(t_lo, t_hi, ratio=RATIO):
    nc = max(1, math.ceil(math.log(t_hi / t_lo) / math.log(ratio) - 1e-9))
    return t_lo * ratio ** np.arange(nc + 1)


def nodes(d):
    """Chebyshev-Lobatto nodes cos(pi j / d), j = 0..d (both cell ends: P(-1) = K(a))."""
    return np.cos(np.pi * np.arange(d + 1) / d)


def cell_times(a, b, x):
    la, lb = math.log(a), math.log(b)
    return np.exp(0.5 * (la + lb) + 0.5 * (lb - la) * x)


def structural_zero(f: Facts, kind):
    """Table coordinates z_i on which K does not depend at any t (exact zero rows of K): the
    motion of every other coordinate does not see z_i (the column i of Z Az Z^-1 is exactly
    zero) and the terminal condition does not involve it (z_i is a start-state component
    that is not a penalized free component, or the constant 1). Then V(z) is independent of
    z_i, so K's row i is 0, and the Riccati equation of the other rows is closed (every
    term through row or column i vanishes)."""
    Z = zmap(f, kind)
    N = Z.shape[0]
    Az = np.zeros((N, N))
    Az[:f.n, :f.n], Az[:f.n, -1] = f.A, f.c
    F = lambda M: np.array([[Fraction(float(v)) for v in row] for row in M], dtype=object)
    Azt = F(Z) @ F(Az) @ ktable_coords.inverse(Z)
    penal = set(f.free) if (kind == "pffs" and f.S is not None) else set()
    out = np.zeros(N, bool)
    for i in range(N):
        ok = i == N - 1 or (i < f.n and i not in penal)
        out[i] = ok and all(v == 0 for v in Azt[:, i])
    return out


def cell_scale(Kmid, zero):
    """Powers of two with scale_i^2 ~ K_ii (1 on the structural zero rows)."""
    dg = np.where(zero, 1.0, np.abs(np.diag(Kmid)))
    return 2.0 ** np.round(0.5 * np.log2(dg))


def fit_cell(Ks, zero, d=DEGREE):
    """(scale, coef (d+1, N, N)) of one cell from K (table coordinates, float) at its d+1
    Lobatto nodes (`nodes`, tau from +1 down to -1); rows `zero` exactly 0."""
    s = cell_scale(Ks[d // 2], zero)
    x = nodes(d)
    Ks = Ks / s[None, :, None] / s[None, None, :]
    Ks[:, zero, :] = 0.0
    Ks[:, :, zero] = 0.0
    V = np.polynomial.chebyshev.chebvander(x, d)
    coef = np.linalg.solve(V, Ks.reshape(d + 1, -1)).reshape(Ks.shape)
    coef = (coef + coef.transpose(0, 2, 1)) / 2
    return s, coef


def node_forms(f: Facts, edges, d=DEGREE, digits=DIGITS, cells=None):
    """The fixed two-point form C_t (mpmath) at every cell's Lobatto nodes: {t: C_t}; a
    cell's start is the previous cell's end (one evaluation)."""
    out = {}
    for c in (range(len(edges) - 1) if cells is None else cells):
        ts = cell_times(float(edges[c]), float(edges[c + 1]), nodes(d))
        ts[0], ts[-1] = float(edges[c + 1]), float(edges[c])
        for t in ts:
            if float(t) not in out:
                out[float(t)] = fixed_form_mp(f, float(t), digits)
    return out, ts


def start_digits(s, zero, digits=DIGITS):
    """The mpmath digits of a cell's start K(a): `digits` plus twice the decades of K's
    dynamic range sr = log10(max s^2 / min s^2) over the rows that are not structural zeros
    (small t: the Gramian's condition grows like 10^sr, and the certificate's allowance,
    10^-(digits - LOST - sr) of max|K(a)| per entry (ktable_cert), must stay small against
    the coarsest entry, s_min^2)."""
    sv = np.asarray(s, float)[~np.asarray(zero, bool)]
    sr = math.ceil(2 * math.log10(sv.max() / sv.min())) if sv.size else 0
    return digits + 2 * max(0, sr)


def build(f: Facts, kind, t_lo=None, t_hi=None, d=DEGREE, ratio=RATIO, digits=DIGITS,
          forms=None, cells=None):
    """The certified table of one kind: dict of the file's arrays (the TABLE FILE FORMAT of
    the module docstring). `forms`: `node_forms` of the same edges (shared by the kinds).
    `cells`: only these cell indices (scale, coef, delta, weight hold those rows, in that
    order; what the default test run regenerates of a bundled table)."""
    lo, hi = default_range(f)
    t_lo = lo if t_lo is None else t_lo
    t_hi = hi if t_hi is None else t_hi
    edges = cell_edges(t_lo, t_hi, ratio)
    cells = list(range(len(edges) - 1)) if cells is None else list(cells)
    nc = len(cells)
    forms = forms if forms is not None else node_forms(f, edges, d, digits, cells)[0]
    Z = zmap(f, kind)
    N = Z.shape[0]
    zero = structural_zero(f, kind)
    scale = np.empty((nc, N))
    coef = np.empty((nc, d + 1, N, N))
    delta = np.empty(nc)
    weight = np.empty((nc, N))
    for k, c in enumerate(cells):
        a, b = float(edges[c]), float(edges[c + 1])
        ts = cell_times(a, b, nodes(d))
        ts[0], ts[-1] = b, a
        Kmp = [to_table(kind_form(f, forms[float(t)], kind), Z) for t in ts]
        s, P = fit_cell(np.array([K.astype(float) for K in Kmp]), zero, d)
        da = start_digits(s, zero, digits)
        Ka = Kmp[-1] if da == digits else to_table(
            kind_form(f, fixed_form_mp(f, a, da), kind, da), Z, da)
        delta[k], weight[k] = certify(f, Z, a, b, s, P, Ka, da, zero)
        scale[k], coef[k] = s, P
    meta = {"kind": kind, "degree": d, "n": f.n, "target_dim": len(f.rows(kind)),
            "t_lo": float(edges[0]), "t_hi": float(edges[-1]), "ratio": ratio,
            "method": "Chebyshev in log t per cell, fit to the doubled two-point form; "
                      "delta from the Riccati comparison theorem (codegen/ktable_cert.py), "
                      "cell starts exact in mpmath",
            "version": VERSION}
    return {"edges": edges, "scale": scale, "coef": coef, "delta": delta, "weight": weight,
            "zmap": Z, "meta": np.array(json.dumps(meta, sort_keys=True))}


def npz_bytes(arrays) -> bytes:
    """The table as deterministic .npz bytes (fixed zip timestamps, sorted names)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            arr = io.BytesIO()
            np.lib.format.write_array(arr, np.asarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, arr.getvalue())
    return buf.getvalue()


def spec_range(model, f: Facts):
    """(t_lo, t_hi) of a spec with [ktable] (its keys, else `default_range`)."""
    lo, hi = default_range(f)
    return model.ktable.get("t_lo", lo), model.ktable.get("t_hi", hi)


def ktable_files(model, kinds) -> dict[str, bytes]:
    """{"ktable_<kind>.npz": bytes} for a spec with [ktable] (`spec_range`), the kinds' node
    forms computed once."""
    f = Facts.of(model)
    t_lo, t_hi = spec_range(model, f)
    forms, _ = node_forms(f, cell_edges(t_lo, t_hi))
    return {f"ktable_{kind}.npz": npz_bytes(build(f, kind, t_lo, t_hi, forms=forms))
            for kind in kinds}


def sample_cells(nc):
    """The cells the default test run regenerates of a bundled table: the first (the graded
    small-t end), one in the middle and the last (the stiffest)."""
    return sorted({0, nc // 2, nc - 1})


def ktable_sample(model, kinds) -> dict[str, dict]:
    """{"ktable_<kind>.npz": build(..., cells=sample_cells(nc))}: a few cells of each table,
    exactly as `ktable_files` computes them (the same edges, node forms and proof)."""
    f = Facts.of(model)
    t_lo, t_hi = spec_range(model, f)
    edges = cell_edges(t_lo, t_hi)
    cells = sample_cells(len(edges) - 1)
    forms, _ = node_forms(f, edges, cells=cells)
    return {f"ktable_{kind}.npz": {**build(f, kind, t_lo, t_hi, forms=forms, cells=cells),
                                   "cells": np.array(cells)} for kind in kinds}
