"""Nonlinear model specs: linearize `[nonlinear]` dynamics and emit the NLP steering artifacts.

A spec may replace `A`, `B`, `c` by a `[nonlinear]` table::

    [nonlinear]
    f = ["vx", "(g + uf/m)*cos(rx)*sin(ry)", ...]   # n expressions over state, input, constants
    x_op = [0, 0, ...]                               # operating point, n numbers or expressions
    u_op = [0, 0, 0]                                 # m numbers or expressions
    intervals = 30                                   # optional: NLP shooting intervals N
    substeps = 2                                     # optional: RK4 steps per interval

`linearize(raw)` fills in `A`, `B`, `c` (exact where SymPy can keep them exact) so the linear
pipeline runs unchanged; `nlp_artifacts(raw)` returns the files the runtime NLP
(`kinorrt.nlp.solver.load_nlp`) reads: a serialized CasADi `f(x, u) -> xdot` and a JSON description.
Numbers follow `kinorrt.codegen.spec`: floats are the exact decimal they print as (9.81 is 981/100).
"""
from __future__ import annotations

import copy
import hashlib
import json
import math

import casadi as ca
import sympy as sp

from kinorrt.codegen.exact import parse_constants, parse_exact
from kinorrt.codegen.translate import UnsupportedFunction, to_casadi
from kinorrt.errors import SpecError
from kinorrt.steering.artifacts import normalized_hash

NONLINEAR_KEYS = {"f", "x_op", "u_op", "intervals", "substeps"}
DERIVED_KEYS = ("A", "B", "c")
F_FILE = "nlp_f.casadi"
JSON_FILE = "nlp.json"
FORMAT = 1
DEFAULT_INTERVALS = 30
DEFAULT_SUBSTEPS = 2

def _names(raw: dict, key: str) -> list[str]:
    names = raw.get(key)
    if not isinstance(names, list) or not names or not all(isinstance(s, str) for s in names):
        raise SpecError(key, f"expected a non-empty list of names, got {names!r}")
    return names


def _model(raw: dict):
    """Validate the [nonlinear] table -> (state symbols, input symbols, f, x_op, u_op)."""
    table = raw.get("nonlinear")
    if not isinstance(table, dict):
        raise SpecError("nonlinear", f"expected a table, got {table!r}")
    unknown = set(table) - NONLINEAR_KEYS
    if unknown:
        raise SpecError("nonlinear", f"unknown key(s) {sorted(unknown)}; "
                                     f"known: {sorted(NONLINEAR_KEYS)}")
    for key in ("f", "x_op", "u_op"):
        if key not in table:
            raise SpecError(f"nonlinear.{key}", "required key is missing")
    state, inputs = _names(raw, "state"), _names(raw, "input")
    constants = parse_constants(raw.get("constants"), tuple(state + inputs))
    xs = tuple(sp.Symbol(s, real=True) for s in state)
    us = tuple(sp.Symbol(s, real=True) for s in inputs)
    env = {**{s.name: s for s in xs + us}, **constants}
    n, m = len(xs), len(us)
    for key, size in (("f", n), ("x_op", n), ("u_op", m)):
        if not isinstance(table[key], list) or len(table[key]) != size:
            raise SpecError(f"nonlinear.{key}", f"expected a list of {size} entries (one per "
                                                f"{'state' if size == n else 'input'}), "
                                                f"got {table[key]!r}")
    f = sp.Matrix([parse_exact(e, f"nonlinear.f[{i}]", env) for i, e in enumerate(table["f"])])
    allowed = set(xs + us)
    for i, e in enumerate(f):
        extra = e.free_symbols - allowed
        if extra:
            raise SpecError(f"nonlinear.f[{i}]", f"uses undefined name(s) "
                                                 f"{sorted(str(s) for s in extra)}; expected "
                                                 "state, input or [constants] names")
    ops = []
    for key in ("x_op", "u_op"):
        vals = [parse_exact(v, f"nonlinear.{key}[{i}]", constants)
                for i, v in enumerate(table[key])]
        for i, v in enumerate(vals):
            if v.free_symbols or not v.is_real:
                raise SpecError(f"nonlinear.{key}[{i}]", f"expected a real number, got "
                                                         f"{table[key][i]!r}")
        ops.append(sp.Matrix(vals))
    for key, lo in (("intervals", 1), ("substeps", 1)):
        v = table.get(key, lo)
        if not isinstance(v, int) or isinstance(v, bool) or v < lo:
            raise SpecError(f"nonlinear.{key}", f"expected a positive integer, got {v!r}")
    return xs, us, f, ops[0], ops[1]


def _spec_value(expr: sp.Expr, field: str):
    """An exact SymPy number -> a spec entry (int, or a string such as "981/100")."""
    expr = sp.simplify(expr) if not expr.is_Rational else expr
    if expr.free_symbols or not expr.is_real:
        raise SpecError(field, f"linearization is not a real number: {expr}")
    return int(expr) if expr.is_Integer else str(expr)


