"""Stage 1 of the generator: a TOML model spec -> a validated, exact `LinearModel`.

Spec format (all matrices as lists of rows; entries are numbers or expression strings over
the `[constants]` table, e.g. ``"l/J"``, parsed by the whitelist of `kinorrt.codegen.expr` (numbers,
names, ``+ - * / **``, parentheses, sin cos tan exp log sqrt abs ...; nothing is executed);
floats are read as the exact decimal they print as, so ``9.81`` is ``981/100``)::

    name = "double_integrator_2d"
    state = ["px", "py", "vx", "vy"]     # state names, n of them
    input = ["ax", "ay"]                 # input names, m of them
    A = [[0,0,1,0], ...]                 # n x n
    B = [[0,0], ...]                     # n x m
    c = [0,0,0,0]                        # optional drift, default 0
    R = [[1,0],[0,1]]                    # m x m, symmetric positive definite
    S = [[...]]                          # optional, free-part size, symmetric PSD
    sampled = ["px", "py"]               # x1: names or indices
    free = ["vx", "vy"]                  # x2: the rest, each state exactly once
    [constants]                          # optional named numbers or expressions
    g = 9.81                             # a constant may use others: k = "l/J" (no cycles)
    [bounds]                             # optional, for the planner
    state_lower = [..]; state_upper = [..]; input_lower = [..]; input_upper = [..]
    # use "-inf"/"inf" for an unbounded component
    [ktable]                             # optional: certified K(t) tables (codegen/ktable.py)
    t_lo = 2.0; t_hi = 1e4               # optional range in s (default ktable.default_range)
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

from kinorrt.codegen.exact import number as _number
from kinorrt.codegen.exact import parse_constants, parse_exact  # noqa: F401 - re-exported
from kinorrt.codegen.nonlinear import linearize
from kinorrt.errors import SpecError
from kinorrt.steering.artifacts import normalized_hash

KNOWN_KEYS = {"name", "description", "state", "input", "A", "B", "c", "R", "S", "sampled",
              "free", "constants", "bounds", "nonlinear", "ktable"}
BOUND_KEYS = {"state_lower", "state_upper", "input_lower", "input_upper"}


@dataclass(frozen=True)
class LinearModel:
    """A validated linear model with exact rational matrices (SymPy)."""
    name: str
    description: str
    state: tuple[str, ...]
    input: tuple[str, ...]
    A: sp.Matrix
    B: sp.Matrix
    c: sp.Matrix
    R: sp.Matrix
    S: sp.Matrix | None
    sampled: tuple[int, ...]
    free: tuple[int, ...]
    bounds: dict          # name -> tuple of floats (inf allowed), only keys given
    nonlinear: dict | None  # raw [nonlinear] table, interpreted by kinorrt.codegen.nonlinear
    spec_hash: str
    ktable: dict | None = None  # [ktable]: {"t_lo"?, "t_hi"?} floats, or None (no tables)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def nilpotent(self) -> bool:
        return (self.A ** self.n).is_zero_matrix


def _matrix(raw, field: str, rows: int | None, cols: int | None, constants) -> sp.Matrix:
    if not isinstance(raw, list) or not raw or not all(isinstance(r, list) for r in raw):
        raise SpecError(field, f"expected a list of rows (a matrix), got {raw!r}")
    widths = {len(r) for r in raw}
    if len(widths) != 1:
        raise SpecError(field, f"rows have different lengths {sorted(widths)}")
    shape = (len(raw), widths.pop())
    want = (rows if rows is not None else shape[0], cols if cols is not None else shape[1])
    if shape != want:
        raise SpecError(field, f"expected shape {want[0]}x{want[1]}, got {shape[0]}x{shape[1]}")
    return sp.Matrix([[_number(v, f"{field}[{i}][{j}]", constants) for j, v in enumerate(r)]
                      for i, r in enumerate(raw)])


def _vector(raw, field: str, n: int, constants) -> sp.Matrix:
    if not isinstance(raw, list) or len(raw) != n:
        raise SpecError(field, f"expected a list of {n} numbers, got {raw!r}")
    return sp.Matrix([_number(v, f"{field}[{i}]", constants) for i, v in enumerate(raw)])


def _names(raw, field: str) -> tuple[str, ...]:
    if not isinstance(raw, list) or not raw or not all(isinstance(s, str) for s in raw):
        raise SpecError(field, f"expected a non-empty list of names, got {raw!r}")
    if len(set(raw)) != len(raw):
        raise SpecError(field, f"names must be distinct, got {raw!r}")
    return tuple(raw)


def _indices(raw, field: str, names: tuple[str, ...]) -> tuple[int, ...]:
    if not isinstance(raw, list):
        raise SpecError(field, f"expected a list of state names or indices, got {raw!r}")
    out = []
    for item in raw:
        if isinstance(item, str) and item in names:
            out.append(names.index(item))
        elif isinstance(item, int) and not isinstance(item, bool) and 0 <= item < len(names):
            out.append(item)
        else:
            raise SpecError(field, f"{item!r} is not a state name ({', '.join(names)}) "
                                   f"or an index in 0..{len(names) - 1}")
    return tuple(out)


def _bound(v, field: str) -> float:
    """A bound: a number, or the string "inf" / "-inf" (never NaN)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise SpecError(field, f"expected a number or 'inf'/'-inf', got {v!r}")
    if isinstance(v, str) and v.strip().lower() not in ("inf", "-inf", "+inf"):
        raise SpecError(field, f"expected a number or 'inf'/'-inf', got {v!r}")
    out = float(v)
    if math.isnan(out):
        raise SpecError(field, f"expected a number or 'inf'/'-inf', got {v!r}")
    return out


