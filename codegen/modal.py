"""Numerically sound evaluation of e^{At}, the drift integral and the Gramian for any A.

Used for models whose A is not nilpotent (stable, oscillating, unstable, mixed, with drift c).
A closed form with exponentials cancels growing terms (an upright pendulum: -4836 where the
cost is 184); this module never subtracts growing quantities.

Method
------
1. *Modal split* (generation time). A real Schur form with the eigenvalues of real part
   <= SPLIT_TOL |A| first, then a Sylvester solve, gives a real V with
   ``V^-1 A V = diag(As, Au)``: As holds the stable, oscillating and polynomially growing
   modes (Re <= 0), Au the exponentially unstable ones (Re > 0). Without unstable modes
   V = I (no transformation at all). In z = V^-1 x the unstable part is carried in reversed
   time through ``D(t) = diag(I, e^{-Au t})``; the quantities

       F(t)  = diag(e^{As t}, I)            (Fs = e^{As t} is stored)
       Du(t) = e^{-Au t}
       Gs(t) = D(t) Gz(t) D(t)^T,            Gz the Gramian of (V^-1 A V, V^-1 B)
       gs(t) = D(t) int_0^t e^{Az r} V^-1 c dr

   stay bounded wherever the model's own quantities do (polynomially for oscillating and
   integrator modes; the unstable block converges), and the fixed-final-state cost is
   ``t + dt^T Gs^-1 dt`` with ``dt = D z1 - F z0 - gs``, each term O(1).
2. *Addition rule*, which only adds positive semi-definite terms:

       Gs(a+b) = F(b) Gs(a) F(b)^T + D(a) Gs(b) D(a)^T,   gs(a+b) = F(b) gs(a) + D(a) gs(b),
       Fs(a+b) = Fs(a) Fs(b),                            Du(a+b) = Du(a) Du(b).

3. *Tables* (generation time, extended precision): the quantities at d BASE^j H for
   d < BASE, j < LEVELS, H = STEP / max(1, |Az|_1), built by the addition rule from a
   Taylor series at H.
4. *Runtime*: t = m H + tau with 0 <= tau < H; the degree-TAYLOR series at tau (remainder
   below (STEP^(TAYLOR+1) / (TAYLOR+1)!) e^STEP ~ 1e-19 relative), then one addition per
   base-BASE digit of m, each entry looked up by index (CasADi MX parametric indexing).
   Range: t < T_MAX = BASE^LEVELS H (the arrival-time search is clamped to it).

Accuracy bound: each addition is a sum of two PSD products, so its relative rounding
error is O(n eps kappa_F) with kappa_F = max |F| |F^-1| over one step (1 for normal A,
modest otherwise); after the LEVELS + 1 additions and the Taylor step the relative error of
Gs, gs, Fs, Du is below about (LEVELS + 2) n eps kappa_F kappa(V) (kappa(V) the condition of
the modal split, 1 without unstable modes): ~1e-14 for the bundled models. The costs then
lose what the Cholesky solve of the Jacobi-scaled Gs loses, eps times its condition number,
the same as any evaluation of delta^T G^-1 delta. Tested against Van Loan + doubling in
tests/reference.py to 1e-8 relative (and observed ~1e-13).

Small tf: that condition number grows like (|A| t)^-2(kmax-1) (kmax the largest
controllability index) when the state coordinates mix the controllability levels, as the
modal coordinates and a cart-pole's own do (1.8e-4 relative at t = 0.01, NaN below 5e-3).
Below t_s the emitted functions therefore use `kinorrt.codegen.graded` (a controllability
staircase and plain tables in its coordinates, built by `build_plain` here); these tables
serve from t_s on (`kinorrt.codegen.expo`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sl

BASE = 32          # table entries per level
LEVELS = 5         # levels: t < BASE^LEVELS H = 33.5M H
TAYLOR = 14        # Taylor degree of the step series (|Az| tau <= STEP)
STEP = 0.25
SPLIT_TOL = 1e-9   # eigenvalues with Re > SPLIT_TOL max(1, |A|) are the unstable part

LD = np.longdouble


@dataclass(frozen=True)
class Split:
    """Generation-time data of the modal evaluation (float64 views; tables computed in
    extended precision)."""
    n: int
    ns: int
    nu: int
    V: np.ndarray
    Vinv: np.ndarray
    Az: np.ndarray
    H: float
    t_max: float
    series: dict        # name -> list of TAYLOR+1 coefficient arrays (ascending powers)
    tables: np.ndarray  # (levels, BASE, width) packed [Fs, Du, Gs, gs] (column-major)
    kappa_v: float
    levels: int = LEVELS

    @property
    def width(self) -> int:
        return 3 * self.n ** 2 + self.n


def modal_split(A: np.ndarray):
    """(V, Vinv, ns): V^-1 A V = diag(As, Au) (ns x ns, Re <= tol; the rest Re > tol)."""
    n = A.shape[0]
    tol = SPLIT_TOL * max(1.0, np.abs(A).sum(0).max())
    eig = np.linalg.eigvals(A)
    nu = int(np.sum(eig.real > tol))
    if nu == 0:
        return np.eye(n), np.eye(n), n
    T, U, ns = sl.schur(A, output="real", sort=lambda re, im: re <= tol)
    X = sl.solve_sylvester(T[:ns, :ns], -T[ns:, ns:], -T[:ns, ns:])
    Y = np.eye(n)
    Y[:ns, ns:] = X
    Yinv = np.eye(n)
    Yinv[:ns, ns:] = -X
    return U @ Y, Yinv @ U.T, ns


def _expm_series(M, order):
    out, term = [], np.eye(M.shape[0], dtype=LD)
    for k in range(order + 1):
        out.append(term / LD(math.factorial(k)))
        term = term @ M
    return out


def _mul_series(a, b, order):
    """Coefficients of the product of two matrix power series (truncated)."""
    out = []
    for k in range(order + 1):
        acc = None
        for i in range(k + 1):
            if i < len(a) and k - i < len(b):
                p = a[i] @ b[k - i]
                acc = p if acc is None else acc + p
        out.append(acc)
    return out


def _series(Az, Bz_brb, cz, ns, order, V, Vinv):
    """Taylor coefficients (extended precision) of Fx, Dx, Gx, gx at small tau (x
    coordinates: Fx = V F V^-1, Dx = V D V^-1, Gx = V Gs V^T, gx = V gs)."""
    n = Az.shape[0]
    As, Au = Az[:ns, :ns], Az[ns:, ns:]
    # Gz(tau) = sum_k tau^(k+1)/(k+1)! sum_i C(k,i) A^i BRB A^T^(k-i)
    P = [np.eye(n, dtype=LD)]
    for _ in range(order + 1):
        P.append(P[-1] @ Az)
    gz = [np.zeros((n, n), dtype=LD)]
    for k in range(order):
        Mk = sum(LD(math.comb(k, i)) * (P[i] @ Bz_brb @ P[k - i].T) for i in range(k + 1))
        gz.append(Mk / LD(math.factorial(k + 1)))
    cv = [np.zeros((n, 1), dtype=LD)] + [(P[k] @ cz) / LD(math.factorial(k + 1))
                                         for k in range(order)]
    Fs = _expm_series(As, order)
    Du = _expm_series(-Au, order) if Au.size else None
    D, F = [], []
    for k in range(order + 1):
        Dk, Fk = np.zeros((n, n), dtype=LD), np.zeros((n, n), dtype=LD)
        if k == 0:
            Dk[:ns, :ns] = np.eye(ns, dtype=LD)
            Fk[ns:, ns:] = np.eye(n - ns, dtype=LD)
        if Du is not None:
            Dk[ns:, ns:] = Du[k]
        Fk[:ns, :ns] = Fs[k]
        D.append(Dk)
        F.append(Fk)
    Gs = _mul_series(_mul_series(D, gz, order), [d.T for d in D], order)
    gs = _mul_series(D, cv, order)
    sim = lambda M: V @ M @ Vinv
    return {"Fx": [sim(m) for m in F], "Dx": [sim(m) for m in D],
            "Gx": [V @ m @ V.T for m in Gs], "gx": [V @ m for m in gs]}


def _eval_series(coeffs, tau):
    acc = coeffs[-1].copy()
    for c in reversed(coeffs[:-1]):
        acc = acc * tau + c
    return acc


def combine(qa, qb):
    """Quantities at a + b from those at a and at b (the addition rule, x coordinates)."""
    Fa, Da, Ga, ga = qa
    Fb, Db, Gb, gb = qb
    return (Fa @ Fb, Da @ Db, Fb @ Ga @ Fb.T + Da @ Gb @ Da.T, Fb @ ga + Da @ gb)


def _pack(q):
    return np.concatenate([np.asarray(m, dtype=float).reshape(-1, order="F") for m in q])


def build(A, BRB, c) -> Split:
    """The modal split, its Taylor series and the lookup tables of a model."""
    A, BRB = np.asarray(A, float), np.asarray(BRB, float)
    c = np.asarray(c, float).reshape(-1, 1)
    n = A.shape[0]
    V, Vinv, ns = modal_split(A)
    nu = n - ns
    Az = Vinv @ A @ V
    Az[:ns, ns:] = 0.0
    Az[ns:, :ns] = 0.0
    return _tables(Az, Az.astype(LD), (Vinv @ BRB @ Vinv.T).astype(LD), (Vinv @ c).astype(LD),
                   ns, V, Vinv, LEVELS)


def build_plain(Az, BRBz, cz, levels: int) -> Split:
    """Tables of a model in given coordinates without a modal split (V = I, D = I; extended
    precision inputs): the plain e^{At}, drift and Gramian (`kinorrt.codegen.graded`)."""
    n = Az.shape[0]
    I = np.eye(n)
    return _tables(np.asarray(Az, dtype=float), np.asarray(Az, dtype=LD),
                   np.asarray(BRBz, dtype=LD), np.asarray(cz, dtype=LD).reshape(-1, 1),
                   n, I, I, levels)


def _tables(Az, Az_ld, BRBz, cz, ns, V, Vinv, levels) -> Split:
    n = Az.shape[0]
    H = STEP / max(1.0, float(np.abs(Az).sum(0).max()))
    ser = _series(Az_ld, BRBz, cz, ns, TAYLOR, V.astype(LD), Vinv.astype(LD))
    step = tuple(_eval_series(ser[k], LD(H)) for k in ("Fx", "Dx", "Gx", "gx"))
    ident = (np.eye(n, dtype=LD), np.eye(n, dtype=LD), np.zeros((n, n), dtype=LD),
             np.zeros((n, 1), dtype=LD))
    width = 3 * n * n + n
    tables = np.zeros((levels, BASE, width))
    for j in range(levels):
        q = ident
        for d in range(BASE):
            tables[j, d] = _pack(q)
            q = combine(q, step)
        step = q                   # BASE^(j+1) H
    return Split(n=n, ns=ns, nu=n - ns, V=V, Vinv=Vinv, Az=Az, H=H,
                 t_max=float(BASE ** levels * H),
                 series={k: [np.asarray(m, dtype=float) for m in v] for k, v in ser.items()},
                 tables=tables, kappa_v=float(np.linalg.cond(V)), levels=levels)


# ----------------------------------------------------------------------------- CasADi side

def _unpack(row, sp: Split):
    """SX row -> (Fx, Dx, Gx, gx) (column-major as packed)."""
    n = sp.n
    out, off = [], 0
    for r, cc in ((n, n), (n, n), (n, n), (n, 1)):
        out.append(ca.reshape(row[off:off + r * cc], r, cc))
        off += r * cc
    return out


def _combine_sx(qa, qb, unstable: bool):
    Fa, Da, Ga, ga = qa
    Fb, Db, Gb, gb = qb
    if unstable:
        G = ca.mtimes([Fb, Ga, Fb.T]) + ca.mtimes([Da, Gb, Da.T])
        return ca.mtimes(Fa, Fb), ca.mtimes(Da, Db), (G + G.T) / 2, \
            ca.mtimes(Fb, ga) + ca.mtimes(Da, gb)
    G = ca.mtimes([Fb, Ga, Fb.T]) + Gb          # D = I without unstable modes
    return ca.mtimes(Fa, Fb), Da, (G + G.T) / 2, ca.mtimes(Fb, ga) + gb


def assemble_function(sp: Split) -> ca.Function:
    """SX (tau, rows of the LEVELS tables) -> (Fx, Dx, Gx, gx) at tau + sum of the rows."""
    tau = ca.SX.sym("tau")
    rows = [ca.SX.sym(f"row{j}", sp.width) for j in range(sp.levels)]
    q = []
    for k in ("Fx", "Dx", "Gx", "gx"):
        coeffs = sp.series[k]
        acc = ca.SX(ca.DM(coeffs[-1]))
        for cf in reversed(coeffs[:-1]):
            acc = acc * tau + ca.DM(cf)
        q.append(acc)
    q[2] = (q[2] + q[2].T) / 2
    for j in range(sp.levels):
        q = _combine_sx(q, _unpack(rows[j], sp), sp.nu > 0)
    return ca.Function("modal_blocks", [tau] + rows, q, {"cse": True})


def blocks_mx(sp: Split, t: ca.MX, assemble: ca.Function):
    """(Fs, Du, Gs, gs) at MX time t (clamped to [0, t_max))."""
    tc = ca.fmin(ca.fmax(t, 0), sp.t_max * (1 - 1e-15))
    m = ca.floor(tc / sp.H)
    tau = tc - m * sp.H
    rows = []
    rest = m
    for j in range(sp.levels):
        d = ca.fmod(rest, BASE)
        rest = ca.floor(rest / BASE)
        tab = ca.MX(ca.DM(sp.tables[j].reshape(-1)))
        rows.append(tab[d * sp.width + ca.DM(np.arange(sp.width))])
    return assemble(tau, *rows)


# ----------------------------------------------------------------------------- SX algebra

def chol_scaled(M):
    """Jacobi-scaled Cholesky of an SPD SX matrix: M = S^-1 L L^T S^-1, returns (L, s) with
    s = diag(S) = 1 / sqrt(diag M) (removes the t^k grading of a Gramian at small t)."""
    n = M.shape[0]
    s = [1 / ca.sqrt(M[i, i]) for i in range(n)]
    Ms = [[M[i, j] * s[i] * s[j] for j in range(n)] for i in range(n)]
    L = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        acc = Ms[j][j]
        for k in range(j):
            acc = acc - L[j][k] * L[j][k]
        L[j][j] = ca.sqrt(ca.fmax(acc, 1e-300))
        inv = 1 / L[j][j]
        for i in range(j + 1, n):
            acc = Ms[i][j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k]
            L[i][j] = acc * inv
    return L, s


def whiten(L, s, b):
    """L^-1 S b (forward substitution), b an SX column (or matrix, column by column)."""
    n = len(s)
    cols = []
    for c in range(b.shape[1]):
        y = []
        for i in range(n):
            acc = b[i, c] * s[i]
            for k in range(i):
                acc = acc - L[i][k] * y[k]
            y.append(acc / L[i][i])
        cols.append(ca.vertcat(*y))
    return ca.horzcat(*cols)


def unwhiten(L, s, y):
    """S L^-T y (back substitution): with whiten, M^-1 b = unwhiten(whiten(b))."""
    n = len(s)
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - L[k][i] * x[k]
        x[i] = acc / L[i][i]
    return ca.vertcat(*[x[i] * s[i] for i in range(n)])