def jacobians(raw_spec: dict) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """Exact (A, B, c) of the [nonlinear] f at (x_op, u_op): c = f(op) - A x_op - B u_op."""
    xs, us, f, x_op, u_op = _model(raw_spec)
    at = dict(zip(xs + us, list(x_op) + list(u_op)))
    A = f.jacobian(xs).subs(at)
    B = f.jacobian(us).subs(at)
    c = f.subs(at) - A * x_op - B * u_op
    return A, B, c


def linearize(raw_spec: dict) -> dict:
    """Return a copy of the raw spec with A, B, c filled in from the [nonlinear] table.

    Idempotent: A, B, c already in the spec must equal the derived ones (else SpecError)."""
    A, B, c = jacobians(raw_spec)
    derived = {"A": A, "B": B, "c": c}
    constants = parse_constants(raw_spec.get("constants"))
    for key in (k for k in DERIVED_KEYS if k in raw_spec):
        M = derived[key]
        given = raw_spec[key] if key != "c" else [[v] for v in raw_spec[key]] \
            if isinstance(raw_spec[key], list) else raw_spec[key]
        try:
            same = sp.Matrix([[parse_exact(v, key, constants) for v in row] for row in given]) == M
        except (TypeError, ValueError, SpecError):
            same = False
        if not same:
            raise SpecError(key, f"differs from the Jacobian of nonlinear.f at the operating "
                                 f"point; a spec with a [nonlinear] table should not give "
                                 f"{', '.join(DERIVED_KEYS)} (they are derived)")
    out = copy.deepcopy(raw_spec)
    out["A"] = [[_spec_value(A[i, j], f"A[{i}][{j}]") for j in range(A.cols)]
                for i in range(A.rows)]
    out["B"] = [[_spec_value(B[i, j], f"B[{i}][{j}]") for j in range(B.cols)]
                for i in range(B.rows)]
    out["c"] = [_spec_value(c[i], f"c[{i}]") for i in range(c.rows)]
    return out


def _to_casadi(expr: sp.Expr, env: dict):
    """The generator's translator, with the spec field named in its error."""
    try:
        return to_casadi(expr, env)
    except UnsupportedFunction as exc:
        raise SpecError("nonlinear.f", exc.detail) from None


def casadi_dynamics(raw_spec: dict) -> ca.Function:
    """The CasADi Function f(x, u) -> xdot of the [nonlinear] table (constants numeric)."""
    xs, us, f, _, _ = _model(raw_spec)
    x = ca.SX.sym("x", len(xs))
    u = ca.SX.sym("u", len(us))
    env = {**{s: x[i] for i, s in enumerate(xs)}, **{s: u[i] for i, s in enumerate(us)}}
    xdot = ca.vertcat(*[_to_casadi(e, env) for e in f])
    return ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])


def _floats(M: sp.Matrix) -> list:
    return [[float(M[i, j]) for j in range(M.cols)] for i in range(M.rows)]


def _bound(values) -> list | None:
    """Bounds as JSON: infinite components become null."""
    if values is None:
        return None
    return [v if math.isfinite(v) else None for v in values]


def nlp_artifacts(raw_spec: dict, model) -> dict[str, str]:
    """Files for generated/<name>/: the serialized f and a JSON description (deterministic);
    model is the spec's `kinorrt.codegen.spec.LinearModel` (``parse_spec(raw_spec)``)."""
    table = raw_spec["nonlinear"]
    _, _, _, x_op, u_op = _model(raw_spec)
    text = casadi_dynamics(raw_spec).serialize()
    info = {
        "format": FORMAT,
        "name": model.name,
        "state": list(model.state),
        "input": list(model.input),
        "sampled": list(model.sampled),
        "free": list(model.free),
        "R": _floats(model.R),
        "S": _floats(model.S) if model.S is not None else None,
        "A": _floats(model.A), "B": _floats(model.B), "c": [float(v) for v in model.c],
        "x_op": [float(v) for v in x_op], "u_op": [float(v) for v in u_op],
        "bounds": {k: _bound(model.bounds.get(k)) for k in
                   ("state_lower", "state_upper", "input_lower", "input_upper")},
        "discretisation": {
            "scheme": "multiple shooting, RK4, piecewise-linear control, free tf",
            "intervals": int(table.get("intervals", DEFAULT_INTERVALS)),
            "substeps": int(table.get("substeps", DEFAULT_SUBSTEPS)),
        },
        "function": {"file": F_FILE, "sha256": hashlib.sha256(text.encode()).hexdigest(),
                     "casadi": ca.__version__},
        "spec_hash": normalized_hash(raw_spec),   # of the spec as written, as in manifest.json
    }
    body = ",\n".join(f" {json.dumps(k)}: {json.dumps(info[k], sort_keys=True)}"
                      for k in sorted(info))
    return {F_FILE: text, JSON_FILE: "{\n" + body + "\n}\n"}
