"""Generate a model from arrays, without writing a spec file by hand.

    from kinorrt.codegen.api import generate_model, from_statespace
    folder = generate_model("my_di", A, B, R, sampled=[0, 1], out="generated/my_di")
    model = kinorrt.load_model(folder)

`generate_model` writes the spec TOML that the arrays stand for (state and input names,
A, B, c, R, S, the partition, bounds) into the output folder's `spec.toml` through the
ordinary pipeline (`kinorrt.codegen.pipeline.generate`: validate, derive, emit, write), so the result
is the same artifact `kinorrt codegen` makes from that TOML. Numbers are read exactly as the
decimals they print as (``0.1`` is ``1/10``), like spec files. `from_statespace` takes a
python-control ``StateSpace`` (continuous time; its A and B, its state and input labels).
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from kinorrt.codegen.pipeline import generate
from kinorrt.errors import SpecError
from kinorrt.steering.model import load_model

BOUND_KEYS = ("state_lower", "state_upper", "input_lower", "input_upper")


def _num(v, field: str, allow_inf: bool = False) -> str:
    if isinstance(v, (bool, np.bool_)):
        raise SpecError(field, f"expected a number, got {v!r}")
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise SpecError(field, f"expected a number, got {v!r}") from None
    if math.isinf(f) and allow_inf:
        return '"inf"' if f > 0 else '"-inf"'
    if not math.isfinite(f):
        raise SpecError(field, f"expected a finite number, got {f}")
    return repr(f)


def _matrix(a, field: str, rows: int | None = None, cols: int | None = None) -> str:
    arr = np.asarray(a)
    if arr.ndim != 2 or (rows is not None and arr.shape[0] != rows) or \
            (cols is not None and arr.shape[1] != cols):
        raise SpecError(field, f"expected a {rows if rows is not None else 'k'}x"
                               f"{cols if cols is not None else 'k'} array, got shape "
                               f"{arr.shape}")
    return "[" + ", ".join("[" + ", ".join(_num(v, field) for v in row) + "]"
                           for row in arr.tolist()) + "]"


def _vector(a, field: str, size: int, allow_inf: bool = False) -> str:
    arr = np.asarray(a).reshape(-1) if np.ndim(a) else np.asarray([a])
    if arr.shape != (size,):
        raise SpecError(field, f"expected {size} numbers, got shape {np.shape(a)}")
    return "[" + ", ".join(_num(v, field, allow_inf) for v in arr.tolist()) + "]"


def _names(names, default: str, size: int, field: str) -> list[str]:
    names = [f"{default}{i}" for i in range(size)] if names is None else [str(s) for s in names]
    if len(names) != size:
        raise SpecError(field, f"expected {size} names, got {len(names)}")
    return names


def _part(part, names: list[str], field: str) -> list[str]:
    out = []
    for p in part:
        if isinstance(p, (int, np.integer)) and not isinstance(p, bool):
            if not 0 <= int(p) < len(names):
                raise SpecError(field, f"index {p} is out of range 0..{len(names) - 1}")
            out.append(names[int(p)])
        else:
            out.append(str(p))
    return out


def _quote(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def spec_text(name: str, A, B, R, *, sampled, free=None, c=None, S=None, state=None,
              input=None, bounds=None, description: str = "") -> str:
    """The spec TOML of the arrays (see the module docstring); validated by the pipeline."""
    A = np.asarray(A)
    n = A.shape[0] if A.ndim == 2 else 0
    Bm = np.asarray(B)
    m = Bm.shape[1] if Bm.ndim == 2 else 0
    state = _names(state, "x", n, "state")
    inputs = _names(input, "u", m, "input")
    sampled = _part(sampled, state, "sampled")
    free = [s for s in state if s not in sampled] if free is None else _part(free, state, "free")
    lines = [f"name = {_quote(name)}"]
    if description:
        lines.append(f"description = {_quote(description)}")
    lines += [f"state = [{', '.join(map(_quote, state))}]",
              f"input = [{', '.join(map(_quote, inputs))}]",
              f"A = {_matrix(A, 'A', n, n)}", f"B = {_matrix(B, 'B', n, m)}"]
    if c is not None:
        lines.append(f"c = {_vector(c, 'c', n)}")
    lines.append(f"R = {_matrix(R, 'R', m, m)}")
    if S is not None:
        lines.append(f"S = {_matrix(S, 'S', len(free), len(free))}")
    lines += [f"sampled = [{', '.join(map(_quote, sampled))}]",
              f"free = [{', '.join(map(_quote, free))}]"]
    if bounds:
        unknown = set(bounds) - set(BOUND_KEYS)
        if unknown:
            raise SpecError("bounds", f"unknown key(s) {sorted(unknown)}; known: "
                                      f"{list(BOUND_KEYS)}")
        lines.append("[bounds]")
        for key in BOUND_KEYS:
            if key in bounds:
                size = n if key.startswith("state") else m
                lines.append(f"{key} = {_vector(bounds[key], f'bounds.{key}', size, True)}")
    return "\n".join(lines) + "\n"


def generate_model(name: str, A, B, R, *, sampled, free=None, c=None, S=None, state=None,
                   input=None, bounds=None, description: str = "", out=None,
                   compile: bool = True) -> Path:
    """Generate the steering of x' = A x + B u + c with control weight R (and terminal
    penalty S on the free part) into `out` (default generated/<name>/); returns the folder.

    sampled / free: state indices or names (free defaults to the rest); state / input: names
    (default x0.., u0..); bounds: dict of state_lower/upper, input_lower/upper (inf allowed).
    compile: also build the C now (else on first load). Bad arrays raise SpecError naming
    the field."""
    text = spec_text(name, A, B, R, sampled=sampled, free=free, c=c, S=S, state=state,
                     input=input, bounds=bounds, description=description)
    with tempfile.TemporaryDirectory(prefix="kinorrt-spec-") as tmp:
        path = Path(tmp) / f"{name}.toml"
        path.write_text(text)
        _, folder = generate(path, out)
    if compile:
        load_model(folder)
    return Path(folder)


def from_statespace(sys, name: str, R, *, sampled, free=None, S=None, bounds=None,
                    description: str = "", out=None, compile: bool = True) -> Path:
    """`generate_model` from a python-control ``StateSpace`` (continuous time): its A and B,
    and its state and input labels as names."""
    dt = getattr(sys, "dt", None)
    if not hasattr(sys, "A") or not hasattr(sys, "B"):
        raise SpecError("sys", f"expected a python-control StateSpace, got {type(sys).__name__}")
    if dt not in (0, None):
        raise SpecError("sys", f"expected a continuous-time system (dt = 0), got dt = {dt}")
    state = getattr(sys, "state_labels", None)
    inputs = getattr(sys, "input_labels", None)
    return generate_model(name, np.asarray(sys.A, float), np.asarray(sys.B, float), R,
                          sampled=sampled, free=free, S=S, state=state, input=inputs,
                          bounds=bounds, description=description, out=out, compile=compile)
