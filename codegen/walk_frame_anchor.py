"""The anchor of the scaled frame's search as a CasADi function (emitted in C beside
``<kind>_probe``): from a model-only row (`kinorrt.codegen.walk_frame`), x0, the target and t,
the NA values of an anchor of `kinorrt.steering.walk` (the fixed-costate bound's data, the
right-side bound's 20 values, the second-order bound's NSO, the left-side bound's NL, the
rounding e0 of p0), step for step the formulas of the Python twin
(`kinorrt.steering.walk_frame._FTable.probe`, `walk_second.anchor_data`,
`walk_left.anchor_data`, `walk.walk`'s from_data), built from the search parameters only
(so the generator and the C text derive the same function). A row of NaN gives NaN values."""
from __future__ import annotations

import casadi as ca
import numpy as np

from kinorrt.codegen.walk_frame import row_width

NSO = 39                  # the second-order data (kinorrt.steering.walk_second.NSO)
NL = 11                   # the left-side data (kinorrt.steering.walk_left.NL)
NA = 10 + 20 + NSO + NL + 1   # values of an anchor: base, right-side, second-order, left, e0


def _nrm(v) -> ca.SX:
    return ca.sqrt(ca.sumsqr(v)) if v.numel() else ca.SX(0)


def _dot(u, v) -> ca.SX:
    return ca.dot(u, v) if u.numel() else ca.SX(0)


def _mm(*ms):
    """Product of SX/DM matrices (empty dimensions allowed)."""
    out = ms[0]
    for m in ms[1:]:
        out = ca.mtimes(out, m)
    return out


def _unpack(row, n, nr, ns, nu):
    out, off = [], 0
    for r, c in ((nr, n), (nr, 1), (nr, nr), (nr, nr), (nu, ns), (nu, nr), (nu, nu),
                 (nu, nu), (nr, nr)):
        blk = row[off:off + r * c]
        out.append(ca.reshape(blk, c, r).T if r * c else ca.SX(r, c))
        off += r * c
    return out


def _consts(p):
    fr = p["frame"]
    n, nr, ns, nu = p["n"], fr["nr"], fr["ns"], fr["nu"]
    VT = np.asarray(fr["VT"], float)
    Vi = np.asarray(fr["Vinv"], float)
    As = np.asarray(fr["As"], float).reshape(ns, ns)
    Au = np.asarray(fr["Au"], float).reshape(nu, nu)
    Y = np.asarray(fr["Y"], float).reshape(nu, nr)
    U = np.asarray(fr["U"], float).reshape(nr, nu)
    BRB = np.asarray(p["BRB"], float)
    return {"n": n, "nr": nr, "ns": ns, "nu": nu, "VT": VT, "Vi": Vi, "V": VT.T, "As": As,
            "Au": Au, "Y": Y, "U": U, "BRB": BRB, "A": np.asarray(p["A"], float),
            "c": np.asarray(p["c"], float), "Bz": Vi @ BRB @ Vi.T, "K": U @ Au @ Y,
            "IUY": np.eye(nr) - U @ Y}


def _cost(C, row, x0, xt, t):
    """(J, g, the unpacked row, a, m, P, v0, Bp) of the row's probe."""
    n, nr, ns, nu = C["n"], C["nr"], C["ns"], C["nu"]
    blocks = _unpack(row, n, nr, ns, nu)
    Pi, phi, W, Dr = blocks[:4]
    v0 = _mm(ca.DM(C["A"]), x0) + ca.DM(C["c"])
    a = _mm(Dr, xt) - _mm(Pi, x0) - phi
    m = _mm(W, a)
    J = t + _dot(a, m)
    P = _mm(Pi.T, m)
    Bp = _mm(ca.DM(C["BRB"]), P)
    g = 1.0 - _dot(P, 2.0 * v0 + Bp)
    return J, g, blocks, a, m, P, v0, Bp


def cost_function(p, kind: str) -> ca.Function:
    """(row, x0, target, t) -> (J, J'): the prescan's probe."""
    C = _consts(p)
    row, x0, xt, t = _symbols(p, C)
    J, g = _cost(C, row, x0, xt, t)[:2]
    return ca.Function(f"{kind}_fcost", [row, x0, xt, t], [J, g],
                       ["row", "x0", "target", "t"], ["cost", "dcost"], {"cse": True})


