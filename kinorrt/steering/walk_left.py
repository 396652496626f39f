"""The scaled frame's left-side bound of the certified tf search (models with unstable modes;
codegen/walk_frame_left.py has the method and what it proves): the anchor's values from its
row and the reach left of it. The C: codegen/walk_frame_c.py (SCALED_FRAME)."""
from __future__ import annotations

import math

import numpy as np

from kinorrt.steering.reach import _level, _norm, _reach_over, scan_levels

NL = 11   # values of an anchor's left-side data (after the second-order data)


def _fro(M) -> float:
    return float(np.sqrt((M * M).sum())) if M.size else 0.0


def anchor_data(ft, m, Pi, xt, x0, v0, er):
    """The left-side data of an anchor (NL floats, rounding allowances included): the cubic's
    coefficients and the transients' coefficients (codegen/walk_frame_left.py)."""
    fl = ft.fr["left"]
    n0 = fl["n0"]
    ns = ft.ns
    ST, Si = np.asarray(fl["ST"], float), np.asarray(fl["Si"], float)
    A0, Q0, Ws = (np.asarray(fl[k], float) for k in ("A0", "Q0", "Ws"))
    A0 = A0.reshape(n0, n0)
    Q0 = Q0.reshape(ft.nu, n0)
    Ws = Ws.reshape(ns, ft.nr)
    nm = _norm(m)
    cu_v = ft.U.T @ m
    ecu = er * (_fro(ft.U) * nm + _norm(cu_v))
    wz = ST @ (Ws @ m) if ns else np.zeros(0)
    ew = er * (_fro(Ws) * nm * fl["nST"] + _norm(wz))
    PQ0 = ft.IUY @ Pi @ ft.V[:, :ns]
    dz = ST @ (PQ0.T @ m) if ns else np.zeros(0)
    ed = er * (_fro(PQ0) * nm * fl["nST"] + _norm(dz))
    vz = ft.Vi @ v0
    vzeta = Si @ vz[:ns] if ns else np.zeros(0)
    z0s = (ft.Vi @ x0)[:ns]
    d0, v0_, vl_ = dz[:n0], vzeta[:n0], vzeta[n0:]
    w0, wl = wz[:n0], wz[n0:]
    ad = A0.T @ d0
    aad = A0.T @ ad
    qc = Q0.T @ cu_v
    a_0, nQ0 = fl["a_0"], fl["nQ0"]
    nv0, nad, naad, nqc = _norm(v0_), _norm(ad), _norm(aad), _norm(qc)
    t1, t2 = float(d0 @ v0_), float(qc @ ad)
    lin = 1.0 - 2.0 * t1 - 2.0 * t2 + 2.0 * ed * nv0 + 2.0 * (nqc + nQ0 * ecu) * a_0 * ed \
        + 2.0 * nQ0 * ecu * nad + er * (1.0 + 2.0 * abs(t1) + 2.0 * abs(t2) + 2.0 * _norm(d0) * nv0
                                         + 2.0 * nqc * nad)
    tq = float(ad @ v0_)
    quad = tq + a_0 * ed * nv0 + er * (abs(tq) + nad * nv0)
    ea2 = a_0 * a_0 * ed
    nqa2 = (nqc + nQ0 * ecu) * (naad + ea2)
    nva2 = nv0 * (naad + ea2)
    nw0, nwl = _norm(w0) + ew, _norm(wl) + ew
    cuN = _norm(cu_v) + ecu
    cu, MU, ML = ft.fr["cu"], fl["MU"], fl["ML"]
    kl = 2.0 * fl["cl"] * _norm(vl_) * nwl
    aeu = 4.0 * cuN * (_norm(ft.Y @ xt) + ft.cz_u + nQ0 * nw0)
    axe = 4.0 * cuN * _norm(z0s)
    acx0 = 4.0 * cuN * cu * (ft.cz_s + fl["b_sl"] * ML * nwl)
    acxw = 4.0 * cuN * cu * fl["b_s0"] * nw0
    ael = 4.0 * cuN * cu * fl["b_ul"] * nwl
    ag = 2.0 * cuN * cuN * MU * cu * ft.fr["beta_z"]
    return (lin, quad, nqa2, nva2, kl, aeu, axe, acx0, acxw, ael, ag)


def _env(tab, t, v0, kmin):
    """A decreasing envelope at t: its value at the largest level t_k <= t (v0 below t_0)."""
    if not t >= math.ldexp(1.0, kmin):
        return v0
    e = math.frexp(t)[1]              # t >= 2^(e - 1)
    return tab[min(e - 1 - kmin, len(tab) - 1)]


def transients(vals, b, h, p):
    """C0(b - h): the bound of the transients on [b - h, b] (codegen/walk_frame_left.py)."""
    fl = p["frame"]["left"]
    kmin = p["kmin"]
    kl, aeu, axe, acx0, acxw, ael, ag = (float(v) for v in vals[4:11])
    MU, ML, XT0 = fl["MU"], fl["ML"], fl["XT0"]
    t = max(b - h, 0.0)
    EU, EL, XE = _env(fl["eu"], t, MU, kmin), _env(fl["el"], t, ML, kmin), \
        _env(fl["xe"], t, XT0, kmin)
    EU2, EL2, XE2 = _env(fl["eu"], 0.5 * t, MU, kmin), _env(fl["el"], 0.5 * t, ML, kmin), \
        _env(fl["xe"], 0.5 * t, XT0, kmin)
    N0f = fl["ntab_0f"][_level(b, kmin, len(fl["ntab_0f"]))]
    cx = EU2 * XT0 + XE2
    return kl * EL + aeu * EU + axe * XE + (acx0 + acxw * N0f) * cx \
        + ael * (EU2 * ML + EL2) + ag * (EU2 * (2.0 * XT0 + XT0 * XT0) + 2.0 * XE2 + XE2 * XE2)


def reach_left(anc, need, thr, p, off):
    """The largest s <= need with the left-side bound above thr on [b - s, b], over the
    growth levels (reach.scan_levels; a lower level has a smaller N0b and a later t = b - h,
    so smaller transients; the transients are the same at every h <= hb, where b - h stays in
    b's envelope bin: a bound not above thr there is not above it at the lower levels)."""
    b, phi0 = float(anc[0]), float(anc[30])
    vals = anc[off:off + NL]
    c0 = phi0 - thr
    if not (need > 0 and c0 > 0):
        return 0.0
    lin, quad, nqa2, nva2 = (float(v) for v in vals[:4])
    fl = p["frame"]["left"]
    hb = b - math.ldexp(1.0, math.frexp(b)[1] - 1)

    def at(k, h, r):
        a0 = c0 - transients(vals, b, h, p)
        if not a0 > 0:
            return -1.0 if h <= hb else 0.0
        N0b = fl["ntab_0b"][k]
        if math.isfinite(N0b):
            a2 = -(quad + N0b * nqa2)
            a3 = N0b * nva2 / 3.0
            if math.isfinite(a2) and math.isfinite(a3) and math.isfinite(lin):
                return _reach_over(r, a0, -lin, a2, a3, h)
        return 0.0
    return scan_levels(need, p["kmin"], len(fl["ntab_0b"]), at)
