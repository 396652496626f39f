"""The proof of a K(t) table cell: delta with -delta W <= K~ - P <= delta W on the cell.

In a cell's scaled coordinates z~ = D Z z (D = diag(scale), powers of two; Z the integer
zmap) and its time tau (t = sqrt(ab) e^{h tau}, h = ln(b/a) / 2), the value function's form
K~ = D^-1 Z^-T K Z^-1 D^-1 obeys the Riccati equation

    K~_tau = g(tau) F(K~),  F(X) = X Az + Az^T X - X Mz X,  g = h sqrt(ab) e^{h tau} > 0,

with Az = D Z Az_raw Z^-1 D^-1, Mz = Bz R^-1 Bz^T, Bz = D Z [B; 0; 0] (tests/reference_long.py
derives the equation). Comparison theorem (forward in tau, Mz >= 0): if L(-1) <= K~(-1) and
L_tau <= g F(L) then L <= K~; if U(-1) >= K~(-1) and U_tau >= g F(U) then U >= K~ (D = K~ - L
obeys D_tau = g (D Bt + Bt^T D) + S, S >= 0, so D stays PSD). With L, U = P -+ delta W,
Acl = Az - Mz P and R = P_tau - g F(P):

    lower:  delta' W >= +R + g delta (W Acl + Acl^T W) + g delta^2 W Mz W,
    upper:  delta' W >= -R + g delta (W Acl + Acl^T W) - g delta^2 W Mz W,

both implied (conjugating by W^-1/2) by the scalar majorant delta' = rho + mu delta + m delta^2
with (W = L L^T) rho >= ||L^-1 R L^-T||, mu >= lambda_max(g (L^T Acl L^-T + T)), m >=
g ||L^T Mz L||, and delta(-1) >= ||L^-1 (P(-1) - K~(a)) L^-T||. Each cell starts from the
exact K~(a) (no chaining: errors do not propagate between cells).

Arithmetic that decides the bound:
  * R's Chebyshev coefficients EXACTLY, in integers: P's float coefficients, Az, Bz (dyadic)
    and R^-1 (a fraction) are exact rationals; g is a Chebyshev series e^{h tau} =
    I0(h) + 2 sum I_k(h) T_k (mpmath at 50 digits, rounded to 2^-EG) plus a proven tail
    |eta| <= eta_bar (the rounding, 1e-40 of g for mpmath's own error, and the series tail
    sum_{k>q} 2 (h/2)^k / k! e^{h^2/4}); rho = sum_k ||R^_k||_F + eta_bar sum_k ||F^_k||_F,
    each Frobenius norm (an upper bound of the spectral norm) from its exact square, rounded up.
  * mu per sub-interval of tau: lambda_max of S = L^T Acl L^-T + T at the centre proven by an
    exact LDL^T of lam I - S (all pivots > 0, in fractions), plus the sub-interval's half
    width times sum_k k^2 ||S_k||_F (|T_k'| <= k^2); g bounded by h t at its ends.
  * the scalar majorant stepped per sub-interval in mpmath with a relative margin 1e-20 per step
    (its few exp and products are correctly rounded to 30 digits).
  * delta(-1) from K~(a) computed in mpmath (`ktable.fixed_form_mp` at `ktable.start_digits`
    digits: DIGITS + 2 sr, sr = ceil(log10(max s^2 / min s^2)) the decades of K's dynamic range
    on the cell); the doubling and the graded Gramian's inversion lose fewer than LOST + sr of
    them (LOST = 10; tested at large t, where the doubling cancels, and at small t, where G's
    condition is ~10^sr: tests/codegen/test_ktable_gen.py), so the allowance is
    10^-(digits - LOST - sr) max|K~(a) s_i s_j| per entry before scaling, i.e. at most
    10^-(DIGITS - LOST) of the coarsest entry's scale after it.
Metric: W = L L^T, L a dyadic lower-triangular factor of a Lyapunov metric of g Acl at the
cell's centre (`_metric`), so mu is small although Acl is far from normal; the file's
diagonal weight is the row sums of |W| (W <= diag(row sums), diagonal dominance).
The rows `ktable.structural_zero` proves zero are left out (weight 0).
"""
from __future__ import annotations

import math
from fractions import Fraction

import mpmath as mp
import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from kinorrt.codegen import ktable_coords

