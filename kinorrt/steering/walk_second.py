"""The scaled frame's second-order bound of the certified tf search (models with unstable
modes; codegen/walk_frame.py has the method and what it proves): the anchor's data from its
row (the dual value at m, J'(b), J''(b), the residual's Taylor coefficients and the norms of
the remainders) and the reach on either side. The C: codegen/walk_frame_c.py (SCALED_FRAME)."""
from __future__ import annotations

import math

import numpy as np

from kinorrt.steering.reach import _level, _norm, _reach_over, scan_levels

NSO = 39   # values of an anchor's second-order data (anc[30:30 + NSO])


def _fro(M) -> float:
    return float(np.sqrt((M * M).sum()))


def anchor_data(ft, t, a, m, Pi, W, Xt, YG, Guu, Z0, Gr, P, yz, v0, ell, kv, Pz, er):
    """The second-order data of an anchor at t (NSO floats): the dual value at m, its slope
    and curvature with lam = m + sigma e, e = W (w1 + YG^T kappa) (the derivative of the
    scaled costate), the residual's Taylor coefficients to second order and the norms the
    remainders need (rounding allowances included)."""
    ns, As, Au, Y, U, K, Bz = ft.ns, ft.As, ft.Au, ft.Y, ft.U, ft.K, ft.Bz
    BRB = ft.BRB
    nr = len(m)
    gam = 4.0 * (nr + ft.n + 2) * 2.0 ** -53     # dot products' relative error (margin 4)
    # the residual r = a - Gs_r lam and its derivatives at the anchor (r0 = 0 and r1 = 0 in
    # exact arithmetic): r' = -K r + f_r, f_r = -Pi y + Gs_r (K^T lam - e)
    r0 = a - Gr @ m
    am = np.abs(m)
    err_r0 = gam * (np.abs(a) + np.abs(Gr) @ am)
    # the dual value at m, t + m^T (a + r0) (<= J), lowered by its rounding
    phi0 = float(t + m @ (a + r0)) - gam * (abs(t) + float(am @ (np.abs(a) + np.abs(r0)))) \
        - float(am @ err_r0)
    y0 = v0 + BRB @ P
    v = -(Pi @ y0) + YG.T @ kv                    # w1 + YG^T kappa
    e = W @ v
    p1 = Pi.T @ e
    fr0 = v - Gr @ e
    r1 = fr0 - K @ r0
    er0 = _norm(err_r0)
    ngr, npi = _fro(Gr), _fro(Pi)
    er1 = gam * (_norm(v) + ngr * _norm(e) + npi * _norm(y0)) + ft.nK * er0
    PiA = Pi @ ft.A
    dPi = PiA - K @ Pi                            # Pi'
    q1x = dPi.T @ m + p1                          # q'(0)
    dG = -K @ Gr - Gr @ K.T + Pi @ BRB @ Pi.T     # Gs_r'
    km = K.T @ m
    g0, g1 = e - km, K.T @ e
    fr1 = -(dPi @ y0 + Pi @ (BRB @ q1x)) - dG @ g0 + Gr @ g1
    r2 = fr1 - K @ r1
    nb = _fro(BRB)
    er2 = gam * (2.0 * ft.nK * npi * _norm(y0) + _fro(PiA) * _norm(y0)
                 + npi * nb * _norm(q1x) + (2.0 * ft.nK * ngr + npi * npi * nb) * _norm(g0)
                 + ngr * _norm(g1)) + ft.nK * er1
    P1z = ft.VT @ p1
    Ps0, Ps1, cu, ce = Pz[:ns], P1z[:ns], Pz[ns:], P1z[ns:]
    # slope and curvature of the q-part: H0 = J'(b) there, H1 = -2 q'(0)^T y0 (= J''(b))
    e0 = er * (npi * _norm(m) + _norm(P))
    e1 = er * (npi * _norm(e) + _norm(p1))
    H0 = 1.0 - float(P @ (2.0 * v0 + BRB @ P))
    H0 -= e0 * (2.0 * _norm(v0) + 2.0 * ft.brb * (_norm(P) + e0))
    q1z = np.concatenate([ell + Ps1, ce])
    H1 = -2.0 * float(q1z @ yz)
    nq1, ny = _norm(q1z), _norm(yz)
    evt = ft.nVT
    H1 -= 2.0 * (er * nq1 * ny + evt * (e1 + (ft.a_s + ft.a_u * _fro(Xt)) * e0) * ny
                 + nq1 * ft.fr["beta_z"] * evt * e0)
    # the residual's polynomial part of 2 int (e - K^T lam)^T r (codegen/walk_frame.py)
    ng0, ng1 = _norm(g0), _norm(g1)
    k1 = float(g0 @ r0)
    k2 = float(g0 @ r1 - g1 @ r0)
    k3 = float(0.5 * g0 @ r2 - g1 @ r1)
    k4 = float(g1 @ r2)
    # ... its rounding: |k1|, |k2|, |k3|, |k4| errors
    ek = (ng0 * er0, ng0 * er1 + ng1 * er0, 0.5 * ng0 * er2 + ng1 * er1, ng1 * er2)
    # the remainder's anchor data: the projections of r'' and the cross block's derivative
    om2 = Y @ r2
    IUY = ft.IUY
    PQ0 = IUY @ ft.Q0(Pi)
    T = np.hstack([Xt, np.eye(ft.nu)])
    Cx = IUY @ YG.T                               # (I - UY) Gs_r Y^T
    C1 = -Cx @ Au.T + PQ0 @ (Bz[:ns, :] @ T.T)
    ge1 = -Au @ (YG @ e) - Guu @ (Au.T @ ce) + T @ (Bz @ P1z)
    X1 = Xt @ As - Au @ Xt
    X2 = X1 @ As - Au @ X1
    wp = IUY.T @ e
    return (phi0, H0, H1, k1, k2, k3, k4, ek[0], ek[1], ek[2], ek[3],
            _norm(om2) + _fro(Y) * er2, _norm(wp), _norm(ce), _norm(Au.T @ ce),
            _norm(kv), _norm(Ps1), _norm(As.T @ Ps0), _norm(As.T @ Ps1),
            _norm(As.T @ (As.T @ Ps0)), _norm(As.T @ (As.T @ Ps1)), ny,
            _fro(Xt), _fro(Xt @ As), _fro(Xt @ As @ As), _fro(Au @ Xt), _fro(Au @ Au @ Xt),
            _fro(Au @ Xt @ As), _fro(X1), _fro(X2), _fro(Z0), _fro(PQ0), _fro(PQ0 @ As),
            _fro(PQ0 @ As @ As), _fro(C1), _norm(ge1), _norm(cu), ng0, ng1)


