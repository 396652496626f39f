"""The scaled constraint frame of the certified tf search for models with unstable modes:
model-only rows of the probe (table and exact), the frame's constants, and the right-side
bound it gives and its second-order bound on both sides (evaluated in `kinorrt.steering.walk`
and `walk_second`; in C by `walk_frame_c`: SCALED_FRAME).

On the tiny-t ramp (J ~ 1e11-1e19 below 0.1 s on the cart-pole, where the float closed form
loses accuracy) the search first uses the ramp bound (`walk_frame_ramp`): a lower bound of J
over whole spans from the anchor's row costate alone, with a Taylor-model Gramian that does
not rely on the modal tables.

Frame
-----
For the constraint rows C (all states for the fixed final state, the sampled ones for PFF)
and the unstable modal basis V_u (`kinorrt.codegen.modal`: z = V^-1 x, V^-1 A V =
diag(As, Au)), U = C V_u must have full column rank nu (else no frame: the fixed-costate
bound alone); Y = (U^T U)^-1 U^T (for the fixed final state the unstable rows of V^-1, so that
Y C V_s = 0). Dr(t) = I - U Y + U e^{-Au t} Y (the modal D(t) for the fixed final state) is a
group (Dr(a) Dr(b) = Dr(a + b)) and Dr' = -K Dr with K = U Au Y. The scaled quantities

    Pi(t) = Dr C e^{At},  phi(t) = Dr C g(t),  Gs_r(t) = Dr C G C^T Dr^T,  W = Gs_r^-1

are bounded at any t and come from the modal blocks without a growing term: Dr C V = T_r D(t)
with T_r = [Dr U_s, U], so Pi = Theta Fx, phi = Theta gx, Gs_r = Theta Gx Theta^T, Theta =
T_r V^-1 (Theta = I for the fixed final state). With a = Dr x1_r - Pi x0 - phi the probe is
J = t + a^T W a (PFF: the minimum over the free final state, by the Schur complement), m = W a
(the scaled costate), p0 = Pi^T m (the costate at the start of the edge), and the
fixed-costate bound's data of `walk.py` follow with F_r replaced by Pi (w1 = -Pi (v0 + BRB p0),
e = W w1, p1 = Pi^T e, gamma = w1^T e). A row is packed [Pi (nr x n), phi (nr), W (nr x nr),
Dr (nr x nr), Xt (nu x ns), YG (nu x nr), Guu (nu x nu), Z0 (nu x nu), Gs_r (nr x nr)],
row-major, with
Xt = Y Pi V_s (= e^{-Au t} Y U_s e^{As t}), YG = Y Gs_r, Guu = Y Gs_r Y^T and its derivative
Z0 = -Au Guu - Guu Au^T + [Xt, I] BRB_z [Xt, I]^T (BRB_z = V^-1 BRB V^-T). A numerically
singular Gs_r (tiny t) gives a row of NaN: a probe that is not evaluable.

The right-side bound (s = b + sigma, 0 <= sigma <= h)
-----------------------------------------------------
The dual holds for any constraint costate per s; take lam_r(s) = Dr(s)^T m (m fixed: the
unstable part of the costate held at the start of the edge, the rest at its end). Then
J(s) >= L(s) = s + 2 m^T (Dr delta_r)(s) - m^T Gs_r(s) m for every s, and

    L'(s) = rho(s) = 1 - 2 q^T v0 - q^T BRB q - 2 kappa^T omega(s),
    q(s) = Pi(s)^T m,  kappa = Au^T c_u (c_u = U^T m, the unstable part of p0 in z),
    omega = Y (Dr delta_r - Gs_r m),  omega' = -Au omega + f,
    f(s) = Guu(s) kappa - [Xt(s), I] (v0_z + BRB_z q_z(s)).

In z coordinates q_u = c_u is constant and q_s(b + sigma) = e^{As^T sigma} (P_s + Xs
(e^{-Au^T sigma} - I) c_u) (Xs = Xt^T): only bounded exponentials enter (forward e^{As tau},
backward e^{-Au tau}, tabulated as N_s(h), N_u(h), and cu >= int_0^inf ||e^{-Au s}|| ds), so the
bound does not fall off like e^{2 mu sigma}. Integrating omega's equation, int_0^sigma kappa^T
omega = c_u^T (F(sigma) - omega(sigma) + omega0) with F = int f, exactly (kappa^T Au^-1 =
c_u^T); with f = f0 + tau f1 + R, |R| <= tau^2 / 2 cf2 (f1 = f'(0) exact, cf2 >= sup |f''| from
the anchor's vectors and N_s, N_u), |omega(sigma) - omega0| <= min(sigma N_u, cu) sup |f| +
(min(sigma N_u |Au omega0|, (1 + N_u) |omega0|)), and the q-terms' Taylor bound
(|Delta q| <= sigma D1, |Delta q - sigma l| <= sigma^2 / 2 D2, l = q_s'(0)):

    L(b + sigma) >= J(b) + sigma (J'(b) - 2 c_u^T f0) - sigma^2 (c_u^T f1 + l^T y_s)
                    - sigma^3 / 3 (D2 |y_s| + beta D1^2 + |c_u| cf2) - 2 |c_u| E(sigma),

E the bound of |omega - omega0| above (two variants: sigma N_u, a cubic, or cu, which lowers
the constant term); each variant's cubic's first root (as in `walk.py`) is a reach, the larger
is taken, and the levels of N are scanned from the needed reach's down. Left of an anchor
the frame's left-side bound (`walk_frame_left`: the same dual, its unstable part's change
bounded without integrating omega backwards) comes first; both sides, and near a minimum,
keep `walk.py`'s fixed-costate bounds (levels scanned the same way, their
rounding allowance absolute: e0 = FRAME_REL (|Pi| |m| + |p0|), since the bound holds for the
m used and only p0 = Pi^T m, p1 = Pi^T e round); the frame's data carry FRAME_REL times their
magnitudes. What is proven: as in `walk.py` (every t not within WIDTH_REL of a probed point
has J(t) >= best (1 - EPS_REL)), with the same caveats (J carries eps times the Gramian's
scaled condition number; N, cu are generation-time float bounds).

The second-order bound (both sides; `kinorrt.steering.walk_second`)
--------------------------------------------------------------------
Take lam(tau) = m + tau e (s = b + tau) with e = W (w1 + YG^T kappa), the derivative of the
scaled costate m(s) = W(s) a(s) at b. With q = Pi^T lam, y = v0 + BRB q, the residual
r = a - Gs_r lam (r(b) = 0, and r'(b) = 0 by the choice of e) and H = 1 - 2 q^T v0 - q^T BRB q,
the dual phi(s) = s + 2 lam^T a - lam^T Gs_r lam <= J(s) has, exactly,

    phi' = H + 2 (e - K^T lam)^T r,   r' = -K r + f_r,   f_r = -Pi y + Gs_r (K^T lam - e),

so phi(b) = J(b), phi'(b) = J'(b) and phi''(b) = H'(b) = -2 q'(b)^T y(b) = J''(b). Bounds:
(1) the q-part: in z coordinates q_u = U^T lam (linear in tau) and q_s = e^{As^T tau} (P_s(lam)
+ Xs (e^{-Au^T tau} - I) U^T lam), so |q_z'|, |q_z''| on the cell come from the growth of
e^{As tau} and e^{-Au tau} on that side (right: ntab_s, ntab_u; left: ntab_sb = e^{-As tau},
ntab_ub = e^{Au tau}) and anchor norms, and H'' >= -2 |q''| |y| - 2 beta |q'|^2 (right; left:
H'' <= 2 |q''| |y|, the Gramian term has the helpful sign): a cubic remainder. (2) the residual:
r'' (b) = f_r'(b) from Pi' = Pi A - K Pi and Gs_r' = -K Gs_r - Gs_r K^T + Pi BRB Pi^T (exact at the
anchor: the cancellations between the large unstable costate's terms are kept), so the
polynomial part of 2 int (e - K^T lam)^T (r0 + tau r1 + tau^2 / 2 r2) is exact; the rest is
split (e - K^T lam)^T R = ((I - UY)^T e)^T (I - UY) R + (U^T e - kappa(tau))^T Y R and each
projection's third derivative is bounded from its own equation (Y r: omega' = -Au omega +
Guu kappa - [Xt, I] y_z - YG e, with Guu' = Z0 and (YG e)' exact at the anchor; (I - UY) r:
the cross block C = (I - UY) Gs_r Y^T with C' exact at the anchor): a quartic remainder, folded
into the cubic (s^4 <= h s^3). The rounding of the anchor data enters as allowances (the dual
value phi0 = t + m^T (a + r0) lowered by the dot products' error bound, and the probe's
FRAME_REL). The reach: the cubic's first root, the growth levels scanned from the needed
reach's down. What is proven: as for the right-side bound above (the tests check the bound
against the independent reference's cost on dense grids on the cart-pole, an upright
pendulum, an unstable spiral with drift and a mixed 6-state model; its curvature against
J''). The table of these models continues beyond the uniform part with geometric points of
ratio TAB_FAR_RATIO up to TAB_FAR times its end (`walk_tables.time_grid(far=True)`): the
cart-pole's minima lie at 1-130 s.

Measured (Python twin, cart-pole, 5 nominal pairs per kind, exact probes per candidate,
median): right-side frame bound only 2277 (fixed) and 1339 (pff); with the second-order
bound 279 and 79; with the far grid 157 and 48; with the left-side bound (12 nominal pairs,
total) 4170 -> 2453 (fixed) and 3693 -> 1247 (pff), those between the table's end and the
best cost 1200 -> 156 and 1864 -> 158 (tests/steering/frame_sweep.py). The C (`walk_frame_c`) reads the same rows
(the C layout) and computes an anchor's values with the generated ``<kind>_fanchor``.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg as sl

from kinorrt.codegen import modal, walk_frame_left, walk_frame_ramp, walk_frame_tail

MARGIN = 1.0 + 1e-6
FRAME_REL = 1e-12   # rounding of the right-side bound's data from the scaled costate m


def frame(split, rows: list):
    """The frame constants (dict of float lists) for the constraint rows, or None when
    C V_u is rank deficient (an unstable mode the constraint does not see)."""
    n, ns, nu = split.n, split.ns, split.nu
    V, Vi = np.asarray(split.V, float), np.asarray(split.Vinv, float)
    C = np.eye(n)[list(rows), :]
    U = C @ V[:, ns:]
    sv = np.linalg.svd(U, compute_uv=False)
    if sv.size < nu or sv[-1] <= 1e-8 * max(1.0, sv[0]):
        return None
    if len(rows) == n:
        if list(rows) != list(range(n)):
            raise ValueError("the fixed final state's rows are all states in order")
        Y = Vi[ns:, :]
    else:
        Y = np.linalg.solve(U.T @ U, U.T)
    Az = np.asarray(split.Az, float)
    return {"rows": [int(r) for r in rows], "U": U, "Y": Y, "full": len(rows) == n, "Us": C @ V[:, :ns],
            "V": V, "Vinv": Vi, "As": Az[:ns, :ns], "Au": Az[ns:, ns:], "ns": ns, "nu": nu,
            "n": n, "nr": len(rows)}


def row_width(fr) -> int:
    n, nr, ns, nu = fr["n"], fr["nr"], fr["ns"], fr["nu"]
    return nr * n + nr + 3 * nr * nr + nu * ns + nu * nr + 2 * nu * nu


def _row_np(fr, BRBz, F, D, G, g):
    """One row from the modal blocks (x coordinates, float64)."""
    ns, nu, nr = fr["ns"], fr["nu"], fr["nr"]
    V, Vi, U, Y, Us, Au = fr["V"], fr["Vinv"], fr["U"], fr["Y"], fr["Us"], fr["Au"]
    if fr["full"]:            # Theta = I: the modal blocks themselves
        Dr, Pi, phi, Gr = D, F, g, 0.5 * (G + G.T)
    else:
        Du = (Vi @ D @ V)[ns:, ns:]
        Dr = np.eye(nr) - U @ Y + U @ Du @ Y
        Th = np.hstack([Dr @ Us, U]) @ Vi
        Pi, phi = Th @ F, Th @ g
        Gr = Th @ (0.5 * (G + G.T)) @ Th.T
        Gr = 0.5 * (Gr + Gr.T)
    s = 1.0 / np.sqrt(np.diag(Gr))
    try:
        L = np.linalg.cholesky(Gr * s[:, None] * s[None, :])
    except np.linalg.LinAlgError:
        # numerically singular (tiny t): a row of NaN, a probe that is not evaluable (the
        # search covers nothing from it and nothing below it, as the exact probe's NaN)
        L = np.full((nr, nr), np.nan)
    Li = sl.solve_triangular(L, np.eye(nr), lower=True, check_finite=False)
    W = (Li.T @ Li) * s[:, None] * s[None, :]
    W = 0.5 * (W + W.T)
    Xt = (Y @ Pi @ V)[:, :ns]
    YG = Y @ Gr
    Guu = YG @ Y.T
    Guu = 0.5 * (Guu + Guu.T)
    T = np.hstack([Xt, np.eye(nu)])
    Z0 = -Au @ Guu - Guu @ Au.T + T @ BRBz @ T.T
    Z0 = 0.5 * (Z0 + Z0.T)
    return np.concatenate([Pi.reshape(-1), phi.reshape(-1), W.reshape(-1), Dr.reshape(-1),
                           Xt.reshape(-1), YG.reshape(-1), Guu.reshape(-1), Z0.reshape(-1),
                           Gr.reshape(-1)])


def rows_table(split, fr, BRB, grid: list) -> list:
    """The rows at the grid times (lists of floats)."""
    tt = ca.MX.sym("t")
    fn = ca.Function("walk_blocks", [tt],
                     modal.blocks_mx(split, tt, modal.assemble_function(split))).map(len(grid))
    Fx, Dx, Gx, gx = (np.asarray(v, dtype=float) for v in fn(ca.DM(grid).T))
    n = split.n
    BRBz = fr["Vinv"] @ np.asarray(BRB, float) @ fr["Vinv"].T
    out = []
    for j in range(len(grid)):
        sl_ = slice(j * n, (j + 1) * n)
        out.append([float(v) for v in _row_np(fr, BRBz, Fx[:, sl_], Dx[:, sl_], Gx[:, sl_],
                                              gx[:, j:j + 1])])
    return out


def row_function(split, fr, BRB) -> ca.Function:
    """SX (Fx, Dx, Gx, gx) -> row: the exact probe's model-only data from the modal blocks."""
    n, ns, nu, nr = fr["n"], fr["ns"], fr["nu"], fr["nr"]
    Fx, Dx, Gx, gx = (ca.SX.sym("Fx", n, n), ca.SX.sym("Dx", n, n), ca.SX.sym("Gx", n, n),
                      ca.SX.sym("gx", n))
    V, Vi, U, Y, Us = (ca.DM(fr[k]) for k in ("V", "Vinv", "U", "Y", "Us"))
    Au = ca.DM(fr["Au"])
    BRBz = ca.DM(fr["Vinv"] @ np.asarray(BRB, float) @ fr["Vinv"].T)
    if fr["full"]:
        Dr, Pi, phi, Gr = Dx, Fx, gx, (Gx + Gx.T) / 2
    else:
        Du = ca.mtimes([Vi, Dx, V])[ns:, ns:]
        Dr = ca.DM.eye(nr) - ca.mtimes(U, Y) + ca.mtimes([U, Du, Y])
        Th = ca.mtimes(ca.horzcat(ca.mtimes(Dr, Us), U), Vi)
        Pi, phi = ca.mtimes(Th, Fx), ca.mtimes(Th, gx)
        Gr = ca.mtimes([Th, (Gx + Gx.T) / 2, Th.T])
        Gr = (Gr + Gr.T) / 2
    L, s = modal.chol_scaled(Gr)
    W = ca.horzcat(*[modal.unwhiten(L, s, modal.whiten(L, s, ca.DM.eye(nr)[:, i]))
                     for i in range(nr)])
    W = (W + W.T) / 2
    Xt = ca.mtimes([Y, Pi, V])[:, :ns]
    YG = ca.mtimes(Y, Gr)
    Guu = ca.mtimes(YG, Y.T)
    Guu = (Guu + Guu.T) / 2
    T = ca.horzcat(Xt, ca.DM.eye(nu))
    Z0 = -ca.mtimes(Au, Guu) - ca.mtimes(Guu, Au.T) + ca.mtimes([T, BRBz, T.T])
    Z0 = (Z0 + Z0.T) / 2
    rm = lambda M: ca.reshape(M.T, -1, 1)           # noqa: E731  (row-major)
    row = ca.vertcat(rm(Pi), phi, rm(W), rm(Dr), rm(Xt), rm(YG), rm(Guu), rm(Z0), rm(Gr))
    inner = ca.Function("walk_row_sx", [Fx, Dx, Gx, gx], [ca.densify(row)], {"cse": True})
    return inner


