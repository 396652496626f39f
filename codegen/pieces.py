"""Bernstein coefficients of a polynomial on fixed pieces of [0, 1], for certified isolation.

For q(s) = sum_k b_k s^k and a piece [lo, hi], the Bernstein coefficients of q on the piece
are beta = M b with an exact rational matrix M (Taylor shift s = lo + (hi - lo) u, then the
monomial-to-Bernstein map on [0, 1] in u). The matrices are computed here with fractions and
emitted as floating-point constants. By Descartes' rule in Bernstein form, q has at most as
many roots in (lo, hi) as beta has sign changes (and the same parity), so one sign change
certifies exactly one root and none certifies no root.

Rounding: beta is computed in floating point from a rounded M, so coefficient j is off by
at most about (n + 2) eps (|M| |b|)_j. On a piece with lo >= 0 every entry of M is >= 0
(binomial weights), so |M| |b| are the Bernstein coefficients of r(s) = sum |b_k| s^k, and
each is at most r(hi) (the weights of the Bernstein map are <= 1). The bound
``ROUND * r(hi)``, ROUND >> (n + 2) eps, is one Horner evaluation per piece; a coefficient
within it counts as a sign change on both sides, so the count can only be raised by
rounding, never lowered.
"""
from __future__ import annotations

import functools
from fractions import Fraction
from math import comb

import casadi as ca
import numpy as np

SPLITS = (Fraction(0), Fraction(1, 20), Fraction(1, 5), Fraction(1, 2), Fraction(1))
COUNT = len(SPLITS) - 1
ROUND = 1e-13     # relative rounding bound of one Bernstein coefficient (>> (n + 2) eps)


def piece_matrix_exact(degree: int, lo: Fraction, hi: Fraction) -> list[list[Fraction]]:
    """Exact M with beta = M b: Bernstein coefficients on [lo, hi] of sum_k b_k s^k."""
    w = hi - lo
    n = degree
    # local monomial coefficients c_m = sum_{k >= m} C(k, m) lo^(k - m) w^m b_k
    shift = [[Fraction(comb(k, m)) * lo ** (k - m) * w ** m if k >= m else Fraction(0)
              for k in range(n + 1)] for m in range(n + 1)]
    # Bernstein on [0, 1]: beta_j = sum_{m <= j} C(j, m) / C(n, m) c_m
    bern = [[Fraction(comb(j, m), comb(n, m)) if m <= j else Fraction(0)
             for m in range(n + 1)] for j in range(n + 1)]
    return [[sum(bern[j][m] * shift[m][k] for m in range(n + 1)) for k in range(n + 1)]
            for j in range(n + 1)]


@functools.lru_cache(maxsize=None)
def piece_matrices(degree: int) -> tuple[np.ndarray, ...]:
    """Float matrices of the pieces between consecutive SPLITS."""
    return tuple(np.array([[float(v) for v in row]
                           for row in piece_matrix_exact(degree, lo, hi)])
                 for lo, hi in zip(SPLITS[:-1], SPLITS[1:]))


def bounds() -> list[tuple[float, float]]:
    return [(float(lo), float(hi)) for lo, hi in zip(SPLITS[:-1], SPLITS[1:])]


def _mul(M: np.ndarray, b):
    """M b as a list of SX/MX entries, skipping exact zeros of M."""
    return [sum((float(M[j, k]) * b[k] for k in range(M.shape[1]) if M[j, k] != 0), 0)
            for j in range(M.shape[0])]


def coefficients(b, degree: int, piece: int):
    """(beta, bound) of piece `piece` as lists: Bernstein coefficients and their rounding
    bounds (one for all: ROUND r(hi), see abs_bound)."""
    M = piece_matrices(degree)[piece]
    hi = float(SPLITS[piece + 1])
    r = 0
    for k in range(degree, -1, -1):
        r = r * hi + ca.fabs(b[k])
    return _mul(M, b), [ROUND * r] * (degree + 1)


def sign_changes(beta, bound):
    """Sign changes of beta, a coefficient within its bound counting on both sides."""
    tiny = [ca.fabs(v) <= e for v, e in zip(beta, bound)]
    pos = [v > 0 for v in beta]
    count = 0
    for i in range(len(beta) - 1):
        count = count + ca.logic_or(ca.logic_or(tiny[i], tiny[i + 1]), pos[i] != pos[i + 1])
    return count


def polygon_crossing(beta, lo: float, hi: float):
    """Where the control polygon of a piece with one sign change crosses zero (start point
    of the solve): u = (i + beta_i / (beta_i - beta_{i+1})) / n, mapped to [lo, hi]."""
    n = len(beta) - 1
    u = 0
    for i in range(n):
        cross = (beta[i] > 0) != (beta[i + 1] > 0)
        den = beta[i] - beta[i + 1]
        frac = beta[i] / ca.if_else(den == 0, 1, den)
        u = u + ca.if_else(cross, (i + frac) / n, 0)
    u = ca.if_else(ca.logic_and(u > 0, u < 1), u, 0.5)
    return lo + (hi - lo) * u


def branch_index(b, degree: int):
    """(index, Bernstein coefficients of every piece, concatenated). Index: which branch may run: 0 no root in [0, 1]; 1 + j the one root is on piece j (every
    piece certified); COUNT + 1 several pieces hold one root each; COUNT + 2 (the default,
    derivative cascades) some piece is not certified (two or more sign changes)."""
    coeffs = [coefficients(b, degree, j) for j in range(COUNT)]
    counts = [sign_changes(*c) for c in coeffs]
    certified, changed, which = 1, 0, 0
    for j, c in enumerate(counts):
        certified = ca.logic_and(certified, c <= 1)
        changed = changed + (c >= 1)
        which = which + j * (c >= 1)
    index = ca.if_else(certified, ca.if_else(changed == 0, 0, ca.if_else(
        changed == 1, 1 + which, COUNT + 1)), COUNT + 2)
    return index, [v for beta, _ in coeffs for v in beta]
