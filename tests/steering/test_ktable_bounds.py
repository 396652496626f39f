"""The K(t) table search's cheap cell bound (kinorrt/steering/ktable_twin.bounds: the first
three Chebyshev coefficients, the tail matrix, the tangent of t) and a dense zmap, on TEST-ONLY
tables (tests/ktable_ref.py): the bound against the table polynomial minus its error and
against the independent references, its tightness, the tail matrix, and the search with a
dense zmap (z's rounding bound) against the walk."""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

import ktable_ref
from kinorrt.steering import artifacts, ktable, ktable_twin
from kinorrt.steering.model import Model, load_model
from reference import mp_cost
from reference_long import reference_for
from test_ktable import EPS, PARAMS, _pairs


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory):
    m = load_model("cartpole_upright")
    tabs = {k: ktable_ref.cached(m, k, **PARAMS) for k in ("fixed", "pff")}
    root = tmp_path_factory.mktemp("ktb")
    mt = Model(ktable_ref.folder_with(artifacts.GENERATED / "cartpole_upright",
                                      root / "plain" / "cartpole_upright", tabs))
    dense = {k: ktable_ref.dense(v, seed=5) for k, v in tabs.items()}
    md = Model(ktable_ref.folder_with(artifacts.GENERATED / "cartpole_upright",
                                      root / "dense" / "cartpole_upright", dense))
    return m, mt, md


def _cell_minima(tab, f, k, c, n=2001):
    us = np.linspace(-1.0, 1.0, n)
    return min(ktable_twin._value(tab, f[k, c], c, u) for u in us)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_cell_bound_is_below_the_table_and_tight(cartpole, kind):
    """lb_c <= min over the cell of F_c - e_c (what the table proves below J) in every cell
    below the threshold's reach, for pairs of three regimes; and the bound is tight: in some
    cell it is within 1% of min F_c - e_c, so a bound 3% tighter fails this test. The cells
    past a pair's upper bound (not computed, e = inf) have lb = lo >= the walk's minimum."""
    _, mt, _ = cartpole
    tab = mt._ktables[kind].table
    ratio = []
    for seed, box, reach in ((0, 20.0, 4.0), (1, 2.0, 0.5), (2, 50.0, 20.0)):
        x0, xt = _pairs(mt, kind, 6, seed, box, reach)
        raw = np.hstack([x0, xt, np.ones((6, 1))])
        q, e, lb = tab.bounds(raw)
        f = ktable_twin.full(tab, q)
        w = mt._call(f"{kind}_opt", 6, [x0, xt])
        for k in range(6):
            for c in range(0, tab.nc, 2):
                if tab.lo[c] > 1e5:
                    break
                if not np.isfinite(e[k, c]):
                    # a cell past the pair's upper bound U >= min J: J >= t >= lo_c >= min J
                    assert lb[k, c] == tab.lo[c] and tab.lo[c] >= w[1][k] * (1 - EPS)
                    continue
                low = _cell_minima(tab, f, k, c) - e[k, c]
                assert lb[k, c] <= low + 1e-12 * abs(low), (seed, k, c, lb[k, c], low)
                if lb[k, c] > tab.lo[c] and low > 0:
                    ratio.append(lb[k, c] / low)
    assert max(ratio) >= 0.99, max(ratio)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_cell_bound_is_below_the_references(cartpole, kind):
    """lb_c <= J(t) of the independent references: mpmath (reference.mp_cost) at the ends and
    middle of the graded cells below 0.05 s, the float / Riccati reference on 40 points of
    every other cell up to the threshold; on nearby and far pairs."""
    m, mt, _ = cartpole
    tab = mt._ktables[kind].table
    ref = reference_for(m)
    for seed, box, reach in ((3, 20.0, 4.0), (4, 1.0, 0.05)):
        x0, xt = _pairs(m, kind, 2, seed, box, reach)
        raw = np.hstack([x0, xt, np.ones((2, 1))])
        _, _, lb = tab.bounds(raw)
        w = m._call(f"{kind}_opt", 2, [x0, xt])
        for k in range(2):
            for c in range(tab.nc):
                a, b = tab.edges[c], tab.edges[c + 1]
                if a > 1.5 * w[1][k]:
                    break
                if b < 0.05:
                    if c % 4:
                        continue
                    ts = [a, (a * b) ** 0.5, b]
                    J = np.array([mp_cost(m, kind, x0[k], xt[k], t) for t in ts])
                else:
                    ts = np.geomspace(a, b, 40)
                    J = ref.costs(kind, x0[k:k + 1], xt[k:k + 1], ts)[0]
                assert lb[k, c] <= np.nanmin(J) * (1 + 1e-9), (seed, k, c, lb[k, c], J)