SHIFT = 0.25         # the metric's Lyapunov shift (tau units)
NSUB = 16            # sub-intervals of tau for mu and m
EG = 200             # g's Chebyshev coefficients rounded to 2^-EG
QG = 14              # g's Chebyshev degree
LOST = 10            # digits the mpmath doubling may lose to cancellation (tested)
STEP_MARGIN = 1e-20  # relative margin per majorant step


def _frac(M):
    M = np.asarray(M, float)
    out = np.empty(M.shape, dtype=object)
    for idx in np.ndindex(M.shape):
        out[idx] = Fraction(float(M[idx]))
    return out


def _dyadic_ints(M):
    """(ints, e) with M = ints / 2^e exactly (M float)."""
    M = np.asarray(M, float)
    e = 0
    for v in M.ravel():
        if v != 0.0:
            m, ex = math.frexp(float(v))
            e = max(e, 53 - ex)
    out = np.empty(M.shape, dtype=object)
    for idx in np.ndindex(M.shape):
        out[idx] = int(Fraction(float(M[idx])) * (1 << e))
    return out, e


def _cheb_mul(X, Y, matmul):
    """2 * (X Y) as Chebyshev series: X (p+1, ...), Y (q+1, ...), product by `matmul`."""
    p, q = len(X) - 1, len(Y) - 1
    out = [None] * (p + q + 1)
    for i in range(p + 1):
        for j in range(q + 1):
            v = matmul(X[i], Y[j])
            for k in (i + j, abs(i - j)):
                out[k] = v if out[k] is None else out[k] + v
    return out


def _cheb_der2(C):
    """2 * derivative of a Chebyshev series (integers stay integers)."""
    d = len(C) - 1
    D = [C[0] * 0 for _ in range(max(d, 1))]
    # c'_{k-1} = c'_{k+1} + 2 k c_k; c'_0 halved: work with 2 c'
    for k in range(d, 0, -1):
        D[k - 1] = (D[k + 1] if k + 1 < d else C[0] * 0) + 4 * k * C[k]
    # 2 c'_0 = (2 c'_2 + 4 c_1) / 2: halve the 0th entry exactly (it is even)
    D[0] = _halve(D[0])
    return D


def _halve(M):
    out = np.empty(M.shape, dtype=object)
    for idx in np.ndindex(M.shape):
        v = M[idx]
        assert v % 2 == 0
        out[idx] = v // 2
    return out


def _sqrt_up(x: Fraction) -> float:
    """A float >= sqrt(x) (x a nonnegative fraction)."""
    if x == 0:
        return 0.0
    s = math.sqrt(float(x)) * (1 + 1e-12)
    while Fraction(s) * Fraction(s) < x:
        s *= 1 + 1e-12
    return s


def _up(x: float) -> float:
    return float(np.nextafter(np.nextafter(x, np.inf), np.inf)) if x > 0 else \
        float(np.nextafter(x, np.inf))


def _lmax_up(S):
    """A float >= lambda_max(S) (S a symmetric fraction matrix): a shifted float estimate,
    proven by an exact LDL^T of lam I - S with positive pivots."""
    Sf = np.array([[float(v) for v in row] for row in S])
    lam = float(np.linalg.eigvalsh(Sf).max())
    bump = 1e-12 * max(1.0, float(np.abs(Sf).sum()))
    for _ in range(60):
        cand = lam + bump
        if _pd(S, Fraction(cand)):
            return cand
        bump *= 4
    return float(np.abs(Sf).sum(1).max())        # Gershgorin fallback: always an upper bound


def _pd(S, lam):
    n = S.shape[0]
    A = [[(lam if i == j else 0) - S[i, j] for j in range(n)] for i in range(n)]
    for k in range(n):
        p = A[k][k]
        if p <= 0:
            return False
        for i in range(k + 1, n):
            if A[i][k] != 0:
                fac = A[i][k] / p
                for j in range(k + 1, n):
                    A[i][j] -= fac * A[k][j]
    return True


