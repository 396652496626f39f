"""The scaled frame's tiny-tf ramp bound of the certified tf search (models with unstable
modes; codegen/walk_frame_ramp.py has the method and what it proves): the anchor's data from
its row costate and the reach on either side. The same steps as the generated C
(codegen/walk_frame_c.py: kr_<kind>_ramp_data, kr_<kind>_ramp_reach)."""
from __future__ import annotations

import math

import numpy as np

EPS = 2.0 ** -52


def lam_rows(ft, row, x0, xt):
    """lam_r = Dr^T W a of a row (the anchor's row costate; codegen/walk_frame.py)."""
    Pi, phi, W, Dr = ft.unpack(row)[:4]
    with np.errstate(all="ignore"):
        a = Dr @ xt - Pi @ x0 - phi
        return Dr.T @ (W @ a)


class Ramp:
    """The ramp bound of one candidate (x0, target) with the walk parameters p."""

    def __init__(self, p: dict, x0, xt, v0):
        rp = p["frame"]["ramp"]
        self.K, self.t_max, self.a, self.a1 = rp["K"], rp["t_max"], rp["a"], rp["a1"]
        self.rows, self.halve, self.bisect = rp["rows"], rp["halve"], rp["bisect"]
        self.span, self.tail, self.gate = rp["span"], rp["tail"], rp["gate"]
        self.A = np.asarray(p["A"], float)
        self.BRB = np.asarray(p["BRB"], float)
        self.aB = np.abs(self.BRB)
        self.beta = p["brb_norm"]
        self.n = p["n"]
        self.x0, self.xt, self.v0 = x0, xt, v0
        c = np.asarray(p["c"], float)
        n = self.n
        self.g = (4 * n + 8 * self.K + 16) * EPS
        self.nv0 = math.sqrt(float(v0 @ v0)) * (1.0 + 4.0 * EPS)
        self.dv = 4.0 * (n + 1) * EPS * (self.a1 * math.sqrt(float(x0 @ x0))
                                         + math.sqrt(float(c @ c)))
        self.rho_r = 4.0 * (n + 2) * EPS

    def terms(self, T):
        """The Taylor terms for spans up to T: the smallest K <= K_max with
        (a T)^K / K! e^{a T} <= tail (K_max past it)."""
        aT = self.a * T
        e, term = math.exp(aT), 1.0
        for K in range(1, self.K):
            term *= aT / K
            if term * e <= self.tail:
                return K
        return self.K

    def data(self, lam_r, b):
        """The anchor's data at b: (Q's coefficients raised by their rounding, M1's,
        |lam|, |L(b)| - eL(b), K, T), None when not finite; spans up to T = min(t_max,
        span b) with the K terms they need."""
        T = min(self.t_max, self.span * b)
        K = self.terms(T)
        n, A, BRB, aB, v0 = self.n, self.A, self.BRB, self.aB, self.v0
        lam = np.zeros(n)
        lam[self.rows] = lam_r
        w = [lam]
        for k in range(1, K):
            w.append((A.T @ w[-1]) / k)
        bw = [BRB @ x for x in w]
        aw = [np.abs(x) for x in w]
        abw = [aB @ x for x in aw]
        g = self.g
        cq = [0.0] * (2 * K - 1)
        for k in range(K):
            cq[2 * k] += float(w[k] @ bw[k]) + g * float(aw[k] @ abw[k])
            for m in range(k + 1, K):
                cq[k + m] += 2.0 * (float(w[k] @ bw[m]) + g * float(aw[k] @ abw[m]))
        cq = [cq[j] / (j + 1) for j in range(2 * K - 1)]
        av0 = np.abs(v0)
        mu = [float(w[k] @ v0) for k in range(K)]
        mua = [float(aw[k] @ av0) for k in range(K)]
        cm = [abs(mu[k]) + g * mua[k] for k in range(K)]
        nl = math.sqrt(float(lam @ lam)) * (1.0 + 4.0 * EPS)
        L = float(np.asarray(lam_r) @ self.xt) - float(lam @ self.x0)
        eL = float(np.abs(lam_r) @ np.abs(self.xt)) + float(np.abs(lam) @ np.abs(self.x0))
        bp = b
        for k in range(K):
            L -= bp / (k + 1) * mu[k]
            eL += bp / (k + 1) * (abs(mu[k]) + mua[k])
            bp *= b
        X = abs(L) - g * eL - b * (self.nv0 * self.rho(nl, b, K) + nl * math.exp(self.a * b)
                                   * self.dv)
        out = (cq, cm, nl, X, K, T)
        if not all(math.isfinite(v) for v in cq + cm + [nl, X]):
            return None
        return out

    def rho(self, nl, t, K):
        """rho(t): the K-term Taylor tail and the floats' recursion error of e^{A^T r} lam."""
        at, a1t = self.a * t, self.a1 * t
        tail = math.exp(K * math.log(at) - math.lgamma(K + 1) + at) if at > 0 else 0.0
        return nl * (tail + self.rho_r * (1.0 + a1t) * math.exp(a1t))

    def bound(self, d, tj, tm):
        """The lower bound of J on [tj, tm] (the anchor's b inside it)."""
        cq, cm, nl, X, K, _ = d
        Q = 0.0
        for c in reversed(cq):
            Q = Q * tm + c
        Q *= tm
        rh = self.rho(nl, tm, K)
        q = (math.sqrt(max(Q, 0.0)) + math.sqrt(self.beta * tm) * rh) ** 2
        M1 = 0.0
        for c in reversed(cm):
            M1 = M1 * tm + c
        M1 += self.nv0 * rh + nl * math.exp(self.a * tm) * self.dv
        z = X - (tm - tj) * M1
        if not (z > 0 and q > 0):
            return tj
        return tj + (z * z / q) * (1.0 - 16.0 * EPS)

    def reach(self, d, b, side, need, thr):
        """The largest span s <= need proven above thr: [b - s, b] (side -1) or [b, b + s]
        (side +1; spans past the data's T are not tried), by the steps of the module
        docstring."""
        if side > 0:
            need = min(need, d[5] - b)
        if not need > 0:
            return 0.0
        f = (lambda s: self.bound(d, b - s, b)) if side < 0 else \
            (lambda s: self.bound(d, b, b + s))                  # noqa: E731
        if f(need) > thr:
            return need
        bad, good, s = need, 0.0, need
        for _ in range(self.halve):
            s *= 0.25
            if f(s) > thr:
                good = s
                break
            bad = s
        if good == 0.0:
            return 0.0
        for _ in range(self.bisect):
            mid = 0.5 * (good + bad)
            if f(mid) > thr:
                good = mid
            else:
                bad = mid
        return good
