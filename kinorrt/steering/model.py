"""Loaded steering of a generated model: batched calls into the compiled closed forms.

``load_model(name)`` verifies the artifact (see `kinorrt.steering.artifacts`), compiles its C on first
use and calls the ``kr_batch_*`` loops through ctypes (a few microseconds per call). Without a
C compiler it falls back, with one warning, to the serialized CasADi functions (same numbers,
slower). No sympy is imported.
"""
from __future__ import annotations

import ctypes
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinorrt.steering import artifacts, ktable, walk
from kinorrt.errors import ArtifactError, CacheError, UsageError
from kinorrt.steering.carray import address
from kinorrt.steering.protocol import SteerKind
from kinorrt.steering.walk_small import net_ok

_WARNED = {"no_compiler": False, "cache": False}
TRAJ_GROWTH = 16.0   # ln(1e-9 / eps): largest 2 mu tf for which trajectory() is returned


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
    """ctypes calls of the kr_batch_* loops; one output buffer per call, sliced per output."""

    def __init__(self, lib_path: Path, signatures: dict):
        self.lib = ctypes.CDLL(str(lib_path))
        self.fns, self.sig, self.widths = {}, signatures, {}
        for name in signatures:
            f = getattr(self.lib, f"kr_batch_{name}")
            f.argtypes = [ctypes.c_longlong, ctypes.c_void_p, ctypes.c_void_p]
            f.restype = ctypes.c_int
            self.fns[name] = f
            self.widths[name] = [r * c for _, r, c in signatures[name]["outputs"]]
        self._ptr = {k: ctypes.c_void_p * k for k in range(1, 9)}
        self._stage = {}

    def _out_pointers(self, buf, widths, K):
        """Pointers to the per-output blocks (K * width doubles each) of one buffer."""
        offs, acc = [], 0
        for w in widths:
            offs.append(address(buf) + acc * buf.itemsize)
            acc += K * w
        return self._ptr[len(widths)](*offs)

    def _staging(self, name, K, inputs):
        """Persistent input/output buffers and pointer arrays for small K (no per-call
        pointer building: ctypes attribute access dominates tiny calls)."""
        key = (name, K)
        st = self._stage.get(key)
        if st is None:
            ins = [np.empty((K, a.shape[1])) for a in inputs]
            widths = self.widths[name]
            buf = np.empty(K * sum(widths))
            pin = self._ptr[len(ins)](*[a.ctypes.data for a in ins])
            pout = self._out_pointers(buf, widths, K)
            st = self._stage[key] = (ins, buf, pin, pout, widths)
        return st

    def __call__(self, name, K, inputs):
        if K <= 64:
            ins, buf, pin, pout, widths = self._staging(name, K, inputs)
            for dst, src in zip(ins, inputs):
                dst[...] = src
            if self.fns[name](K, pin, pout):
                raise ArtifactError(f"generated function {name} failed (returned nonzero)")
            buf = buf.copy()
        else:
            widths = self.widths[name]
            buf = np.empty(K * sum(widths))
            pin = self._ptr[len(inputs)](*[address(a) for a in inputs])
            if self.fns[name](K, pin, self._out_pointers(buf, widths, K)):
                raise ArtifactError(f"generated function {name} failed (returned nonzero)")
        outs, off = [], 0
        for w in widths:   # scalar outputs as (K,) views, others as (K, w)
            outs.append(buf[off:off + K] if w == 1 else buf[off:off + K * w].reshape(K, w))
            off += K * w
        return outs


