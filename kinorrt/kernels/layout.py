"""The Python side of ``csrc/kernels.h``: its structs as ctypes structures, its constants,
its count enum and its function signatures.

These declarations are checked, once per process and before the library is used
(`kinorrt.kernels.build.library`), against the header and the compiled library:
`mismatches` compares every struct's size and field offsets and every constant with the
library's ``kr_layout`` table, and every function signature with the header's prototype. A
difference leaves the kernels unavailable (the numpy paths run) with one warning naming it.
"""
from __future__ import annotations

import ctypes
import re

_P = ctypes.POINTER
_D = _P(ctypes.c_double)
_L = _P(ctypes.c_longlong)
_ll = ctypes.c_longlong
_vp = ctypes.c_void_p
_dbl = ctypes.c_double


class EdgeParams(ctypes.Structure):
    """kr_edge's parameters (`kinorrt.kernels.edge.EdgeArrays` as pointers)."""
    _fields_ = [(k, _ll) for k in ("n", "m", "k1", "ku1", "nrows", "nurows", "d", "ns", "nb",
                                   "np")] \
        + [("rows", _L), ("urows", _L)] \
        + [(k, _D) for k in ("lo", "hi", "ulo", "uhi", "sc", "sr2", "glo", "ghi", "blo",
                             "bhi", "br", "S8", "S8u", "S2")] \
        + [("dom_only", _P(ctypes.c_ubyte)), ("pstart", _L)] \
        + [(k, _D) for k in ("pa", "pb", "plo", "phi")]


class CertParams(ctypes.Structure):
    """kr_cert's parameters (`kinorrt.kernels.cert.CertArrays` as pointers)."""
    _fields_ = [(k, _ll) for k in ("n", "m", "d", "ns", "nb", "np", "nurows", "coarse",
                                   "levels", "max_samples", "taylor")] \
        + [(k, _dbl) for k in ("hrho", "rate", "traj_growth", "anchor_log", "h", "dmu",
                               "dpos", "tol")] \
        + [(k, _L) for k in ("pos", "urows", "pstart")] \
        + [(k, _D) for k in ("A", "B", "c", "AT", "Hc", "URB", "dinv", "dx", "urow", "lower",
                             "upper", "dlo", "dhi", "slo", "shi", "ulo", "uhi", "sc", "sr",
                             "blo", "bhi", "br", "pa", "pb")]


class ExactParams(ctypes.Structure):
    """kr_exact_*'s parameters (`kinorrt.kernels.exact.ExactArrays` as pointers)."""
    _fields_ = [(k, _ll) for k in ("n", "r", "E", "N", "b2", "pieces", "grid")] \
        + [(k, _D) for k in ("M", "T", "cst", "bern1", "bern", "vgrid")] \
        + [("ncoarse", _ll), ("reach", _ll), ("coarse", _L)]


class ChooseParams(ctypes.Structure):
    """One ChooseParent or Rewire kernel: exact test, edge check, steering function."""
    _fields_ = [("ex", _vp), ("ep", _vp), ("steer", _vp), ("poly", _vp), ("undecided", _vp),
                ("n", _ll), ("tw", _ll), ("nout", _ll), ("widths", _L), ("at", _ll)]


class GridParams(ctypes.Structure):
    """kr_grid_*'s grid and query (`kinorrt.world.grid.GridIndex` sets every field)."""
    _fields_ = [(k, _vp) for k in ("start", "sid", "head", "next", "nc", "sxy", "X", "g",
                                   "sa", "sb", "q")] \
        + [(k, _dbl) for k in ("r", "r2", "limit")] \
        + [("cap", _ll), ("dim", _ll), ("out", _vp), ("hope", _vp), ("pos", _vp),
           ("nout", _ll)]


class TreeParams(ctypes.Structure):
    """kr_step_grow's tree (`kinorrt.kernels.step.TreeArrays` sets every field)."""
    _fields_ = [(k, _vp) for k in ("states", "lam", "cost", "edge_cost", "tf", "penalty",
                                   "parent", "depth", "first_child", "next_sibling",
                                   "prev_sibling", "kind", "optimal")] + [("dim", _ll)]


class GoalParams(ctypes.Structure):
    """kr_step_grow's goal edges (`kinorrt.kernels.step.GoalArrays` sets every field)."""
    _fields_ = [(k, _vp) for k in ("state", "tol", "cost", "pen", "tf", "lam", "xf", "kind",
                                   "status", "opt")] \
        + [(k, _ll) for k in ("region", "connect", "fixed_code", "no_edge", "unknown", "valid",
                              "invalid")]