def _symbols(p, C):
    fr = {"n": C["n"], "nr": C["nr"], "ns": C["ns"], "nu": C["nu"]}
    return (ca.SX.sym("row", row_width(fr)), ca.SX.sym("x0", C["n"]), ca.SX.sym("xt", C["nr"]),
            ca.SX.sym("t"))


def anchor_function(p, kind: str) -> ca.Function:
    """(row, x0, target, t) -> the NA values of the anchor at t (see the module docstring)."""
    C = _consts(p)
    fr = p["frame"]
    row, x0, xt, t = _symbols(p, C)
    out = _anchor(C, fr, p, row, x0, xt, t)
    return ca.Function(f"{kind}_fanchor", [row, x0, xt, t], [ca.vertcat(*out)],
                       ["row", "x0", "target", "t"], ["anchor"], {"cse": True})


def _anchor(C, fr, p, row, x0, xt, t):
    n, nr, ns, nu = C["n"], C["nr"], C["ns"], C["nu"]
    J, g, blocks, a, m, P, v0, Bp = _cost(C, row, x0, xt, t)
    Pi, phi, W, Dr, Xt, YG, Guu, Z0, Gr = blocks
    D = ca.DM
    VT, Vi, V, As, Au, Y = D(C["VT"]), D(C["Vi"]), D(C["V"]), D(C["As"]), D(C["Au"]), D(C["Y"])
    BRB, Bz, A = D(C["BRB"]), D(C["Bz"]), D(C["A"])
    # _FTable.probe
    y = v0 + Bp
    w1 = -_mm(Pi, y)
    e = _mm(W, w1)
    p1 = _mm(Pi.T, e)
    gam = _dot(w1, e)
    Pz = _mm(VT, P)
    Ps, Pu = Pz[:ns], Pz[ns:]
    yz = _mm(Vi, y)
    ys, yu = yz[:ns], yz[ns:]
    kv = _mm(Au.T, Pu)
    f0 = _mm(Guu, kv) - yu - _mm(Xt, ys)
    ell = _mm(As.T, Ps) - _mm(Xt.T, kv)
    w0 = _mm(Y, a) - _mm(YG, m)
    xs, gn = _nrm(Xt), _nrm(Guu)
    a_s, a_u, bz = fr["a_s"], fr["a_u"], fr["beta_z"]
    er = fr["frame_rel"]
    nP, ny0 = _nrm(Pz), _nrm(ys)
    kap = _nrm(kv)
    nkap = kap * (1.0 + er)
    ef = er * (gn * kap + _nrm(yu) + xs * ny0)
    ew = er * (_nrm(_mm(Y, a)) + _nrm(YG) * _nrm(m))
    X1 = _mm(Xt, As) - _mm(Au, Xt)
    Bl = _mm(Bz, ca.vertcat(ell, ca.SX.zeros(nu, 1)))
    f1 = _mm(Z0, kv) - _mm(X1, ys) - _mm(Xt, Bl[:ns]) - Bl[ns:]
    ef1 = er * (_nrm(Z0) * kap + _nrm(X1) * ny0 + (1.0 + xs) * bz * _nrm(ell))
    brb = p["brb_norm"]
    gq = g - er * _nrm(P) * (2.0 * _nrm(v0) + brb * _nrm(P))
    npu = _nrm(Pu) * (1.0 + er)
    puf0 = _dot(Pu, f0) + er * npu * _nrm(f0) + npu * ef
    puf1 = _dot(Pu, f1) + er * npu * _nrm(f1) + npu * ef1
    ly = _dot(ell, ys) + er * _nrm(ell) * ny0
    nf0, nf1 = _nrm(f0) + ef, _nrm(f1) + ef1
    nw0, aw0 = _nrm(w0) + ew, _nrm(_mm(Au, w0)) + a_u * ew
    d1a = _nrm(ell) * (1.0 + er)
    d1b = _nrm(_mm(Xt, As)) * _nrm(Pu) + xs * kap
    d2a = _nrm(_mm(As.T, _mm(As.T, Ps - _mm(Xt.T, Pu)))) + er * a_s * a_s * (1.0 + xs) * nP
    d2b = _nrm(_mm(Xt, As, As)) * _nrm(Pu) + 2.0 * _nrm(_mm(Xt, As)) * kap \
        + xs * _nrm(_mm(Au.T, kv))
    z0 = _nrm(Z0) + er * (2.0 * a_u * gn + bz * (1.0 + xs) ** 2)
    x1 = _nrm(X1)
    x2 = _nrm(_mm(Xt, As, As) - 2.0 * _mm(Au, Xt, As) + _mm(Au, Au, Xt))
    kauk = _nrm(_mm(Au.T, kv)) * (1.0 + er)
    ext = [gq, puf0, puf1, ly, npu, nf0, nf1, nw0, aw0, ny0 * (1.0 + er), d1a, d1b, d2a, d2b,
           nkap, z0, x1, xs, x2, kauk]
    ext += _second(C, fr, p, t, a, m, Pi, W, Xt, YG, Guu, Z0, Gr, P, yz, v0, ell, kv, Pz, er)
    ext += _left(C, fr, m, Pi, xt, x0, v0, er)
    npi = _nrm(Pi)
    e0 = er * (npi * _nrm(m) + _nrm(P))
    e1 = er * (npi * _nrm(e) + _nrm(p1))
    # walk.walk's from_data (the frame's absolute rounding e0, e1)
    na = p["a_norm"]
    Ap = _mm(A.T, P)
    A2p = _mm(A.T, Ap)
    n0, m0 = _nrm(P), _nrm(p1)
    nv0 = _nrm(v0)
    r1 = -2.0 * _dot(Ap, v0 + _mm(BRB, P)) - 2.0 * na * e0 * (nv0 + brb * (n0 + e0))
    base = [t, J, g, r1, n0 + e0, _nrm(Ap) + na * e0, _nrm(A2p) + na * na * e0, gam, m0 + e1,
            _nrm(_mm(A.T, p1)) + na * e1]
    return base + ext + [e0]