class _Serialized:
    def __init__(self, path: Path, signatures: dict, walks: dict | None = None):
        import casadi as ca
        des = ca.StringDeserializer(path.read_text())
        names = des.unpack()
        self.fns = {n: des.unpack() for n in names}
        self.maps, self.sig, self.walks = {}, signatures, walks or {}

    def _walk(self, kind, K, inputs):
        """<kind>_opt of a non-nilpotent model: the Python walk, then <kind>_cost."""
        probe, params = self.fns[f"{kind}_probe"], self.walks[kind]
        cost = self.fns[f"{kind}_cost"]
        x0, xt = inputs
        tf = np.empty((K, 1))
        certified = np.ones(K, bool)
        incumbent = np.full(K, np.nan)
        for k in range(K):
            def c(t, k=k):
                out = cost(x0[k], xt[k], t)
                return float(out[0]), float(out[5])

            def f(t, k=k):
                out = probe(x0[k], xt[k], t)
                if not isinstance(out, tuple):      # the scaled frame's row (unstable modes)
                    return (np.asarray(out, dtype=float).reshape(-1),)
                J, g, *rest = out
                return (float(J), float(g), *(np.asarray(v, dtype=float).reshape(-1)
                                              for v in rest))
            st = {}
            tf[k, 0], certified[k] = walk.walk(f, x0[k], params, xt[k], st, cost=c)
            incumbent[k] = st.get("incumbent", np.nan)
        outs = self(f"{kind}_cost", K, [x0, xt, tf])
        # the safety net (walk_small): the final cost differs from the incumbent
        final = np.atleast_1d(outs[0])
        for k in np.flatnonzero(~np.isnan(incumbent)):
            certified[k] &= net_ok(float(final[k]), float(incumbent[k]), params)
        # not certified (a search limit reached, the net): NaN cost, never accepted (as in C)
        outs[0] = np.where(certified, outs[0], np.nan)
        outs[1] = np.where(certified, outs[1], np.nan)
        return [tf[:, 0]] + outs

    def __call__(self, name, K, inputs):
        if name not in self.fns and name.endswith("_opt") and name[:-4] in self.walks:
            return self._walk(name[:-4], K, inputs)
        key = (name, K)
        if key not in self.maps:
            self.maps[key] = self.fns[name].map(K) if K > 1 else self.fns[name]
        res = self.maps[key](*[a.T for a in inputs])
        res = res if isinstance(res, tuple) else (res,)
        outs = []
        for r, (_, rows, cols) in zip(res, self.sig[name]["outputs"]):
            # map(K) concatenates outputs horizontally: (rows, K * cols); per candidate the
            # C layout is column-major (cols, rows)
            arr = np.asarray(r, dtype=float).reshape(rows, K, cols)
            flat = np.ascontiguousarray(arr.transpose(1, 2, 0).reshape(K, rows * cols))
            outs.append(flat[:, 0] if rows * cols == 1 else flat)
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
        self.kinds = tuple(SteerKind(k) for k in f["kinds"])
        # per kind: the target width and the generated functions' names (no formatting per call)
        self._widths = {k: self.n if k is SteerKind.FIXED else len(self.sampled)
                        for k in self.kinds}
        self._opt = {k: f"{k}_opt" for k in self.kinds}
        self._cost = {k: f"{k}_cost" for k in self.kinds}
        self.degrees = dict(f["degrees"])
        self.poly_degrees = tuple(f["poly_degrees"])
        self.bounds = {k: np.array(v, dtype=float) for k, v in f["bounds"].items()}
        self.unstable_rate = float(f.get("unstable_rate", 0.0))
        # certified tables of K(t) (kinorrt/steering/ktable.py): searched before the walk
        self._ktables = {}
        for k in self.kinds:
            name = f"ktable_{k}.npz"
            if name in doc["files"] and not self.nilpotent:
                wk = f.get("walk", {}).get(str(k), {})
                self._ktables[k] = ktable.TableSearch(
                    ktable.KTable(folder / name, str(k), self.n, self._widths[k]), self.A,
                    self.c, wk.get("eps_rel", 1e-8), wk.get("t_cap", math.inf))
        sig = doc["functions"]
        # models with unstable modes: the edge from both ends (codegen/expo.py traj_ends)
        self.two_sided = "traj_ends" in sig
        cc = artifacts.compiler() if backend in ("auto", "compiled") else None
        lib = None
        if cc is not None:
            try:
                lib = artifacts.build(folder / f"{self.name}.c", cc)
            except CacheError as exc:
                if backend == "compiled":
                    raise
                if not _WARNED["cache"]:
                    warnings.warn(f"{exc}; using the serialized CasADi functions, which are "
                                  "slower", RuntimeWarning, stacklevel=2)
                    _WARNED["cache"] = True
        if lib is not None:
            self._call = _Compiled(lib, sig)
            self.backend = "compiled"
        else:
            if backend == "compiled":
                raise ArtifactError("backend 'compiled' requested but no C compiler was found")
            if backend == "auto" and cc is None and not _WARNED["no_compiler"]:
                warnings.warn("no C compiler found ($CC, cc, gcc): using the serialized CasADi "
                              "functions, which are slower", RuntimeWarning, stacklevel=2)
                _WARNED["no_compiler"] = True
            self._call = _Serialized(folder / f"{self.name}.casadi", sig, f.get("walk"))
            self.backend = "serialized"

    def __repr__(self):
        kinds = tuple(map(str, self.kinds))
        return f"Model({self.name!r}, n={self.n}, m={self.m}, kinds={kinds}, " \
               f"backend={self.backend!r})"

    @staticmethod
    def _rows(a, width: int, what: str) -> np.ndarray:
        if type(a) is not np.ndarray or a.dtype != np.float64 or not a.flags.c_contiguous:
            try:
                a = np.ascontiguousarray(a, dtype=float)
            except (TypeError, ValueError):
                raise UsageError(what, f"expected rows of {width} numbers, got "
                                       f"{type(a).__name__} {repr(a)[:60]}") from None
        if a.ndim == 1:
            a = a.reshape(1, -1)
        if a.ndim != 2 or a.shape[1] != width:
            raise UsageError(what, f"expected {width} columns, got shape {a.shape}")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise UsageError(what, f"expected finite numbers, got {a[tuple(bad)]} at row "
                                   f"{bad[0]}, column {bad[1]}")
        return a

    def _state(self, v, what: str) -> np.ndarray:
        """One state (n,) of trajectory(): its shape checked (not its values: the edge
        checks evaluate edges whose states the steering returned)."""
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise UsageError(what, f"expected {self.n} numbers (one state), got "
                                   f"{type(v).__name__}") from None
        if a.shape != (self.n,):
            raise UsageError(what, f"expected {self.n} numbers (one state), got shape "
                                   f"{a.shape}")
        return a

    def _target_width(self, kind: str) -> int:
        w = self._widths.get(kind)
        if w is None:
            raise UsageError("kind", f"expected one of {self.kinds}, got {kind!r}")
        return w

    def steer(self, kind: str, x0, target) -> SteerBatch:
        """Optimal arrival time (global over tf > 0), cost, costate and final state."""
        x0 = self._rows(x0, self.n, "x0")
        tg = self._rows(target, self._target_width(kind), "target")
        if x0.shape[0] != tg.shape[0]:
            if 1 not in (x0.shape[0], tg.shape[0]):
                raise UsageError("target", f"expected 1 or {x0.shape[0]} rows (x0 and target "
                                           f"broadcast), got {tg.shape[0]}")
            x0, tg = np.broadcast_arrays(x0, tg)
            x0, tg = np.ascontiguousarray(x0), np.ascontiguousarray(tg)
        ts = self._ktables.get(kind)
        if ts is not None and ktable.enabled():
            return self._steer_table(ts, kind, x0, tg)
        tf, cost, run, pen, lam, xf, _ = self._call(self._opt[kind], tg.shape[0], [x0, tg])
        return SteerBatch(tf, cost, run, pen, lam, xf)

    def _steer_table(self, ts, kind, x0, tg, stats=None) -> SteerBatch:
        """The table search (ktable.py), then the walk for the pairs it did not certify."""
        name = self._cost[kind]
        cost = lambda a, b, t: self._call(name, a.shape[0], [  # noqa: E731
            np.ascontiguousarray(a), np.ascontiguousarray(b), np.ascontiguousarray(t).reshape(-1, 1)])
        tf, ok, outs = ts.search(x0, tg, cost, stats)
        rest = np.flatnonzero(~ok)
        if rest.size:
            w = self._call(self._opt[kind], rest.size, [np.ascontiguousarray(x0[rest]),
                                                        np.ascontiguousarray(tg[rest])])
            tf = tf.copy()
            tf[rest] = w[0]
            outs = [o.copy() for o in outs]
            for o, v in zip(outs, w[1:]):
                o[rest] = v
        return SteerBatch(tf, *outs[:5])

    def cost_at(self, kind: str, x0, target, tf) -> SteerBatch:
        """Cost and costate at given arrival times tf (K,); one row of x0, target or tf is
        broadcast against the others (one pair at many times, or many pairs at one time)."""
        x0 = self._rows(x0, self.n, "x0")
        tg = self._rows(target, self._target_width(kind), "target")
        try:
            tf = np.asarray(tf, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise UsageError("tf", f"expected arrival times (K,), got {tf!r}") from None
        K = max(x0.shape[0], tg.shape[0], tf.shape[0])
        for what, k in (("x0", x0.shape[0]), ("target", tg.shape[0]), ("tf", tf.shape[0])):
            if k not in (1, K):
                raise UsageError(what, f"expected 1 or {K} rows (x0, target and tf broadcast "
                                       f"against each other), got {k}")
        if tf.shape[0] != K:
            tf = np.broadcast_to(tf, K)
        tf = np.ascontiguousarray(tf)
        if x0.shape[0] != K:
            x0 = np.ascontiguousarray(np.broadcast_to(x0, (K, self.n)))
        if tg.shape[0] != K:
            tg = np.ascontiguousarray(np.broadcast_to(tg, (K, tg.shape[1])))
        cost, run, pen, lam, xf, _ = self._call(self._cost[kind], K, [x0, tg, tf.reshape(K, 1)])
        return SteerBatch(tf.copy(), cost, run, pen, lam, xf)

    def trajectory(self, x0, lam, tf: float, t, x1=None) -> tuple[np.ndarray, np.ndarray]:
        """State (T, n) and control (T, m) of one edge at times t in [0, tf].

        x1: the edge's full final state (for a PFF edge its xf). A model with unstable modes
        (``two_sided``) given x1 evaluates the edge from both ends (`trajectory_ends`: stable
        part forward from x0, unstable part backward from x1; relative error ~eps cond(G)
        at any tf). Without x1 (or without unstable modes) the edge is propagated forward
        from its costate lam, which with unstable modes (rate mu) amplifies rounding by about
        e^{2 mu tf}: beyond TRAJ_GROWTH (relative error ~1e-9) the states are NaN, and every
        edge check rejects such an edge."""
        if x1 is not None and self.two_sided:
            return self.trajectory_ends(x0, x1, tf, t)[:2]
        x0, lam = self._state(x0, "x0"), self._state(lam, "lam")
        t = np.ascontiguousarray(np.asarray(t, dtype=float).reshape(-1, 1))
        K = t.shape[0]
        if 2.0 * self.unstable_rate * float(tf) > TRAJ_GROWTH:
            return np.full((K, self.n), np.nan), np.full((K, self.m), np.nan)
        x0 = np.ascontiguousarray(np.broadcast_to(np.asarray(x0, float), (K, self.n)))
        lam = np.ascontiguousarray(np.broadcast_to(np.asarray(lam, float), (K, self.n)))
        tfa = np.full((K, 1), float(tf))
        x, u = self._call("traj", K, [x0, lam, tfa, t])
        return x.reshape(K, self.n), u.reshape(K, self.m)

    def trajectory_ends(self, x0, x1, tf: float, t):
        """State (T, n), control (T, m) and costate (T, n) at times t of the optimal edge from
        x0 to the full state x1 in time tf, evaluated from both ends (models with unstable
        modes, ``two_sided``; codegen/expo.py ``traj_ends``)."""
        if not self.two_sided:
            raise UsageError("x1", f"{self.name}: no two-sided trajectory (A has no unstable "
                                   "modes); use trajectory(x0, lam, tf, t)")
        x0, x1 = self._state(x0, "x0"), self._state(x1, "x1")
        t = np.ascontiguousarray(np.asarray(t, dtype=float).reshape(-1, 1))
        K = t.shape[0]
        x0 = np.ascontiguousarray(np.broadcast_to(np.asarray(x0, float), (K, self.n)))
        x1 = np.ascontiguousarray(np.broadcast_to(np.asarray(x1, float), (K, self.n)))
        x, u, mu = self._call("traj_ends", K, [x0, x1, np.full((K, 1), float(tf)), t])
        return x.reshape(K, self.n), u.reshape(K, self.m), mu.reshape(K, self.n)

    def poly(self, x0, lam, tf: float) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients (ascending powers of s) of x(s) (n, dx+1) and u(s) (m, du+1)."""
        if not self.nilpotent:
            raise UsageError("poly", f"{self.name}: A is not nilpotent, edges are not "
                                     "polynomials; use trajectory()")
        x0 = np.ascontiguousarray(np.asarray(x0, float).reshape(1, self.n))
        lam = np.ascontiguousarray(np.asarray(lam, float).reshape(1, self.n))
        cx, cu = self._call("poly", 1, [x0, lam, np.array([[float(tf)]])])
        dx, du = self.poly_degrees
        return cx.reshape(dx + 1, self.n).T, cu.reshape(du + 1, self.m).T

    def batch_function(self, name: str) -> tuple[int, list[int]] | None:
        """(address, output widths per row) of the compiled ``kr_batch_<name>`` loop, for C
        code that calls it directly (`kinorrt.kernels`), or None (serialized backend, or no
        such function)."""
        if self.backend != "compiled" or name not in self._call.fns:
            return None
        return ctypes.cast(self._call.fns[name], ctypes.c_void_p).value, \
            list(self._call.widths[name])


_CACHE: dict = {}


def load_model(name_or_path, backend: str = "auto") -> Model:
    """Load (and on first use compile) a generated model; cached per folder and backend."""
    if backend not in ("auto", "compiled", "serialized"):
        raise UsageError("backend", f"expected 'auto', 'compiled' or 'serialized', got {backend!r}")
    folder = artifacts.locate(name_or_path).resolve()
    key = (folder, backend)
    if key not in _CACHE:
        _CACHE[key] = Model(folder, backend)
    return _CACHE[key]
