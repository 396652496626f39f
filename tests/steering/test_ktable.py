"""The K(t) table search (kinorrt/steering/ktable.py, kinorrt/kernels/csrc/ktable.c) on
TEST-ONLY tables (tests/ktable_ref.py: LongReference with a measured error bound): against the
walk, mpmath and the float reference; C against the twin; a wrong table; the wiring."""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import kinorrt.kernels  # noqa: F401  (registers the C passes)
import ktable_ref
from kinorrt.errors import ArtifactError, ConfigError
from kinorrt.steering import artifacts, ktable
from kinorrt.steering.model import Model, load_model
from reference import mp_cost
from reference_long import reference_for

EPS = 1e-8
PARAMS = {"t_lo": 1e-4, "t_hi": 1e6}


def _pairs(model, kind, K, seed, box=20.0, reach=4.0):
    """bench steer's neighbour pairs (positions in a box, targets within reach)."""
    rng = np.random.default_rng(seed)
    samp = model.sampled
    x0 = rng.uniform(-1, 1, (K, model.n))
    x1 = rng.uniform(-1, 1, (K, model.n))
    x0[:, samp] = rng.uniform(0, box, (K, len(samp)))
    x1[:, samp] = x0[:, samp] + rng.uniform(-reach, reach, (K, len(samp)))
    return x0, np.ascontiguousarray(x1 if kind == "fixed" else x1[:, samp])


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory):
    m = load_model("cartpole_upright")
    tabs = {k: ktable_ref.cached(m, k, **PARAMS) for k in ("fixed", "pff")}
    folder = ktable_ref.folder_with(artifacts.GENERATED / "cartpole_upright",
                                    tmp_path_factory.mktemp("kt") / "cartpole_upright", tabs)
    return m, Model(folder), tabs


@pytest.fixture(scope="module")
def spring(tmp_path_factory):
    """spring_mass_2d (eigenvalues +-2i, J oscillates): cells at most a quarter period long."""
    m = load_model("spring_mass_2d")
    tabs = {"fixed": ktable_ref.cached(m, "fixed", t_lo=1e-4, t_hi=40.0, max_len=math.pi / 4)}
    folder = ktable_ref.folder_with(artifacts.GENERATED / "spring_mass_2d",
                                    tmp_path_factory.mktemp("kt") / "spring_mass_2d", tabs)
    return m, Model(folder), tabs


def _walk(m, kind, x0, xt):
    return m._call(f"{kind}_opt", len(x0), [x0, xt])


@pytest.mark.parametrize("kind", ["fixed", "pff"])
@pytest.mark.parametrize("seed,box,reach", [(0, 20.0, 4.0), (1, 2.0, 0.5), (2, 50.0, 20.0)])
def test_table_search_agrees_with_the_walk(cartpole, kind, seed, box, reach):
    """Certified pairs: the same global minimum as the walk's certified search within the
    guarantee (eps_rel both ways), cost and outputs from the exact cost at tf; most pairs
    certified by the table."""
    m, mt, _ = cartpole
    x0, xt = _pairs(m, kind, 48, seed, box, reach)
    st = {}
    tf, ok, outs = mt._ktables[kind].search(x0, xt, lambda a, b, t: mt._call(
        f"{kind}_cost", len(a), [a, b, t.reshape(-1, 1)]), st)
    w = _walk(m, kind, x0, xt)
    assert ok.sum() >= 0.5 * len(ok), st
    rel = outs[0][ok] / w[1][ok] - 1.0
    assert np.abs(rel).max() <= 1.01 * EPS, rel
    at = m.cost_at(kind, x0[ok], xt[ok], tf[ok])
    assert np.array_equal(at.cost, outs[0][ok]) and np.array_equal(at.lam, outs[3][ok])
    # the whole steer: the walk's answer for the rest
    r = mt.steer(kind, x0, xt)
    assert np.array_equal(r.tf[~ok], w[0][~ok]) and np.array_equal(r.cost[~ok], w[1][~ok])
    assert np.array_equal(r.tf[ok], tf[ok])


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_table_minimum_against_the_references(cartpole, kind):
    """The certified cost is the exact cost at tf (mpmath, 1e-9) and no point of the float /
    Riccati reference's dense grid is below it by more than eps_rel."""
    m, mt, _ = cartpole
    x0, xt = _pairs(m, kind, 12, 7)
    ts = mt._ktables[kind]
    tf, ok, outs = ts.search(x0, xt, lambda a, b, t: mt._call(f"{kind}_cost", len(a),
                                                              [a, b, t.reshape(-1, 1)]))
    assert ok.sum() >= 6
    ref = reference_for(m)
    for k in np.flatnonzero(ok)[:6]:
        J = outs[0][k]
        assert abs(mp_cost(m, kind, x0[k], xt[k], tf[k]) - J) <= 1e-9 * J
        grid = ref.search_grid(J)
        costs = ref.costs(kind, x0[k:k + 1], xt[k:k + 1], grid)[0]
        assert np.nanmin(costs) >= J * (1 - EPS), (k, tf[k], grid[np.nanargmin(costs)])


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_c_passes_equal_the_twin(cartpole, kind, monkeypatch):
    """bounds / locate / certify in C and in numpy, bit for bit; and the whole steer with
    KINORRT_KERNELS=0 (the twin) equals the C one."""
    m, mt, _ = cartpole
    ts = mt._ktables[kind]
    kern = ts.passes()
    assert type(kern).__name__ == "KTableKernel"
    for seed, box in ((3, 20.0), (4, 1.0)):
        x0, xt = _pairs(m, kind, 24, seed, box, box / 5)
        raw = np.hstack([x0, xt, np.ones((24, 1))])
        a, b = ts.table.bounds(raw), kern.bounds(raw)
        assert all(np.array_equal(u, v) for u, v in zip(a, b))
        la, lb = ts.table.locate(*a), kern.locate(*a)
        assert np.array_equal(la, lb, equal_nan=True)
        w = _walk(m, kind, x0, xt)
        for s in (1 - EPS, 1 - 1e-12, 1 + 1e-6):
            thr = w[1] * s
            assert np.array_equal(ts.table.certify(*a, thr), kern.certify(*a, thr))
        c = mt.steer(kind, x0, xt)
        monkeypatch.setenv("KINORRT_KERNELS", "0")
        assert type(ts.passes()) is ktable.KTable
        t = mt.steer(kind, x0, xt)
        monkeypatch.delenv("KINORRT_KERNELS")
        assert np.array_equal(c.tf, t.tf) and np.array_equal(c.cost, t.cost)


