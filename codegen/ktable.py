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

Coordinates: zmap = difference coordinates z = [x0; target - C x0; 1] (C selects the
target's rows of x), so a pair's displacement is one block and translation-invariant
directions are exact zero rows. Scaling: per cell, scale_i = 2^round(log2 sqrt K_ii(mid))
(a power of two, so the certificate's scaled matrices are exact), 1 for exact-zero rows.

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


def _mp_context(C):
    """mpmath at DIGITS + 10 for object arrays (mpmath's default 15 digits would round the
    Schur complement and the coordinate change), nothing for floats."""
    if C.dtype != object:
        return contextlib.nullcontext()
    return mp.workdps(DIGITS + 10)


def kind_form(f: Facts, C, kind):
    """K over [x0; y; 1] (raw coordinates) from the fixed two-point form C."""
    with _mp_context(C):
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
    """z_table = zmap @ [x0; target; 1]: [x0; target - C x0; 1]."""
    rows = f.rows(kind)
    N = f.n + len(rows) + 1
    Z = np.eye(N)
    for k, i in enumerate(rows):
        Z[f.n + k, i] = -1.0
    return Z


def to_table(K, Z):
    """K in table coordinates: z^T K z = zt^T Zi^T K Zi zt (Zi = Z^-1, integer)."""
    Zi = np.round(np.linalg.inv(Z)).astype(int)
    if K.dtype == object:
        Zi = Zi.astype(object)
    with _mp_context(K):
        out = Zi.T @ K @ Zi
        return (out + out.T) / 2


def default_range(f: Facts):
    """[t_lo, t_hi] = [min(1 s, 5 / |A|), 1e4 s]. Below t_lo the runtime keeps its walk (the
    graded small-t machinery); lower, K's t^-3 grading varies too fast across a sqrt-2 cell for
    degree 16 (the cart-pole's fixed cell at 0.2 s certified only 1e-3). t_hi: the bench
    pairs' optimal tf are below 300 s, and J >= t, so a minimum beyond t_hi needs a cost above
    1e4 s."""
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
    Zi = np.round(np.linalg.inv(Z)).astype(int)
    F = lambda M: np.array([[Fraction(float(v)) for v in row] for row in M], dtype=object)
    Azt = F(Z) @ F(Az) @ F(Zi)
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


def node_forms(f: Facts, edges, d=DEGREE, digits=DIGITS):
    """The fixed two-point form C_t (mpmath) at every cell's Lobatto nodes: {t: C_t}; a
    cell's start is the previous cell's end (one evaluation)."""
    out = {}
    for c in range(len(edges) - 1):
        ts = cell_times(float(edges[c]), float(edges[c + 1]), nodes(d))
        ts[0], ts[-1] = float(edges[c + 1]), float(edges[c])
        for t in ts:
            if float(t) not in out:
                out[float(t)] = fixed_form_mp(f, float(t), digits)
    return out, ts


def build(f: Facts, kind, t_lo=None, t_hi=None, d=DEGREE, ratio=RATIO, digits=DIGITS,
          forms=None):
    """The certified table of one kind: dict of the file's arrays (the TABLE FILE FORMAT of
    the module docstring). `forms`: `node_forms` of the same edges (shared by the kinds)."""
    lo, hi = default_range(f)
    t_lo = lo if t_lo is None else t_lo
    t_hi = hi if t_hi is None else t_hi
    edges = cell_edges(t_lo, t_hi, ratio)
    nc = len(edges) - 1
    forms = forms if forms is not None else node_forms(f, edges, d, digits)[0]
    Z = zmap(f, kind)
    N = Z.shape[0]
    zero = structural_zero(f, kind)
    scale = np.empty((nc, N))
    coef = np.empty((nc, d + 1, N, N))
    delta = np.empty(nc)
    weight = np.empty((nc, N))
    for c in range(nc):
        a, b = float(edges[c]), float(edges[c + 1])
        ts = cell_times(a, b, nodes(d))
        ts[0], ts[-1] = b, a
        Kmp = [to_table(kind_form(f, forms[float(t)], kind), Z) for t in ts]
        s, P = fit_cell(np.array([K.astype(float) for K in Kmp]), zero, d)
        delta[c], weight[c] = certify(f, Z, a, b, s, P, Kmp[-1], digits, zero)
        scale[c], coef[c] = s, P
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


def ktable_files(model, kinds) -> dict[str, bytes]:
    """{"ktable_<kind>.npz": bytes} for a spec with [ktable] (its t_lo / t_hi, else
    `default_range`), the kinds' node forms computed once."""
    f = Facts.of(model)
    lo, hi = default_range(f)
    t_lo = model.ktable.get("t_lo", lo)
    t_hi = model.ktable.get("t_hi", hi)
    forms, _ = node_forms(f, cell_edges(t_lo, t_hi))
    return {f"ktable_{kind}.npz": npz_bytes(build(f, kind, t_lo, t_hi, forms=forms))
            for kind in kinds}
