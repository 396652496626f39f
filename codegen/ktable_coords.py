"""The K(t) table's coordinates: z_table = zmap @ [x0; target; 1], adapted to K's small-t grading.

At small t the minimum energy of a displacement grows like t^-(2l+1) along the l-th level of
the controllability flag V_1 = span B, V_{l+1} = V_l + A V_l (a chain of integrators of index
k has levels 0..k-1: K's entries run from t^-1 to t^-(2k-1)). A diagonal cell scale follows
that grading only in coordinates whose rows are adapted to the flag: a row of level l must
vanish on V_l (a coarser displacement, large at small t, must not leak into a finer
coordinate). In physical coordinates that fails as soon as one input drives several states
(the cart-pole: B = [0, 0, 1, -2] makes the level-3 direction 2 p + th), and the cells below
about 1 s cannot be proven (measured: mu = 22 at 0.2 s, 2.5e3 at 0.02 s).

`state_rows` builds such rows in exact arithmetic (Fractions of the float A, B): from the
finest level down, the reduced echelon basis of the annihilator of V_l, each new row reduced
against the pivots of the finer rows (adding a finer row to a coarser one keeps it adapted)
and normalised to pivot 1, so the rows have distinct pivots: after sorting by pivot the matrix
is unit upper triangular. The entries are rounded to floats (the pivots stay exactly 1), so the
stored zmap is exact in the file, its inverse is exact in dyadic rationals (`inverse`), and the
proof works with exactly the zmap the runtime applies; the rounding only makes the adaptation
approximate (by 1e-16 of a row), which costs accuracy, never soundness. Where the physical
coordinates are already adapted (each input drives one chain: the double integrators, the
spring-mass, Clohessy-Wiltshire) the rows are the identity and nothing changes.

The table coordinates (`zmap`): [Zs x0; Zt (target - C x0); 1], Zs the state rows, Zt the
rows adapted to the target's flag C V_l (C selects the target's rows of x).
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np


def _rref(rows, n):
    """Reduced row echelon form of Fraction rows (list of lists): (rows, pivots)."""
    M = [list(r) for r in rows]
    piv, r = [], 0
    for c in range(n):
        p = next((i for i in range(r, len(M)) if M[i][c] != 0), None)
        if p is None:
            continue
        M[r], M[p] = M[p], M[r]
        pv = M[r][c]
        M[r] = [v / pv for v in M[r]]
        for i in range(len(M)):
            if i != r and M[i][c] != 0:
                fac = M[i][c]
                M[i] = [v - fac * w for v, w in zip(M[i], M[r])]
        piv.append(c)
        r += 1
        if r == len(M):
            break
    return M[:r], piv


def _annihilator(vecs, n):
    """Rows y (reduced echelon basis) with y v = 0 for every v in vecs."""
    R, piv = _rref(vecs, n) if vecs else ([], [])
    free = [c for c in range(n) if c not in piv]
    out = []
    for fc in free:
        y = [Fraction(0)] * n
        y[fc] = Fraction(1)
        for row, pc in zip(R, piv):
            y[pc] = -row[fc]
        out.append(y)
    return _rref(out, n)[0] if out else []


def _flag(A, B):
    """[V_1, V_2, ...] (lists of Fraction vectors spanning each level) until it stops growing."""
    n = len(A)
    Af = [[Fraction(float(v)) for v in row] for row in A]
    cur = [[Fraction(float(B[i][j])) for i in range(n)] for j in range(len(B[0]))]
    out, dim, new = [], 0, cur
    while True:
        basis, _ = _rref(cur, n)
        if len(basis) == dim:
            return out
        dim = len(basis)
        out.append(basis)
        new = [[sum(Af[i][k] * v[k] for k in range(n)) for i in range(n)] for v in new]
        cur = basis + new


def adapted_rows(flag, n):
    """Float rows (n, n), unit upper triangular after sorting by pivot, adapted to `flag`
    (list of spanning sets of V_1 ⊂ V_2 ⊂ ...; module docstring)."""
    levels = [[]] + [list(V) for V in flag]          # V_0 = {0}
    rows, pivs = [], []
    for V in reversed(levels):
        for y in _annihilator(V, n):
            y = list(y)
            for r, pc in zip(rows, pivs):             # eliminate the finer rows' pivots
                if y[pc] != 0:
                    fac = y[pc]
                    y = [v - fac * w for v, w in zip(y, r)]
            pc = next((c for c in range(n) if y[c] != 0), None)
            if pc is None:
                continue
            pv = y[pc]
            y = [v / pv for v in y]
            rows.append(y)
            pivs.append(pc)
    order = np.argsort(pivs)
    assert sorted(pivs) == list(range(n)), "flag rows do not span"
    out = np.array([[float(v) for v in rows[k]] for k in order])
    for i in range(n):
        assert out[i, i] == 1.0 and not out[i, :i].any()
    return out


def state_rows(A, B, flag=None):
    """The state block Zs (module docstring); `flag`: `_flag(A, B)` if already computed."""
    A = np.asarray(A, float)
    if flag is None:
        flag = _flag(A.tolist(), np.asarray(B, float).tolist())
    return adapted_rows(flag, A.shape[0])


def target_rows(flag, rows):
    """The target block Zt: rows adapted to the flag C V_l of the target's coordinates."""
    return adapted_rows([[[v[i] for i in rows] for v in V] for V in flag], len(rows))


def zmap(A, B, rows):
    """z_table = zmap @ [x0; target; 1] = [Zs x0; Zt (target - C x0); 1] (floats, exact)."""
    n, m = np.asarray(A).shape[0], len(rows)
    flag = _flag(np.asarray(A, float).tolist(), np.asarray(B, float).tolist())
    Zs, Zt = state_rows(A, B, flag), target_rows(flag, rows)
    N = n + m + 1
    Z = np.zeros((N, N))
    Z[:n, :n] = Zs
    Z[n:n + m, n:n + m] = Zt
    for k, i in enumerate(rows):
        Z[n:n + m, i] -= Zt[:, k]                     # exact: one float per entry
    Z[-1, -1] = 1.0
    return Z


def inverse(Z):
    """The exact inverse of a float matrix (a zmap, R), as a Fraction object array
    (Gauss-Jordan)."""
    N = Z.shape[0]
    M = [[Fraction(float(Z[i, j])) for j in range(N)] + [Fraction(int(i == j))
                                                         for j in range(N)] for i in range(N)]
    R, piv = _rref(M, 2 * N)
    assert piv[:N] == list(range(N)), "singular matrix"
    out = np.empty((N, N), dtype=object)
    for i in range(N):
        for j in range(N):
            out[i, j] = R[i][N + j]
    return out