@pytest.mark.parametrize("kind", ["fixed"])
def test_oscillating_model(spring, kind):
    """spring_mass_2d: the table search's certified costs equal the walk's within eps_rel, no
    point of the float reference's dense grid beats them, and most pairs are certified. (Only
    `fixed`: the test table's PFF K from the float reference's polarized costs is off by up to
    1e-7 of its scale, so its measured bound certifies few pairs; the wrong-table and C tests
    cover PFF on the cart-pole.)"""
    m, mt, _ = spring
    x0, xt = _pairs(m, kind, 48, 3)
    st = {}
    tf, ok, outs = mt._ktables[kind].search(x0, xt, lambda a, b, t: mt._call(
        f"{kind}_cost", len(a), [a, b, t.reshape(-1, 1)]), st)
    w = _walk(m, kind, x0, xt)
    assert ok.sum() >= 0.5 * len(ok), st
    assert np.abs(outs[0][ok] / w[1][ok] - 1.0).max() <= 1.01 * EPS
    ref = reference_for(m)
    for k in np.flatnonzero(ok)[:4]:
        J = outs[0][k]
        costs = ref.costs(kind, x0[k:k + 1], xt[k:k + 1], ref.search_grid(J))[0]
        assert np.nanmin(costs) >= J * (1 - EPS)
    r = mt.steer(kind, x0, xt)
    assert np.array_equal(r.cost[~ok], w[1][~ok]) and np.array_equal(r.cost[ok], outs[0][ok])


def _minimum_cell(ts, x0, xt, kind, mt):
    tf, ok, _ = ts.search(x0, xt, lambda a, b, t: mt._call(f"{kind}_cost", len(a),
                                                           [a, b, t.reshape(-1, 1)]))
    return tf, ok, np.searchsorted(ts.table.edges, tf) - 1


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_a_wrong_table_is_not_certified_into_a_worse_minimum(cartpole, kind, tmp_path):
    """The table lowered beyond its bound in the minimum's cell and in a cell far above it
    (delta left as it was): the search uses only what the table proves plus exact costs, so
    it never certifies a cost above the true minimum: those pairs fall back to the walk and
    the steer's costs equal the walk's (the dip's candidate has an exact cost above the
    table's claim, and the dip is then below the threshold)."""
    m, mt, tabs = cartpole
    x0, xt = _pairs(m, kind, 32, 11)
    tf, ok, cell = _minimum_cell(mt._ktables[kind], x0, xt, kind, mt)
    k = int(np.flatnonzero(ok)[0])
    bad = {key: v.copy() for key, v in tabs[kind].items()}
    far = int(np.searchsorted(bad["edges"], 3 * tf[k]))
    for c in (int(cell[k]), far):
        # a dip of 1e-4 of the diagonal's scale: z~^T P z~ lowered by 1e-4 |z~|^2
        bad["coef"][c, 0] -= 1e-4 * np.eye(bad["coef"].shape[-1])
    folder = ktable_ref.folder_with(artifacts.GENERATED / "cartpole_upright",
                                    tmp_path / "cartpole_upright", {kind: bad})
    mb = Model(folder)
    r = mb.steer(kind, x0, xt)
    w = _walk(m, kind, x0, xt)
    assert (r.cost <= w[1] * (1 + 1.01 * EPS)).all()
    assert r.cost[k] == w[1][k]          # the pair whose minimum was undermined: the walk's


