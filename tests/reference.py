"""Independent numeric steering for tests: scipy expm / quadrature Gramians and brute-force
minimisation over tf. Shares no code with codegen/ or the generated functions.

Sound for any A and any scaling of B R^-1 B^T and c (both enter Van Loan's block matrix
normalised; the Gramian and drift are linear in them): without eigenvalues of positive real
part, Van Loan on a short step (|A| h <= 1/4) plus doubling G(2h) = G(h) + Phi(h) G(h) Phi(h)^T (only PSD terms). With unstable modes, the
spectral projector of the matrix sign function (Newton iteration, not a Schur form) splits
the state into z = [z_s; z_u]; the unstable part is carried in reversed time,
Gs = D G_z D^T with D = diag(I, e^{-Au t}), by the doubling
Gs(2h) = F Gs F^T + D Gs D^T (F = diag(e^{As h}, I)), so nothing grows exponentially and
the cost is t + e^T Gs^-1 e with e = D z1 - F z0 - gs (for mu t <= 1 the plain blocks, which
keep the Gramian's t^k grading). The search grid adds a uniform grid
(1/32 of the shortest period) to the log grid for oscillating models."""
from __future__ import annotations

import numpy as np
from scipy import integrate, linalg, optimize


def _van_loan(A, Q, c, h):
    """expm(h [[A, Q/qs, c/cs], [0, -A^T, 0], [0, 0, 0]]) for the steps h, and (qs, cs): the
    Gramian and the drift are linear in Q and c, so both enter normalised (an expm of a block
    matrix whose off-diagonal block is 1e44 times its diagonal is not accurate: scipy's
    returned a wrong e^{Ah} there) and the caller multiplies the blocks back."""
    n = A.shape[0]
    qs = float(np.abs(Q).max()) or 1.0
    cs = float(np.abs(c).max()) or 1.0
    M = np.zeros((2 * n + 1, 2 * n + 1))
    M[:n, :n], M[:n, n:2 * n], M[n:2 * n, n:2 * n] = A, Q / qs, -A.T
    M[:n, 2 * n] = c / cs
    return linalg.expm(h[:, None, None] * M[None]), qs, cs


