"""Loaded steering of a generated model: batched calls into the compiled closed forms.

``load_model(name)`` verifies the artifact (see `kinorrt.artifacts`), compiles its C on first
use and calls the ``kr_batch_*`` loops through ctypes (a few microseconds per call). Without a
C compiler it falls back, with one warning, to the serialized CasADi functions (same numbers,
slower). No sympy is imported.
"""
from __future__ import annotations

import ctypes
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinorrt import artifacts
from kinorrt.errors import ArtifactError

_WARNED = {"no_compiler": False}


@dataclass(frozen=True)
class SteerBatch:
    """Results for K candidates (see docs/ARCHITECTURE.md)."""
    tf: np.ndarray
    cost: np.ndarray
    running: np.ndarray
    penalty: np.ndarray
    lam: np.ndarray
    xf: np.ndarray

    def __len__(self) -> int:
        return self.tf.shape[0]


class _Compiled:
    def __init__(self, lib_path: Path, signatures: dict):
        self.lib = ctypes.CDLL(str(lib_path))
        self.fns, self.sig = {}, signatures
        for name in signatures:
            f = getattr(self.lib, f"kr_batch_{name}")
            f.argtypes = [ctypes.c_longlong, ctypes.c_void_p, ctypes.c_void_p]
            f.restype = ctypes.c_int
            self.fns[name] = f

    def __call__(self, name, K, inputs):
        outs = [np.empty((K, r * c)) for _, r, c in self.sig[name]["outputs"]]
        pin = (ctypes.c_void_p * len(inputs))(*[a.ctypes.data for a in inputs])
        pout = (ctypes.c_void_p * len(outs))(*[a.ctypes.data for a in outs])
        if self.fns[name](K, pin, pout):
            raise RuntimeError(f"generated function {name} failed")
        return outs


class _Serialized:
    def __init__(self, path: Path, signatures: dict):
        import casadi as ca
        des = ca.StringDeserializer(path.read_text())
        names = des.unpack()
        self.fns = {n: des.unpack() for n in names}
        self.maps, self.sig = {}, signatures

    def __call__(self, name, K, inputs):
        key = (name, K)
        if key not in self.maps:
            self.maps[key] = self.fns[name].map(K) if K > 1 else self.fns[name]
        res = self.maps[key](*[a.T for a in inputs])
        res = res if isinstance(res, tuple) else (res,)
        outs = []
        for r, (_, rows, cols) in zip(res, self.sig[name]["outputs"]):
            arr = np.asarray(r, dtype=float).reshape(rows * cols if K > 1 else -1, -1, order="F")
            outs.append(np.ascontiguousarray(arr.reshape(-1, K).T if K > 1 else arr.T))
        return outs


