"""Controllability-graded evaluation of the Gramian for small tf (models whose A is not nilpotent).

Why: the Gramian G(t) of a controllable pair whose controllability indices are k_i has, in
coordinates graded by controllability, blocks G_pq ~ t^(p+q-1) (p, q the levels); its
condition number grows like t^-2(kmax-1). In the model's own coordinates the levels mix (a
cart-pole's force drives both accelerations; the modal coordinates of `kinorrt.codegen.modal`
mix them too), so rounding each entry of G to double precision, eps |G| ~ eps t, destroys the
t^(2 kmax - 1) information: the cart-pole's cost was off by 1.8e-4 at t = 0.01 and NaN below
5e-3. Jacobi (diagonal) scaling only cures this when the coordinates are already graded.

Method
------
1. *Staircase transform* (generation time): x = T w with T = [B~ | Q_2 .. Q_k], B~ the
   columns of B spanning its range (each scaled by a power of two, so exactly), Q_2.. the
   orthonormal blocks of the controllability staircase (Q_{p+1} spans the part of A Q_p not
   yet reached). Then B_w = T^-1 B is [I; 0] exactly (T^-1, A_w = T^-1 A T, c_w = T^-1 c and
   BRB_w = B_w R^-1 B_w^T in 40-digit mpmath, BRB_w zero outside the first level), and A_w is
   block upper Hessenberg up to O(eps |A|) entries, which are kept (they are the model's).
   B_w must be exact: a B_w with an eps component on the deepest level changes the cost by a
   relative eps / (|A| t)^(kmax-1) (the problem's own sensitivity to B), which no
   evaluation could undo.
2. *Plain tables* in w (no modal split, D = I: e^{A_w t}, the drift, the Gramian), built with
   `kinorrt.codegen.modal`'s Taylor series (extended precision, from A_w and the exactly
   structured BRB_w, so the leading coefficients of every block are the model's) and addition
   rule G(a+b) = F(b) G(a) F(b)^T + G(b). In w every term of every block is of the order of
   the block, (a+b)^(p+q-1) |A|^., so each block is accurate relative to its own size; the
   Jacobi-scaled Cholesky of G_w then sees the well-conditioned D(t)^-1 G_w D(t)^-1 / t,
   D = diag(t^(level-1)) (van der Sluis: Jacobi scaling is within a factor n of the best
   diagonal scaling).
3. *Range*: t < t_s. Without unstable modes the tables cover the whole search range (t_s =
   the modal tables' t_max, or the graded tables' if shorter); with unstable modes (rate mu)
   they carry the growing exponentials unscaled, so t_s = min(BASE H_w, 2 / mu) (e^{2 mu t} <=
   e^4) and from t_s on the modal path of `kinorrt.codegen.modal` is used (accurate there:
   the Gramian's grading is at most (|A| t_s)^-2(kmax-1) ~ 1 and the modal path is exact to
   1e-10 relative at t >= 0.1 / |A|).

4. *PFF*: the free final state in a graded basis of the free coordinates (x2 = P u,
   `free_basis`), the cost and costate from the sampled sub-Gramian in a graded basis of the
   sampled ones, G' = P1 G_ss P1^T = Ks Gw Ks^T (Ks = P1 T[sampled, :] in 40 digits; its own
   Taylor series below H, whose coefficients carry the exact leading terms).

The search
----------
The certified tf search (`kinorrt.codegen.walk`, the scaled frame of `walk_frame`) keeps the
modal probes and table rows: its rows hold W = Gs_r^-1 (and the costate data) as dense
numbers in the frame's (mixed) coordinates, and a quadratic form a^T W a of a dense W
rounded entrywise loses eps |W| |a|^2 whatever Gramian W came from (cond W ~ t^-6 on the
cart-pole: at t = 1e-4 the error is 1e12 |a|^2). Patching those rows with W from these
graded blocks (session 11) made the probe's J = t + a^T W a of the cart-pole -5.9e10 at tf =
1.42e-4, where the cost is +9.7e10 (a true local minimum of the sharp tiny-t ramp): that J
became the incumbent, below every true cost, and the search returned it (7 wrong minima in
10,000 fast pff pairs).

What the search does below t_s (`kinorrt.codegen.walk_small`, twin
`kinorrt.steering.walk_small`; the manifest's ``t_graded`` = t_s):
- an exact probe's J and dJ/dt (the incumbent, the Newton and secant steps) are
  ``<kind>_cost``'s (this module's closed form, 1e-8 relative: tests/steering/
  test_walk_small.py against `mp_cost`), the row supplying only the bounds' other data;
- a table anchor below t_s (``tab_graded``) takes J and dJ/dt from ``<kind>_cost`` too, its
  tabulated row (the same float blocks as the probe's) supplying the bounds' other data;
  the prescan takes no grid time below t_s (its J is a row's);
- the safety net (every certified search, every t): a final cost more than NET_REL = 1e-6
  from the incumbent flags the candidate uncertified (NaN cost), so an incumbent that is not
  a true cost is never returned as certified.
What is NOT proven below t_s: the bounds (`walk._reach`, the frame's, the ramp's) still read
the row's dense data (p0, p1, the frame's and the ramp's costate), so a bound there is as
accurate as the row. The ramp bound (`walk_frame_ramp`) is sound for any lam (the dual;
its L(b) and q carry rounding allowances), but it is not tight enough to be the only bound
there: at pair 5165's minimum (t = 1.442e-3, J = 400.8283) its value at the anchor itself is
400.8256 with the row's lam and 400.8265 with the graded cost's, 4e-6 relative below J,
where the search needs EPS_REL = 1e-8 (measured; at 1.01 tf it is 2.2 times below J). A
proven tiny-t bound needs the dual in w, lam_w^T Gw(t_m) lam_w with D(t) lam_w graded.

Accuracy bound: for t < t_s the blocks carry relative errors of about (LEVELS + 2) n eps
kappa(T) e^{2 mu t} per block (block (p, q) relative to t^(p+q-1)); the cost's relative
error is that times the condition number of the graded, Jacobi-scaled Gramian (PFF: of G'),
which tends to a constant as t -> 0 (the Gramian of the integrator chains of the
controllability indices), plus the model's own sensitivity to the rounding of T
(eps / (|A| t): A_w's O(eps |A|) entries below the staircase). So 1e-8 holds from t ~
1e8 eps / |A| ~ 2e-8 / |A| up: measured <= 1e-12 relative to 60-digit mpmath from t = 1e-6
to 10 (beyond t_s the modal path, unchanged) on the bundled models and on rotated user models (tests/codegen/test_small_tf.py; the
cart-pole's fixed cost 7.5e-10 at t = 1e-9), for exactly representable x0, x1 whose
x1 - e^{At} x0 does not cancel (x0 = 0, or states O(1) apart). For nearby states the inherent
conditioning of x1 - e^{At} x0 comes on top; it is not the closed form's.
Not covered: `traj(x0, lam, tf, s)` of models without unstable modes keeps the x-coordinate
blocks; lam in x coordinates already carries eps |lam| on its shallow levels, so its states
lose eps (|A| t)^-(kmax-1) where the coordinates mix levels (none of the bundled ones).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mpmath as mp
import numpy as np
import scipy.linalg as sl

from kinorrt.codegen import modal

DPS = 40            # digits of the generation-time transform
RANK_TOL = 1e-10    # relative singular-value threshold of the staircase's rank decisions
GROWTH = 2.0        # with unstable modes: t_s <= GROWTH / mu


@dataclass(frozen=True)
class Graded:
    """The staircase transform and the plain tables in its coordinates."""
    T: np.ndarray
    Tinv: np.ndarray
    Aw: np.ndarray
    BRBw: np.ndarray
    Bw: np.ndarray          # T^-1 B ([diag(2^-e); 0] on B's columns)
    cw: np.ndarray
    levels: list            # the level (1..k) of each w coordinate
    sampled: list           # the PFF sampled state indices (the targets' order)
    free: list              # the PFF free state indices
    P: np.ndarray           # PFF: x2 = P u, the columns of T^-1[:, free] P graded (below)
    MP: np.ndarray          # T^-1[:, free] P (40 digits, rounded once)
    P1: np.ndarray          # PFF: the sampled space's graded basis (rows of Ks = P1 T[samp])
    Ks: np.ndarray          # P1 T[samp, :] (40 digits), echelon from the shallowest level
    O: np.ndarray           # [Ks; T[free, :]]
    Zser: list              # Taylor coefficients of Z(t) = O Gw(t) Ks^T (t < H)
    split: modal.Split      # plain tables of (A_w, BRB_w, c_w), V = I
    t_s: float              # the graded path serves t < t_s
    kappa_t: float


def _orth(M, tol):
    """Orthonormal basis of range(M) (SVD, singular values above tol)."""
    if M.size == 0:
        return M[:, :0]
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    return U[:, : int(np.sum(s > tol))]


def staircase(A: np.ndarray, B: np.ndarray):
    """(T, levels): x = T w, T's first columns B's independent columns scaled by powers of
    two, then the orthonormal staircase blocks (the part of A Q_p not in the span so far)."""
    n = A.shape[0]
    scale = max(np.abs(A).max(), 1e-300)
    bnorm = max(np.abs(B).max(), 1e-300)
    Q1 = _orth(B, RANK_TOL * bnorm * max(1, B.shape[1]))
    r1 = Q1.shape[1]
    # B's independent columns: pivoted QR
    _, _, piv = sl.qr(B, pivoting=True, mode="economic")
    cols = sorted(piv[:r1].tolist())
    Bt = np.array(B[:, cols], dtype=float)
    for j in range(r1):
        e = math.frexp(float(np.linalg.norm(Bt[:, j])))[1]
        Bt[:, j] = np.ldexp(Bt[:, j], -e + 1)        # exact: a power of two
    basis, blocks, levels = Q1, [Q1], [1] * r1
    lvl = 1
    while basis.shape[1] < n:
        M = A @ blocks[-1]
        M = M - basis @ (basis.T @ M)
        M = M - basis @ (basis.T @ M)
        Qn = _orth(M, RANK_TOL * scale * max(1.0, np.abs(blocks[-1]).max()) * n)
        if Qn.shape[1] == 0:
            break                                   # not controllable: the rest is one level
        lvl += 1
        blocks.append(Qn)
        basis = np.hstack([basis, Qn])
        levels += [lvl] * Qn.shape[1]
    if basis.shape[1] < n:
        rest = np.linalg.svd(np.eye(n) - basis @ basis.T)[0][:, : n - basis.shape[1]]
        basis = np.hstack([basis, rest])
        levels += [lvl + 1] * rest.shape[1]
    T = np.hstack([Bt, basis[:, r1:]])
    return T, levels


def free_basis(M: np.ndarray, levels: list) -> np.ndarray:
    """Orthogonal P with the columns of M P in echelon form from the deepest level: column j
    pivots on a row no shallower than column j+1's and is zero (to rounding) on the rows
    before its pivot. In the free coordinates x2 of a PFF problem the levels mix (a
    cart-pole's v and om carry levels 1 and 3), so the normal equations in x2 were as
    ill-conditioned as the Gramian; in u = P^T x2 they are graded and the Jacobi-scaled
    Cholesky solves them."""
    n2 = M.shape[1]
    order = sorted(range(M.shape[0]), key=lambda i: -levels[i])
    tol = 1e-12 * max(np.abs(M).max(), 1e-300)
    rest, cols = np.eye(n2), []
    for r in order:
        if rest.shape[1] == 0:
            break
        v = M[r] @ rest
        nv = float(np.linalg.norm(v))
        if nv <= tol:
            continue
        cols.append(rest @ (v / nv))
        rest = rest @ np.linalg.svd(v[None, :])[2][1:].T
    if rest.shape[1]:
        cols += list(rest.T)
    return np.array(cols).T


def _mp(M):
    return mp.matrix(np.asarray(M, dtype=float).tolist())


def _ld(M, shape):
    return np.array([[np.longdouble(mp.nstr(M[i, j], 30)) for j in range(shape[1])]
                     for i in range(shape[0])], dtype=np.longdouble)


def build(A, B, R, c, t_modal: float, sampled: list, free: list) -> Graded:
    """The graded evaluation of a model (t_modal: the modal tables' range; sampled, free: the
    PFF state indices, in the targets' order)."""
    A, B, R = (np.asarray(v, float) for v in (A, B, R))
    c = np.asarray(c, float).reshape(-1, 1)
    n = A.shape[0]
    T, levels = staircase(A, B)
    with mp.workdps(DPS):
        Tm = _mp(T)
        Ti = mp.inverse(Tm)
        Aw = Ti * _mp(A) * Tm
        Bw = Ti * _mp(B)
        BRBw = Bw * mp.inverse(_mp(R)) * Bw.T
        r1 = levels.count(1)
        for i in range(n):              # exactly structured: B_w = [I; 0] on B's columns
            for j in range(n):
                if i >= r1 or j >= r1:
                    BRBw[i, j] = 0
        cw = Ti * _mp(c)
        Aw_ld, BRB_ld, cw_ld = _ld(Aw, (n, n)), _ld(BRBw, (n, n)), _ld(cw, (n, 1))
        Bw_f = np.array(_ld(Bw, (n, B.shape[1])), dtype=float)
        Tinv = np.array(_ld(Ti, (n, n)), dtype=float)
        free = [int(i) for i in free]
        P = free_basis(Tinv[:, free], levels) if free else np.zeros((0, 0))
        MP = np.array(_ld(_mp(Tinv[:, free]) * _mp(P), (n, len(free))), dtype=float) \
            if free else np.zeros((n, 0))
        samp = [int(i) for i in sampled]
        K = T[samp, :]
        P1 = free_basis(K.T, [-v for v in levels]).T if free else np.eye(n)
        Ks_ld = _ld(_mp(P1) * _mp(K), (len(samp), n))
        O_ld = np.vstack([Ks_ld, T[free, :].astype(np.longdouble)])
    BRB_ld = (BRB_ld + BRB_ld.T) / 2
    eig = np.linalg.eigvals(A)
    mu = float(max(0.0, eig.real.max()))
    unstable = mu > modal.SPLIT_TOL * max(1.0, np.abs(A).sum(0).max())
    levels_w = 1 if unstable else modal.LEVELS
    sp = modal.build_plain(Aw_ld, BRB_ld, cw_ld, levels_w)
    I = np.eye(n, dtype=np.longdouble)
    gser = modal._series(Aw_ld, BRB_ld, cw_ld, n, modal.TAYLOR, I, I)["Gx"]
    Zser = [np.asarray(O_ld @ g @ Ks_ld.T, dtype=float) for g in gser]
    t_s = min(sp.t_max, GROWTH / mu) if unstable else sp.t_max
    t_s = min(t_s, t_modal)
    return Graded(T=T, Tinv=Tinv, Aw=np.array(Aw_ld, dtype=float),
                  BRBw=np.array(BRB_ld, dtype=float), Bw=Bw_f, cw=np.array(cw_ld, dtype=float),
                  levels=levels, sampled=samp, free=free, P=P, MP=MP, P1=P1,
                  Ks=np.asarray(Ks_ld, dtype=float), O=np.asarray(O_ld, dtype=float), Zser=Zser,
                  split=sp, t_s=float(t_s),
                  kappa_t=float(np.linalg.cond(T)))
