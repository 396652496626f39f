"""The scaled frame's second-order bound of the certified tf search (models with unstable
modes; codegen/walk_frame.py has the method and what it proves): the anchor's data from its
row and the reach on either side."""
from __future__ import annotations

import math

import numpy as np

from kinorrt.steering.reach import _cubic_reach, _level, _norm

NSO = 29   # values of an anchor's second-order data (anc[30:30 + NSO])


def _fro(M) -> float:
    return float(np.sqrt((M * M).sum()))


def anchor_data(ft, t, a, m, Pi, W, Xt, YG, Gr, P, yz, v0, ell, kv, Pz, er):
    """The second-order data of an anchor at t (NSO floats): the dual value at m, its slope
    and curvature with lam = m + sigma e, e = W (w1 + YG^T kappa) (the derivative of the
    scaled costate; rounding allowances included), the residual's start values and the norms
    the remainder needs."""
    ns, As, Au, Y, U = ft.ns, ft.As, ft.Au, ft.Y, ft.U
    r0 = a - Gr @ m                               # vanishes in exact arithmetic
    nm, ngr = _norm(m), _fro(Gr)
    # floating-point error bounds of the dot products (length nr + 2, twice the standard
    # gamma): r0 componentwise, the dual value at m, t + m^T (a + r0) (<= J), lowered by its
    gam = 2.0 * (len(m) + 2) * 2.0 ** -53
    am = np.abs(m)
    err_r0 = gam * (np.abs(a) + np.abs(Gr) @ am)
    phi0 = float(t + m @ (a + r0)) - gam * (abs(t) + float(am @ (np.abs(a) + np.abs(r0)))) \
        - float(am @ err_r0)
    om0 = Y @ r0
    rp0 = r0 - U @ om0
    er0 = _norm(err_r0)
    v = -(Pi @ (v0 + ft.BRB @ P)) + YG.T @ kv     # w1 + YG^T kappa
    e = W @ v
    p1 = Pi.T @ e
    vg = Gr @ e
    fr0 = v - vg
    efr0 = er * (_norm(v) + ngr * _norm(e) + _fro(YG) * _norm(kv))
    P1z = ft.VT @ p1
    Ps0, Ps1, cu, ce = Pz[:ns], P1z[:ns], Pz[ns:], P1z[ns:]
    # slope and curvature of the q-part: H0 = J'(b) there, H1 = -2 q'(0)^T y0 (= J''(b))
    fro_pi = _fro(Pi)
    e0 = er * (fro_pi * nm + _norm(P))
    e1 = er * (fro_pi * _norm(e) + _norm(p1))
    vz = _norm(v0)
    H0 = 1.0 - float(P @ (2.0 * v0 + ft.BRB @ P))
    H0 -= e0 * (2.0 * vz + 2.0 * ft.brb * (_norm(P) + e0))
    q1z = np.concatenate([ell + Ps1, ce])
    H1 = -2.0 * float(q1z @ yz)
    nq1, ny = _norm(q1z), _norm(yz)
    evt = ft.nVT
    H1 -= 2.0 * (er * nq1 * ny + evt * (e1 + (ft.a_s + ft.a_u * _fro(Xt)) * e0) * ny
                 + nq1 * ft.fr["beta_z"] * evt * e0)
    se = e - Y.T @ kv
    return (phi0, H0, H1, _norm(om0) + _fro(Y) * er0, _norm(rp0) + ft.fr["nIUY"] * er0,
            _norm(fr0) + efr0, _norm(se) * (1.0 + er), _norm(Y.T @ (Au.T @ ce)) * (1.0 + er),
            _norm(Ps0), _norm(Ps1), _norm(cu), _norm(ce), _norm(As.T @ Ps0),
            _norm(As.T @ Ps1), _norm(As.T @ (As.T @ Ps0)), _norm(As.T @ (As.T @ Ps1)),
            _fro(Xt), _fro(Xt @ As), _fro(Xt @ As @ As), _fro(Au @ Xt), _fro(Au @ Au @ Xt),
            _fro(Au @ Xt @ As), _fro(ft.Q0(Pi)), _fro(ft.Q0(Pi) @ As), ny * (1.0 + er),
            _fro(YG), _norm(vg) + er * ngr * _norm(e), _norm(kv) * (1.0 + er),
            _norm(Au.T @ ce) * (1.0 + er))


