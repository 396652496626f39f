"""Stage 3 of the generator: CasADi functions from the derivation.

For each steering kind (``fixed``; ``pff``; ``pffs`` when the model has S):
  ``<kind>_cost(x0, target, tf) -> (cost, running, penalty, lam, xf)``  cost at a given tf
  ``<kind>_opt(x0, target) -> (tf, cost, running, penalty, lam, xf)``   global optimum in tf
and, kind-independent, ``traj(x0, lam, tf, s) -> (x, u)`` (state and control at time s of an
edge whose costate at tf is lam), and for nilpotent A ``poly(x0, lam, tf) -> (Cx, Cu)``, the
polynomial coefficients (ascending powers of s) of x(s) and u(s).

Conventions: u(s) = -1/2 R^-1 B^T e^{A^T (tf - s)} lam and
x(s) = e^{As} x0 + int_0^s e^{Ar} c dr - 1/2 G(s) e^{A^T (tf - s)} lam.
The fixed-final-state costate is lam = -2 G(tf)^-1 (x1 - xbar(tf)).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import sympy as sp

from kinorrt.codegen import roots
from kinorrt.codegen.derive import (RING, S_, T, Derivation, coefficient_matrices, entry_rational,
                            exp_nilpotent)
from kinorrt.codegen.spec import LinearModel
from kinorrt.codegen.translate import to_casadi
from kinorrt.errors import DerivationError


@dataclass(frozen=True)
class CostFunctions:
    """SX functions of one kind, all (x0, target, tf) -> ...: ``full`` every output,
    ``cost`` the cost alone (the cheapest form: searches evaluate it most), ``value``
    (cost, dc/dt) for polishing."""
    full: ca.Function
    cost: ca.Function
    value: ca.Function


@dataclass(frozen=True)
class Emitted:
    """Neutral description of the emitted functions: name -> casadi.Function, plus facts."""
    functions: dict
    degrees: dict           # kind -> polynomial degree of the stationarity condition (or 0)
    poly_degrees: tuple     # (degree of x(s), degree of u(s)) for nilpotent models, else ()
    searches: dict = field(default_factory=dict)  # kind -> kinorrt.codegen.walk parameters (non-
    # nilpotent models: <kind>_opt is the C walk over <kind>_probe, not a CasADi function)
    unstable_rate: float = 0.0   # largest real part of an eigenvalue of A (traj's growth)


def fl(v) -> float:
    return float(sp.Rational(v)) if not isinstance(v, float) else v


def poly_sx(coeffs, x):
    return roots.horner([ca.SX(fl(c)) for c in coeffs], x)


def matrix_sx(M: sp.Matrix, env) -> ca.SX:
    out = ca.SX(*M.shape)
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if M[i, j] != 0:
                out[i, j] = to_casadi(M[i, j], env)
    return out


def rational_matrix_sx(rm, t) -> ca.SX:
    """A RationalMatrix evaluated entrywise (each entry cancelled on its own). Divisions are
    shared: one reciprocal per distinct denominator, and monomial denominators c t^k as
    powers of 1/t."""
    rows, cols = rm.num.shape
    flat = rm.num.to_list()
    out = ca.SX(rows, cols)
    recip, powers = {}, [ca.SX(1), 1 / t]
    for i in range(rows):
        for j in range(cols):
            if flat[i][j] != RING.zero:
                num, den = entry_rational(flat[i][j], rm.den)
                nz = [k for k, v in enumerate(den) if v != 0]
                if len(nz) == 1:
                    k = nz[0]
                    while len(powers) <= k:
                        powers.append(powers[-1] * powers[1])
                    inv = powers[k] * (1 / fl(den[k])) if fl(den[k]) != 1 else powers[k]
                else:
                    key = tuple(den)
                    if key not in recip:
                        recip[key] = 1 / poly_sx(den, t)
                    inv = recip[key]
                out[i, j] = poly_sx(num, t) * inv
    return out


def quad_forms_sx(mats: list[sp.Matrix], w) -> ca.SX:
    """[w^T M_k w for k] with symmetric rational M_k (the products w_i w_j shared)."""
    out, prods = [], {}
    for M in mats:
        acc = ca.SX(0)
        for i in range(M.shape[0]):
            for j in range(i, M.shape[1]):
                if M[i, j] != 0:
                    if (i, j) not in prods:
                        prods[i, j] = w[i] * w[j]
                    acc = acc + (fl(M[i, j]) * (1 if i == j else 2)) * prods[i, j]
        out.append(acc)
    return ca.vertcat(*out)


def _dm(M: sp.Matrix) -> ca.DM:
    return ca.DM(np.array(M.evalf(), dtype=float))


class _Model:
    """Float views of the model and the permutation to [x1; x2]."""

    def __init__(self, model: LinearModel):
        self.model = model
        self.n, self.m = model.n, model.m
        self.perm = list(model.sampled) + list(model.free)
        self.n1 = len(model.sampled)
        self.A, self.B, self.c = _dm(model.A), _dm(model.B), _dm(model.c)
        self.BRB = _dm(model.B * model.R.inv() * model.B.T)
        self.RinvBT = _dm(model.R.inv() * model.B.T)
        self.S = _dm(model.S) if model.S is not None else None

    def kinds(self):
        return [("fixed", None), ("pff", ca.DM.zeros(self.n - self.n1, self.n - self.n1))] + \
            ([("pffs", self.S)] if self.S is not None else [])

    def pff_outputs(self, x0, xc, lam1, x2f, S, Gp_fn, t, rhs):
        """(cost, running, penalty, lam, xf) from the PFF solution (permuted), and the cost
        in its cheap form t + 1/2 lam^T rhs (from G D [lam1; x2f] = 2 (rhs - [0; x2f]),
        D = blockdiag(I, S), M [lam1; x2f] = rhs)."""
        lamp = ca.vertcat(lam1, ca.mtimes(S, x2f))
        running = t + 0.25 * ca.dot(lamp, ca.mtimes(Gp_fn, lamp))
        penalty = 0.5 * ca.dot(x2f, ca.mtimes(S, x2f))
        inv = np.argsort(self.perm)
        lam = lamp[list(inv)]
        xf = ca.vertcat(xc, x2f)[list(inv)]
        return [running + penalty, running, penalty, lam, xf], t + 0.5 * ca.dot(lamp, rhs)


def _cost_function(kind, mdl: _Model, body) -> CostFunctions:
    """body(x0, target, t) -> ((cost, running, penalty, lam, xf), cheap cost)."""
    x0 = ca.SX.sym("x0", mdl.n)
    xt = ca.SX.sym("target", mdl.n if kind == "fixed" else mdl.n1)
    t = ca.SX.sym("tf")
    outs, cheap = body(x0, xt, t)
    lam, xf = outs[3], outs[4]
    # dc/dt in closed form from the numeric costate (Webb's formula; H(tf) for PFF): used to
    # polish the root of the expanded polynomial, which loses accuracy when coasting
    dcost = 1 + ca.dot(lam, ca.mtimes(mdl.A, xf) + mdl.c) \
        - 0.25 * ca.dot(lam, ca.mtimes(mdl.BRB, lam))
    outs = [ca.densify(ca.SX(o)) for o in outs] + [dcost]
    args, opts = [x0, xt, t], {"cse": True}
    full = ca.Function(f"{kind}_cost", args, outs, ["x0", "target", "tf"],
                       ["cost", "running", "penalty", "lam", "xf", "dcost"], opts)
    return CostFunctions(full, ca.Function(f"{kind}_cost_only", args, [cheap], opts),
                         ca.Function(f"{kind}_value", args, [cheap, dcost], opts))


def emit_polynomial(der: Derivation) -> Emitted:
    """All functions of a nilpotent model."""
    mdl = _Model(der.model)
    env = {T: None}
    fns, degrees = {}, {}
    perm = mdl.perm

    def blocks(t):
        env[T] = t
        return matrix_sx(der.phi, env), matrix_sx(der.gamma, env), matrix_sx(der.gram, env)

    for kind, S in mdl.kinds():
        forms = der.forms[kind]

        def body(x0, xt, t, kind=kind, S=S):
            phi, gam, gram = blocks(t)
            xbar = ca.mtimes(phi, x0) + ca.mtimes(gam, mdl.c)
            if kind == "fixed":
                delta = xt - xbar
                d = ca.mtimes(rational_matrix_sx(der.gram_inv, t), delta)
                cost = t + ca.dot(delta, d)
                return [cost, cost, ca.SX(0), -2 * d, xt], cost
            # row slices as (rows, 0): a plain slice of a 1 x 1 matrix is a row (1 x 0 when
            # empty), which breaks the sizes of a one-state model with no free part
            xbp = xbar[perm, 0]
            rhs = ca.vertcat(xbp[:mdl.n1, 0] - xt, xbp[mdl.n1:, 0])
            sol = ca.mtimes(rational_matrix_sx(der.pff_inv[kind], t), rhs)
            gp = gram[perm, perm]
            return mdl.pff_outputs(x0, xt, sol[:mdl.n1, 0], sol[mdl.n1:, 0], S, gp, t, rhs)
        cfs = _cost_function(kind, mdl, body)
        cost_fn = cfs.full
        x0, xt = cost_fn.sx_in(0), cost_fn.sx_in(1)
        w = ca.vertcat(x0, xt, 1)
        coeff_fn = ca.Function(f"{kind}_coeffs", [x0, xt],
                               [quad_forms_sx(coefficient_matrices(forms.stationarity), w)])
        fns[f"{kind}_cost"] = cost_fn
        fns[f"{kind}_opt"] = roots.optimal_time_polynomial(
            f"{kind}_opt", cfs, coeff_fn, forms.degree, mdl.n, xt.numel())
        degrees[kind] = forms.degree
    fns["traj"] = _traj_function(mdl, lambda s: blocks(s), lambda t: blocks(t)[0])
    fns["poly"], poly_degrees = _poly_function(der, mdl)
    return Emitted(functions=fns, degrees=degrees, poly_degrees=poly_degrees)


def _traj_function(mdl: _Model, blocks, phi_of) -> ca.Function:
    x0, lam = ca.SX.sym("x0", mdl.n), ca.SX.sym("lam", mdl.n)
    tf, s = ca.SX.sym("tf"), ca.SX.sym("s")
    phi, gam, gram = blocks(s)
    back = ca.mtimes(phi_of(tf - s).T, lam)
    x = ca.mtimes(phi, x0) + ca.mtimes(gam, mdl.c) - 0.5 * ca.mtimes(gram, back)
    u = -0.5 * ca.mtimes(mdl.RinvBT, back)
    return ca.Function("traj", [x0, lam, tf, s], [ca.densify(x), ca.densify(u)], ["x0", "lam", "tf", "s"], ["x", "u"])


def _poly_function(der: Derivation, mdl: _Model):
    """Coefficients in s of x(s) and u(s), as polynomials in tf (nilpotent A)."""
    model = der.model
    tfs = sp.Symbol("tf", positive=True)
    phi_s = der.phi.subs(T, S_)
    back = exp_nilpotent(model.A, tfs - S_).T               # multiplies lam
    xl = sp.expand(-der.gram.subs(T, S_) * back / 2)
    ul = sp.expand(-model.R.inv() * model.B.T * back / 2)
    gc = sp.expand(der.gamma.subs(T, S_) * model.c)

    def coeffs_in_s(M):
        deg = max(sp.Poly(e, S_).degree() for e in M if e != 0) if any(M) else 0
        return [M.applyfunc(lambda e: sp.Poly(e, S_).coeff_monomial(S_ ** k)
                            if e != 0 else 0) for k in range(deg + 1)]
    x0, lam, tf = ca.SX.sym("x0", mdl.n), ca.SX.sym("lam", mdl.n), ca.SX.sym("tf")
    env = {tfs: tf}
    cx_phi, cx_lam, cx_c = coeffs_in_s(phi_s), coeffs_in_s(xl), coeffs_in_s(gc)
    dx = max(len(cx_phi), len(cx_lam), len(cx_c))
    cols = []
    for k in range(dx):
        col = ca.SX.zeros(mdl.n, 1)
        if k < len(cx_phi):
            col += ca.mtimes(matrix_sx(cx_phi[k], env), x0)
        if k < len(cx_lam):
            col += ca.mtimes(matrix_sx(cx_lam[k], env), lam)
        if k < len(cx_c):
            col += matrix_sx(cx_c[k], env)
        cols.append(col)
    cu = coeffs_in_s(ul)
    ucols = [ca.mtimes(matrix_sx(M, env), lam) for M in cu]
    fn = ca.Function("poly", [x0, lam, tf], [ca.densify(ca.horzcat(*cols)),
                                             ca.densify(ca.horzcat(*ucols))],
                     ["x0", "lam", "tf"], ["Cx", "Cu"])
    return fn, (dx - 1, len(ucols) - 1)
