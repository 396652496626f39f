"""Spec expressions -> exact SymPy, by a whitelist over Python's `ast` (never `eval`, never
`sympify` of user text: both execute code).

Accepted: numbers (read exactly: ``9.81`` is 981/100, ``1e-3`` is 1/1000), names given by the
caller (the spec's constants, state and input names), ``pi``, ``+ - * / **``, unary ``+``/``-``,
parentheses, and calls of the functions in `FUNCTIONS`. Everything else (attributes,
subscripts, comparisons, lambdas, strings, ``^``, keywords, ...) is a `SpecError` naming the field.

Sizes are bounded so that no spec can hang the generator: the text length, the digits and
decimal exponent of a literal, the exponent of ``**`` (a number with |p| <= `MAX_EXPONENT`
and a small denominator) and the bit size of every exact intermediate number.
"""
from __future__ import annotations

import ast
import warnings
from fractions import Fraction

import sympy as sp

from kinorrt.errors import SpecError

MAX_LENGTH = 2000          # characters of one expression
MAX_LITERAL_DIGITS = 60    # significant digits of one numeric literal
MAX_DECIMAL_EXPONENT = 400  # |e| in 1e<e> (doubles reach about 1e308)
MAX_EXPONENT = 64          # |p| of an exponent p = a/b in x**p
MAX_EXPONENT_DENOMINATOR = 8
MAX_BITS = 8192            # bit size of any exact rational met while evaluating
MAX_NODES = 2000           # AST nodes of one expression

FUNCTIONS = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "exp": sp.exp, "log": sp.log,
    "sqrt": sp.sqrt, "abs": sp.Abs, "asin": sp.asin, "acos": sp.acos, "atan": sp.atan,
    "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh, "sign": sp.sign,
}
ARITY = {"atan2": 2}
BUILTIN_NAMES = {"pi": sp.pi}
_NODE_NAMES = {ast.Attribute: "attribute access is", ast.Subscript: "subscripts are",
               ast.Compare: "comparisons are", ast.Lambda: "lambdas are", ast.BoolOp: "and/or are",
               ast.IfExp: "conditionals are", ast.JoinedStr: "f-strings are",
               ast.List: "lists are", ast.Tuple: "tuples are", ast.Dict: "dicts are",
               ast.Set: "sets are", ast.NamedExpr: "assignments are",
               ast.Starred: "starred arguments are"}
_ALLOWED_TEXT = "numbers, names, + - * / **, parentheses and " + ", ".join(sorted(FUNCTIONS))


def _err(field: str, text: str, why: str) -> SpecError:
    return SpecError(field, f"cannot use expression {text!r}: {why}; expected {_ALLOWED_TEXT}")


def exact_float(value: float) -> sp.Rational:
    """A finite float as the exact decimal it prints as (9.81 -> 981/100)."""
    f = Fraction(repr(value))
    return sp.Rational(f.numerator, f.denominator)


def _check_bits(value, field: str, text: str):
    if isinstance(value, sp.Rational) and \
            max(int(value.p).bit_length(), int(value.q).bit_length()) > MAX_BITS:
        raise _err(field, text, f"an intermediate number exceeds {MAX_BITS} bits")
    return value


def _literal(node: ast.Constant, field: str, text: str) -> sp.Rational:
    v = node.value
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(field, text, f"the literal {v!r} is not a real number")
    if isinstance(v, int):
        if v.bit_length() > MAX_LITERAL_DIGITS * 10 // 3:
            raise _err(field, text, f"the literal has more than {MAX_LITERAL_DIGITS} digits")
        return sp.Integer(v)
    src = (ast.get_source_segment(text, node) or repr(v)).replace("_", "")
    mantissa, _, exp10 = src.lower().partition("e")
    digits = sum(ch.isdigit() for ch in mantissa)
    if digits > MAX_LITERAL_DIGITS:
        raise _err(field, text, f"the literal has more than {MAX_LITERAL_DIGITS} digits")
    if exp10 and abs(int(exp10)) > MAX_DECIMAL_EXPONENT:
        raise _err(field, text, f"the literal's exponent exceeds {MAX_DECIMAL_EXPONENT}")
    f = Fraction(src)
    return sp.Rational(f.numerator, f.denominator)


def _short(value) -> str:
    text = str(value)
    return text if len(text) <= 24 else f"{text[:10]}...({len(text)} characters)"