def _coeffs(anc, side, h, p):
    """(c1, c2, c3) of the bound J(b + side s) >= phi0 + c1 s + c2 s^2 - c3 s^3, 0 <= s <= h
    (the quartic remainder folded in: s^4 <= h s^3), with the growth of the frame at the
    level of h on that side; None where the growth is not bounded."""
    fr = p["frame"]
    k = _level(h, p["kmin"], len(fr["ntab_s"]))
    if side > 0:
        Ns, Nu = fr["ntab_s"][k], fr["ntab_u"][k]
    else:
        Ns, Nu = fr["ntab_sb"][k], fr["ntab_ub"][k]
    if not (math.isfinite(Ns) and math.isfinite(Nu)):
        return None
    # Python floats: a growth past the range is inf (the bound then not finite: skipped), as
    # in C, without numpy's overflow warning when h or the anchor's values are numpy scalars
    h = float(h)
    (phi0, H0, H1, k1, k2, k3, k4, ek1, ek2, ek3, ek4, nom2, nwp, nce, nauce, nkap, nPs1,
     nAPs0, nAPs1, nAAPs0, nAAPs1, ny0, xt, xta, xtaa, axt, aaxt, axta, x1, x2, z0, pq0, pq0a,
     pq0aa, nC1, nge1, ncu, ng0, ng1) = (float(v) for v in anc[30:30 + NSO])
    bz, a_u, a_s = fr["beta_z"], fr["a_u"], fr["a_s"]
    du = min(1.0 + Nu, h * a_u * Nu)              # ||e^{-Au tau} - I||
    cl = ncu + h * nce                            # |U^T lam|
    # the q-part: q_z = [e^{As^T tau} g(tau); U^T lam], sup |q_z'|, |q_z''|
    G1 = nPs1 + axt * Nu * cl + xt * du * nce
    G2 = aaxt * Nu * cl + 2.0 * axt * Nu * nce
    AG0 = nAPs0 + h * nAPs1 + xta * du * cl
    AAG0 = nAAPs0 + h * nAAPs1 + xtaa * du * cl
    AG1 = nAPs1 + axta * Nu * cl + xta * du * nce
    Q1 = math.hypot(Ns * (AG0 + G1), nce)
    Q2 = Ns * (AAG0 + 2.0 * AG1 + G2)
    Y0 = ny0 + bz * h * Q1                        # sup |y_z|
    M = 2.0 * Q2 * Y0 + (2.0 * bz * Q1 * Q1 if side > 0 else 0.0)
    # the residual's third derivative, projected: omega = Y r (weight |c_e - kappa|) and
    # (I - UY) r (weight |(I - UY)^T e|)
    YP = Nu * Ns * xt + 1.0                       # sup |[Xt(s), I]|
    KAP = nkap + h * nauce
    ZT = 2.0 * bz * Nu * Ns * x1 * YP             # sup |(T Bz T^T)'|
    ZS = Nu * Nu * (z0 + h * ZT)                  # sup |Guu'|
    GU2 = 2.0 * a_u * ZS + ZT                     # sup |Guu''|
    PE = Ns * (nPs1 + xt * du * nce) + nce        # sup |(Pi V)^T e|
    PE1 = Ns * (xt * Nu * nauce + nAPs1 + xta * du * nce)     # sup |(Pi V)'^T e|
    HE1 = ZS * nauce + Nu * Ns * x1 * bz * PE + YP * bz * PE1
    GE2 = a_u * Nu * (nge1 + h * HE1) + HE1       # sup |(YG e)''|
    F2 = GU2 * KAP + 2.0 * ZS * nauce + (Nu * Ns * (x2 * Y0 + 2.0 * x1 * bz * Q1)
                                         + YP * bz * Q2) + GE2
    Mo = a_u * Nu * (nom2 + h * F2) + F2
    DD1 = Ns * bz * (pq0a * YP + pq0 * Nu * Ns * x1)
    CS1 = Nu * (nC1 + h * DD1)
    CS2 = a_u * CS1 + DD1
    Mp = Ns * (pq0aa * Y0 + 2.0 * pq0a * bz * Q1 + pq0 * bz * Q2) + CS2 * KAP \
        + 3.0 * CS1 * nauce + Ns * bz * (pq0a * PE + pq0 * PE1)
    c4 = max(0.0, 0.25 * k4 + ek4) + (nwp * Mp + (nce + KAP) * Mo) / 12.0
    c1 = side * H0 + 2.0 * side * k1 - 2.0 * ek1
    c2 = 0.5 * H1 + k2 - ek2
    c3 = M / 6.0 - side * 2.0 / 3.0 * k3 + 2.0 / 3.0 * ek3 + h * c4
    return c1, c2, c3


def reach_second(anc, side, need, thr, p, r0=0.0):
    """The largest s <= need with the second-order bound above thr on [b, b + s] (side +1)
    or [b - s, b] (side -1), over the growth levels (reach.scan_levels), or a value <= r0
    when it cannot exceed the reach r0 found already."""
    phi0 = anc[30]
    c0 = phi0 - thr
    if not (need > 0 and c0 > 0):
        return 0.0

    def at(k, h, r):
        c = _coeffs(anc, side, h, p)
        if c is not None and all(math.isfinite(v) for v in c):
            return _reach_over(r, c0, c[0], c[1], c[2], h)
        return 0.0
    return scan_levels(need, p["kmin"], len(p["frame"]["ntab_s"]), at, r0)
