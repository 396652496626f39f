"""`within_scan`: `kinorrt.world.nearest.NearestIndex`'s brute-force radius scan in C
(``kr_within``, ``csrc/scan.c``)."""
from __future__ import annotations

import numpy as np

from kinorrt.kernels.build import arr, enabled, library
from kinorrt.steering.carray import address


def within_scan():
    """``scan(X, lo, hi, q, r2) -> ids`` in C (ids ascending in [lo, hi) with squared
    distance <= r2, X a C-contiguous (dim, cap) array), or None without the kernels."""
    lib = library() if enabled() else None
    if lib is None:
        return None
    fn = lib.kr_within
    first = np.empty(1024, dtype=np.int64)
    buf = [first, address(first)]

    def scan(X, lo, hi, q, r2):
        if buf[0].shape[0] < hi - lo:
            grown = np.empty(2 * (hi - lo), dtype=np.int64)
            buf[:] = grown, address(grown)
        q = arr(q)
        c = fn(address(X), X.shape[1], X.shape[0], lo, hi, address(q), r2, buf[1])
        return buf[0][:c].copy()
    return scan