def _second(C, fr, p, t, a, m, Pi, W, Xt, YG, Guu, Z0, Gr, P, yz, v0, ell, kv, Pz, er):
    """walk_second.anchor_data (NSO values)."""
    n, nr, ns, nu = C["n"], C["nr"], C["ns"], C["nu"]
    D = ca.DM
    As, Au, Y, K, Bz, BRB = D(C["As"]), D(C["Au"]), D(C["Y"]), D(C["K"]), D(C["Bz"]), D(C["BRB"])
    A, VT, IUY = D(C["A"]), D(C["VT"]), D(C["IUY"])
    nK = fr["nK"]
    gam = 4.0 * (nr + n + 2) * 2.0 ** -53
    r0 = a - _mm(Gr, m)
    am = ca.fabs(m)
    err_r0 = gam * (ca.fabs(a) + _mm(ca.fabs(Gr), am))
    phi0 = (t + _dot(m, a + r0)) - gam * (ca.fabs(t) + _dot(am, ca.fabs(a) + ca.fabs(r0))) \
        - _dot(am, err_r0)
    y0 = v0 + _mm(BRB, P)
    v = -_mm(Pi, y0) + _mm(YG.T, kv)
    e = _mm(W, v)
    p1 = _mm(Pi.T, e)
    fr0 = v - _mm(Gr, e)
    r1 = fr0 - _mm(K, r0)
    er0 = _nrm(err_r0)
    ngr, npi = _nrm(Gr), _nrm(Pi)
    er1 = gam * (_nrm(v) + ngr * _nrm(e) + npi * _nrm(y0)) + nK * er0
    PiA = _mm(Pi, A)
    dPi = PiA - _mm(K, Pi)
    q1x = _mm(dPi.T, m) + p1
    dG = -_mm(K, Gr) - _mm(Gr, K.T) + _mm(Pi, BRB, Pi.T)
    km = _mm(K.T, m)
    g0, g1 = e - km, _mm(K.T, e)
    fr1 = -(_mm(dPi, y0) + _mm(Pi, _mm(BRB, q1x))) - _mm(dG, g0) + _mm(Gr, g1)
    r2 = fr1 - _mm(K, r1)
    nb = float(np.sqrt((C["BRB"] * C["BRB"]).sum()))
    er2 = gam * (2.0 * nK * npi * _nrm(y0) + _nrm(PiA) * _nrm(y0) + npi * nb * _nrm(q1x)
                 + (2.0 * nK * ngr + npi * npi * nb) * _nrm(g0) + ngr * _nrm(g1)) + nK * er1
    P1z = _mm(VT, p1)
    Ps0, Ps1, cu, ce = Pz[:ns], P1z[:ns], Pz[ns:], P1z[ns:]
    brb = p["brb_norm"]
    e0 = er * (npi * _nrm(m) + _nrm(P))
    e1 = er * (npi * _nrm(e) + _nrm(p1))
    H0 = 1.0 - _dot(P, 2.0 * v0 + _mm(BRB, P))
    H0 = H0 - e0 * (2.0 * _nrm(v0) + 2.0 * brb * (_nrm(P) + e0))
    q1z = ca.vertcat(ell + Ps1, ce)
    H1 = -2.0 * _dot(q1z, yz)
    nq1, ny = _nrm(q1z), _nrm(yz)
    evt = fr["nVT"]
    H1 = H1 - 2.0 * (er * nq1 * ny + evt * (e1 + (fr["a_s"] + fr["a_u"] * _nrm(Xt)) * e0) * ny
                     + nq1 * fr["beta_z"] * evt * e0)
    ng0, ng1 = _nrm(g0), _nrm(g1)
    k1 = _dot(g0, r0)
    k2 = _dot(g0, r1) - _dot(g1, r0)
    k3 = 0.5 * _dot(g0, r2) - _dot(g1, r1)
    k4 = _dot(g1, r2)
    ek = (ng0 * er0, ng0 * er1 + ng1 * er0, 0.5 * ng0 * er2 + ng1 * er1, ng1 * er2)
    om2 = _mm(Y, r2)
    PQ0 = _mm(IUY, Pi, D(C["V"][:, :ns]))
    T = ca.horzcat(Xt, ca.DM.eye(nu))
    Cx = _mm(IUY, YG.T)
    C1 = -_mm(Cx, Au.T) + _mm(PQ0, _mm(D(C["Bz"][:ns, :]), T.T))
    ge1 = -_mm(Au, _mm(YG, e)) - _mm(Guu, _mm(Au.T, ce)) + _mm(T, _mm(Bz, P1z))
    X1 = _mm(Xt, As) - _mm(Au, Xt)
    X2 = _mm(X1, As) - _mm(Au, X1)
    wp = _mm(IUY.T, e)
    return [phi0, H0, H1, k1, k2, k3, k4, ek[0], ek[1], ek[2], ek[3],
            _nrm(om2) + _nrm(Y) * er2, _nrm(wp), _nrm(ce), _nrm(_mm(Au.T, ce)),
            _nrm(kv), _nrm(Ps1), _nrm(_mm(As.T, Ps0)), _nrm(_mm(As.T, Ps1)),
            _nrm(_mm(As.T, _mm(As.T, Ps0))), _nrm(_mm(As.T, _mm(As.T, Ps1))), ny,
            _nrm(Xt), _nrm(_mm(Xt, As)), _nrm(_mm(Xt, As, As)), _nrm(_mm(Au, Xt)),
            _nrm(_mm(Au, Au, Xt)), _nrm(_mm(Au, Xt, As)), _nrm(X1), _nrm(X2), _nrm(Z0),
            _nrm(PQ0), _nrm(_mm(PQ0, As)), _nrm(_mm(PQ0, As, As)), _nrm(C1), _nrm(ge1),
            _nrm(cu), ng0, ng1]