def _coeffs(anc, side, h, p):
    """(c1, c2, c3) of the bound J(b + side s) >= phi0 + c1 s + c2 s^2 - c3 s^3, 0 <= s <= h,
    with the growth of the frame at the level of h on that side; None if not bounded."""
    fr = p["frame"]
    k = _level(h, p["kmin"], len(fr["ntab_s"]))
    if side > 0:
        Ns, Nu = fr["ntab_s"][k], fr["ntab_u"][k]
    else:
        Ns, Nu = fr["ntab_sb"][k], fr["ntab_ub"][k]
    if not (math.isfinite(Ns) and math.isfinite(Nu)):
        return None
    (phi0, H0, H1, nom0, nrp0, nfr0, nse, nyauce, nPs0, nPs1, ncu, nce, nAPs0, nAPs1, nAAPs0,
     nAAPs1, xt, xta, xtaa, axt, aaxt, axta, q0n, q0a, ny0, ygn, nvg, nkap,
     nauce) = anc[30:30 + NSO]
    bz, a_u = fr["beta_z"], fr["a_u"]
    nU, nY, nIUY, nK, nUAu = (fr[k] for k in ("nU", "nY", "nIUY", "nK", "nUAu"))
    du = min(1.0 + Nu, h * a_u * Nu)              # ||e^{-Au tau} - I||
    cl = ncu + h * nce                            # |U^T lam|
    # q_z = [e^{As^T tau} g(tau); U^T lam]: sup |q_z'|, |q_z''|
    G1 = nPs1 + axt * Nu * cl + xt * du * nce
    G2 = aaxt * Nu * cl + 2.0 * axt * Nu * nce
    AG0 = nAPs0 + h * nAPs1 + xta * du * cl
    AAG0 = nAAPs0 + h * nAAPs1 + xtaa * du * cl
    AG1 = nAPs1 + axta * Nu * cl + xta * du * nce
    Q1 = math.hypot(Ns * (AG0 + G1), nce)
    Q2 = Ns * (AAG0 + 2.0 * AG1 + G2)
    Y0 = ny0 + bz * h * Q1                        # sup |y_z|
    M = 2.0 * Q2 * Y0 + (2.0 * bz * Q1 * Q1 if side > 0 else 0.0)
    # the residual r = a - Gs_r lam: |r| <= R0 + R1 s + R2 s^2 / 2
    Dn = nIUY + nU * Nu * nY                      # sup ||Dr(tau)||
    S0 = Ns * (q0n + nU * du * xt)                # sup ||(Pi V)_s||
    S1 = Ns * (nUAu * Nu * xt + q0a + nU * du * xta)
    Pn = S0 + nU                                  # sup ||Pi V||
    YP = Nu * Ns * xt + 1.0                       # sup ||Y Pi V||
    YGs = Dn * Nu * (ygn + h * YP * bz * Pn)      # sup ||Y Gs_r||
    KAP = nkap + h * nauce
    PE = Ns * (nPs1 + xt * du * nce) + nce        # sup |(Pi V)^T e|
    PE2 = PE + YP * du * nce
    GE = Dn * (nvg + ygn * du * nce) + h * Dn * Pn * bz * PE2
    F1 = (S1 * Y0 + Pn * bz * Q1) + ((nK + a_u) * YGs * KAP + Pn * bz * YP * KAP
                                     + YGs * a_u * nce) + (nK * GE + YGs * a_u * nce
                                                           + Pn * bz * PE)
    R0 = nU * Nu * nom0 + nrp0
    R1 = Dn * nfr0
    R2 = Dn * F1
    S = nse + h * nyauce                          # sup |e - K^T lam|
    c1 = side * H0 - 2.0 * S * R0
    c2 = 0.5 * H1 - S * R1
    c3 = M / 6.0 + S * R2 / 3.0
    return c1, c2, c3


def reach_second(anc, side, need, thr, p):
    """The largest s <= need with the second-order bound above thr on [b, b + s] (side +1)
    or [b - s, b] (side -1): the growth levels from need's down while a level's h exceeds
    the reach found."""
    phi0 = anc[30]
    c0 = phi0 - thr
    if not (need > 0 and c0 > 0):
        return 0.0
    kmin, nt = p["kmin"], len(p["frame"]["ntab_s"])
    k = _level(need, kmin, nt)
    r = 0.0
    while k >= 0:
        h = min(math.ldexp(1.0, k + kmin), need)
        if h <= r:
            break
        c = _coeffs(anc, side, h, p)
        if c is not None and all(math.isfinite(v) for v in c):
            r = max(r, _cubic_reach(c0, c[0], c[1], c[2], h))
        k -= 1
    return r