def _exponent(value, field: str, text: str) -> sp.Rational:
    if not isinstance(value, sp.Rational):
        raise _err(field, text, "an exponent must be a number (a rational such as 2 or 1/2)")
    if abs(value) > MAX_EXPONENT or value.q > MAX_EXPONENT_DENOMINATOR:
        raise _err(field, text, f"the exponent {_short(value)} is out of range "
                                f"(|p| <= {MAX_EXPONENT}, denominator <= "
                                f"{MAX_EXPONENT_DENOMINATOR})")
    return value


def _power(base, ex: sp.Rational, field: str, text: str):
    if isinstance(base, sp.Rational):
        bits = max(int(base.p).bit_length(), int(base.q).bit_length())
        if bits * abs(ex) > MAX_BITS:
            raise _err(field, text, f"{_short(base)}**{_short(ex)} exceeds {MAX_BITS} bits")
        if base == 0 and ex < 0:
            raise _err(field, text, "division by zero")
    return base ** ex


def names_in(text: str, field: str) -> set[str]:
    """The bare names an expression string uses (function names excluded); SpecError if the
    text is not an expression."""
    tree = _parse(text, field)
    called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and id(n) not in called}


def _parse(text: str, field: str) -> ast.Expression:
    if len(text) > MAX_LENGTH:
        raise _err(field, text[:40] + "...", f"longer than {MAX_LENGTH} characters")
    if "^" in text:
        raise _err(field, text, "'^' is not a power; write '**'")
    try:
        with warnings.catch_warnings():     # "1if x" and the like: a SyntaxWarning
            warnings.simplefilter("ignore")
            tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as exc:
        msg = getattr(exc, "msg", None) or type(exc).__name__
        raise _err(field, text, f"not an expression ({msg})") from None
    if sum(1 for _ in ast.walk(tree)) > MAX_NODES:
        raise _err(field, text, f"more than {MAX_NODES} terms")
    return tree


def parse_expression(text: str, field: str, names: dict) -> sp.Expr:
    """Parse one spec expression string exactly; `names` maps the allowed names to SymPy
    values or symbols. Raises SpecError(field, ...) for anything outside the whitelist."""
    if not isinstance(text, str):
        raise SpecError(field, f"expected an expression string, got {type(text).__name__}")
    tree = _parse(text, field)
    src = text.strip()
    known = {**BUILTIN_NAMES, **names}

    def ev(node):
        if isinstance(node, ast.Constant):
            return _literal(node, field, src)
        if isinstance(node, ast.Name):
            if node.id not in known:
                listed = ", ".join(sorted(names)) or "none"
                raise SpecError(field, f"expression {text!r} uses undefined constant or name "
                                       f"{node.id!r}; known names: {listed} (define "
                                       "constants in [constants])")
            return known[node.id]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = ev(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Pow):
                base = ev(node.left)
                return _check_bits(_power(base, _exponent(ev(node.right), field, src),
                                          field, src), field, src)
            ops = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
                   ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}
            op = ops.get(type(node.op))
            if op is None:
                raise _err(field, src, f"the operator {type(node.op).__name__} is not allowed")
            a, b = ev(node.left), ev(node.right)
            if isinstance(node.op, ast.Div) and b == 0:
                raise _err(field, src, "division by zero")
            return _check_bits(op(a, b), field, src)
        if isinstance(node, ast.Call):
            fname = node.func.id if isinstance(node.func, ast.Name) else None
            if fname not in FUNCTIONS or node.keywords:
                shown = fname or type(node.func).__name__
                raise _err(field, src, f"{shown}(...) is not an allowed function")
            want = ARITY.get(fname, 1)
            if len(node.args) != want:
                raise _err(field, src, f"{fname} takes {want} argument(s), got {len(node.args)}")
            return FUNCTIONS[fname](*[ev(a) for a in node.args])
        what = _NODE_NAMES.get(type(node), f"{type(node).__name__} is")
        raise _err(field, src, f"{what} not allowed")

    try:
        value = ev(tree.body)
    except RecursionError:
        raise _err(field, src, "nested too deeply") from None
    if not isinstance(value, sp.Basic):
        raise _err(field, src, "not a number or expression")
    if value.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        raise _err(field, src, "the value is not finite")
    return value
