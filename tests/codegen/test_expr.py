"""The spec expression whitelist: exact values, the allowed grammar, constants of constants."""
from __future__ import annotations

import sympy as sp
import pytest

from kinorrt.codegen.exact import parse_constants
from kinorrt.codegen.expr import parse_expression
from kinorrt.codegen.nonlinear import jacobians
from kinorrt.codegen.spec import parse_spec
from kinorrt.errors import SpecError


@pytest.mark.parametrize("text,value", [
    ("9.81", sp.Rational(981, 100)), ("1e-3", sp.Rational(1, 1000)), ("-2**2", -4),
    ("(1 + 2) * 3 / 4", sp.Rational(9, 4)), ("2**-1", sp.Rational(1, 2)),
    ("sqrt(4)", 2), ("abs(-3)", 3), ("pi", sp.pi), ("0.1 + 0.2", sp.Rational(3, 10)),
    ("1_000", 1000), ("+5", 5), ("2**(1/2)", sp.sqrt(2)),
])
def test_values_are_exact(text, value):
    assert parse_expression(text, "f", {}) == value


def test_names_map_to_the_given_values_and_symbols():
    x = sp.Symbol("x", real=True)
    out = parse_expression("(g + u/m)*cos(x)", "f", {"g": sp.Rational(981, 100), "u": x,
                                                       "m": sp.Integer(2), "x": x})
    assert out == (sp.Rational(981, 100) + x / 2) * sp.cos(x)


def test_constants_of_constants_in_any_order():
    got = parse_constants({"k": "l/J", "l": 0.125, "J": "2*h", "h": 0.5})
    assert got == {"k": sp.Rational(1, 8), "l": sp.Rational(1, 8), "J": 1, "h": sp.Rational(1, 2)}


def test_a_spec_may_use_derived_constants():
    spec = {"name": "d", "state": ["p", "v"], "input": ["a"], "A": [[0, 1], [0, "-c"]],
            "B": [[0], ["1/m"]], "R": [[1]], "sampled": ["p"], "free": ["v"],
            "constants": {"c": "b/m", "b": 0.5, "m": 2}}
    model = parse_spec(spec)
    assert model.A[1, 1] == sp.Rational(-1, 4) and model.B[1, 0] == sp.Rational(1, 2)


def test_nonlinear_specs_use_derived_constants_too():
    spec = {"name": "pend", "state": ["th", "w"], "input": ["u"], "R": [[1]],
            "sampled": ["th"], "free": ["w"], "constants": {"k": "g/l", "g": 9.81, "l": 2},
            "nonlinear": {"f": ["w", "-k*sin(th) + u"], "x_op": [0, 0], "u_op": [0]}}
    A, B, _ = jacobians(spec)
    assert A[1, 0] == -sp.Rational(981, 200) and B[1, 0] == 1


def test_nothing_is_executed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for text in ("__import__('os').system('touch pwned')", "exec('1')", "p.__class__"):
        with pytest.raises(SpecError, match="not (an )?allowed"):
            parse_expression(text, "A[0][1]", {"p": sp.Symbol("p")})
    assert not (tmp_path / "pwned").exists()