class NumericModel:
    def __init__(self, A, B, c, R, sampled, free, S=None):
        self.A, self.B, self.c = (np.asarray(v, float) for v in (A, B, c))
        self.R = np.asarray(R, float)
        self.n = self.A.shape[0]
        self.BRB = self.B @ np.linalg.solve(self.R, self.B.T)
        self.sampled, self.free = np.asarray(sampled), np.asarray(free)
        self.S = None if S is None else np.asarray(S, float)

    @classmethod
    def of(cls, model):
        return cls(model.A, model.B, model.c, model.R, model.sampled, model.free, model.S)

    def blocks(self, t):
        """Phi, drift and Gramian at times t (array): one Van Loan expm at h = t / 2^k with
        |A| h <= 1/4, then k doublings G(2h) = G(h) + Phi(h) G(h) Phi(h)^T (stable also with damping)."""
        return self._doubling(self.A, self.BRB, self.c, t)

    @staticmethod
    def _doubling(A, BRB, c, t):
        n = A.shape[0]
        t = np.atleast_1d(np.asarray(t, float))
        scale = max(1.0, float(np.abs(A).max()))
        k = np.maximum(0, np.ceil(np.log2(np.maximum(t, 1e-300) * scale / 0.25))).astype(int)
        h = t / 2.0 ** k
        E, qs, cs = _van_loan(A, BRB, c, h)
        phi = E[:, :n, :n]
        gram = E[:, :n, n:2 * n] @ np.swapaxes(phi, 1, 2) * qs
        drift = E[:, :n, 2 * n] * cs
        for j in range(int(k.max()) if len(k) else 0):
            sel = k > j
            P, G, d = phi[sel], gram[sel], drift[sel]
            gram[sel] = G + P @ G @ np.swapaxes(P, 1, 2)
            drift[sel] = np.einsum("tij,tj->ti", P, d) + d
            phi[sel] = P @ P
        return phi, drift, gram

    def _sign_split(self):
        """(V, ns) from the spectral projector of sign(A - sigma I), or None without
        unstable modes (sigma: half the smallest positive real part of an eigenvalue)."""
        if hasattr(self, "_split"):
            return self._split
        ev = np.linalg.eigvals(self.A)
        pos = ev.real[ev.real > 1e-9 * max(1.0, np.abs(self.A).max())]
        if pos.size == 0:
            self._split = None
            return None
        n = self.n
        S = self.A - 0.5 * pos.min() * np.eye(n)
        for _ in range(100):
            Si = np.linalg.inv(S)
            mu = np.abs(np.linalg.det(Si)) ** (1.0 / n) if _ < 20 else 1.0
            Sn = 0.5 * (mu * S + Si / mu)
            if np.abs(Sn - S).max() <= 1e-14 * np.abs(Sn).max():
                S = Sn
                break
            S = Sn
        Pu = 0.5 * (np.eye(n) + S)
        nu = pos.size
        Us = np.linalg.svd(np.eye(n) - Pu)[0][:, :n - nu]
        Uu = np.linalg.svd(Pu)[0][:, :nu]
        V = np.hstack([Us, Uu])
        self._split = (V, n - nu)
        return self._split

    def scaled_blocks(self, t):
        """(Fx, Dx, gx, Gx) at times t with cost t + e^T Gx^-1 e, e = Dx x1 - Fx x0 - gx."""
        t = np.atleast_1d(np.asarray(t, float))
        split = self._sign_split()
        n = self.n
        if split is None:
            phi, drift, gram = self.blocks(t)
            return phi, np.broadcast_to(np.eye(n), phi.shape), drift, gram
        V, ns = split
        Vi = np.linalg.inv(V)
        Az = Vi @ self.A @ V
        Az[:ns, ns:] = 0
        Az[ns:, :ns] = 0
        Qz, cz = Vi @ self.BRB @ Vi.T, Vi @ self.c
        k = np.maximum(0, np.ceil(np.log2(np.maximum(t, 1e-300) * max(1.0, np.abs(Az).max())
                                          / 0.25))).astype(int)
        h = t / 2.0 ** k
        E, qs, cs = _van_loan(Az, Qz, cz, h)
        ez = E[:, :n, :n]
        Gz = E[:, :n, n:2 * n] @ np.swapaxes(ez, 1, 2) * qs
        gz = E[:, :n, 2 * n] * cs
        D = np.broadcast_to(np.eye(n), ez.shape).copy()
        F = np.broadcast_to(np.eye(n), ez.shape).copy()
        D[:, ns:, ns:] = linalg.expm(-h[:, None, None] * Az[None, ns:, ns:])
        F[:, :ns, :ns] = ez[:, :ns, :ns]
        Gs = D @ Gz @ np.swapaxes(D, 1, 2)
        gs = np.einsum("tij,tj->ti", D, gz)
        for j in range(int(k.max()) if len(k) else 0):
            sel = k > j
            Fj, Dj, G, g = F[sel], D[sel], Gs[sel], gs[sel]
            Gs[sel] = Fj @ G @ np.swapaxes(Fj, 1, 2) + Dj @ G @ np.swapaxes(Dj, 1, 2)
            gs[sel] = np.einsum("tij,tj->ti", Fj, g) + np.einsum("tij,tj->ti", Dj, g)
            F[sel], D[sel] = Fj @ Fj, Dj @ Dj
        Fx, Dx = V @ F @ Vi, V @ D @ Vi
        gx, Gx = np.einsum("ij,tj->ti", V, gs), V @ Gs @ V.T
        # short times (mu t <= 1: nothing has grown): the plain x-coordinate blocks. The
        # modal ones lose the Gramian's t^k grading there (z = V^-1 x mixes t and t^3
        # entries: relative error eps / t^2, 2e-6 at t = 1e-5 against 60-digit arithmetic)
        mu = float(np.linalg.eigvals(self.A).real.max())
        short = t * mu <= 1.0
        if short.any():
            phi, drift, gram = self.blocks(t[short])
            Fx[short], Dx[short], gx[short], Gx[short] = phi, np.eye(n), drift, gram
        return Fx, Dx, gx, Gx

    def search_grid(self, t_hi, log=3000, per_period=32, cap=40000):
        """Log grid over [1e-5, 1e5] plus, for oscillating A, a uniform grid of step
        period / per_period up to t_hi (at most cap points)."""
        grid = np.geomspace(1e-5, 1e5, log)
        w = np.abs(np.linalg.eigvals(self.A).imag).max()
        if w > 0:
            step = 2 * np.pi / w / per_period
            m = int(min(cap, np.ceil(t_hi / step)))
            grid = np.union1d(grid, np.linspace(t_hi / m, t_hi, m))
        return grid

    def gram_quad(self, t):
        f = lambda s: (linalg.expm(self.A * (t - s)) @ self.BRB @ linalg.expm(self.A.T * (t - s)))
        return integrate.quad_vec(f, 0.0, t, epsabs=1e-13, epsrel=1e-12)[0]

    def costs(self, kind, x0, target, t):
        """Costs (K, len(t)) of K pairs at every t; PFF minimises exactly over x2."""
        Fx, Dx, gx, W, ok = self._grid(t)
        out = np.full((x0.shape[0], len(t)), np.inf)
        tt = t[ok]
        free = np.einsum("tij,kj->kti", Fx, x0) + gx[None]
        if kind == "fixed":
            e = np.einsum("tij,kj->kti", Dx, target) - free
            out[:, ok] = tt[None] + np.einsum("kti,tij,ktj->kt", e, W, e, optimize=True)
            return np.where(out >= t[None], out, np.inf)    # below t: rounding (c >= t)
        cols = np.flatnonzero(ok)
        for j in range(len(tt)):
            out[:, cols[j]] = self._pff_costs_vec(kind, free[:, j], Dx[j], target, tt[j], W[j])
        return np.where(out >= t[None], out, np.inf)        # below t: rounding (c >= t)

    def costs_at(self, kind, x0, target, t):
        """Costs (K,) of K pairs, pair k at its own time t[k] (blocks for all times at once,
        the same formulas as `costs`)."""
        t = np.asarray(t, float)
        Fx, Dx, gx, W, ok = self._grid(t)
        out = np.full(t.shape[0], np.inf)
        idx = np.flatnonzero(ok)
        free = np.einsum("kij,kj->ki", Fx, x0[idx]) + gx
        if kind == "fixed":
            e = np.einsum("kij,kj->ki", Dx, target[idx]) - free
            out[idx] = t[idx] + np.einsum("ki,kij,kj->k", e, W, e)
        else:
            for j, k in enumerate(idx):
                out[k] = self._pff_costs_vec(kind, free[j:j + 1], Dx[j], target[k:k + 1],
                                             t[k], W[j])[0]
        return np.where(out >= t, out, np.inf)              # below t: rounding (c >= t)

    def _grid(self, t):
        """Blocks and inverse Gramians at times t, cached for the last grid used."""
        key = (t.shape, float(t[0]), float(t[-1]), float(t.sum()))
        if getattr(self, "_key", None) != key:
            Fx, Dx, gx, gram = self.scaled_blocks(t)
            s = 1 / np.sqrt(np.einsum("tii->ti", gram))
            scaled = gram * s[:, :, None] * s[:, None, :]
            ok = np.linalg.cond(scaled) < 1e12          # numerically singular at tiny t: skip
            W = np.linalg.inv(scaled[ok]) * s[ok][:, :, None] * s[ok][:, None, :]
            self._cache = (Fx[ok], Dx[ok], gx[ok], W, ok)
            self._key = key
        return self._cache

    def _pff_costs_vec(self, kind, free, Dx, target, t, W):
        """min over x2 of t + e^T W e + 1/2 x2^T S x2, e = Dx [xc; x2] - free, W = Gx^-1."""
        i1, i2 = self.sampled, self.free
        S = self.S if (kind == "pffs" and self.S is not None) else np.zeros((len(i2), len(i2)))
        a = (Dx[:, i1] @ target.T).T - free            # (K, n)
        M = Dx[:, i2]
        H = 2 * M.T @ W @ M + S
        try:
            x2 = np.linalg.solve(H, -2 * (M.T @ W @ a.T)).T
        except np.linalg.LinAlgError:
            # the reversed-time factor of an unstable mode has underflowed (e^{-mu t} at
            # mu t ~ 370: M loses rank); the cost there is >= t, so such t is only skipped,
            # and `unresolved_t` lets a caller assert its best cost lies below it
            self.unresolved_t = min(getattr(self, "unresolved_t", np.inf), float(t))
            return np.full(len(a), np.inf)
        e = a + (M @ x2.T).T
        return t + np.einsum("ki,ij,kj->k", e, W, e) + 0.5 * np.einsum("ki,ij,kj->k", x2, S, x2)

    def pff_free_state(self, kind, x0, target, t):
        """x2(tf) by a numeric minimisation over x2 (scipy.optimize), for cross-checks.
        In the scaled form: e = Dx x - (Fx x0 + gx) = a + M x2, cost e^T Gx^-1 e."""
        Fx, Dx, gx, Gx = (b[0] for b in self.scaled_blocks([t]))
        W = np.linalg.inv(Gx)
        S = self.S if (kind == "pffs" and self.S is not None) else np.zeros((len(self.free),) * 2)
        i1, i2 = self.sampled, self.free
        a = Dx[:, i1] @ target - (Fx @ x0 + gx)
        M = Dx[:, i2]

        def J(x2):
            e = a + M @ x2
            return e @ W @ e + 0.5 * x2 @ S @ x2

        def grad(x2):
            return 2 * M.T @ (W @ (a + M @ x2)) + S @ x2
        hess = 2 * M.T @ W @ M + S
        start = np.linalg.lstsq(M, -a, rcond=None)[0]
        res = optimize.minimize(J, start, jac=grad, hess=lambda x2: hess,
                                method="trust-exact", options={"gtol": 1e-10})
        return res.x, t + res.fun

    def brute_force(self, kind, x0, target, grid=None, refine=3):
        """Global min over tf per pair: dense log grid, then Brent around the best minima."""
        grid = self.search_grid(1e3) if grid is None else grid
        C = self.costs(kind, x0, target, grid)
        best_t, best_c = np.empty(len(x0)), np.empty(len(x0))
        for k in range(len(x0)):
            c = C[k]
            loc = local_minima(c)
            loc = loc[np.argsort(c[loc])][:refine] if len(loc) else [int(np.argmin(c))]
            best_t[k], best_c[k] = grid[np.argmin(c)], c.min()
            for j in loc:
                lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
                f = lambda t: self.costs(kind, x0[k:k + 1], target[k:k + 1], np.array([t]))[0, 0]
                r = optimize.minimize_scalar(f, bounds=(lo, hi), method="bounded",
                                             options={"xatol": 1e-12 * hi})
                if r.fun < best_c[k]:
                    best_t[k], best_c[k] = r.x, r.fun
        return best_t, best_c