class GrowParams(ctypes.Structure):
    """kr_step_run's node growth (`kinorrt.kernels.step.GrowArrays` sets every field)."""
    _fields_ = [(k, _vp) for k in ("tp", "cp", "gl", "gobuf", "go", "res", "sel", "counts",
                                   "info")] \
        + [(k, _ll) for k in ("i", "kind", "insert", "small", "cap", "m")] + [("safety", _dbl)]


class KtabParams(ctypes.Structure):
    """kr_ktable_*'s table (`kinorrt.kernels.ktable.KTableKernel` sets every field)."""
    _fields_ = [(k, _ll) for k in ("N", "M", "nc", "d", "samples", "newton", "max_evals",
                                   "exact_z")] \
        + [(k, _dbl) for k in ("rnd", "hmin", "gz", "infl")] \
        + [(k, _L) for k in ("iu0", "iu1", "bad")] \
        + [(k, _D) for k in ("zmap", "T", "Wd", "Sc", "cab", "lo", "hi", "lm", "lh", "edges",
                             "tmax", "TL", "gsm", "smax", "tm0", "tm1", "zabs", "cabs")]


class Entry(ctypes.Structure):
    """One row of ``kr_layout``'s table."""
    _fields_ = [("name", ctypes.c_char_p), ("value", _ll)]


STRUCTS = {"EdgeParams": EdgeParams, "CertParams": CertParams, "ExactParams": ExactParams,
           "ChooseParams": ChooseParams, "kr_entry": Entry, "GridParams": GridParams,
           "TreeParams": TreeParams, "GoalParams": GoalParams,
           "GrowParams": GrowParams, "KtabParams": KtabParams}
KMAX, RMAX, HMAX, NOUT_MAX = 16, 64, 64, 16     # array limits of the C side
CERT_N, CERT_SPLIT = 16, 4      # kr_cert: largest n, m, d; children of a split sample
KT_NMAX, KT_CMAX, KT_STACK, KT_DMAX = 64, 4096, 256, 64   # kr_ktable_*: largest z, cells;
#                                                          B&B stack; degree + 1
ROW_WIDTH0 = 4                  # a chosen edge: tf, cost, running, penalty, lam (n), xf (n)
VERDICTS = {"KR_OBSTACLE": 0, "KR_VALID": 1, "KR_DOMAIN": 2, "KR_STATE": 3, "KR_INPUT": 4,
            "KR_UNRESOLVED": 5, "KR_UNEVALUABLE": 6}
# the counts of kr_choose* and kr_rewire*, in the order of their enum (C_N of them)
COUNTS = ("C_STEER", "C_CAND", "C_CHECK", "C_REJ_KERNEL", "C_REJ_CB", "C_KERNEL", "C_PRUNED",
          "C_REJ_DOMAIN", "C_REJ_STATE", "C_REJ_INPUT", "C_NAN")

# kr_step_choose's outcomes, in the order of their enum
STEPS = ("STEP_ROOM", "STEP_EMPTY", "STEP_DOOMED", "STEP_SMALL", "STEP_NONE", "STEP_CHOSEN",
         "STEP_SCANNED", "STEP_GROWN")

# name -> (restype, argtypes), as declared in kernels.h
FUNCTIONS = {
    "kr_layout": (_P(Entry), []),
    "kr_edge": (ctypes.c_int, [_vp, _vp, _vp, _vp, _dbl]),
    "kr_cert": (ctypes.c_int, [_vp, _vp, _vp, _vp, _vp, _dbl, _vp]),
    "kr_exact_h": (ctypes.c_int, [_vp, _ll, _vp, _ll, _vp, _ll, _vp]),
    "kr_exact_est": (None, [_vp, _ll, _vp, _vp]),
    "kr_exact_keep": (None, [_vp, _ll, _vp, _ll, _vp, _vp, _dbl, _vp]),
    "kr_choose": (_ll, [_vp, _ll, _vp, _vp, _vp, _ll, _dbl, _vp, _vp]),
    "kr_choose_at": (_ll, [_vp, _ll, _vp, _vp, _vp, _vp, _vp, _vp]),
    "kr_rewire": (_ll, [_vp, _ll, _vp, _vp, _vp, _dbl, _ll, _ll, _dbl, _vp, _vp, _vp, _ll,
                        _vp]),
    "kr_rewire_at": (_ll, [_vp, _ll, _vp, _vp, _vp, _dbl, _ll, _vp, _dbl, _dbl, _vp, _dbl,
                           _vp, _vp, _ll, _vp, _vp]),
    "kr_ktable_bounds": (None, [_vp, _ll, _vp, _vp, _vp, _vp]),
    "kr_ktable_locate": (None, [_vp, _ll, _vp, _vp, _vp, _vp]),
    "kr_ktable_certify": (None, [_vp, _ll, _vp, _vp, _vp, _vp, _vp]),
    "kr_within": (_ll, [_vp, _ll, _ll, _ll, _ll, _vp, _dbl, _vp]),
    "kr_grid_build": (_ll, [_vp, _ll, _vp]),
    "kr_grid_insert": (_ll, [_vp, _ll, _ll]),
    "kr_grid_within": (_ll, [_vp]),
    "kr_grid_nearest": (_ll, [_vp, _vp]),
    "kr_step_choose": (_ll, [_vp, _vp, _vp, _vp, _ll, _ll, _dbl, _vp, _dbl, _vp, _vp, _vp]),
    "kr_step_run": (_ll, [_vp, _vp, _vp, _vp, _ll, _ll, _dbl, _vp, _dbl, _vp, _vp, _vp, _vp,
                          _ll, _ll, _dbl, _ll, _vp, _vp]),
    "kr_step_rewire": (_ll, [_vp, _ll, _vp, _vp, _vp, _vp, _dbl, _ll, _dbl, _ll, _ll, _dbl,
                             _vp, _vp, _vp, _ll, _vp, _vp]),
    "kr_step_grow": (_ll, [_vp, _vp, _vp, _vp, _vp, _ll, _ll, _ll, _dbl, _vp, _ll, _ll,
                           _dbl, _ll, _dbl, _vp, _vp, _ll, _vp, _vp]),
}