def _bounds(raw, n: int, m: int) -> dict:
    if not isinstance(raw, dict):
        raise SpecError("bounds", f"expected a table, got {raw!r}")
    unknown = set(raw) - BOUND_KEYS
    if unknown:
        raise SpecError("bounds", f"unknown key(s) {sorted(unknown)}; known: {sorted(BOUND_KEYS)}")
    out = {}
    for key, value in raw.items():
        size = n if key.startswith("state") else m
        if not isinstance(value, list) or len(value) != size:
            raise SpecError(f"bounds.{key}", f"expected a list of {size} numbers, got {value!r}")
        out[key] = tuple(_bound(v, f"bounds.{key}[{i}]") for i, v in enumerate(value))
    for lo, hi in (("state_lower", "state_upper"), ("input_lower", "input_upper")):
        if lo in out and hi in out and any(a > b for a, b in zip(out[lo], out[hi])):
            raise SpecError(f"bounds.{lo}", f"lower bound exceeds upper bound in {hi}")
    return out


def _check_psd(M: sp.Matrix, field: str, strict: bool) -> None:
    if M != M.T:
        raise SpecError(field, "expected a symmetric matrix")
    ok = M.is_positive_definite if strict else M.is_positive_semidefinite
    if not ok:
        kind = "positive definite" if strict else "positive semi-definite"
        eig = min(complex(e).real for e in M.evalf().eigenvals())
        raise SpecError(field, f"expected a symmetric {kind} matrix, smallest eigenvalue {eig:g}")


def parse_spec(raw: dict) -> LinearModel:
    """Validate a spec table (already parsed from TOML) into a `LinearModel`."""
    if not isinstance(raw, dict):
        raise SpecError("spec", "expected a TOML table")
    unknown = set(raw) - KNOWN_KEYS
    if unknown:
        raise SpecError("spec", f"unknown key(s) {sorted(unknown)}; known: {sorted(KNOWN_KEYS)}")
    hashed = raw
    if "nonlinear" in raw:
        raw = linearize(raw)                       # fills A, B, c
    for key in ("name", "state", "input", "A", "B", "R", "sampled", "free"):
        if key not in raw:
            raise SpecError(key, "required key is missing")
    name = raw["name"]
    if not isinstance(name, str) or not name.isidentifier():
        raise SpecError("name", f"expected an identifier (letters, digits, _), got {name!r}")
    state = _names(raw["state"], "state")
    inputs = _names(raw["input"], "input")
    constants = parse_constants(raw.get("constants"), state + inputs)
    n, m = len(state), len(inputs)
    A = _matrix(raw["A"], "A", n, n, constants)
    B = _matrix(raw["B"], "B", n, m, constants)
    c = _vector(raw.get("c", [0] * n), "c", n, constants)
    R = _matrix(raw["R"], "R", m, m, constants)
    _check_psd(R, "R", strict=True)
    sampled = _indices(raw["sampled"], "sampled", state)
    free = _indices(raw["free"], "free", state)
    if not sampled:
        raise SpecError("sampled", "expected at least one sampled state component")
    every = sorted(sampled + free)
    if every != list(range(n)):
        dup = sorted({i for i in every if every.count(i) > 1})
        missing = sorted(set(range(n)) - set(every))
        raise SpecError("free", "sampled and free must cover every state exactly once; "
                                f"repeated {[state[i] for i in dup]}, "
                                f"missing {[state[i] for i in missing]}")
    S = None
    if "S" in raw:
        S = _matrix(raw["S"], "S", len(free), len(free), constants)
        _check_psd(S, "S", strict=False)
    ctrb = sp.Matrix.hstack(*[A ** k * B for k in range(n)])
    rank = ctrb.rank()
    if rank < n:
        raise SpecError("A, B", f"(A, B) is not controllable: the controllability matrix has "
                                f"rank {rank}, expected {n}")
    bounds = _bounds(raw.get("bounds", {}), n, m)
    ktable = _ktable(hashed.get("ktable"))
    return LinearModel(name=name, description=str(raw.get("description", "")), state=state,
                       input=inputs, A=A, B=B, c=c, R=R, S=S, sampled=sampled, free=free,
                       bounds=bounds, nonlinear=raw.get("nonlinear"),
                       spec_hash=normalized_hash(hashed), ktable=ktable)


def _ktable(raw) -> dict | None:
    """The optional [ktable] table: {} or t_lo / t_hi, positive, t_lo < t_hi."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise SpecError("ktable", f"expected a table, got {raw!r}")
    unknown = set(raw) - {"t_lo", "t_hi"}
    if unknown:
        raise SpecError("ktable", f"unknown key(s) {sorted(unknown)}; known: ['t_hi', 't_lo']")
    out = {}
    for key, value in raw.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or value <= 0:
            raise SpecError(f"ktable.{key}", f"expected a positive number of seconds, got {value!r}")
        out[key] = float(value)
    if "t_lo" in out and "t_hi" in out and out["t_lo"] >= out["t_hi"]:
        raise SpecError("ktable.t_hi", f"expected t_hi > t_lo = {out['t_lo']}, got {out['t_hi']}")
    return out


def load_spec(path: str | Path) -> LinearModel:
    """Read and validate a TOML spec file."""
    path = Path(path)
    if path.is_dir():
        raise SpecError("spec", f"{path} is a folder; expected a TOML spec file")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError("spec", f"file not found: {path}") from None
    except UnicodeDecodeError:
        raise SpecError("spec", f"{path} is not a text (UTF-8) TOML file") from None
    except OSError as exc:
        raise SpecError("spec", f"cannot read {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError("spec", f"{path} is not valid TOML: {exc}") from None
    return parse_spec(raw)
