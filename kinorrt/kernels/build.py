"""Building and loading the kernels library, the ``KINORRT_KERNELS`` switch, and the helpers
that pass numpy arrays to C.

The unit is ``csrc/kernels.h`` followed by the .c files of `SOURCES` (each ``#include
"kernels.h"`` line becomes a ``#line`` marker, so the compiler's messages name the right
file and line), compiled once into the artifact cache (`kinorrt.steering.artifacts.build_text`,
content-hashed, without fused multiply-adds so the kernels round as the numpy paths do).
`library` then checks the library against `kinorrt.kernels.layout` and refuses it on any
difference.
"""
from __future__ import annotations

import ctypes
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

from kinorrt.steering import artifacts
from kinorrt.errors import BuildError, env_switch
from kinorrt.kernels import layout

CSRC = Path(__file__).with_name("csrc")
HEADER = CSRC / "kernels.h"
SOURCES = tuple(CSRC / f for f in ("edge.c", "cert.c", "exact.c", "choose.c", "rewire.c", "scan.c",
                                   "grid.c", "step.c", "ktable.c", "layout.c"))
_INCLUDE = '#include "kernels.h"'
def enabled() -> bool:
    """Whether the kernels may be used: ``KINORRT_KERNELS`` unset, empty or 1 / on / true /
    yes; 0 / off / false / no turns them off; any other value is a ConfigError."""
    return env_switch("KINORRT_KERNELS")


def unit_text() -> bytes:
    """The translation unit: the header, then each source with its include replaced by a
    ``#line`` marker."""
    parts = [f'#line 1 "{HEADER.name}"\n'.encode(), HEADER.read_bytes()]
    for f in SOURCES:
        lines = f.read_text().splitlines(keepends=True)
        for i, line in enumerate(lines):
            if line.strip() == _INCLUDE:
                lines[i] = f'#line {i + 2} "{f.name}"\n'
        parts.append(f'#line 1 "{f.name}"\n'.encode())
        parts.append("".join(lines).encode())
    return b"".join(parts)


def _unavailable(why: str) -> None:
    warnings.warn(f"kinorrt kernels unavailable, using the numpy paths: {why}",
                  RuntimeWarning, stacklevel=3)


@lru_cache(maxsize=None)
def library():
    """The compiled kernels with their functions declared, or None: no compiler, or (with
    one warning) a failed build or a library whose layout differs from
    `kinorrt.kernels.layout`'s declarations."""
    cc = artifacts.compiler()
    if cc is None:
        return None
    try:      # no fused multiply-adds: the kernels round like the numpy paths they replace
        lib = ctypes.CDLL(str(artifacts.build_text("kernels", unit_text(), cc,
                                                   ("-ffp-contract=off",))))
    except (BuildError, OSError) as e:
        _unavailable(str(e))
        return None
    lib.kr_layout.restype, lib.kr_layout.argtypes = layout.FUNCTIONS["kr_layout"]
    bad = layout.mismatches(lib, HEADER.read_text())
    if bad:
        _unavailable("csrc/kernels.h and kinorrt/kernels/layout.py disagree: "
                     + "; ".join(bad))
        return None
    layout.declare(lib)
    return lib


def arr(a, dtype=float) -> np.ndarray:
    """``a`` as a C-contiguous array of ``dtype``: itself when it already is one (no copy,
    the common case on the hot paths)."""
    if type(a) is np.ndarray and a.dtype == dtype and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(np.asarray(a, dtype=dtype))


class Pinned:
    """Keeps the arrays a ctypes structure points into alive."""

    def __init__(self):
        self.keep: list = []

    def ptr(self, a, dtype=float):
        a = arr(a, dtype)
        if a.size == 0:
            a = np.zeros(1, dtype=dtype)
        self.keep.append(a)
        ct = {np.int64: layout._L, np.uint8: ctypes.POINTER(ctypes.c_ubyte)}.get(dtype,
                                                                               layout._D)
        return a.ctypes.data_as(ct)
