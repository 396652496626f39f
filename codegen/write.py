"""Stages 4-5 of the generator: emitted functions -> file texts -> atomic write.

Files of ``generated/<name>/``:
  ``<name>.c``        CasADi-generated C of every function, plus ``kr_batch_<f>`` loops that
                      evaluate K candidates in one call (the runtime calls them via ctypes);
  ``<name>.casadi``   the same functions serialized (fallback when no C compiler exists);
  ``spec.toml``       the spec the artifact was generated from;
  ``manifest.json``   spec hash, tool versions, model facts, function signatures, file hashes;
  ``ktable_<kind>.npz`` (specs with [ktable]) the certified K(t) tables (codegen/ktable.py),
                      the one binary file kind (bytes, hashed as written).
Everything is deterministic: no timestamps, no absolute paths, sorted keys.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from kinorrt.codegen import walk, walk_cells_c
from kinorrt.codegen.emit import Emitted
from kinorrt.codegen.spec import LinearModel

FORMAT_VERSION = 1
ORDER = ("fixed_cost", "fixed_opt", "pff_cost", "pff_opt", "pffs_cost", "pffs_opt", "traj",
         "poly")


def _ordered(functions: dict) -> list[tuple[str, ca.Function]]:
    return [(k, functions[k]) for k in ORDER if k in functions] + \
        sorted((k, f) for k, f in functions.items() if k not in ORDER)


def signature(fn: ca.Function) -> dict:
    return {"inputs": [[fn.name_in(i), fn.size1_in(i), fn.size2_in(i)]
                       for i in range(fn.n_in())],
            "outputs": [[fn.name_out(i), fn.size1_out(i), fn.size2_out(i)]
                        for i in range(fn.n_out())],
            "work": [int(fn.sz_arg()), int(fn.sz_res()), int(fn.sz_iw()), int(fn.sz_w())]}


def _batch_wrapper(name: str, fn: ca.Function) -> str:
    sz_arg, sz_res, sz_iw, sz_w = (int(fn.sz_arg()), int(fn.sz_res()), int(fn.sz_iw()),
                                   int(fn.sz_w()))
    lines = [f"CASADI_SYMBOL_EXPORT int kr_batch_{name}(casadi_int K, const casadi_real** in, "
             "casadi_real** out) {",
             f"  const casadi_real* arg[{sz_arg + 1}]; casadi_real* res[{sz_res + 1}];",
             f"  static casadi_int iw[{sz_iw + 1}]; static casadi_real w[{sz_w + 1}];",
             "  casadi_int k; int i;",
             f"  for (i = 0; i < {sz_arg + 1}; ++i) arg[i] = 0;",
             f"  for (i = 0; i < {sz_res + 1}; ++i) res[i] = 0;",
             "  for (k = 0; k < K; ++k) {"]
    for i in range(fn.n_in()):
        lines.append(f"    arg[{i}] = in[{i}] + k * {fn.nnz_in(i)};")
    for j in range(fn.n_out()):
        lines.append(f"    res[{j}] = out[{j}] + k * {fn.nnz_out(j)};")
    lines += [f"    if ({name}(arg, res, iw, w, 0)) return 1;", "  }", "  return 0;", "}", ""]
    return "\n".join(lines)


_HELPER = re.compile(r"^((?:casadi_real|casadi_int|void|int) casadi_[a-z0-9_]+\()", re.M)


def _static_helpers(text: str) -> str:
    """CasADi emits its helpers (casadi_fabs, casadi_sq, ...) with external linkage; in a
    -fPIC shared object gcc may then not inline them. Make them static."""
    return _HELPER.sub(r"static \1", text)


def emit_c(model_name: str, emitted: Emitted) -> str:
    """CasADi C code of all functions plus the batch loops, as one text."""
    with tempfile.TemporaryDirectory() as tmp:
        fname = f"{model_name}.c"
        cg = ca.CodeGenerator(fname, {"with_header": False, "casadi_real": "double",
                                      "casadi_int": "long long int"})
        for _, fn in _ordered(emitted.functions):
            cg.add(fn)
        cg.generate(tmp + os.sep)
        text = _static_helpers(Path(tmp, fname).read_text())
    wrappers = "\n".join(_batch_wrapper(k, fn) for k, fn in _ordered(emitted.functions))
    wrappers += walk_cells_c.shared_c(emitted.searches)
    wrappers += "".join(walk.c_text(kind, emitted.functions[f"{kind}_probe"],
                                    emitted.functions[f"{kind}_cost"], params,
                                    emitted.functions[f"{kind}_cost"].size1_in(0),
                                    emitted.functions[f"{kind}_cost"].size1_in(1))
                        for kind, params in sorted(emitted.searches.items()))
    head = "/* kinorrt batch loops: evaluate K candidates, inputs/outputs contiguous per " \
           "candidate. Static work arrays: not reentrant. */\n"
    close = text.rfind("#ifdef __cplusplus")
    return text[:close] + head + wrappers + "\n" + text[close:]


def emit_serialized(emitted: Emitted) -> str:
    ser = ca.StringSerializer()
    names = [k for k, _ in _ordered(emitted.functions)]
    ser.pack(names)
    for _, fn in _ordered(emitted.functions):
        ser.pack(fn)
    return ser.encode()


def _matrix(M) -> list:
    return [[float(v) for v in row] for row in np.array(M.evalf(), dtype=float)] \
        if M is not None else None


def _bytes(v: str | bytes) -> bytes:
    return v if isinstance(v, bytes) else v.encode()


def manifest(model: LinearModel, emitted: Emitted, files: dict[str, str | bytes]) -> str:
    facts = {
        "name": model.name, "description": model.description, "n": model.n, "m": model.m,
        "state": list(model.state), "input": list(model.input),
        "sampled": list(model.sampled), "free": list(model.free),
        "nilpotent": model.nilpotent, "A": _matrix(model.A), "B": _matrix(model.B),
        "c": [float(v) for v in model.c], "R": _matrix(model.R), "S": _matrix(model.S),
        "bounds": {k: list(v) for k, v in sorted(model.bounds.items())},
        "kinds": [k[:-4] for k, _ in _ordered(emitted.functions) if k.endswith("_opt")]
        + [k[:-5] for k, _ in _ordered(emitted.functions)
           if k.endswith("_cost") and k[:-5] in emitted.searches],
        "degrees": emitted.degrees, "poly_degrees": list(emitted.poly_degrees),
    }
    if emitted.searches:
        facts["walk"] = {k: v for k, v in sorted(emitted.searches.items())}
        facts["unstable_rate"] = emitted.unstable_rate
    functions = {k: signature(fn) for k, fn in _ordered(emitted.functions)}
    for kind in emitted.searches:
        functions[f"{kind}_opt"] = walk.signature(kind, emitted.functions[f"{kind}_cost"])
    doc = {
        "format": FORMAT_VERSION,
        "generator": "kinorrt codegen",
        "regenerate": f"kinorrt codegen models/{model.name}.toml",
        "spec_hash": model.spec_hash,
        "versions": {"casadi": ca.__version__, "sympy": sp.__version__},
        "model": facts,
        "functions": dict(sorted(functions.items())),
        "files": {k: hashlib.sha256(_bytes(v)).hexdigest() for k, v in sorted(files.items())},
    }
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def render(model: LinearModel, emitted: Emitted, spec_text: str,
           extra: dict[str, str | bytes] | None = None) -> dict[str, str | bytes]:
    """All files of the artifact as {filename: content}."""
    files = {f"{model.name}.c": emit_c(model.name, emitted),
             f"{model.name}.casadi": emit_serialized(emitted),
             "spec.toml": spec_text}
    files.update(extra or {})
    files["manifest.json"] = manifest(model, emitted, files)
    return files


def write_atomic(folder: Path, files: dict[str, str | bytes]) -> None:
    """Write every file through a temporary name and os.replace (never half-written)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb" if isinstance(content, bytes) else "w") as fh:
                fh.write(content)
            os.chmod(tmp, 0o644)        # mkstemp creates 0600; artifacts are shared data
            os.replace(tmp, folder / name)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
