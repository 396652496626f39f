"""Bernstein-form matrices and blocked matrix products shared by the exact tests.

`bernstein` (power -> Bernstein coefficients on [0, 1]), `subdivided` (on 2^levels halvings,
by de Casteljau matrices) and `pieces` (on L equal pieces, by re-expansion) are used by the
edge checker (`kinorrt.world.polynomial`), the certified cost bound (`kinorrt.planners.bound`) and
the exact cost test (`kinorrt.planners.exact`); `mm` and `mmc` split products so that
OpenBLAS starts no threads.
"""
from __future__ import annotations

import math

import numpy as np


def bernstein(deg: int) -> np.ndarray:
    """Matrix T with bernstein = power_coeffs @ T on [0, 1] (ascending power basis)."""
    T = np.zeros((deg + 1, deg + 1))
    for j in range(deg + 1):
        for k in range(j, deg + 1):
            T[j, k] = math.comb(k, j) / math.comb(deg, j)
    return T


def subdivided(T: np.ndarray, levels: int) -> np.ndarray:
    """Extend the power->Bernstein matrix T (N+1, N+1) to the Bernstein coefficients of
    the 2^levels equal pieces of [0, 1] (de Casteljau halving), side by side."""
    N = T.shape[0] - 1
    left = np.zeros((N + 1, N + 1))       # bernstein on [0, 1/2] from bernstein on [0, 1]
    right = np.zeros((N + 1, N + 1))
    for j in range(N + 1):
        for i in range(j + 1):
            left[i, j] = math.comb(j, i) / 2.0 ** j
        for i in range(j, N + 1):
            right[i, j] = math.comb(N - j, i - j) / 2.0 ** (N - j)
    mats = [np.eye(N + 1)]
    for _ in range(levels):
        mats = [m @ h for m in mats for h in (left, right)]
    return np.concatenate([T @ m for m in mats], axis=1)


def pieces(n: int, L: int) -> np.ndarray:
    """Power coefficients on [0, 1] -> Bernstein coefficients on each of the L pieces
    [j / L, (j + 1) / L], as one (n+1, L (n+1)) matrix; block j holds piece j."""
    T = bernstein(n)
    blocks = []
    for j in range(L):
        a, h = j / L, 1.0 / L          # tau = a + h u: power coefficients in u (exact)
        Q = np.array([[math.comb(i, m) * a ** (i - m) * h ** m if m <= i else 0.0
                       for m in range(n + 1)] for i in range(n + 1)])
        blocks.append(Q @ T)
    return np.hstack(blocks)


# OpenBLAS starts threads above 65536 * 4 multiply-adds per product; for these short,
# frequent products the start-up costs far more than the work (and on a loaded machine
# it stalls), so products are split into row blocks below that.
MM_LIMIT = 1 << 17


def mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b (2-D), in row blocks of at most MM_LIMIT multiply-adds each."""
    step = max(1, MM_LIMIT // max(1, a.shape[1] * b.shape[1]))
    if a.shape[0] <= step:
        return a @ b
    return np.concatenate([a[i:i + step] @ b for i in range(0, a.shape[0], step)])


def mmc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b in column blocks of b of at most MM_LIMIT multiply-adds each (no OpenBLAS
    threads, as `mm`)."""
    step = max(1, MM_LIMIT // max(1, a.shape[0] * a.shape[1]))
    if b.shape[1] <= step:
        return a @ b
    return np.concatenate([a @ b[:, i:i + step] for i in range(0, b.shape[1], step)], axis=1)
