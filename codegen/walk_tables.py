"""Generation-time tables of the certified tf search (`kinorrt.codegen.walk`): the growth
bounds N(h) of e^{A tau}, the table probes' time grid and their model-only data."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import scipy.linalg as sl

from kinorrt.codegen import modal

KMIN, NT = -40, 72       # growth table levels h = 2^(k + KMIN), k < NT
H_DENSE_NORM = 512.0     # sampled growth up to H_DENSE = this / |A|_2
SAMPLES_PER_UNIT = 16.0  # sampling step D = 1 / (this |A|_2)
MARGIN = 1.0 + 1e-6
TAB_STEP = 0.25         # table probes: uniform step h = this / |A|_2
TAB_RATIO = 1.1         # geometric part of the grid: ratio
TAB_GEO = 90             # geometric points below t_u = h / (TAB_RATIO - 1)
TAB_UNIFORM = 640        # uniform points above t_u
TAB_FAR = 32.0           # models with unstable modes: geometric points from the uniform
TAB_FAR_RATIO = 1.005    # part's end t_e up to TAB_FAR t_e (the cart-pole's minima: 1-130 s)
TAB_PLAIN_FAR = 3.0      # the other tables: the same geometric part up to this times t_e (the
#                          search runs to the incumbent's cost, beyond t_e on clohessy_wiltshire's
#                          fixed final state: there exact probes took the place of table ones)


def _jordan_size(A: np.ndarray) -> int:
    """Largest Jordan block (numerically: the index of each eigenvalue cluster)."""
    n = A.shape[0]
    ev = np.linalg.eigvals(A)
    scale = max(1.0, float(np.abs(A).max()))
    tol = 1e-7 * scale
    best, seen = 1, []
    for lam in ev:
        if any(abs(lam - s) <= 1e-6 * scale for s in seen):
            continue
        seen.append(lam)
        M = A - lam * np.eye(n)
        P = np.eye(n, dtype=complex)
        ranks = []
        # n + 2 ranks: a block of size n (rank(M^n) = rank(M^(n+1))) is counted as n
        for _ in range(n + 2):
            s = np.linalg.svd(P, compute_uv=False)
            ranks.append(int(np.sum(s > tol * max(1.0, s[0]))))
            if len(ranks) >= 2 and ranks[-1] == ranks[-2]:
                break
            P = P @ M
        best = max(best, len(ranks) - 2)
    return max(best, 1)


def growth_table(A: np.ndarray, t_cap: float) -> list:
    """N(h_k) >= sup_{|tau| <= h_k} ||e^{A tau}||_2 at h_k = 2^(k + KMIN) (see the module
    docstring); inf where no bound is given."""
    n = A.shape[0]
    na = max(float(np.linalg.norm(A, 2)), 1e-12)
    step = 1.0 / (SAMPLES_PER_UNIT * na)
    h_dense = min(H_DENSE_NORM / na, t_cap)
    m = int(math.ceil(h_dense / step))
    grow = math.exp(na * step) * MARGIN
    fwd, bwd = sl.expm(A * step), sl.expm(-A * step)
    P, Q = np.eye(n), np.eye(n)
    run = np.empty(m + 1)       # run[j] = max over |tau| <= j step of the sampled norms
    run[0] = 1.0
    for j in range(1, m + 1):
        P, Q = P @ fwd, Q @ bwd
        run[j] = max(run[j - 1], np.linalg.norm(P, 2), np.linalg.norm(Q, 2))
    ev = np.linalg.eigvals(A)
    alpha = float(np.max(np.abs(ev.real)))
    msize = _jordan_size(A)
    out = []
    for k in range(NT):
        h = math.ldexp(1.0, k + KMIN)
        if h <= h_dense:
            j = min(m, int(math.ceil(h / step)))
            out.append(float(run[j] * grow))
        else:
            e = alpha * (h - h_dense) + (msize - 1) * math.log((1 + h) / (1 + h_dense))
            # Python floats: a product past the range is inf (no bound), without a warning
            v = 2.0 * float(run[m]) * grow * math.exp(e) if e < 700 else math.inf
            out.append(float(v) if v < 1e300 else math.inf)
    return out


def growth_forward(At: np.ndarray, t_cap: float) -> list:
    """N(h_k) >= sup_{0 <= tau <= h_k} ||e^{At tau}||_2, forward only (At = As or -Au of the
    modal split, eigenvalues with Re <= 0): sampled as in `growth_table`; beyond H_DENSE the
    growth e^{max(0, max Re eig) (h - H)} ((1 + h) / (1 + H))^(m - 1) times 2 (model-based)."""
    n = At.shape[0]
    if n == 0:
        return [1.0] * NT
    na = max(float(np.linalg.norm(At, 2)), 1e-12)
    step = 1.0 / (SAMPLES_PER_UNIT * na)
    h_dense = min(H_DENSE_NORM / na, t_cap)
    m = int(math.ceil(h_dense / step))
    grow = math.exp(na * step) * MARGIN
    fwd = sl.expm(At * step)
    P = np.eye(n)
    run = np.empty(m + 1)
    run[0] = 1.0
    for j in range(1, m + 1):
        P = P @ fwd
        run[j] = max(run[j - 1], np.linalg.norm(P, 2))
    alpha = max(0.0, float(np.max(np.linalg.eigvals(At).real)))
    msize = _jordan_size(At)
    out = []
    for k in range(NT):
        h = math.ldexp(1.0, k + KMIN)
        if h <= h_dense:
            out.append(float(run[min(m, int(math.ceil(h / step)))] * grow))
        else:
            e = alpha * (h - h_dense) + (msize - 1) * math.log((1 + h) / (1 + h_dense))
            # Python floats: a product past the range is inf (no bound), without a warning
            v = 2.0 * float(run[m]) * grow * math.exp(e) if e < 700 else math.inf
            out.append(float(v) if v < 1e300 else math.inf)
    return out


def growth_sides(A: np.ndarray, t_cap: float) -> tuple:
    """(left, right): N_l(h_k) >= sup_{0 <= tau <= h_k} ||e^{-A tau}||_2 (the bound left of an
    anchor runs the costate backwards) and N_r(h_k) >= sup_{0 <= tau <= h_k} ||e^{A tau}||_2
    (right of it, forwards), each as `growth_forward`; their maximum is `growth_table`. For a
    stable model N_r stays bounded while N_l grows like e^{|Re eig| h}: the right reach, and
    the search at long arrival times, no longer collapse with the backward growth."""
    return growth_forward(-A, t_cap), growth_forward(A, t_cap)


def decay_integral(Au: np.ndarray) -> float:
    """cu >= int_0^inf ||e^{-Au s}||_2 ds (Au: the unstable block, Re eig > 0): the sampled
    norms (step D = 1 / (16 |Au|)) times e^{|Au| D} over one period S where ||e^{-Au S}|| = r < 1,
    summed geometrically (int over [kS, (k+1)S] <= r^k int over [0, S])."""
    na = max(float(np.linalg.norm(Au, 2)), 1e-12)
    step = 1.0 / (SAMPLES_PER_UNIT * na)
    one = sl.expm(-Au * step)
    P, acc = np.eye(Au.shape[0]), 0.0
    for _ in range(1_000_000):
        nrm = float(np.linalg.norm(P, 2))
        if nrm < 0.5:
            return float(acc * math.exp(na * step) * MARGIN / (1.0 - nrm))
        acc += step * nrm
        P = P @ one
    return math.inf


def time_grid(A: np.ndarray, t_cap: float, far: bool = False) -> dict:
    """The table's time grid (see the module docstring): J0 + 1 geometric points t0 r^j up to
    t_u = TAB_RATIO_SPAN h, then NU uniform points of step h = TAB_STEP / |A|_2; then
    geometric points t_e r2^j (r2 = TAB_FAR_RATIO) from index j1 (t_e's) up to TAB_FAR t_e
    with far (the scaled frame of models with unstable modes, whose minima lie far beyond),
    else up to TAB_PLAIN_FAR t_e."""
    na = max(float(np.linalg.norm(A, 2)), 1e-12)
    h = TAB_STEP / na
    t_u = h / (TAB_RATIO - 1.0)
    t0 = t_u * TAB_RATIO ** (-TAB_GEO)
    geo = [t_u * TAB_RATIO ** (j - TAB_GEO) for j in range(TAB_GEO)] + [t_u]
    uni = [t_u + j * h for j in range(1, TAB_UNIFORM + 1)]
    grid = [t for t in geo + uni if t < t_cap]
    out = {"t0": t0, "t_u": t_u, "h": h, "ratio": TAB_RATIO, "j0": TAB_GEO, "grid": grid}
    if len(grid) == TAB_GEO + 1 + TAB_UNIFORM:
        t_e = grid[-1]
        span = TAB_FAR if far else TAB_PLAIN_FAR
        nfar = int(math.floor(math.log(span) / math.log(TAB_FAR_RATIO)))
        grid += [t for t in (t_e * TAB_FAR_RATIO ** j for j in range(1, nfar + 1)) if t < t_cap]
        out.update({"t_e": t_e, "ratio2": TAB_FAR_RATIO, "j1": TAB_GEO + TAB_UNIFORM})
    return out


def probe_tables(split, kind: str, rows: list, grid: list) -> list:
    """Per grid time, the model-only data of a table probe (see the module docstring), packed
    [F_r (nr x n, row-major), g_r (nr), W_r (nr x nr, row-major)]: the rows r of e^{At} and of
    the drift integral (all rows for the fixed final state, the sampled ones for PFF) and
    W_r = (G_rr)^-1, from the modal blocks (`kinorrt.codegen.modal`, extended-precision tables)
    inverted by the Jacobi-scaled Cholesky factor."""
    tt = ca.MX.sym("t")
    fn = ca.Function("walk_blocks", [tt],
                     modal.blocks_mx(split, tt, modal.assemble_function(split))).map(len(grid))
    Fx, _, Gx, gx = (np.asarray(v, dtype=float) for v in fn(ca.DM(grid).T))
    n = split.n
    rows = list(rows)
    out = []
    for j in range(len(grid)):
        F = Fx[:, j * n:(j + 1) * n]
        G = Gx[:, j * n:(j + 1) * n]
        G = 0.5 * (G + G.T)
        Gr = G[np.ix_(rows, rows)]
        s = 1.0 / np.sqrt(np.diag(Gr))
        try:
            L = np.linalg.cholesky(Gr * s[:, None] * s[None, :])
        except np.linalg.LinAlgError:
            # numerically singular (tiny t, coordinates that mix the controllability
            # levels): a row of NaN, a table probe that is not evaluable, as the exact one
            # there (`kinorrt.codegen.walk`: it ends the search below it)
            out.append([math.nan] * (len(rows) * (n + 1 + len(rows))))
            continue
        Li = sl.solve_triangular(L, np.eye(len(rows)), lower=True)
        W = (Li.T @ Li) * s[:, None] * s[None, :]
        W = 0.5 * (W + W.T)
        out.append([float(v) for v in np.concatenate([F[rows, :].reshape(-1),
                                                      gx[rows, j], W.reshape(-1)])])
    return out
