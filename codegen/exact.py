"""Spec numbers: a number or an expression string of a spec -> an exact SymPy value (shared
by `codegen.spec` and `codegen.nonlinear`)."""
from __future__ import annotations

import math
from fractions import Fraction

import sympy as sp

from kinorrt.errors import SpecError


def parse_exact(value, field: str, env: dict) -> sp.Expr:
    """A spec number or expression string -> exact SymPy value (floats as the decimal they
    print as); expression strings may use the names in env."""
    if isinstance(value, bool):
        raise SpecError(field, f"expected a number or expression string, got {value!r}")
    if isinstance(value, int):
        return sp.Integer(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SpecError(field, f"expected a finite number, got {value!r}")
        f = Fraction(repr(value))
        return sp.Rational(f.numerator, f.denominator)
    if isinstance(value, str):
        try:
            return sp.sympify(value, locals=dict(env), rational=True)
        except (sp.SympifyError, SyntaxError, TypeError) as exc:
            raise SpecError(field, f"cannot parse expression {value!r}: {exc}") from None
    raise SpecError(field, f"expected a number or expression string, got {type(value).__name__}")
