"""The model facts of a generated artifact, recomputed from its (hashed) ``spec.toml`` without
sympy: `kinorrt.steering.artifacts.verify` compares them with the manifest's ``model`` entry,
which the planner's bounds, costs and ``--refine`` use but which no file hash covers.

Spec entries are numbers or expression strings over ``[constants]``; they are evaluated here
by a small whitelist over `ast` (numbers, names, ``+ - * / **``, unary minus, parentheses and
the functions of `FUNCTIONS`), exactly as `fractions.Fraction` where the expression is
rational, else in double precision. This mirrors `kinorrt.codegen.expr` (which builds SymPy values)
for the subset that reaches numbers; anything it cannot evaluate is an ArtifactError.
"""
from __future__ import annotations

import ast
import warnings
import math
from fractions import Fraction

FUNCTIONS = {"sin": math.sin, "cos": math.cos, "tan": math.tan, "exp": math.exp,
             "log": math.log, "sqrt": math.sqrt, "abs": abs, "asin": math.asin,
             "acos": math.acos, "atan": math.atan, "atan2": math.atan2, "sinh": math.sinh,
             "cosh": math.cosh, "tanh": math.tanh,
             "sign": lambda v: (v > 0) - (v < 0)}
MAX_EXPONENT = 64
MAX_LENGTH = 2000


class SpecValueError(ValueError):
    """An entry of spec.toml that this evaluator cannot turn into a number."""


def _number(text: str, node: ast.Constant) -> Fraction:
    v = node.value
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SpecValueError(f"{text!r}: {v!r} is not a number")
    if isinstance(v, int):
        return Fraction(v)
    src = (ast.get_source_segment(text, node) or repr(v)).replace("_", "")
    if len(src) > 80:
        raise SpecValueError(f"{text!r}: literal too long")
    return Fraction(src)


def evaluate(value, names: dict) -> Fraction | float:
    """A spec entry (int, float or expression string) -> Fraction (exact) or float."""
    if isinstance(value, bool):
        raise SpecValueError(f"{value!r} is not a number")
    if isinstance(value, int):
        return Fraction(value)
    if isinstance(value, float):
        return Fraction(repr(value)) if math.isfinite(value) else value
    if not isinstance(value, str) or len(value) > MAX_LENGTH:
        raise SpecValueError(f"{value!r} is not a number or expression")
    text = value.strip()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tree = ast.parse(text, mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        raise SpecValueError(f"{value!r} is not an expression") from None

    def ev(node):
        if isinstance(node, ast.Constant):
            return _number(text, node)
        if isinstance(node, ast.Name):
            if node.id == "pi" and "pi" not in names:
                return math.pi
            if node.id not in names:
                raise SpecValueError(f"{value!r}: unknown name {node.id!r}")
            return names[node.id]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = ev(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult,
                                                                ast.Div, ast.Pow)):
            a, b = ev(node.left), ev(node.right)
            if isinstance(node.op, ast.Add):
                return a + b
            if isinstance(node.op, ast.Sub):
                return a - b
            if isinstance(node.op, ast.Mult):
                return a * b
            if isinstance(node.op, ast.Div):
                if b == 0:
                    raise SpecValueError(f"{value!r}: division by zero")
                return a / b
            if abs(b) > MAX_EXPONENT:
                raise SpecValueError(f"{value!r}: exponent out of range")
            if isinstance(b, Fraction) and b.denominator == 1 and isinstance(a, Fraction):
                if a == 0 and b < 0:
                    raise SpecValueError(f"{value!r}: division by zero")
                return a ** int(b)
            return float(a) ** float(b)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
                node.func.id in FUNCTIONS and not node.keywords:
            return float(FUNCTIONS[node.func.id](*[float(ev(a)) for a in node.args]))
        raise SpecValueError(f"{value!r}: {type(node).__name__} is not allowed")

    try:
        out = ev(tree.body)
    except (RecursionError, OverflowError, ValueError, TypeError, ZeroDivisionError) as exc:
        raise SpecValueError(f"{value!r}: {exc}") from None
    if isinstance(out, complex):
        raise SpecValueError(f"{value!r} is not real")
    return out


def constants(raw) -> dict:
    """The [constants] table, each constant after the ones it uses (as kinorrt.codegen.spec does)."""
    raw = dict(raw or {})
    done: dict = {}
    for _ in range(len(raw) + 1):
        progress = False
        for k, v in raw.items():
            if k in done:
                continue
            try:
                done[k] = evaluate(v, done)
                progress = True
            except SpecValueError:
                pass
        if not progress:
            break
    missing = sorted(set(raw) - set(done))
    if missing:
        raise SpecValueError(f"constants {missing} cannot be evaluated")
    return done


def _matrix(rows, names) -> list[list]:
    return [[evaluate(v, names) for v in row] for row in rows]


def _index(items, state) -> list[int]:
    return [state.index(i) if isinstance(i, str) else int(i) for i in items]


def _bound(v) -> float:
    return float(v)


def _nilpotent(A) -> bool:
    """A ** n == 0, exactly, with sparse rows (the models' A are mostly zeros)."""
    n = len(A)
    rows = [{j: v for j, v in enumerate(row) if v != 0} for row in A]
    P = rows
    for _ in range(n - 1):
        P = [_row_times(r, rows) for r in P]
        if not any(P):
            return True
    return not any(P)


def _row_times(row: dict, rows: list) -> dict:
    out: dict = {}
    for k, a in row.items():
        for j, b in rows[k].items():
            out[j] = out.get(j, 0) + a * b
    return {j: v for j, v in out.items() if v != 0}


def model_facts(spec: dict) -> dict:
    """The manifest ``model`` entries that follow from the spec alone: name, n, m, state,
    input, sampled, free, R, S, bounds, and (for a linear spec) A, B and c.
    Matrices as lists of floats, as in the manifest."""
    names = constants(spec.get("constants"))
    state, inputs = list(spec["state"]), list(spec["input"])
    n = len(state)
    facts = {"name": spec["name"], "n": n, "m": len(inputs), "state": state, "input": inputs,
             "sampled": _index(spec["sampled"], state), "free": _index(spec["free"], state),
             "R": _matrix(spec["R"], names),
             "S": _matrix(spec["S"], names) if "S" in spec else None,
             "bounds": {k: [_bound(v) for v in vals]
                        for k, vals in sorted((spec.get("bounds") or {}).items())}}
    if "nonlinear" not in spec:
        facts["A"] = _matrix(spec["A"], names)
        facts["B"] = _matrix(spec["B"], names)
        facts["c"] = [evaluate(v, names) for v in spec.get("c", [0] * n)]
    return facts


def nilpotent(A) -> bool | None:
    """Whether A ** n == 0, exactly (entries as Fractions; a float is taken at its exact
    binary value, so structural zeros stay zeros); None if an entry is not finite."""
    try:
        return _nilpotent([[Fraction(v) for v in row] for row in A])
    except (TypeError, ValueError, OverflowError):
        return None


def same(a, b, rtol: float = 1e-12) -> bool:
    """Structural equality of manifest values, numbers within rtol (both as floats)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k], rtol) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y, rtol) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str) \
            or a is None or b is None:
        return a == b
    try:
        x, y = float(a), float(b)
    except (TypeError, ValueError, OverflowError):
        return False
    if math.isinf(x) or math.isinf(y):
        return x == y
    return abs(x - y) <= rtol * max(abs(x), abs(y), 1e-300) or x == y
