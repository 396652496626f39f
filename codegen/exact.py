"""Spec numbers: a number or an expression string of a spec -> an exact SymPy value (shared
by `kinorrt.codegen.spec` and `kinorrt.codegen.nonlinear`). Expression strings go through the whitelist of
`kinorrt.codegen.expr` (never sympify: it executes code); constants may use other constants."""
from __future__ import annotations

import math

import sympy as sp

from kinorrt.codegen.expr import exact_float, names_in, parse_expression
from kinorrt.errors import SpecError


def parse_exact(value, field: str, env: dict) -> sp.Expr:
    """A spec number or expression string -> exact SymPy value (floats as the decimal they
    print as); expression strings may use the names in env (see `kinorrt.codegen.expr`: a whitelist,
    no code is ever executed)."""
    if isinstance(value, bool):
        raise SpecError(field, f"expected a number or expression string, got {value!r}")
    if isinstance(value, int):
        return sp.Integer(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SpecError(field, f"expected a finite number, got {value!r}")
        return exact_float(value)
    if isinstance(value, str):
        return parse_expression(value, field, {str(k): v for k, v in env.items()})
    raise SpecError(field, f"expected a number or expression string, got {type(value).__name__}")


def _real(expr: sp.Expr, value, field: str) -> sp.Expr:
    """The value must be a real constant (no free symbols)."""
    if expr.free_symbols:
        names = ", ".join(sorted(str(s) for s in expr.free_symbols))
        raise SpecError(field, f"expression {value!r} uses undefined constant(s) {names}; "
                               "define them in [constants]")
    if not expr.is_Rational:
        if expr.is_real is not True:
            raise SpecError(field, f"expression {value!r} is not a real number")
        expr = sp.nsimplify(expr, rational=True)
    return expr


def number(value, field: str, constants: dict) -> sp.Rational | sp.Expr:
    """parse_exact, then the value must be a real constant (no free symbols)."""
    expr = parse_exact(value, field, constants)
    if not isinstance(value, str):
        return expr
    return _real(expr, value, field)


def parse_constants(raw, reserved: tuple[str, ...] = ()) -> dict[str, sp.Expr]:
    """The [constants] table -> {name: exact value}. A constant may use other constants
    (``k = "l/J"``); they are evaluated in dependency order and a cycle is refused, naming it.
    Names in `reserved` (state and input names) may not be constants."""
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise SpecError("constants", f"expected a table of name = number, got {raw!r}")
    bad = [k for k in raw if not k.isidentifier()]
    if bad:
        raise SpecError("constants", f"constant names must be identifiers, got {bad}")
    clash = sorted(set(raw) & set(reserved))
    if clash:
        raise SpecError("constants", f"{clash} are also state or input names")
    deps = {k: (names_in(v, f"constants.{k}") & set(raw)) if isinstance(v, str) else set()
            for k, v in raw.items()}
    done: dict[str, sp.Expr] = {}
    visiting: list[str] = []

    def visit(name: str) -> None:
        if name in done:
            return
        if name in visiting:
            cycle = visiting[visiting.index(name):] + [name]
            raise SpecError(f"constants.{name}", "constants depend on each other in a cycle: "
                                                 + " -> ".join(cycle))
        visiting.append(name)
        for dep in sorted(deps[name]):
            visit(dep)
        visiting.pop()
        done[name] = number(raw[name], f"constants.{name}", {d: done[d] for d in deps[name]})

    for name in raw:
        visit(name)
    return {k: done[k] for k in raw}