def _left(C, fr, m, Pi, xt, x0, v0, er):
    """walk_left.anchor_data (NL values)."""
    fl = fr["left"]
    ns, nu, nr = C["ns"], C["nu"], C["nr"]
    n0 = fl["n0"]
    D = ca.DM
    fro = lambda M: float(np.sqrt((np.asarray(M, float) ** 2).sum()))   # noqa: E731
    ST = np.asarray(fl["ST"], float).reshape(ns, ns)
    Si = np.asarray(fl["Si"], float).reshape(ns, ns)
    A0 = np.asarray(fl["A0"], float).reshape(n0, n0)
    Q0 = np.asarray(fl["Q0"], float).reshape(nu, n0)
    Ws = np.asarray(fl["Ws"], float).reshape(ns, nr)
    U, Y, IUY, V, Vi = C["U"], C["Y"], C["IUY"], C["V"], C["Vi"]
    cz = Vi @ C["c"].reshape(-1)
    margin = 1.0 + 1e-6
    cz_u = float(np.linalg.norm(np.linalg.solve(C["Au"], cz[ns:]))) * margin
    cz_s = float(np.linalg.norm(cz[:ns])) * margin
    nm = _nrm(m)
    cu_v = _mm(D(U.T), m)
    ecu = er * (fro(U) * nm + _nrm(cu_v))
    wz = _mm(D(ST @ Ws), m) if ns else ca.SX(0, 1)
    ew = er * (fro(Ws) * nm * fl["nST"] + _nrm(wz))
    PQ0 = _mm(D(IUY), Pi, D(V[:, :ns]))
    dz = _mm(D(ST), _mm(PQ0.T, m)) if ns else ca.SX(0, 1)
    ed = er * (_nrm(PQ0) * nm * fl["nST"] + _nrm(dz))
    vz = _mm(D(Vi), v0)
    vzeta = _mm(D(Si), vz[:ns]) if ns else ca.SX(0, 1)
    z0s = _mm(D(Vi), x0)[:ns]
    d0, v0_, vl_ = dz[:n0], vzeta[:n0], vzeta[n0:]
    w0, wl = wz[:n0], wz[n0:]
    ad = _mm(D(A0.T), d0) if n0 else ca.SX(0, 1)
    aad = _mm(D(A0.T), ad) if n0 else ca.SX(0, 1)
    qc = _mm(D(Q0.T), cu_v) if n0 else ca.SX(0, 1)
    a_0, nQ0 = fl["a_0"], fl["nQ0"]
    nv0, nad, naad, nqc = _nrm(v0_), _nrm(ad), _nrm(aad), _nrm(qc)
    t1, t2 = _dot(d0, v0_), _dot(qc, ad)
    lin = 1.0 - 2.0 * t1 - 2.0 * t2 + 2.0 * ed * nv0 + 2.0 * (nqc + nQ0 * ecu) * a_0 * ed \
        + 2.0 * nQ0 * ecu * nad + er * (1.0 + 2.0 * ca.fabs(t1) + 2.0 * ca.fabs(t2)
                                         + 2.0 * _nrm(d0) * nv0 + 2.0 * nqc * nad)
    tq = _dot(ad, v0_)
    quad = tq + a_0 * ed * nv0 + er * (ca.fabs(tq) + nad * nv0)
    ea2 = a_0 * a_0 * ed
    nqa2 = (nqc + nQ0 * ecu) * (naad + ea2)
    nva2 = nv0 * (naad + ea2)
    nw0, nwl = _nrm(w0) + ew, _nrm(wl) + ew
    cuN = _nrm(cu_v) + ecu
    cu, MU, ML = fr["cu"], fl["MU"], fl["ML"]
    kl = 2.0 * fl["cl"] * _nrm(vl_) * nwl
    aeu = 4.0 * cuN * (_nrm(_mm(D(Y), xt)) + cz_u + nQ0 * nw0)
    axe = 4.0 * cuN * _nrm(z0s)
    acx0 = 4.0 * cuN * cu * (cz_s + fl["b_sl"] * ML * nwl)
    acxw = 4.0 * cuN * cu * fl["b_s0"] * nw0
    ael = 4.0 * cuN * cu * fl["b_ul"] * nwl
    ag = 2.0 * cuN * cuN * MU * cu * fr["beta_z"]
    return [lin, quad, nqa2, nva2, kl, aeu, axe, acx0, acxw, ael, ag]