def constants(fr, A, BRB, c) -> dict:
    """The frame constants the search needs (manifest and C): V^T, V^-1, As, Au, Y, their
    norms (times MARGIN) and BRB_z's."""
    Vi = fr["Vinv"]
    BRBz = Vi @ np.asarray(BRB, float) @ Vi.T
    As, Au = fr["As"], fr["Au"]
    nrm = lambda M: float(np.linalg.norm(M, 2)) * MARGIN if M.size else 0.0   # noqa: E731
    fro = lambda M: float(np.sqrt((M * M).sum())) * MARGIN                    # noqa: E731
    U, Y = fr["U"], fr["Y"]
    return {"rows": fr["rows"], "ns": fr["ns"], "nu": fr["nu"], "nr": fr["nr"],
            "VT": fr["V"].T.tolist(), "Vinv": Vi.tolist(), "As": As.tolist(),
            "Au": Au.tolist(), "Y": fr["Y"].tolist(), "U": fr["U"].tolist(), "a_s": nrm(As),
            "a_u": nrm(Au), "beta_z": nrm(BRBz), "frame_rel": FRAME_REL,
            # the second-order bound's model-only norms (Frobenius: >= the spectral norms)
            "nU": fro(U), "nY": fro(Y), "nIUY": fro(np.eye(fr["nr"]) - U @ Y),
            "nK": fro(U @ Au @ Y), "nUAu": fro(U @ Au), "nVT": fro(fr["V"]),
            # the left-side bound's (codegen/walk_frame_left.py)
            "left": walk_frame_left.left_constants(fr, BRB),
            # the tiny-tf ramp bound's (codegen/walk_frame_ramp.py)
            "ramp": walk_frame_ramp.ramp_constants(A, fr["rows"]),
            # the long-tf tail bound's (codegen/walk_frame_tail.py; None: no bound)
            "tail": walk_frame_tail.tail_constants(fr, BRB, c)}
