"""`CertKernel`: the certified edge check of a non-nilpotent model in one C call (``kr_cert``,
``csrc/cert.c``), the compiled twin of `kinorrt.world.linear.CertifiedSampling.valid`.

It takes the `CertArrays` that ``CertifiedSampling.kernel_params(checker)`` exports (the
model's constants, the twin's limits, the checker's bounds and obstacles) and, for models
with unstable modes, the model's compiled ``kr_batch_traj_ends`` (the first grid from both
ends). Same decisions and counts as the twin (tests/kernels/test_cert.py).
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from kinorrt.kernels import edge, layout
from kinorrt.kernels.build import Pinned, enabled, library
from kinorrt.steering.protocol import CompiledSteering

# kr_cert's verdicts -> the checker's counts (as CertifiedSampling.valid records them): kr_edge's
# and the two only the certified sampling has
CAUSES = {**edge.CAUSES, layout.VERDICTS["KR_UNRESOLVED"]: "rejected_unresolved",
          layout.VERDICTS["KR_UNEVALUABLE"]: "rejected_unevaluable"}


@dataclass(frozen=True)
class CertArrays:
    """What kr_cert needs (``csrc/kernels.h``'s CertParams, field by field): sizes and
    limits as ints, scalars as floats, the rest as arrays (slo None: no state bounds)."""
    ints: dict          # n, m, d, coarse, levels, max_samples, taylor
    floats: dict        # hrho, rate, traj_growth, anchor_log, h, dmu, dpos, tol
    arrays: dict        # pos, urows, pstart (int); A ... pb (float); slo, shi may be None


class CertKernel:
    """``valid(x0, lam, tf, x1)`` -> True / False (counted in the checker's counts as the
    twin counts) or None (the twin decides: no memory, a failed evaluation, a huge grid)."""

    def __init__(self, lib, checker, arrays: CertArrays, ends: int | None):
        pin = Pinned()
        a, ptrs = arrays.arrays, {}
        for k, v in a.items():
            if v is None:
                ptrs[k] = None
            elif k in ("pos", "urows", "pstart"):
                ptrs[k] = pin.ptr(np.asarray(v).reshape(-1), np.int64)
            else:
                ptrs[k] = pin.ptr(np.asarray(v, float).reshape(-1))
        counts = dict(ns=len(a["sr"]), nb=len(a["br"]), np=len(a["pstart"]) - 1,
                      nurows=len(a["urows"]))
        self._p = layout.CertParams(**arrays.ints, **counts, **arrays.floats, **ptrs)
        self._pin = pin
        self._address = ctypes.addressof(self._p)
        self._ends = ends
        self._checker = checker
        self._samples = ctypes.c_longlong(0)
        self._sp = ctypes.addressof(self._samples)
        n = arrays.ints["n"]
        self._x0, self._lam, self._x1 = np.empty(n), np.empty(n), np.empty(n)
        self._a0, self._al, self._a1 = (v.ctypes.data for v in (self._x0, self._lam, self._x1))
        self._fn = lib.kr_cert

    @classmethod
    def for_model(cls, checker, model, sampling):
        """The kernel of the compiled non-nilpotent ``model`` for ``checker`` with the twin
        ``sampling`` (a `CertifiedSampling`), or None: kernels off or unavailable, a checker
        whose checks the kernel would bypass, sizes beyond CERT_N, or a model with unstable
        modes without its compiled ``traj_ends``."""
        if not enabled() or not isinstance(model, CompiledSteering) or model.nilpotent:
            return None
        arrays = sampling.kernel_params(checker)
        if arrays is None or max(arrays.ints["n"], arrays.ints["m"],
                                 arrays.ints["d"]) > layout.CERT_N:
            return None
        ends = None
        if getattr(model, "two_sided", False):
            found = model.batch_function("traj_ends")
            if found is None:
                return None
            ends = found[0]
        lib = library()
        return None if lib is None else cls(lib, checker, arrays, ends)

    @property
    def samples(self) -> int:
        """Samples evaluated by the last call."""
        return self._samples.value

    def valid(self, x0, lam, tf, x1=None):
        """The twin's verdict on the edge (x1: its final state, for the two-sided first
        grid of a model with unstable modes; without it the edge is evaluated forward)."""
        self._x0[:] = x0
        self._lam[:] = lam
        ends = None
        if x1 is not None and self._ends is not None:
            self._x1[:] = x1
            ends = self._ends
        return edge.verdict(self._fn(ends, self._address, self._a0, self._al, self._a1, tf,
                                     self._sp), self._checker.counts, CAUSES)
