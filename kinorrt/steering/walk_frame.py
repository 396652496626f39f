"""The scaled frame of the certified tf search for models with unstable modes, in Python
(codegen/walk_frame.py for the method and what it proves; SCALED_FRAME; the C: codegen/walk_frame_c.py): the
probe from a model-only row and the right-side reach."""
from __future__ import annotations

import math

import numpy as np

from kinorrt.steering import walk_left, walk_second
from kinorrt.steering.reach import _norm, _reach_over, scan_levels

LEFT = True   # the left-side bound (walk_left; off: measurements)


def _reach_frame(anc, a0, p, k, h, r0=0.0):
    """The right-side reach in the scaled frame (models with unstable modes, codegen/walk.py)
    with the growth of e^{As tau} and of e^{-Au tau} at level k, over h <= 2^k (at most h):
    the larger of its two cubics (the residual's integral bounded with sigma Nu or with cu),
    or a value <= r0 when neither can exceed the reach r0 found already (reach._reach_over)."""
    fr = p["frame"]
    Ns, Nu = fr["ntab_s"][k], fr["ntab_u"][k]
    if not (math.isfinite(Ns) and math.isfinite(Nu)):
        return 0.0
    (gq, puf0, puf1, ly, npu, nf0, nf1, nw0, aw0, ys, d1a, d1b, d2a, d2b, kap, z0, x1, xs, x2,
     kauk) = anc[10:30]
    bz, a_u, cu = fr["beta_z"], fr["a_u"], fr["cu"]
    Nm = Ns * Nu
    D1 = Ns * (d1a + (1.0 + Nu) * d1b)
    D2 = Ns * d2a + Nm * d2b
    q = 2.0 * bz * Nm * x1 * (1.0 + Nm * xs)
    cf2 = Nu * Nu * (z0 + h * q) * (a_u * kap + kauk) + q * kap \
        + Nm * x2 * (ys + bz * h * D1) + 2.0 * Nm * x1 * bz * D1 + Nm * xs * bz * D2 + bz * D2
    b3 = (D2 * ys + bz * D1 * D1) / 3.0 + npu * cf2 / 3.0
    a1 = gq - 2.0 * puf0
    a2 = -puf1 - ly
    # |omega(s) - omega0| <= s Nu (|Au omega0| + sup |f|)
    r = _reach_over(r0, a0, a1 - 2.0 * npu * Nu * (aw0 + nf0), a2 - 2.0 * npu * Nu * nf1,
                    b3 + npu * Nu * cf2, h)
    # ... <= (1 + Nu) |omega0| + cu sup |f|
    c0 = a0 - 2.0 * npu * ((1.0 + Nu) * nw0 + cu * nf0)
    if c0 > 0:
        r = _reach_over(r, c0, a1 - 2.0 * npu * cu * nf1, a2 - npu * cu * cf2, b3, h)
    return r


def _frame_reach(anc, need, a0, p):
    """The scaled frame's right reach over the growth levels (reach.scan_levels)."""
    return scan_levels(need, p["kmin"], len(p["frame"]["ntab_s"]),
                       lambda k, h, r: _reach_frame(anc, a0, p, k, h, r))


def _frame_left(anc, need, thr, p):
    """The scaled frame's left reach (walk_left; codegen/walk_frame_left.py), 0 without its
    constants (artifacts before it)."""
    if LEFT and "left" in p["frame"]:
        return walk_left.reach_left(anc, need, thr, p, 30 + walk_second.NSO)
    return 0.0