def test_the_left_bound_holds(cartpole):
    """(0, t_lo]: J(s) >= J(b) - (b - s) max(0, X), X = 1 + lam_b^T v0 + |lam_b| |v0|
    (e^{|A| b} - 1) (ktable.py) against mpmath at s in (0, b), b = 0.05 and 1e-3 (wider than the
    tables' t_lo, where the bound is looser), on nearby pairs (whose J falls to the left the
    least steeply); the bound is not vacuous there (above 0.9 J(b) at s = b / 2 for b = 1e-3)."""
    m = load_model("cartpole_upright")
    a = float(np.linalg.norm(m.A, 2))
    for kind in ("fixed", "pff"):
        for b in (0.05, 1e-3):
            x0, xt = _pairs(m, kind, 3, 5, box=1.0, reach=0.05)
            lo = m.cost_at(kind, x0, xt, np.full(3, b))
            v0 = x0 @ m.A.T + m.c
            X = 1 + (lo.lam * v0).sum(1) + np.linalg.norm(lo.lam, axis=1) * \
                np.linalg.norm(v0, axis=1) * math.expm1(a * b)
            for s in (1e-3 * b, 0.5 * b, 0.99 * b):
                J = np.array([mp_cost(m, kind, x0[k], xt[k], s) for k in range(3)])
                bound = lo.cost - (b - s) * np.maximum(X, 0)
                assert (J >= bound).all(), (kind, b, s)
                if s == 0.5 * b and b == 1e-3:
                    assert (bound > 0.9 * lo.cost).all(), (kind, b, bound / lo.cost)


def test_c_passes_registered_on_load(cartpole):
    """A fresh process that imports only `kinorrt` (not kinorrt.kernels): load_model's table
    search runs the C passes; KINORRT_KERNELS=0 the twin."""
    _, mt, _ = cartpole
    code = ("import sys, kinorrt\n"
            "m = kinorrt.load_model(sys.argv[1])\n"
            "print(*(type(m._ktables[k].passes()).__name__ for k in ('fixed', 'pff')))\n")
    for flag, want in ((None, "KTableKernel KTableKernel"), ("0", "KTable KTable")):
        env = {k: v for k, v in os.environ.items() if k != "KINORRT_KERNELS"}
        if flag is not None:
            env["KINORRT_KERNELS"] = flag
        out = subprocess.run([sys.executable, "-c", code, str(mt.folder)], env=env,
                             capture_output=True, text=True, check=True)
        assert out.stdout.split() == want.split(), out.stdout + out.stderr


def test_switch_and_errors(cartpole, monkeypatch, tmp_path):
    """KINORRT_KTABLE=0: the walk only (bit for bit); a bad value: ConfigError; a malformed
    table: ArtifactError naming the field; a folder without tables: no table search."""
    m, mt, tabs = cartpole
    x0, xt = _pairs(m, "fixed", 8, 2)
    monkeypatch.setenv("KINORRT_KTABLE", "0")
    r, w = mt.steer("fixed", x0, xt), _walk(m, "fixed", x0, xt)
    assert np.array_equal(r.tf, w[0]) and np.array_equal(r.cost, w[1])
    monkeypatch.setenv("KINORRT_KTABLE", "maybe")
    with pytest.raises(ConfigError, match="KINORRT_KTABLE"):
        mt.steer("fixed", x0, xt)
    monkeypatch.delenv("KINORRT_KTABLE")
    assert not load_model("spring_mass_2d")._ktables and set(mt._ktables) == {"fixed", "pff"}
    bad = dict(tabs["fixed"])
    bad["weight"] = -bad["weight"]
    folder = ktable_ref.folder_with(artifacts.GENERATED / "cartpole_upright",
                                    tmp_path / "cartpole_upright", {"fixed": bad})
    with pytest.raises(ArtifactError, match="'weight'"):
        Model(folder)
