"""Certified root isolation on Bernstein pieces and the safeguarded Newton solver."""
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from kinorrt.codegen import pieces, roots


def bernstein_value(beta, u):
    n = len(beta) - 1
    from math import comb
    return sum(b * comb(n, j) * u ** j * (1 - u) ** (n - j) for j, b in enumerate(beta))


@pytest.mark.parametrize("degree", [1, 4, 8, 14])
def test_piece_matrices_reproduce_the_bernstein_form(degree):
    rng = np.random.default_rng(degree)
    b = [Fraction(int(v), 97) for v in rng.integers(-50, 50, degree + 1)]
    for lo, hi in zip(pieces.SPLITS[:-1], pieces.SPLITS[1:]):
        M = pieces.piece_matrix_exact(degree, lo, hi)
        beta = [sum(M[j][k] * b[k] for k in range(degree + 1)) for j in range(degree + 1)]
        for u in (Fraction(0), Fraction(1, 3), Fraction(5, 7), Fraction(1)):
            s = lo + (hi - lo) * u
            assert bernstein_value(beta, u) == sum(bk * s ** k for k, bk in enumerate(b))
        F = pieces.piece_matrices(degree)[pieces.SPLITS.index(lo)]
        assert np.allclose(F, np.array([[float(v) for v in r] for r in M]), rtol=1e-15, atol=0)


def from_roots(real, pairs=(), lead=1.0):
    """Normalised ascending coefficients of lead * prod (s - r) prod |s - z|^2."""
    p = np.poly1d([lead])
    for r in real:
        p = p * np.poly1d([1.0, -r])
    for re, im in pairs:
        p = p * np.poly1d([1.0, -2 * re, re * re + im * im])
    c = p.coeffs[::-1]
    return c / np.abs(c).max()


def cases():
    rng = np.random.default_rng(5)
    out = []
    for _ in range(150):           # roots spread over decades, some outside [0, 1]
        k = rng.integers(1, 5)
        out.append((list(10.0 ** rng.uniform(-7, 0.5, k)), [], 8))
    for sp_ in (0.05, 0.2, 0.5, 1.0):  # on and next to the split points
        for d in (0.0, 1e-13, -1e-13, 1e-9, -1e-7):
            out.append(([sp_ + d, 0.7 * sp_, 3.0], [], 6))
            out.append(([sp_ + d], [(0.3, 0.2)], 4))
    for re in (0.01, 0.07, 0.3, 0.9):   # complex pairs near [0, 1]
        for im in (1e-2, 1e-4, 1e-7):
            out.append(([0.6 * re + 0.001], [(re, im)], 8))
            out.append(([], [(re, im), (re * 1.3, im)], 8))
    return out


@pytest.mark.parametrize("real,pairs,degree", cases())
def test_certified_branch_never_misses_a_root(real, pairs, degree):
    c = from_roots(real, pairs)
    deg = len(c) - 1
    c = np.concatenate([c, np.zeros(max(0, degree - deg))]) if deg < degree else c
    degree = len(c) - 1
    index, found = roots.certified_function(degree)(c)
    index, found = int(index), np.array(found).ravel()
    inside = [r for r in real if 0 <= r <= 1]
    if index == pieces.COUNT + 2:
        return                       # not certified: the derivative cascades run
    if index == 0:
        assert not inside
        return
    cand = found if index == pieces.COUNT + 1 else found[index - 1:index]
    for r in inside:
        err = np.min(np.abs(cand - r))
        assert err <= 1e-9 * max(r, 1e-3), (r, cand, index)


def test_counts_are_raised_by_a_vanishing_coefficient():
    """A root exactly on a split point: both neighbouring pieces count a change."""
    c = from_roots([0.2], [(0.5, 0.3)])
    counts = [pieces.sign_changes(*pieces.coefficients(list(c), len(c) - 1, j))
              for j in range(pieces.COUNT)]
    counts = [int(ca.evalf(v)) for v in counts]
    assert counts[1] >= 1 and counts[2] >= 1