def test_tail_matrix_bounds_the_tail():
    """|z^T C_j z| summed over j <= z^T S z (S of _tail_matrix) for random z and for the
    common eigenvectors of C_j = Q D_j Q^T, where the sum is attained: 0.97 S fails there."""
    rng = np.random.default_rng(0)
    N, d = 7, 9
    Q, _ = np.linalg.qr(rng.standard_normal((N, N)))
    C = np.stack([(Q * (rng.standard_normal(N) * 0.5 ** j)) @ Q.T for j in range(d - 2)])
    C = 0.5 * (C + C.transpose(0, 2, 1))
    S = ktable._tail_matrix(C, N, d)
    zs = list(rng.standard_normal((200, N))) + [Q[:, i] for i in range(N)]
    for z in zs:
        assert np.abs(np.einsum("i,jik,k->j", z, C, z)).sum() <= z @ S @ z
    tight = [np.abs(np.einsum("i,jik,k->j", Q[:, i], C, Q[:, i])).sum() > 0.97 * (Q[:, i] @ S
             @ Q[:, i]) for i in range(N)]
    assert all(tight)


def test_dense_zmap_bounds_z_rounding(cartpole):
    """A dense zmap: za >= |z| of exact rational arithmetic componentwise (the rounding
    bound of z = zmap @ raw), and za = |z| for the difference coordinates' zmap."""
    m, mt, md = cartpole
    tab, tabd = mt._ktables["fixed"].table, md._ktables["fixed"].table
    assert tab.exact_z and not tabd.exact_z
    x0, xt = _pairs(m, "fixed", 8, 9)
    raw = np.hstack([x0, xt, np.ones((8, 1))])
    z, za = ktable_twin.zcoords(tabd, raw)
    for k in range(8):
        for i in range(tabd.N):
            ex = sum(Fraction(float(tabd.zmap[i, l])) * Fraction(float(raw[k, l]))
                     for l in range(tabd.N))
            assert abs(ex) <= Fraction(float(za[k, i]))
    z0, za0 = ktable_twin.zcoords(tab, raw)
    assert np.array_equal(za0, np.abs(z0))


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_dense_zmap_search(cartpole, kind):
    """The search on the dense-zmap table: C equals the twin bit for bit; certified pairs equal
    the walk's minimum within eps_rel, the rest are the walk's bit for bit; some certify."""
    m, _, md = cartpole
    ts = md._ktables[kind]
    kern = ts.passes()
    assert type(kern).__name__ == "KTableKernel"
    x0, xt = _pairs(m, kind, 32, 12)
    raw = np.hstack([x0, xt, np.ones((32, 1))])
    a, b = ts.table.bounds(raw), kern.bounds(raw)
    assert all(np.array_equal(u, v) for u, v in zip(a, b))
    assert np.array_equal(ts.table.locate(*a), kern.locate(*a), equal_nan=True)
    w = m._call(f"{kind}_opt", 32, [x0, xt])
    assert np.array_equal(ts.table.certify(*a, w[1] * (1 - EPS)), kern.certify(*a, w[1] * (1 - EPS)))
    tf, ok, outs = ts.search(x0, xt, lambda p, r, t: md._call(f"{kind}_cost", len(p),
                                                             [p, r, t.reshape(-1, 1)]))
    assert ok.sum() >= 8, ok.sum()
    assert np.abs(outs[0][ok] / w[1][ok] - 1.0).max() <= 1.01 * EPS
    r = md.steer(kind, x0, xt)
    assert np.array_equal(r.tf[~ok], w[0][~ok]) and np.array_equal(r.cost[~ok], w[1][~ok])
