"""Parsing helpers of problem files (see `kinorrt.problem.load` for the format).

Values checked one by one with a `ProblemError` naming the field: numbers (with "inf" where
allowed), vectors, tables with known and required keys; then the pieces built from them:
obstacles, the position indices, the sampling box, the model's default bounds and the world.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.errors import GeometryError, ProblemError, checked_table
from kinorrt.world.geometry import Box, Sphere, World
from kinorrt.world.polytope import Polytope

BOUND_KEYS = ("state_lower", "state_upper", "input_lower", "input_upper")


def number(value, field: str, allow_inf: bool = False) -> float:
    """One number from a file: int/float, or "inf"/"-inf" when allow_inf. No bools, no NaN."""
    if isinstance(value, str) and allow_inf and value.strip().lower() in ("inf", "+inf", "-inf"):
        return float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        form = "a number or 'inf'/'-inf'" if allow_inf else "a number"
        raise ProblemError(field, f"expected {form}, got {value!r}")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ProblemError(field, f"expected a finite number, got {value!r}")
    return v


def vector(raw, field: str, size: int | None = None, allow_inf: bool = False) -> np.ndarray:
    """A list of numbers of the given length (any length when size is None)."""
    if not isinstance(raw, (list, tuple)) or (size is not None and len(raw) != size):
        what = f"a list of {size} numbers" if size is not None else "a list of numbers"
        raise ProblemError(field, f"expected {what}, got {raw!r}")
    return np.array([number(v, f"{field}[{i}]", allow_inf) for i, v in enumerate(raw)])


def table(raw, field: str, known: set[str], required: tuple[str, ...] = (),
          prefix: str | None = None) -> dict:
    """A dict with only known keys and all required ones (named prefix.key; prefix defaults
    to field, "" names them bare): `kinorrt.errors.checked_table` raising ProblemError."""
    return checked_table(raw, field, known, required, ProblemError, prefix)


def _model_bounds(info, n: int, m: int) -> dict:
    given = getattr(info, "bounds", None) or {}
    out = {}
    for key in BOUND_KEYS:
        size = n if key.startswith("state") else m
        default = -math.inf if key.endswith("lower") else math.inf
        out[key] = np.asarray(given.get(key, np.full(size, default)), float)
    return out


def build_world(lower, upper, obstacles, robot_radius: float):
    """The problem's `kinorrt.world.geometry.World`."""
    return World(lower, upper, obstacles=tuple(obstacles), robot_radius=robot_radius)


def _obstacle(raw, field: str, d: int):
    kind = raw.get("type") if isinstance(raw, dict) else None
    if kind == "sphere":
        raw = table(raw, field, {"type", "center", "centre", "radius"}, ("radius",))
        key = "center" if "center" in raw else "centre"
        if key not in raw:
            raise ProblemError(f"{field}.center", "required key is missing")
        r = number(raw["radius"], f"{field}.radius")
        if r <= 0:
            raise ProblemError(f"{field}.radius", f"expected a positive number, got {r}")
        return Sphere(vector(raw[key], f"{field}.{key}", d), r)
    if kind == "box":
        raw = table(raw, field, {"type", "lo", "hi", "center", "centre", "size"})
        if "lo" in raw or "hi" in raw:
            lo, hi = (vector(raw.get(k), f"{field}.{k}", d) for k in ("lo", "hi"))
        else:
            key = "center" if "center" in raw else "centre"
            c = vector(raw.get(key), f"{field}.{key}", d)
            size = vector(raw.get("size"), f"{field}.size", d)
            lo, hi = c - size / 2, c + size / 2
        if np.any(lo >= hi):
            raise ProblemError(field, f"expected lo < hi in every axis, got {lo} / {hi}")
        return Box(lo, hi)
    if kind in ("polygon", "polytope"):
        return _polytope(raw, field, d, kind)
    raise ProblemError(f"{field}.type", "expected 'sphere', 'box', 'polygon' or 'polytope', "
                       f"got {kind!r}")


def _rows(raw, field: str, cols: int) -> list:
    """A non-empty list of lists of ``cols`` numbers."""
    if not isinstance(raw, list) or not raw:
        raise ProblemError(field, f"expected a list of points (lists of {cols} numbers), got "
                           f"{raw!r}")
    return [vector(r, f"{field}[{i}]", cols).tolist() for i, r in enumerate(raw)]


def _polytope(raw, field: str, d: int, kind: str) -> Polytope:
    """A polygon (2-D, ``vertices`` in order around it) or a polytope (``vertices`` in convex
    position, or half-spaces ``A`` (rows of d numbers) and ``b``: A p <= b)."""
    if kind == "polygon":
        raw = table(raw, field, {"type", "vertices"}, ("vertices",))
        if d != 2:
            raise ProblemError(f"{field}.type", f"expected 'polytope' in a {d}-D domain "
                               "(a polygon is 2-D)")
    else:
        raw = table(raw, field, {"type", "vertices", "A", "b"})
        given = [k for k in ("vertices", "A") if k in raw]
        if len(given) != 1 or ("A" in raw) != ("b" in raw):
            raise ProblemError(field, "expected either vertices = [[...], ...] or half-spaces "
                               f"A = [[...], ...] with b = [...], got keys {sorted(raw)}")
    try:
        if "vertices" in raw:
            return Polytope.from_vertices(_rows(raw["vertices"], f"{field}.vertices", d),
                                          f"{field}.vertices")
        A = _rows(raw["A"], f"{field}.A", d)
        return Polytope(A, vector(raw["b"], f"{field}.b", len(A)))
    except GeometryError as e:
        where = e.field.replace("polytope", field, 1) if e.field.startswith("polytope") \
            else e.field
        raise ProblemError(where, e.detail) from None


def _position(raw, d: int, names: tuple[str, ...]) -> np.ndarray:
    if raw is None:
        return np.arange(d)
    if not isinstance(raw, list) or len(raw) != d:
        raise ProblemError("position", f"expected {d} state indices or names (one per domain "
                                       f"axis), got {raw!r}")
    out = []
    for item in raw:
        if isinstance(item, str) and item in names:
            out.append(names.index(item))
        elif isinstance(item, int) and not isinstance(item, bool) and 0 <= item < len(names):
            out.append(item)
        else:
            raise ProblemError("position", f"{item!r} is not a state name ({', '.join(names)}) "
                                           f"or an index in 0..{len(names) - 1}")
    return np.array(out, int)

def _sampling(raw, n: int, position, lower, upper, state_lo, state_hi, names) -> tuple:
    raw = table(raw if raw is not None else {}, "sampling", {"lower", "upper"})
    rest = np.setdiff1d(np.arange(n), position)
    out = []
    for key, dom, bound in (("lower", lower, state_lo), ("upper", upper, state_hi)):
        vals = np.array(bound, float)
        vals[position] = dom
        if key in raw:
            size = len(raw[key]) if isinstance(raw[key], list) else -1
            if size == n:
                vals = vector(raw[key], f"sampling.{key}", n)
            elif size == len(rest):
                vals[rest] = vector(raw[key], f"sampling.{key}", len(rest))
            else:
                raise ProblemError(f"sampling.{key}", f"expected {n} numbers (every state) or "
                                   f"{len(rest)} (the non-position components "
                                   f"{[names[i] for i in rest]}), got {raw[key]!r}")
        bad = [names[i] for i in range(n) if not math.isfinite(vals[i])]
        if bad:
            raise ProblemError(f"sampling.{key}", f"required (finite) for {bad}: give "
                               f"{len(rest)} numbers for {[names[i] for i in rest]}")
        out.append(vals)
    return tuple(out)