class _FTable:
    """The scaled-frame rows of models with unstable modes (codegen/walk_frame.py): the
    table (``kr_<kind>_tprobe``) and the exact probe's row, and the anchor data of both the
    fixed-costate bound and the scaled frame's right-side bound (codegen/walk.py)."""

    def __init__(self, p: dict):
        fr = p["frame"]
        self.n, self.nr, self.ns, self.nu = p["n"], fr["nr"], fr["ns"], fr["nu"]
        self.VT, self.Vi = np.asarray(fr["VT"]), np.asarray(fr["Vinv"])
        self.As = np.asarray(fr["As"]).reshape(self.ns, self.ns)
        self.Au = np.asarray(fr["Au"]).reshape(self.nu, self.nu)
        self.Y = np.asarray(fr["Y"]).reshape(self.nu, self.nr)
        self.fr, self.pr, self.brb = fr, p.get("probe_rel", 0.0), p["brb_norm"]
        self.Bz = self.Vi @ np.asarray(p["BRB"]) @ self.Vi.T
        self.BRB = np.asarray(p["BRB"], float)
        self.U = np.asarray(fr["U"], float).reshape(self.nr, self.nu)
        self.V = self.VT.T
        self.nVT, self.a_s, self.a_u = fr["nVT"], fr["a_s"], fr["a_u"]
        self.A = np.asarray(p["A"], float)
        self.K = self.U @ self.Au @ self.Y
        self.IUY = np.eye(self.nr) - self.U @ self.Y
        self.nK = fr["nK"]
        # the drift in modal coordinates (the left-side bound's transients)
        cz = self.Vi @ np.asarray(p["c"], float).reshape(-1)
        margin = 1.0 + 1e-6
        self.cz_u = _norm(np.linalg.solve(self.Au, cz[self.ns:])) * margin
        self.cz_s = _norm(cz[:self.ns]) * margin
        tab = p.get("tab")
        self.rows = np.asarray(tab["table"], float) if tab is not None else None

    def unpack(self, row):
        n, nr, ns, nu = self.n, self.nr, self.ns, self.nu
        out, off = [], 0
        for r, c in ((nr, n), (nr, 1), (nr, nr), (nr, nr), (nu, ns), (nu, nr), (nu, nu),
                     (nu, nu), (nr, nr)):
            out.append(np.asarray(row[off:off + r * c], float).reshape(r, c))
            off += r * c
        out[1] = out[1].reshape(-1)
        return out

    def Q0(self, Pi):
        """(Pi V)_s: the stable columns of the row's Pi in modal coordinates."""
        return Pi @ self.V[:, :self.ns]

    def probe(self, row, t, x0, xt, v0, v0z, BRB):
        """(cost, dcost, p0, p1, gamma, the right-side bound's data (20 values) and the
        second-order bound's (walk_second.NSO), the absolute rounding of p0 and of p1); a
        row of NaN (tiny t) gives NaN data."""
        with np.errstate(all="ignore"):
            return self._probe(row, t, x0, xt, v0, v0z, BRB)

    def _probe(self, row, t, x0, xt, v0, v0z, BRB):
        Pi, phi, W, Dr, Xt, YG, Guu, Z0, Gr = self.unpack(row)
        ns, pr, fr = self.ns, self.pr, self.fr
        As, Au = self.As, self.Au
        a = Dr @ xt - Pi @ x0 - phi
        m = W @ a
        J = float(t + a @ m)
        P = Pi.T @ m
        Bp = BRB @ P
        g = 1.0 - float(P @ (2.0 * v0 + Bp))
        y = v0 + Bp
        w1 = -(Pi @ y)
        e = W @ w1
        p1 = Pi.T @ e
        gam = float(w1 @ e)
        Pz = self.VT @ P
        Ps, Pu = Pz[:ns], Pz[ns:]
        yz = self.Vi @ y
        ys, yu = yz[:ns], yz[ns:]
        kv = Au.T @ Pu
        f0 = Guu @ kv - yu - Xt @ ys
        ell = As.T @ Ps - Xt.T @ kv
        w0 = self.Y @ a - YG @ m
        fro = lambda M: float(np.sqrt((M * M).sum()))          # noqa: E731
        xs, gn = fro(Xt), fro(Guu)
        a_s, a_u, bz = fr["a_s"], fr["a_u"], fr["beta_z"]
        # rounding of the formulas below from m (the bound holds for the m used): frame_rel
        # relative to the magnitudes that enter each (codegen/walk.py)
        er = fr["frame_rel"]
        nP, ny0 = _norm(Pz), _norm(ys)
        kap = _norm(kv)
        nkap = kap * (1.0 + er)
        ef = er * (gn * kap + _norm(yu) + xs * ny0)
        ew = er * (_norm(self.Y @ a) + fro(YG) * _norm(m))
        X1 = Xt @ As - Au @ Xt
        Bl = self.Bz @ np.concatenate([ell, np.zeros(self.nu)])
        f1 = Z0 @ kv - X1 @ ys - Xt @ Bl[:ns] - Bl[ns:]
        ef1 = er * (fro(Z0) * kap + fro(X1) * ny0 + (1.0 + xs) * bz * _norm(ell))
        # J'(b) = the q-part of rho at 0, and the unstable residual's data (codegen/walk.py)
        gq = g - er * _norm(P) * (2.0 * _norm(v0) + self.brb * _norm(P))
        npu = _norm(Pu) * (1.0 + er)
        puf0 = float(Pu @ f0) + er * npu * _norm(f0) + npu * ef
        puf1 = float(Pu @ f1) + er * npu * _norm(f1) + npu * ef1
        ly = float(ell @ ys) + er * _norm(ell) * ny0
        nf0, nf1 = _norm(f0) + ef, _norm(f1) + ef1
        nw0, aw0 = _norm(w0) + ew, _norm(Au @ w0) + a_u * ew
        # sup |q_s'| <= N_s (|l| + (1 + N_u) d1b) (q_s' = e^{As^T r} (l + As^T Xs (e^{-Au^T r} - I)
        # c_u - Xs (e^{-Au^T r} - I) kappa); d1b = 0 for the fixed final state
        d1a = _norm(ell) * (1.0 + er)
        d1b = fro(Xt @ As) * _norm(Pu) + xs * kap
        d2a = _norm(As.T @ (As.T @ (Ps - Xt.T @ Pu))) + er * a_s * a_s * (1.0 + xs) * nP
        d2b = fro(Xt @ As @ As) * _norm(Pu) + 2.0 * fro(Xt @ As) * kap \
            + xs * _norm(Au.T @ kv)
        z0 = fro(Z0) + er * (2.0 * a_u * gn + bz * (1.0 + xs) ** 2)
        x1 = fro(X1)
        x2 = fro(Xt @ As @ As - 2.0 * Au @ Xt @ As + Au @ Au @ Xt)
        kauk = _norm(Au.T @ kv) * (1.0 + er)
        ext = (gq, puf0, puf1, ly, npu, nf0, nf1, nw0, aw0, ny0 * (1.0 + er), d1a, d1b, d2a,
               d2b, nkap, z0, x1, xs, x2, kauk)
        ext += walk_second.anchor_data(self, t, a, m, Pi, W, Xt, YG, Guu, Z0, Gr, P, yz, v0,
                                       ell, kv, Pz, er)
        if "left" in fr:
            ext += walk_left.anchor_data(self, m, Pi, xt, x0, v0, er)
        e0 = er * (fro(Pi) * _norm(m) + _norm(P))
        e1 = er * (fro(Pi) * _norm(e) + _norm(p1))
        return (J if J == J else math.inf), g, P, p1, gam, ext, e0, e1