def _g_series(a, b):
    """g's coefficients as ints / 2^EG, and eta_bar (module docstring); h, sqrt(ab)."""
    with mp.workdps(50):
        h = (mp.log(mp.mpf(b)) - mp.log(mp.mpf(a))) / 2
        G0 = h * mp.sqrt(mp.mpf(a) * mp.mpf(b))
        gam, err = [], mp.mpf(0)
        for k in range(QG + 1):
            v = G0 * mp.besseli(k, h) * (1 if k == 0 else 2)
            iv = int(mp.nint(v * mp.mpf(2) ** EG))
            gam.append(iv)
            err += abs(v - mp.mpf(iv) / mp.mpf(2) ** EG)
        tail = G0 * 2 * (h / 2) ** (QG + 1) / mp.factorial(QG + 1) * mp.exp(h * h / 4) \
            / (1 - h / 2)
        eta = err + tail + mp.mpf("1e-40") * G0 * mp.exp(h)
        return gam, Fraction(float(eta * (1 + mp.mpf("1e-10")))), float(h), float(G0)


def _scaled_model(f, Z, s):
    """Az, Bz (fractions, exact) and R^-1 in the cell's scaled table coordinates."""
    n = f.n
    N = Z.shape[0]
    Az = np.zeros((N, N))
    Az[:n, :n], Az[:n, -1] = f.A, f.c
    Bz = np.zeros((N, f.B.shape[1]))
    Bz[:n] = f.B
    Zf, Zif = _frac(Z), ktable_coords.inverse(Z)
    Dm = _diag(_frac(s))
    Dmi = _diag(_frac(1.0 / s))
    Azt = Dm @ Zf @ _frac(Az) @ Zif @ Dmi
    Bzt = Dm @ Zf @ _frac(Bz)
    return Azt, Bzt, ktable_coords.inverse(f.R)


def _diag(v):
    N = len(v)
    out = np.empty((N, N), dtype=object)
    for i in range(N):
        for j in range(N):
            out[i, j] = v[i] if i == j else Fraction(0)
    return out


def _metric(Azt, Mzt, P0, g_mid):
    """L (lower triangular, dyadic, power-of-two diagonal) with W = L L^T a Lyapunov metric
    of g Acl at the cell's centre, shifted by SHIFT: (gAcl - SHIFT I)^T X + X (gAcl - SHIFT I)
    = -Q, Q = diag(max(SHIFT, row and column sums of |gAcl - SHIFT I|)) (fast rows get a
    weight of their own size, so W is well conditioned), so the log norm of g Acl in W is at
    most 2 SHIFT there."""
    A = g_mid * (_flt(Azt) - _flt(Mzt) @ P0)
    N = A.shape[0]
    As = A - SHIFT * np.eye(N)
    q = np.maximum(np.abs(As).sum(1), np.abs(As).sum(0))
    X = solve_continuous_lyapunov(As.T, -np.diag(np.maximum(q, SHIFT)))
    X = (X + X.T) / 2
    X /= np.abs(np.diag(X)).max()
    C = np.linalg.cholesky(X + 1e-14 * np.eye(N))
    out = np.empty((N, N), dtype=object)
    for i in range(N):
        for j in range(N):
            out[i, j] = Fraction(0) if j > i else Fraction(float(np.float32(C[i, j])))
    return out


def _flt(M):
    return np.array([[float(v) for v in row] for row in M])


def _tri_inv(L):
    """Exact inverse of a lower-triangular fraction matrix."""
    N = L.shape[0]
    X = np.empty((N, N), dtype=object)
    X[:] = Fraction(0)
    for i in range(N):
        X[i, i] = 1 / L[i, i]
        for j in range(i):
            X[i, j] = -sum(L[i, k] * X[k, j] for k in range(j, i)) / L[i, i]
    return X


def _fro_up(M, den=1):
    """An upper bound (float) of ||M / den||_F, M an int or fraction matrix."""
    return _sqrt_up(sum(Fraction(v) ** 2 for v in M.ravel()) / Fraction(den) ** 2)


