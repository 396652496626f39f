"""The scaled frame's long-tf tail bound in Python (codegen/walk_frame_tail.py for the method
and what it proves; the C: codegen/walk_frame_c.py): J(t) >= t + LB_k on each part
[t_k, t_k+1] from the pair alone, and the cut beyond which no t can beat a threshold. The
operations are the C's, in its order (the twin's decisions are the C's)."""
from __future__ import annotations

import math


class Tail:
    """The tail bound of one pair (x0, the target's constraint rows xt)."""

    def __init__(self, p: dict, x0, xt):
        fr = p["frame"]
        tl = fr["tail"]
        n, ns, nu, nr = p["n"], fr["ns"], fr["nu"], fr["nr"]
        Vi, Y, Li = fr["Vinv"], fr["Y"], tl["Li"]
        kc, ncs, kd = tl["kc"], tl["ncs"], tl["kd"]     # the drift's terms
        x0 = [float(v) for v in x0]
        xt = [float(v) for v in xt]
        w0, w1, zs = [], [], []
        for i in range(nu):
            s = 0.0
            for j in range(n):
                s += Vi[ns + i][j] * x0[j]
            w0.append(s + kc[i])
            s = 0.0
            for j in range(nr):
                s += Y[i][j] * xt[j]
            w1.append(s + kc[i])
        nz = 0.0
        for i in range(ns):
            s = 0.0
            for j in range(n):
                s += Vi[i][j] * x0[j]
            nz += s * s
        nz = math.sqrt(nz)
        q0 = q1 = 0.0
        for i in range(nu):
            s0 = s1 = 0.0
            for j in range(nu):
                s0 += Li[i][j] * w0[j]
                s1 += Li[i][j] * w1[j]
            q0 += s0 * s0
            q1 += s1 * s1
        nx0 = math.sqrt(sum(v * v for v in x0))
        nxt = math.sqrt(sum(v * v for v in xt))
        nkc = math.sqrt(sum(v * v for v in kc))
        rel = tl["rel"]
        e0 = rel * tl["nLi"] * (tl["nVu"] * nx0 + nkc)
        e1 = rel * tl["nLi"] * (fr["nY"] * nxt + nkc)
        nw0 = math.sqrt(q0) * (1.0 - rel) - e0
        nw1 = math.sqrt(q1) * (1.0 + rel) + e1
        nz = nz * (1.0 + rel) + rel * tl["nVs"] * nx0
        ts, th, tn, isg = tl["t"], tl["theta"], tl["taun"], tl["isg"]
        self.t = ts
        self.lb = []
        nd = tl["nd"]
        if nd:                  # the fixed final state's decaying modes
            Dx = tl["Dx"]
            r0 = r1 = nkd = 0.0
            for i in range(nd):
                s0 = s1 = 0.0
                for j in range(n):
                    s0 += Dx[i][j] * x0[j]
                    s1 += Dx[i][j] * xt[j]
                s0 += kd[i]
                s1 += kd[i]
                r0 += s0 * s0
                r1 += s1 * s1
                nkd += kd[i] * kd[i]
            nkd = math.sqrt(nkd)
            r0 = math.sqrt(r0) * (1.0 + rel) + rel * (tl["nDx"] * nx0 + nkd)
            r1 = math.sqrt(r1) * (1.0 - rel) - rel * (tl["nDx"] * nxt + nkd)
            thd, ie = tl["thd"], tl["ieps"]
        for k in range(len(th)):
            s = nw0 - th[k] * nw1 - tn[k] * (nz + ts[k + 1] * ncs)
            if s < 0:
                s = 0.0
            v = s * s * isg[k]
            if nd:
                d = r1 - thd[k] * r0
                if d > 0:
                    w = (s * s + d * d) * ie[k]
                    if w > v:
                        v = w
            self.lb.append(v)
        self.thr, self.cut_at = math.nan, math.inf

    def cut(self, thr: float) -> float:
        """The smallest t such that every t' >= t has J(t') >= thr by the parts' bounds (inf
        when the last part does not reach thr); cached per thr."""
        if thr == self.thr:
            return self.cut_at
        ts, lb = self.t, self.lb
        T = math.inf
        if not ts[-1] >= thr:          # beyond the last part only J >= t
            self.thr, self.cut_at = thr, T
            return T
        T = ts[-1]
        k = len(lb) - 1
        while k >= 0:
            if ts[k] + lb[k] >= thr:
                T = ts[k]
            else:
                c = thr - lb[k]
                if c < ts[k]:
                    c = ts[k]
                if c < T:
                    T = c
                break
            k -= 1
        self.thr, self.cut_at = thr, T
        return T