def local_minima(c):
    """Indices of the interior grid points of ``c`` no higher than both neighbours."""
    return np.flatnonzero((c[1:-1] <= c[:-2]) & (c[1:-1] <= c[2:])) + 1


def mp_cost(model, kind, x0, target, t, digits=None):
    """The cost at one t in high-precision arithmetic (mpmath, shares nothing with the
    float paths above): Van Loan's block exponential expm(t [[A, BRB, c], [0, -A^T, 0],
    [0, 0, 0]]) with B R^-1 B^T formed from B and R in the working precision, then
    t + e^T G^-1 e (PFF: the exact minimum over x2). Sound at any t: the working precision
    covers the Gramian's t^-2n grading at small t and e^{2 |A| t} cancellation at large t
    (digits = 40 + 2 n log10(1/t) + 2 max|Re eig(A)| t / ln 10 unless given)."""
    return float(mp_solve(model, kind, x0, target, t, digits)[0])


def mp_digits(model, t):
    """The working precision of `mp_cost` at t: 40 digits, plus the Gramian's t^-2n grading
    at small t, plus the cancellation of Van Loan's blocks e^{At} and e^{-A^T t} (like
    e^{2 max|Re eig(A)| t}) at large t."""
    A = np.asarray(model.A, float)
    rate = float(np.abs(np.linalg.eigvals(A).real).max())
    return (40 + int(2 * A.shape[0] * max(0.0, -np.log10(t)))
            + int(2 * rate * t / np.log(10)))