def certify(f, Z, a, b, s, P, Ka, digits, zero=None, info=None):
    """(delta, weight) of one cell (module docstring); delta = inf if it cannot be proven.
    `zero`: structural zero rows (`ktable.structural_zero`: K and P vanish there exactly;
    the proof runs on the other rows, whose Riccati equation is closed; weight 0 there)."""
    Nfull = P.shape[1]
    zero = np.zeros(Nfull, bool) if zero is None else np.asarray(zero, bool)
    keep = np.flatnonzero(~zero)
    assert not np.any(P[:, zero, :]) and not np.any(P[:, :, zero])
    kmax = max(abs(float(v)) for v in Ka.ravel())
    assert all(abs(float(v)) <= 1e-20 * kmax for v in Ka[zero].ravel()), "zero rows of K"
    Azt, Bzt, Ri = _scaled_model(f, Z, s)
    Azt, Bzt = Azt[np.ix_(keep, keep)], Bzt[keep]
    assert all(v == 0 for v in _scaled_model(f, Z, s)[0][np.ix_(keep, np.flatnonzero(zero))
                                                        ].ravel())
    dl, w = _certify(f, a, b, s[keep], P[:, keep][:, :, keep], Ka[np.ix_(keep, keep)],
                     digits, Azt, Bzt, Ri, info)
    weight = np.zeros(Nfull)
    weight[keep] = w
    return dl, weight


def _certify(f, a, b, s, P, Ka, digits, Azt, Bzt, Ri, info=None):
    d = P.shape[0] - 1
    N = P.shape[1]
    Mzt = Bzt @ Ri @ Bzt.T
    gam, eta, h, G0 = _g_series(a, b)
    L = _metric(Azt, Mzt, _cheb_at(P, 0.0), G0)
    Li = _tri_inv(L)
    lden = math.lcm(*[v.denominator for v in Li.ravel()])
    Lii = np.array([[int(v * lden) for v in row] for row in Li], dtype=object)  # L^-1 = Lii/lden
    # conjugation: X^ = L^-1 X L^-T (R, F, start error); L^T Y L^-T (Acl); L^T Mz L (m)

    # integers: P = Pi / 2^p, Az = Ai / 2^q, Bz = Bi / 2^r, R^-1 = Rn / rd
    Pi, p = _dyadic_ints(P)
    Ai, q = _common(Azt)
    Bi, r = _common(Bzt)
    rd = math.lcm(*[v.denominator for v in Ri.ravel()])
    Rn = np.array([[int(v * rd) for v in row] for row in Ri], dtype=object)
    # F = (Pi Ai + Ai^T Pi) 2^(p+2r) rd / Den - (Pi Bi) Rn (Pi Bi)^T 2^q / Den,
    # Den = 2^(2p+2r+q) rd; the quadratic term is a Chebyshev product (2x, so den2 = 2 Den)
    lin = [(Pi[j] @ Ai + Ai.T @ Pi[j]) * (2 * (1 << (p + 2 * r)) * rd) for j in range(d + 1)]
    Y = [Pi[j] @ Bi for j in range(d + 1)]
    quad = _cheb_mul(Y, [y.T for y in Y], lambda X, Yt: X @ Rn @ Yt)
    F2 = [(lin[j] if j <= d else 0) - quad[j] * (1 << q) for j in range(2 * d + 1)]
    den2 = 2 * (1 << (2 * p + 2 * r + q)) * rd        # F = F2 / den2
    gF4 = _cheb_mul(gam, F2, lambda gk, Fj: Fj * gk)  # g F = gF4 / (2^(EG+1) den2)
    Dp = _cheb_der2(list(Pi))                         # P_tau = Dp / 2^(p+1)
    den_r = (1 << (EG + 1)) * den2
    fac = den_r // (1 << (p + 1))
    assert fac * (1 << (p + 1)) == den_r
    Rc = [(Dp[j] * fac if j < len(Dp) else 0) - gF4[j] for j in range(len(gF4))]
    conj = lambda M: Lii @ M @ Lii.T                  # / lden^2
    rho = sum(_fro_up(conj(M), den_r * lden ** 2) for M in Rc)
    rho += float(eta) * sum(_fro_up(conj(M), den2 * lden ** 2) for M in F2) * (1 + 1e-12)
    rho = _up(rho)

    # m: g ||L^T Mz L||_F; the variation of L^T Acl L^-T over tau (k >= 1 terms)
    Lt = L.T
    mnorm = _fro_up(Lt @ Mzt @ L)
    Pf = [_frac(P[j]) for j in range(d + 1)]
    var = 0.0
    for j in range(1, d + 1):
        X = Lt @ (Mzt @ Pf[j]) @ Li.T
        var += j * j * _fro_up(X + X.T)
    var = _up(var * (1 + 1e-12))
    hw = Fraction(1, NSUB)
    sub = []
    for js in range(NSUB):
        tc = Fraction(-1) + (2 * js + 1) * hw
        X = Lt @ (Azt - Mzt @ Pf_at(Pf, tc)) @ Li.T
        lam = _up(_lmax_up(X + X.T) + float(hw) * var * (1 + 1e-12))
        t_lo_s = math.sqrt(a * b) * math.exp(h * float(tc - hw))
        t_hi_s = math.sqrt(a * b) * math.exp(h * float(tc + hw))
        g_hi, g_lo = h * t_hi_s * (1 + 1e-12), h * t_lo_s * (1 - 1e-12)
        sub.append((lam * (g_hi if lam >= 0 else g_lo), g_hi * mnorm))

    # start: ||L^-1 (P(-1) - K~(a)) L^-T||, plus K(a)'s mpmath allowance
    Kq = _mpfrac(Ka)
    sf = [Fraction(float(x)) for x in s]
    D0 = Pf_at(Pf, Fraction(-1))
    E0 = np.empty((N, N), dtype=object)
    kmax = max(abs(float(v)) for v in Ka.ravel())
    ea = 0.0
    for i in range(N):
        for j in range(N):
            E0[i, j] = D0[i, j] - Kq[i, j] / (sf[i] * sf[j])
            ea += (kmax / (float(s[i]) * float(s[j]))) ** 2
    li2 = _fro_up(Li) ** 2
    sr = math.ceil(2 * math.log10(float(max(s)) / float(min(s))))
    lost = LOST + max(0, sr)
    delta0 = _up(_fro_up(Li @ E0 @ Li.T) + 10.0 ** -(digits - lost) * math.sqrt(ea) * li2
                 * (1 + 1e-9))
    # the reported diagonal weight: W = L L^T <= diag(row sums of |W|)
    W = L @ L.T
    if info is not None:
        info.update(rho=rho, delta0=delta0, mu=max(v[0] for v in sub), m=max(v[1] for v in sub))
    weight = np.array([_up(float(sum(abs(v) for v in W[i]))) for i in range(N)])
    with mp.workdps(30):
        cap = None
        for _ in range(8):
            dl, top = mp.mpf(delta0), mp.mpf(delta0)
            Lh = mp.mpf(2) / NSUB
            for mu, mm in sub:
                kap = mp.mpf(mu) + mp.mpf(mm) * (mp.mpf(cap) if cap is not None else 0)
                ek = mp.exp(kap * Lh)
                dl = (dl * ek + mp.mpf(rho) * (mp.expm1(kap * Lh) / kap if kap != 0 else Lh)) \
                    * (1 + mp.mpf(STEP_MARGIN))
                top = max(top, dl)
            topf = _up(float(top) * (1 + 1e-15))
            if cap is not None and topf <= cap:
                return topf, weight
            if not math.isfinite(topf) or topf > 1.0:
                break
            cap = 2 * topf
    return math.inf, weight


