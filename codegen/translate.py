"""SymPy expressions -> CasADi SX: the one translator of the generator (closed forms in
`kinorrt.codegen.emit`, nonlinear dynamics in `kinorrt.codegen.nonlinear`)."""
from __future__ import annotations

import casadi as ca
import sympy as sp

from kinorrt.errors import SpecError

FUNCTIONS = {
    sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.exp: ca.exp, sp.log: ca.log,
    sp.asin: ca.asin, sp.acos: ca.acos, sp.atan: ca.atan, sp.sinh: ca.sinh, sp.cosh: ca.cosh,
    sp.tanh: ca.tanh, sp.Abs: ca.fabs, sp.sign: ca.sign, sp.atan2: ca.atan2,
}


class UnsupportedFunction(SpecError, TypeError):
    """The expression uses a function with no CasADi counterpart in FUNCTIONS."""


def to_casadi(expr, env: dict):
    """Numbers, symbols in env, +, *, ** and the functions of FUNCTIONS -> CasADi SX."""
    expr = sp.sympify(expr)
    if expr.is_Symbol:
        return env[expr]
    if expr.is_Number or expr.is_NumberSymbol:
        return ca.SX(float(expr))
    args = [to_casadi(a, env) for a in expr.args]
    if expr.is_Add or expr.is_Mul:
        out = args[0]
        for a in args[1:]:
            out = out + a if expr.is_Add else out * a
        return out
    if expr.is_Pow:
        ex = expr.args[1]
        if ex == sp.Rational(1, 2):
            return ca.sqrt(args[0])
        if ex.is_Integer:
            k = int(ex)
            return args[0] ** k if k >= 0 else 1 / args[0] ** (-k)
        return ca.power(args[0], args[1])
    func = FUNCTIONS.get(expr.func)
    if func is None:
        raise UnsupportedFunction(
            "expression", f"function {expr.func.__name__} has no CasADi translation; supported: "
            f"{sorted(k.__name__ for k in FUNCTIONS)}")
    return func(*args)