def _solve(q, a, b, iters, x=None):
    qs = [ca.SX(v) for v in q]
    dq = [k * qs[k] for k in range(1, len(q))]
    f = lambda s: roots.horner(qs, s)
    r = roots._safeguarded(f, lambda s, fs: roots.horner(dq, s), ca.SX(a), ca.SX(b),
                           f(ca.SX(a)), f(ca.SX(b)), iters, x=x)
    return float(ca.evalf(r))


def bracketed_cases(count=80):
    """One root in a bracket, the other roots of a degree-11 polynomial near it (within a
    factor ~0.1-3), the bracket halfway to its neighbours: Newton steps are often rejected."""
    rng = np.random.default_rng(1)
    for _ in range(count):
        root = 10 ** rng.uniform(-3, 0)
        others = root * (1 + rng.choice([-1, 1], 12) * 10 ** rng.uniform(-1, 0.5, 12))
        others = [o for o in others if abs(o - root) > 0.3 * root][:10]
        a = max([o for o in others if o < root] + [0.0])
        b = min([o for o in others if o > root] + [1.0])
        yield (from_roots([root] + others), root, (a + root) / 2 if a > 0 else 0.0,
               (b + root) / 2 if b < 1 else 1.0)


def test_extra_solver_steps_do_not_move_a_converged_root():
    for q, root, a, b in bracketed_cases():
        ref = _solve(q, a, b, 25)
        assert abs(ref - root) <= 1e-9 * root
        for iters in (26, 27, 30, 40):
            assert abs(_solve(q, a, b, iters) - ref) <= 1e-13 * root, (root, iters)


def test_bracket_end_that_is_the_root_is_returned():
    q = [1.5, -3.5, 1.0]               # (s - 0.5) (s - 3), exact in floating point
    assert _solve(q, 0.1, 0.5, 3) == 0.5
    assert _solve(q, 0.5, 0.9, 3) == 0.5


def test_a_flat_end_is_not_taken_for_the_root():
    """q(0) ~ 1e-38 (all low-order coefficients tiny, from a quadrotor pair with the penalty):
    the end's |q| is tiny, but the root at s = 0.02727 is far from it."""
    b = [-2.23881439e-38, -2.76356513e-36, -1.59615323e-32, -3.97069685e-27, -8.94947343e-25,
         -2.01699928e-21, -1.76076252e-16, -5.30496288e-14, -9.89276719e-11, -5.74244177e-09,
         -5.66003280e-04, 2.83360006e-02, -2.78215941e-01, 0.0, 1.0]
    real = np.roots(b[::-1])
    real = sorted(r.real for r in real if abs(r.imag) < 1e-12 and 0 < r.real < 1)
    assert len(real) == 3 and 0.02 < real[0] < 0.03
    assert abs(_solve(b, 0.0, 0.05, roots.PIECE_ITER) - real[0]) <= 1e-12
    _, found = roots.certified_function(len(b) - 1)(b)
    assert np.allclose(np.array(found).ravel()[:3], real, rtol=1e-10, atol=0)


@pytest.mark.parametrize("degree", [4, 8, 14])
def test_rounding_bound_dominates_abs_matrix_times_abs_coefficients(degree):
    """The bound ROUND r(hi) >= ROUND (|M| |b|)_j for every coefficient j (M >= 0 exactly)."""
    rng = np.random.default_rng(degree)
    for _ in range(20):
        b = rng.normal(size=degree + 1) * 10.0 ** rng.uniform(-30, 0, degree + 1)
        b = b / np.abs(b).max()
        for j, M in enumerate(pieces.piece_matrices(degree)):
            assert np.all(M >= 0)
            _, bound = pieces.coefficients(list(b), degree, j)
            assert float(ca.evalf(bound[0])) >= pieces.ROUND * (M @ np.abs(b)).max() * (1 - 1e-12)