def mp_solve(model, kind, x0, target, t, digits=None, dcost=False):
    """(cost, lam, xf[, dc/dt]) at one t (floats; see `mp_cost`): the costate
    lam = -2 G^-1 e at tf and the final state; dc/dt by a central difference of relative
    step 1e-15 in the working precision (its error ~1e-30 relative)."""
    import mpmath as mp
    if digits is None:
        digits = mp_digits(model, t)
    with mp.workdps(digits + (30 if dcost else 0)):
        tm = mp.mpf(float(t))
        c, lam, xf = _mp_at(model, kind, x0, target, tm)
        out = [float(c), np.array([float(v) for v in lam]), np.array([float(v) for v in xf])]
        if dcost:
            h = tm * mp.mpf("1e-15")
            cp = _mp_at(model, kind, x0, target, tm + h)[0]
            cm = _mp_at(model, kind, x0, target, tm - h)[0]
            out.append(float((cp - cm) / (2 * h)))
        return tuple(out)


def mp_blocks(model, t):
    """(Phi, G, g) at t in mpmath, in the caller's working precision: Van Loan's block
    exponential expm(t [[A, BRB, c], [0, -A^T, 0], [0, 0, 0]]), BRB = B R^-1 B^T formed in
    that precision; G symmetrized. The one mpmath exponential of the references (`_mp_at`,
    `mp_edge`, reference_long._mp_K)."""
    import mpmath as mp
    A, B, R, c = (np.asarray(v, float) for v in (model.A, model.B, model.R, model.c))
    n = A.shape[0]
    c = c.reshape(-1)
    Am, Bm = mp.matrix(A.tolist()), mp.matrix(B.tolist())
    BRB = Bm * mp.inverse(mp.matrix(R.tolist())) * Bm.T
    M = mp.zeros(2 * n + 1, 2 * n + 1)
    for i in range(n):
        M[i, 2 * n] = mp.mpf(float(c[i]))
        for j in range(n):
            M[i, j], M[i, n + j], M[n + i, n + j] = Am[i, j], BRB[i, j], -Am[j, i]
    E = mp.expm(M * mp.mpf(t))
    phi = E[:n, :n]
    G = E[:n, n:2 * n] * phi.T
    return phi, (G + G.T) / 2, E[:n, 2 * n]