def expected() -> dict:
    """The ``kr_layout`` table these declarations imply: struct sizes, field offsets,
    constants and count indices."""
    out = {}
    for cname, cls in STRUCTS.items():
        out[cname] = ctypes.sizeof(cls)
        for f, _ in cls._fields_:
            out[f"{cname}.{f}"] = getattr(cls, f).offset
    out.update(KMAX=KMAX, RMAX=RMAX, HMAX=HMAX, NOUT_MAX=NOUT_MAX, CERT_N=CERT_N,
               CERT_SPLIT=CERT_SPLIT, KT_NMAX=KT_NMAX, KT_CMAX=KT_CMAX, KT_STACK=KT_STACK,
               KT_DMAX=KT_DMAX)
    out["ROW_WIDTH(0)"] = ROW_WIDTH0
    out.update(VERDICTS)
    out.update({c: i for i, c in enumerate(COUNTS)})
    out["C_N"] = len(COUNTS)
    out.update({s: i for i, s in enumerate(STEPS)})
    return out


def table(lib) -> dict:
    """The library's ``kr_layout`` table as a dict."""
    rows, out, i = lib.kr_layout(), {}, 0
    while rows[i].name is not None:
        out[rows[i].name.decode()] = rows[i].value
        i += 1
    return out


def _kind(ctype) -> str:
    """The C-side category of a ctypes type: a pointer, or the scalar's C name."""
    if ctype is None:
        return "void"
    return {_ll: "long long", ctypes.c_int: "int", _dbl: "double"}.get(ctype, "pointer")


def _c_kind(decl: str) -> str:
    decl = decl.strip()
    if "*" in decl or decl.split()[0] in ("batch_fn", "edge_cb"):
        return "pointer"
    words = decl.replace("const", "").split()
    return " ".join(words[:-1]) if len(words) > 1 else words[0]


def prototypes(header: str) -> dict:
    """name -> (return kind, [argument kinds]) of the kr_* prototypes in ``header``."""
    text = re.sub(r"/\*.*?\*/", " ", header, flags=re.S)
    out = {}
    for ret, name, args in re.findall(r"^\s*([A-Za-z_][\w ]*?\**)\s*\b(kr_\w+)\s*\(([^)]*)\)\s*;",
                                      text, flags=re.M):
        kinds = [] if args.strip() in ("", "void") else [_c_kind(a) for a in args.split(",")]
        out[name] = ("pointer" if "*" in ret or "*" in name else _c_kind(ret + " x"), kinds)
    return out


def mismatches(lib, header: str) -> list[str]:
    """How the library and the header differ from these declarations (empty: they agree)."""
    have = table(lib)
    want = expected()
    out = [f"{k}: C {have.get(k)}, Python {want.get(k)}"
           for k in sorted(set(have) | set(want)) if have.get(k) != want.get(k)]
    protos = prototypes(header)
    for name in sorted(set(protos) | set(FUNCTIONS)):
        if name not in FUNCTIONS or name not in protos:
            out.append(f"{name}: declared in {'the header' if name in protos else 'Python'} "
                       "only")
            continue
        res, args = FUNCTIONS[name]
        py = (_kind(res), [_kind(a) for a in args])
        if py != protos[name]:
            out.append(f"{name}: header {protos[name]}, Python {py}")
    return out


def declare(lib) -> None:
    """Set the argument and result types of every function of `FUNCTIONS` on ``lib``."""
    for name, (res, args) in FUNCTIONS.items():
        f = getattr(lib, name)
        f.restype, f.argtypes = res, args