def _cheb_at(P, x):
    return np.polynomial.chebyshev.chebval(x, P)


def Pf_at(Pf, x: Fraction):
    """sum_j Pf[j] T_j(x), exact (x a fraction)."""
    t0, t1 = Fraction(1), x
    out = Pf[0] * t0
    if len(Pf) > 1:
        out = out + Pf[1] * t1
    for j in range(2, len(Pf)):
        t0, t1 = t1, 2 * x * t1 - t0
        out = out + Pf[j] * t1
    return out


def _mpfrac(K):
    out = np.empty(K.shape, dtype=object)
    for idx in np.ndindex(K.shape):
        out[idx] = Fraction(float(K[idx])) if not hasattr(K[idx], "man_exp") else \
            _mpf_frac(K[idx])
    return out


def _mpf_frac(v):
    sign, man, exp, _ = v._mpf_
    return (-1) ** sign * Fraction(int(man)) * (Fraction(2) ** int(exp))


def _common(M):
    """(ints, e) with M = ints / 2^e for a dyadic fraction matrix."""
    e = 0
    for v in M.ravel():
        den = v.denominator
        assert den & (den - 1) == 0, "not dyadic"
        e = max(e, den.bit_length() - 1)
    out = np.empty(M.shape, dtype=object)
    for idx in np.ndindex(M.shape):
        out[idx] = int(M[idx] * (1 << e))
    return out, e