def _mp_at(model, kind, x0, target, tm):
    import mpmath as mp
    n = np.asarray(model.A).shape[0]
    phi, G, drift = mp_blocks(model, tm)
    x0m = mp.matrix([float(v) for v in np.asarray(x0, float)])
    free = phi * x0m + drift
    W = mp.inverse(G)
    tg = [float(v) for v in np.asarray(target, float)]
    if kind == "fixed":
        e = mp.matrix(tg) - free
        return tm + (e.T * W * e)[0], -2 * (W * e), mp.matrix(tg)
    sampled, freeidx = [int(i) for i in model.sampled], [int(i) for i in model.free]
    S = np.zeros((len(freeidx),) * 2) if (kind != "pffs" or model.S is None) \
        else np.asarray(model.S, float)
    Sm = mp.matrix(S.tolist())
    a = -free
    for k, i in enumerate(sampled):
        a[i] += tg[k]
    Mm = mp.zeros(n, len(freeidx))
    for k, i in enumerate(freeidx):
        Mm[i, k] = 1
    H = Mm.T * W * Mm + Sm / 2
    x2 = -(mp.inverse(H) * (Mm.T * W * a))
    e = a + Mm * x2
    xf = mp.zeros(n, 1)
    for k, i in enumerate(sampled):
        xf[i] = tg[k]
    for k, i in enumerate(freeidx):
        xf[i] = x2[k]
    return tm + (e.T * W * e)[0] + (x2.T * Sm * x2)[0] / 2, -2 * (W * e), xf


def mp_edge(model, x0, x1, tf, s, digits=None):
    """The optimal edge's state at time s (float array) in high precision (see `mp_cost`):
    x(s) = Phi(s) x0 + g(s) + G(s) Phi(tf - s)^T G(tf)^-1 (x1 - Phi(tf) x0 - g(tf))."""
    import mpmath as mp
    A = np.asarray(model.A, float)
    n = A.shape[0]
    if digits is None:
        rate = float(np.abs(np.linalg.eigvals(A).real).max())
        digits = 40 + int(2 * n * max(0.0, -np.log10(tf))) + int(2 * rate * tf / np.log(10))
    with mp.workdps(digits):
        tfm, sm = mp.mpf(float(tf)), mp.mpf(float(s))
        P_t, G_t, g_t = mp_blocks(model, tfm)
        P_s, G_s, g_s = mp_blocks(model, sm)
        P_q, _, _ = mp_blocks(model, tfm - sm)
        a = mp.matrix([float(v) for v in np.asarray(x0, float)])
        b = mp.matrix([float(v) for v in np.asarray(x1, float)])
        k = mp.lu_solve(G_t, b - P_t * a - g_t)
        x = P_s * a + g_s + G_s * (P_q.T * k)
        return np.array([float(v) for v in x])
