"""Stage 2 of the generator: symbolic derivation, in the time variable only.

Every quantity is written as a quadratic form in ``w = [x0; target; 1]`` over a denominator
that depends on ``t`` only, with exact rational coefficients. Matrices of polynomials in ``t``
are SymPy ``DomainMatrix`` objects over ``QQ[t]``; ``G(t)`` and the PFF matrix ``M(t)`` are
inverted fraction-free (``inv_den``), never through a dense symbolic adjugate.

For nilpotent ``A`` everything is polynomial and the optimal arrival time is a root of a
polynomial whose coefficients are quadratic forms in ``w``. For other ``A`` the generator
emits closed-form ``e^{At}``, ``G(t)`` with exponentials and evaluates the stationarity
condition numerically (see `kinorrt.codegen.emit`).

Identities checked here (a `DerivationError` is raised when one fails):
  * Webb and van den Berg's ``dc/dt = 1 - 2 (A x1 + c)^T d - d^T B R^-1 B^T d`` equals the
    derivative of ``c(t) = t + delta^T G^-1 delta``;
  * the PFF Hamiltonian ``H(tf)`` equals ``dJ/dtf`` (with and without the terminal penalty).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp
from sympy import QQ
from sympy.polys.matrices import DomainMatrix

from kinorrt.codegen.spec import LinearModel
from kinorrt.errors import DerivationError, UsageError  # noqa: F401 - DerivationError re-exported

T = sp.Symbol("t", positive=True)
S_ = sp.Symbol("s", nonnegative=True)
RING = QQ[T]


@dataclass(frozen=True)
class RationalMatrix:
    """Polynomial matrix over a common polynomial denominator: value = num / den."""
    num: DomainMatrix
    den: object  # element of RING


@dataclass(frozen=True)
class Forms:
    """One steering kind: the quadratic forms that define it (all over RING).

    cost: c(t) = t + w^T cost.num w / cost.den (for PFF + penalty: running + penalty).
    stationarity: dc/dt numerator, ``p(t; w) = w^T num w``; den is the positive factor
    removed. ``degree``: degree of p in t after cancelling common factors."""
    kind: str
    nw: int
    cost: RationalMatrix
    stationarity: DomainMatrix
    degree: int
    cancelled_degree: int   # degree before cancelling common factors


@dataclass(frozen=True)
class Derivation:
    """Everything emit needs for a nilpotent model."""
    model: LinearModel
    phi: sp.Matrix          # e^{At} (sympy, in t)
    gamma: sp.Matrix        # int_0^t e^{As} ds
    gram: sp.Matrix         # weighted Gramian G(t)
    gram_inv: RationalMatrix
    pff_inv: dict           # kind -> RationalMatrix of M(t)^-1 (permuted coordinates)
    forms: dict             # kind -> Forms


def dm(M: sp.Matrix) -> DomainMatrix:
    return DomainMatrix.from_Matrix(sp.Matrix(M)).convert_to(RING)


def _map(M: DomainMatrix, fn) -> DomainMatrix:
    rows, cols = M.shape
    flat = M.to_list()
    return DomainMatrix([[fn(flat[i][j]) for j in range(cols)] for i in range(rows)],
                        (rows, cols), RING)


def diff(M: DomainMatrix) -> DomainMatrix:
    x = RING.gens[0]
    return _map(M, lambda p: p.diff(x))


def scale(M: DomainMatrix, p) -> DomainMatrix:
    return _map(M, lambda q: q * p)


def sym(M: DomainMatrix) -> DomainMatrix:
    """Symmetric part (M + M^T) / 2 of a square matrix over RING."""
    half = RING.convert(sp.Rational(1, 2))
    return _map(M + M.transpose(), lambda q: q * half)


def entries(M: DomainMatrix) -> list:
    return [p for row in M.to_list() for p in row]


def cancel(M: DomainMatrix, den):
    """Divide M and den by the gcd of all their entries (made monic, kept positive on t>0)."""
    g = functools.reduce(RING.gcd, entries(M), den)
    if g == RING.zero:
        return M, den
    return _map(M, lambda p: RING.exquo(p, g)), RING.exquo(den, g)


def degree(p) -> int:
    return RING.to_sympy(p).as_poly(T).degree() if p != RING.zero else -1


def max_degree(M: DomainMatrix) -> int:
    return max(degree(p) for p in entries(M))


def exp_nilpotent(A: sp.Matrix, t) -> sp.Matrix:
    n = A.shape[0]
    out, term = sp.zeros(n, n), sp.eye(n)
    for k in range(n):
        out += term * t ** k / sp.factorial(k)
        term = term * A
    return sp.expand(out)


def integrate0(M: sp.Matrix, var) -> sp.Matrix:
    """Entrywise int_0^var of a polynomial matrix in var."""
    return M.applyfunc(lambda e: sp.integrate(sp.expand(e), (var, 0, var)))


def _last_unit(nw: int, value) -> DomainMatrix:
    """A matrix that is `value` at (nw-1, nw-1) and zero elsewhere (picks w_last^2 = 1)."""
    rows = [[RING.zero] * nw for _ in range(nw)]
    rows[nw - 1][nw - 1] = value
    return DomainMatrix(rows, (nw, nw), RING)


def _stationarity(kind: str, nw: int, cost_num, cost_den, check_num) -> Forms:
    """p(t; w) = numerator of dc/dt for c = t + w^T cost_num w / cost_den.

    check_num: the same numerator computed independently (Webb's formula or H), over
    cost_den**2; it must agree exactly."""
    deriv = diff(cost_num) * cost_den - cost_num * cost_den.diff(RING.gens[0])
    numer = sym(deriv) + _last_unit(nw, cost_den ** 2)
    if sym(check_num) + _last_unit(nw, cost_den ** 2) != numer:
        raise DerivationError(f"{kind}: the stationarity identity failed (dc/dt from the cost "
                              "differs from the closed-form condition)")
    before = max_degree(numer)
    reduced, _ = cancel(numer, cost_den ** 2)
    return Forms(kind=kind, nw=nw, cost=RationalMatrix(cost_num, cost_den),
                 stationarity=reduced, degree=max_degree(reduced), cancelled_degree=before)


def derive(model: LinearModel) -> Derivation:
    """Derive all closed forms of a model with nilpotent A."""
    if not model.nilpotent:
        raise UsageError("model", "derive() needs a nilpotent A; other models go through "
                                    "kinorrt.codegen.expo.emit_modal")
    n, A, B, c = model.n, model.A, model.B, model.c
    r = sp.Symbol("r", positive=True)
    BRB = B * model.R.inv() * B.T
    phi = exp_nilpotent(A, T)
    phi_r = phi.subs(T, r)
    gamma = integrate0(phi_r, r).subs(r, T)
    gram = sp.expand(integrate0(phi_r * BRB * phi_r.T, r).subs(r, T))
    G = dm(gram)
    Ginv, gden = G.inv_den()
    Ginv, gden = cancel(Ginv, gden)
    forms = {}

    # --- fixed final state: w = [x0; x1; 1], delta = x1 - phi x0 - gamma c = L w
    nw = 2 * n + 1
    L = dm(sp.Matrix.hstack(-phi, sp.eye(n), -gamma * c))
    cost_num = sym(L.transpose() * Ginv * L)
    K = dm(sp.Matrix.hstack(sp.zeros(n, n), A, c))     # A x1 + c = K w
    # Webb: dc/dt * den^2 - den^2 = -2 den (K w)^T N L w - w^T L^T N BRB N L w
    NL = Ginv * L
    webb = scale(K.transpose() * NL, -2 * gden) - NL.transpose() * dm(BRB) * NL
    forms["fixed"] = _stationarity("fixed", nw, cost_num, gden, webb)

    # --- PFF in permuted coordinates xp = P x = [x1; x2]
    perm = list(model.sampled) + list(model.free)
    P = sp.Matrix([[1 if j == perm[i] else 0 for j in range(n)] for i in range(n)])
    n1, n2 = len(model.sampled), len(model.free)
    Gp = P * gram * P.T
    pff_inv = {}
    kinds = [("pff", sp.zeros(n2, n2))] + ([("pffs", model.S)] if model.S is not None else [])
    nw = n + n1 + 1
    xbar = sp.Matrix.hstack(P * phi, sp.zeros(n, n1), P * gamma * c)     # P xbar = xbar w
    Lstack = xbar - sp.Matrix.hstack(sp.zeros(n, n), sp.Matrix.vstack(sp.eye(n1),
                                                                   sp.zeros(n2, n1)),
                                     sp.zeros(n, 1))   # [xbar1 - xc; xbar2]
    Ap, cp, BRBp = P * A * P.T, P * c, P * BRB * P.T
    for kind, S in kinds:
        blk = sp.diag(sp.eye(n1), S)
        M = Gp * blk / 2 + sp.diag(sp.zeros(n1, n1), sp.eye(n2))
        Minv, mden = dm(M).inv_den()
        Minv, mden = cancel(Minv, mden)
        pff_inv[kind] = RationalMatrix(Minv, mden)
        sol = Minv * dm(Lstack)                       # [lambda1; x2f] * mden
        lam1, x2f = sol.extract(list(range(n1)), list(range(nw))), \
            sol.extract(list(range(n1, n)), list(range(nw)))
        lam = DomainMatrix.vstack(lam1, dm(S) * x2f)  # lambda * mden
        sel = dm(sp.Matrix.hstack(sp.zeros(n1, n), sp.eye(n1), sp.zeros(n1, 1)))
        xf = DomainMatrix.vstack(scale(sel, mden), x2f)  # x(tf) * mden
        quarter, half = RING.convert(sp.Rational(1, 4)), RING.convert(sp.Rational(1, 2))
        # J * mden^2 = t mden^2 + w^T (1/4 lam^T G lam + 1/2 x2f^T S x2f) w
        jnum = sym(scale(lam.transpose() * dm(Gp) * lam, quarter)
                   + scale(x2f.transpose() * dm(S) * x2f, half))
        # H * mden^2 = mden^2 + lam^T (A xf + c mden) - 1/4 lam^T BRB lam
        c_row = dm(cp * sp.Matrix([[0] * (nw - 1) + [1]]))
        hnum = lam.transpose() * (dm(Ap) * xf + scale(c_row, mden)) \
            - scale(lam.transpose() * dm(BRBp) * lam, quarter)
        # dJ/dt numerator over mden^3 must equal H numerator over mden^2, times mden
        jden = mden ** 2
        forms_k = _pff_forms(kind, nw, jnum, jden, hnum, mden)
        forms[kind] = forms_k
    return Derivation(model=model, phi=phi, gamma=gamma, gram=gram,
                      gram_inv=RationalMatrix(Ginv, gden), pff_inv=pff_inv, forms=forms)


def _pff_forms(kind, nw, jnum, jden, hnum, mden) -> Forms:
    """Check H == dJ/dtf and reduce H's numerator (J = t + w^T jnum w / mden^2)."""
    x = RING.gens[0]
    # d/dt (jnum / mden^2) = (jnum' mden - 2 jnum mden') / mden^3
    lhs = sym(diff(jnum) * mden - scale(jnum, 2 * mden.diff(x)))
    if lhs != scale(sym(hnum), mden):
        raise DerivationError(f"{kind}: the identity H(tf) = dJ/dtf failed")
    numer = sym(hnum) + _last_unit(nw, mden ** 2)
    before = max_degree(numer)
    reduced, _ = cancel(numer, mden ** 2)
    return Forms(kind=kind, nw=nw, cost=RationalMatrix(jnum, jden), stationarity=reduced,
                 degree=max_degree(reduced), cancelled_degree=before)


def coefficient_matrices(M: DomainMatrix) -> list[sp.Matrix]:
    """[M_0, M_1, ...] with M(t) = sum_k M_k t^k (rational sympy matrices)."""
    deg = max_degree(M)
    rows, cols = M.shape
    out = [sp.zeros(rows, cols) for _ in range(deg + 1)]
    flat = M.to_list()
    for i in range(rows):
        for j in range(cols):
            for (k,), v in flat[i][j].to_dict().items():
                out[k][i, j] = sp.Rational(int(v.numerator), int(v.denominator))
    return out


def entry_rational(num, den) -> tuple[list, list]:
    """One entry num/den, cancelled, as (numerator coeffs, denominator coeffs), ascending."""
    g = RING.gcd(num, den)
    if num == RING.zero:
        return [sp.Integer(0)], [sp.Integer(1)]
    p, q = RING.exquo(num, g), RING.exquo(den, g)

    def coeffs(poly):
        d = poly.to_dict()
        top = max(k for (k,) in d)
        return [sp.Rational(int(d[(k,)].numerator), int(d[(k,)].denominator))
                if (k,) in d else sp.Integer(0) for k in range(top + 1)]
    return coeffs(p), coeffs(q)