class Model:
    """A generated model with its steering functions (API in docs/ARCHITECTURE.md)."""

    def __init__(self, folder: Path, backend: str = "auto"):
        self.folder = folder
        self.manifest = doc = artifacts.verify(folder)
        f = doc["model"]
        self.name, self.n, self.m = f["name"], f["n"], f["m"]
        self.state_names, self.input_names = tuple(f["state"]), tuple(f["input"])
        self.sampled = np.array(f["sampled"], dtype=int)
        self.free = np.array(f["free"], dtype=int)
        self.A, self.B = np.array(f["A"]), np.array(f["B"])
        self.c, self.R = np.array(f["c"]), np.array(f["R"])
        self.S = np.array(f["S"]) if f["S"] is not None else None
        self.nilpotent = bool(f["nilpotent"])
        self.kinds = tuple(f["kinds"])
        self.degrees = dict(f["degrees"])
        self.poly_degrees = tuple(f["poly_degrees"])
        self.bounds = {k: np.array(v, dtype=float) for k, v in f["bounds"].items()}
        sig = doc["functions"]
        cc = artifacts.compiler() if backend in ("auto", "compiled") else None
        if cc is not None:
            self._call = _Compiled(artifacts.build(folder / f"{self.name}.c", cc), sig)
            self.backend = "compiled"
        else:
            if backend == "compiled":
                raise ArtifactError("backend 'compiled' requested but no C compiler was found")
            if backend == "auto" and not _WARNED["no_compiler"]:
                warnings.warn("no C compiler found ($CC, cc, gcc): using the serialized CasADi "
                              "functions, which are slower", RuntimeWarning, stacklevel=2)
                _WARNED["no_compiler"] = True
            self._call = _Serialized(folder / f"{self.name}.casadi", sig)
            self.backend = "serialized"

    def __repr__(self):
        return f"Model({self.name!r}, n={self.n}, m={self.m}, kinds={self.kinds}, " \
               f"backend={self.backend!r})"

    @staticmethod
    def _rows(a, width: int, what: str) -> np.ndarray:
        a = np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=float)))
        if a.shape[1] != width:
            raise ValueError(f"{what}: expected {width} columns, got shape {a.shape}")
        return a

    def _target_width(self, kind: str) -> int:
        if kind not in self.kinds:
            raise ValueError(f"steering kind {kind!r} not in {self.kinds}")
        return self.n if kind == "fixed" else len(self.sampled)

    def steer(self, kind: str, x0, target) -> SteerBatch:
        """Optimal arrival time (global over tf > 0), cost, costate and final state."""
        x0 = self._rows(x0, self.n, "x0")
        tg = self._rows(target, self._target_width(kind), "target")
        if x0.shape[0] != tg.shape[0]:
            x0, tg = np.broadcast_arrays(x0, tg)
            x0, tg = np.ascontiguousarray(x0), np.ascontiguousarray(tg)
        tf, cost, run, pen, lam, xf = self._call(f"{kind}_opt", tg.shape[0], [x0, tg])
        return SteerBatch(tf[:, 0], cost[:, 0], run[:, 0], pen[:, 0], lam, xf)

    def cost_at(self, kind: str, x0, target, tf) -> SteerBatch:
        """Cost and costate at given arrival times tf (K,)."""
        x0 = self._rows(x0, self.n, "x0")
        tg = self._rows(target, self._target_width(kind), "target")
        K = max(x0.shape[0], tg.shape[0])
        tf = np.ascontiguousarray(np.broadcast_to(np.asarray(tf, dtype=float).reshape(-1), K))
        x0 = np.ascontiguousarray(np.broadcast_to(x0, (K, self.n)))
        tg = np.ascontiguousarray(np.broadcast_to(tg, (K, tg.shape[1])))
        cost, run, pen, lam, xf = self._call(f"{kind}_cost", K, [x0, tg, tf.reshape(K, 1)])
        return SteerBatch(tf.copy(), cost[:, 0], run[:, 0], pen[:, 0], lam, xf)

    def trajectory(self, x0, lam, tf: float, t) -> tuple[np.ndarray, np.ndarray]:
        """State (T, n) and control (T, m) of one edge at times t in [0, tf]."""
        t = np.ascontiguousarray(np.asarray(t, dtype=float).reshape(-1, 1))
        K = t.shape[0]
        x0 = np.ascontiguousarray(np.broadcast_to(np.asarray(x0, float), (K, self.n)))
        lam = np.ascontiguousarray(np.broadcast_to(np.asarray(lam, float), (K, self.n)))
        tfa = np.full((K, 1), float(tf))
        x, u = self._call("traj", K, [x0, lam, tfa, t])
        return x, u

    def poly(self, x0, lam, tf: float) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients (ascending powers of s) of x(s) (n, dx+1) and u(s) (m, du+1)."""
        if not self.nilpotent:
            raise ValueError(f"{self.name}: A is not nilpotent, edges are not polynomials; "
                             "use trajectory()")
        x0 = np.ascontiguousarray(np.asarray(x0, float).reshape(1, self.n))
        lam = np.ascontiguousarray(np.asarray(lam, float).reshape(1, self.n))
        cx, cu = self._call("poly", 1, [x0, lam, np.array([[float(tf)]])])
        dx, du = self.poly_degrees
        return cx.reshape(dx + 1, self.n).T, cu.reshape(du + 1, self.m).T


_CACHE: dict = {}


def load_model(name_or_path, backend: str = "auto") -> Model:
    """Load (and on first use compile) a generated model; cached per folder and backend."""
    if backend not in ("auto", "compiled", "serialized"):
        raise ValueError(f"backend: expected 'auto', 'compiled' or 'serialized', got {backend!r}")
    folder = artifacts.locate(name_or_path).resolve()
    key = (folder, backend)
    if key not in _CACHE:
        _CACHE[key] = Model(folder, backend)
    return _CACHE[key]
