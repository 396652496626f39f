"""The scaled frame's LEFT-side bound of the certified tf search (models with unstable modes):
its generation-time constants. The reach is `kinorrt.steering.walk_left` (Python twin) and
`kinorrt.codegen.walk_frame_c` (C, SCALED_FRAME); the anchor's values come from
`walk_left.anchor_data` (twin) and `walk_frame_anchor._left` (CasADi).

Why not the fixed costate, nor the stable part held at the start
-----------------------------------------------------------------
Left of an anchor b the fixed-costate dual (walk.py) lets the unstable part of the start
costate decay like e^{-mu sigma}: its slope rises to ~v_u^2 / B_uu (657 on the cart-pole) and
the dual loses c_u^2 B_uu / (2 mu) (~280) within 1 / mu of b, whatever the growth bound. Holding
the stable part at the start instead (the mirror of the right frame) loses the stable part's
dual value (the optimal end costate's stable part does not decay with tf), and for PFF its
coupling e^{-A_l t} Y_l U_o e^{A_o t} grows like e^{2 mu t}. The right frame itself (unstable
part held at the start, the rest at the end) is the one that stays near the optimum on BOTH
sides at long tf; what fails left of b is only how its residual was bounded (omega' = -Au omega
+ f integrated backwards grows like e^{mu sigma}). The bound below avoids that ODE.

The bound (s = b - sigma, 0 <= sigma <= h <= b)
-----------------------------------------------
With the anchor's scaled costate m, the dual L(s) = s + 2 m^T a(s) - m^T Gs_r(s) m <= J(s)
(L(b) >= phi0, walk_second's rounding-lowered dual value). Split m = m_p + Y^T c_u (c_u = U^T m,
m_p = (I - Y^T U^T) m): L = L_p + Theta exactly, where L_p(s) = s + 2 m_p^T a - m_p^T Gs_r m_p has
start costate [d_s(s); 0] in modal coordinates, d_s(s) = e^{As^T s} w, w = ((I - U Y) U_s)^T m,
so L_p' = 1 - 2 d_s^T v_s - d_s^T B_ss d_s (no residual: K^T m_p = 0), and

    Theta(s) = 2 c_u^T (e^{-Au s} Y x1_r - Xt(s) z0_s - z0_u - Y phi(s) - Phi(s)) - c_u^T Guu(s) c_u,
    Phi(s) = int_0^s e^{-Au (s - r)} [Xt(r), I] B_z [d_s(r); 0] dr,
    Y phi(s) = int_0^s e^{-Au (s - r)} [Xt(r), I] c_z dr,
    Guu(s) = int_0^s e^{-Au (s - r)} H(r) e^{-Au^T (s - r)} dr,  H = [Xt, I] B_z [Xt, I]^T,

(z0 = V^-1 x0, c_z = V^-1 c, Xt(r) = e^{-Au r} X e^{As r}, X = Y U_s; X = 0 for the fixed final
state). The stable block is split again, z_s = S zeta, S^-1 As S = diag(A0, Al) (Al: the
eigenvalues with Re < -LEFT_SPLIT min eig(Au), A0 the rest; a sorted Schur form decoupled by
its Sylvester equation), costates d_zeta = S^T d_s. With Q0 solving Au Q0 + Q0 A0^T = Bt_u0
(Bt_u = B_us S^-T, its columns on A0), Phi's A0-part is exactly Q0 d_0(s) - e^{-Au s} Q0 w_0.
Everything else is a transient: it carries e^{-Au s}, Xt(s) or e^{Al s}. Hence, exactly,

    L(b - sigma) = L(b) - sigma + 2 int_0^sigma d_0(b - tau)^T v_0 + d_l(...)^T v_l dtau
                   + (int d_s^T B_ss d_s >= 0) - 2 c_u^T Q0 (d_0(b - sigma) - d_0(b))
                   + c_u^T (Ghat(b) - Ghat(b - sigma)) c_u (>= 0: Ghat = int e^{-Au r} B_uu
                   e^{-Au^T r} increases) + [the transients at b - sigma minus those at b],

and with d_0(b - tau) = e^{-A0^T tau} d_0 = d_0 - tau A0^T d_0 + R, |R| <= tau^2 / 2 N0b
|A0^T^2 d_0| (N0b >= sup_{tau <= h} ||e^{-A0 tau}||, tabulated):

    L(b - sigma) >= phi0 - C0(b - h) - sigma (1 - 2 d_0^T v_0 - 2 c_u^T Q0 A0^T d_0)
                    - sigma^2 ((A0^T d_0)^T v_0 + N0b |Q0^T c_u| |A0^T^2 d_0|)
                    - sigma^3 / 3 N0b |v_0| |A0^T^2 d_0|,

C0(t) the transients' bound at t = b - h (each at b - sigma and at b is bounded at t, their
envelopes decreasing): with EU(t) >= sup_{s >= t} ||e^{-Au s}||, EL(t) >= sup_{s >= t}
||e^{Al s}||, XE(t) >= sup_{s >= t} ||Xt(s)||, XT0 = XE(0), MU = EU(0), ML = EL(0), cu, cl the
integrals of ||e^{-Au s}||, ||e^{Al s}|| over s >= 0 and the convolutions split at t / 2,

    C0(t) = 2 cl |v_l| |w_l| EL(t) + 4 |c_u| (|Y x1_r| + |Au^-1 c_zu| + |Q0 w_0|) EU(t)
            + 4 |c_u| |z0_s| XE(t) + 4 |c_u| cu (|c_zs| + b_s0 N0f(b) |w_0| + b_sl ML |w_l|)
            (EU(t/2) XT0 + XE(t/2)) + 4 |c_u| cu b_ul |w_l| (EU(t/2) ML + EL(t/2))
            + 2 |c_u|^2 MU cu beta_z (EU(t/2) (2 XT0 + XT0^2) + 2 XE(t/2) + XE(t/2)^2)

(b_s0, b_sl, b_ul the norms of B_ss S^-T's and Bt_u's column blocks, N0f >= sup_{tau <= b}
||e^{A0 tau}||). At long tf the linear coefficient is J'(b) up to the transients, the quadratic
and cubic ones vanish with the marginal modes' costate, and C0 is below 1e-300: the reach is
(J(b) - best) / J'(b), where the fixed-costate and frame bounds gave ~0.5 s on the cart-pole.
The rounding of the anchor's vectors from m enters as FRAME_REL allowances (the bound holds for
the m used). The envelopes: EU(t_k) = ||e^{-Au t_k}|| MU (submultiplicativity; the norms at
the levels t_k = 2^(k + KMIN) by expm while above 1e-3, then squared from the level below),
likewise EL, and XE(t_k) = ||e^{-Au t_k}|| ||e^{As t_k}|| |X| MUS with MUS >= sup_tau
||e^{-Au tau}|| ||e^{As tau}|| (sampled as `walk_tables.decay_integral`, up to a period S where
the product is below 1/2). What is proven: as for the frame's other bounds (codegen/walk_frame.py);
the tests check it against the exact dual on dense grids and the search's minima against the
independent reference.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sl

from kinorrt.codegen.walk_tables import KMIN, MARGIN, NT, SAMPLES_PER_UNIT, growth_forward

LEFT_SPLIT = 0.5   # Al: the stable eigenvalues with Re < -this min eig(Au)
FLOOR = 1e-300     # a norm that underflows is bounded by this


def _fro(M) -> float:
    M = np.asarray(M, float)
    return float(np.sqrt((M * M).sum())) if M.size else 0.0


def _sup_int(mats: list, signs: list) -> tuple:
    """(sup, int) over tau >= 0 of prod_i ||e^{s_i M_i tau}||_2 (decaying): sampled at step
    D = 1 / (16 sum |M_i|), times e^{sum |M_i| D} between samples, up to a time S where the
    product P(S) < 1/2; beyond, P(kS + u) <= P(S)^k P(u) (submultiplicativity)."""
    mats = [np.asarray(M, float) for M in mats if np.asarray(M).size]
    if not mats:
        return 1.0, math.inf
    na = max(sum(float(np.linalg.norm(M, 2)) for M in mats), 1e-12)
    step = 1.0 / (SAMPLES_PER_UNIT * na)
    ones = [sl.expm(s * M * step) for M, s in zip(mats, signs)]
    Ps = [np.eye(M.shape[0]) for M in mats]
    grow = math.exp(na * step) * MARGIN
    sup, acc = 1.0, 0.0
    for _ in range(2_000_000):
        prod = 1.0
        for P in Ps:
            prod *= float(np.linalg.norm(P, 2))
        sup = max(sup, prod)
        if prod < 0.5:
            return float(sup * grow), float(acc * grow / (1.0 - prod))
        acc += step * prod
        Ps = [P @ o for P, o in zip(Ps, ones)]
    return math.inf, math.inf


def _level_norms(M: np.ndarray, kmin: int, nt: int) -> list:
    """n_k >= ||e^{M t_k}||_2 (M decaying) at t_k = 2^(k + kmin): expm while the norm is above
    1e-3, then n_{k+1} = n_k^2 (e^{2 M t} = (e^{M t})^2)."""
    out, sq = [], False
    for k in range(nt):
        t = math.ldexp(1.0, k + kmin)
        if not sq:
            v = float(np.linalg.norm(sl.expm(M * t), 2)) * MARGIN if M.size else 0.0
            if v < 1e-3:
                sq = True
        else:
            v = out[-1] * out[-1]
        out.append(max(v, FLOOR) if M.size else 0.0)
    return out


def _split_stable(As: np.ndarray, mu: float):
    """(S, A0, Al): z_s = S zeta, S^-1 As S = diag(A0, Al), Al the eigenvalues with
    Re < -LEFT_SPLIT mu."""
    ns = As.shape[0]
    if ns == 0:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0))
    T, Z, k0 = sl.schur(As, output="real", sort=lambda x, y=0.0: x >= -LEFT_SPLIT * mu)
    R = sl.solve_sylvester(T[:k0, :k0], -T[k0:, k0:], -T[:k0, k0:]) if 0 < k0 < ns else \
        np.zeros((k0, ns - k0))
    E = np.eye(ns)
    E[:k0, k0:] = R
    S = Z @ E
    D = np.linalg.solve(S, As @ S)
    return S, D[:k0, :k0], D[k0:, k0:]


def left_constants(fr: dict, BRB) -> dict:
    """The left-side bound's constants (lists of floats; see the module docstring)."""
    ns, nu = fr["ns"], fr["nu"]
    As, Au, Vi = np.asarray(fr["As"], float), np.asarray(fr["Au"], float), fr["Vinv"]
    mu = float(np.min(np.linalg.eigvals(Au).real))
    S, A0, Al = _split_stable(As, mu)
    n0, nl = A0.shape[0], Al.shape[0]
    Bz = Vi @ np.asarray(BRB, float) @ Vi.T
    Si = np.linalg.inv(S) if ns else np.zeros((0, 0))
    Bt = Bz[ns:, :ns] @ Si.T                       # Bt_u = B_us S^-T
    Bss = Bz[:ns, :ns] @ Si.T
    Q0 = sl.solve_sylvester(Au, A0.T, Bt[:, :n0]) if n0 else np.zeros((nu, 0))
    X = np.asarray(fr["Y"], float) @ fr["Us"]      # Y U_s
    MU, cu = _sup_int([Au], [-1.0])
    ML, cl = _sup_int([Al], [1.0]) if nl else (0.0, 0.0)
    MUS, _ = _sup_int([Au, As], [-1.0, 1.0]) if ns else (MU, cu)
    nX = _fro(X)
    eu = [v * MU for v in _level_norms(-Au, KMIN, NT)]
    el = [v * ML for v in _level_norms(Al, KMIN, NT)] if nl else [0.0] * NT
    if nX > 0:
        nu_k = _level_norms(-Au, KMIN, NT)
        ns_k = [float(np.linalg.norm(sl.expm(As * math.ldexp(1.0, k + KMIN)), 2)) * MARGIN
                for k in range(NT)]
        # the product P(t) = ||e^{-Au t}|| ||e^{As t}||: from the sampled norms while both are
        # finite and P > 1e-3, then squared (P(2t) <= P(t)^2)
        pk, sq = [], False
        for k in range(NT):
            v = nu_k[k] * ns_k[k] if not sq else pk[-1] * pk[-1]
            if not math.isfinite(v):
                v = pk[-1] * pk[-1]
            if v < 1e-3:
                sq = True
            pk.append(max(v, FLOOR))
        xe = [v * nX * MUS for v in pk]
    else:
        xe = [0.0] * NT
    nrm = lambda M: float(np.linalg.norm(M, 2)) * MARGIN if np.asarray(M).size else 0.0  # noqa
    return {"n0": n0, "nl": nl, "S": S.tolist(), "ST": S.T.tolist(), "Si": Si.tolist(),
            "A0": A0.tolist(), "Q0": Q0.tolist(),
            "Ws": ((np.eye(fr["nr"]) - fr["U"] @ fr["Y"]) @ fr["Us"]).T.tolist(),
            "MU": MU, "ML": ML, "cl": cl, "XT0": nX * MUS, "a_0": nrm(A0),
            "nQ0": _fro(Q0) * MARGIN, "nST": _fro(S.T) * MARGIN,
            "b_s0": nrm(Bss[:, :n0]), "b_sl": nrm(Bss[:, n0:]), "b_ul": nrm(Bt[:, n0:]),
            "eu": eu, "el": el, "xe": xe,
            "ntab_0b": growth_forward(-A0, math.inf), "ntab_0f": growth_forward(A0, math.inf)}
