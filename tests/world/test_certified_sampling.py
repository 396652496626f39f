"""kinorrt.world.linear.CertifiedSampling: the margins hold between samples, an accepted edge
is valid on a fine grid, a clearly valid edge is accepted, and the small expm is scipy's."""
from collections import defaultdict

import numpy as np
import pytest
from scipy.linalg import expm as scipy_expm

import kinorrt
from kinorrt.planners.edges import ClosedFormEdges
from kinorrt.problem.load import load_problem
from kinorrt.world.geometry import EdgeChecker
from kinorrt.world.linear import CertifiedSampling, expm
from regimes import pairs

PROBLEMS = ("spring_mass", "cartpole", "cw_rendezvous")


def test_expm_is_scipys():
    rng = np.random.default_rng(0)
    for scale in (0.0, 1e-8, 0.3, 2.0, 40.0):
        M = rng.normal(size=(3, 5, 5)) * scale
        want = scipy_expm(M)
        np.testing.assert_allclose(expm(M), want, rtol=0, atol=1e-12 * np.abs(want).max())
    assert np.isnan(expm(np.full((2, 2), np.inf))).all()


@pytest.mark.parametrize("name", ["spring_mass_2d", "cartpole_upright", "clohessy_wiltshire",
                                  "double_integrator_drag_2d"])
def test_margins_bound_the_edge_between_samples(name):
    model = kinorrt.load_model(name)
    cs = CertifiedSampling(model.A, model.B, model.R, model.c)
    rng = np.random.default_rng(1)
    x0, tg = pairs(model, "fixed", "nearby", 6, rng)
    x0, tg = x0 * 0.2, tg * 0.2
    b = model.steer("fixed", x0, tg)
    pos = model.sampled
    for i in range(6):
        tf = float(b.tf[i])
        t = np.linspace(0.0, tf, cs.intervals(tf) + 1)
        rho = 0.5 * (t[1] - t[0])
        if model.two_sided:
            X, U, mus = model.trajectory_ends(x0[i], b.xf[i], tf, t)
        else:
            X, U = model.trajectory(x0[i], b.lam[i], tf, t)
            mus = cs.costates(b.lam[i], tf, t)
        mp, ms, mi = cs.margins(X, U, mus, rho, pos)
        fine = np.linspace(0.0, tf, 4001)
        if model.two_sided:
            Xf, Uf, _ = model.trajectory_ends(x0[i], b.xf[i], tf, fine)
        else:
            Xf, Uf = model.trajectory(x0[i], b.lam[i], tf, fine)
        near = np.abs(fine[:, None] - t[None]) <= rho * (1 + 1e-12)      # (F, T)
        for k in range(t.size):
            sel = near[:, k]
            dx = np.abs(Xf[sel] - X[k])
            slack = 1e-9 * max(1.0, np.abs(X).max())
            assert (dx <= ms[k] + slack).all()
            assert (np.linalg.norm(Xf[sel][:, pos] - X[k, pos], axis=1) <= mp[k] + slack).all()
            assert (np.abs(Uf[sel] - U[k]) <= mi[k] + 1e-9 * max(1.0, np.abs(U).max())).all()
        # and the margins are not vacuous: second order in rho
        assert mp.max() <= 2 * np.linalg.norm((Xf[1:] - Xf[:-1])[:, pos], axis=1).sum() + 1.0


def _fine_valid(problem, X, U):
    """Validity on a dense grid of samples: domain, obstacles, state and input bounds."""
    w = problem.world
    ok = w.points_free(X[:, np.asarray(problem.position)]).all()
    if problem.state_lower is not None:
        ok &= bool(((X >= problem.state_lower - 1e-9) & (X <= problem.state_upper + 1e-9)).all())
    if problem.input_lower is not None:
        ok &= bool(((U >= problem.input_lower - 1e-9) & (U <= problem.input_upper + 1e-9)).all())
    return bool(ok)


def _clearance(problem, X):
    """Smallest distance of the centre to an obstacle or the domain boundary (fine grid)."""
    w = problem.world
    P = X[:, np.asarray(problem.position)]
    d = np.minimum(P - w.lower, w.upper - P).min()
    for c, r in zip(w.sphere_centers, w.sphere_radii):
        d = min(d, float((np.linalg.norm(P - c, axis=1) - r).min()))
    return d


@pytest.mark.parametrize("name", PROBLEMS)
def test_accepted_edges_are_valid_and_clear_edges_accepted(name):
    problem = load_problem(name)
    model = kinorrt.load_model(problem.model)
    checker = EdgeChecker.for_problem(problem)
    edges = ClosedFormEdges(model, checker, problem.position, defaultdict(int), None)
    rng = np.random.default_rng(5)
    lo, hi = np.asarray(problem.sample_lower), np.asarray(problem.sample_upper)
    K = 60
    x0 = rng.uniform(lo, hi, (K, model.n))
    x1 = x0 + rng.uniform(-1, 1, (K, model.n)) * 0.25 * (hi - lo)
    b = model.steer("fixed", x0, x1)
    accepted = clear = 0
    for i in range(K):
        tf = float(b.tf[i])
        ok = edges.valid(x0[i], b.lam[i], tf, b.xf[i])
        fine = np.linspace(0.0, tf, 20001)
        X, U = model.trajectory(x0[i], b.lam[i], tf, fine, x1=b.xf[i])
        if not np.isfinite(X).all():
            assert not ok
            continue
        truth = _fine_valid(problem, X, U)
        assert truth or not ok, (i, tf)                 # accepted => valid
        if ok:
            accepted += 1
        # valid with clearance and without bounds in play: accepted
        if truth and _clearance(problem, X) > 0.02 and problem.state_lower is None \
                and problem.input_lower is None:
            clear += 1
            assert ok, (i, tf)
    assert accepted > 0
    assert checker.counts["checks"] == K


def test_bench_geometry_times_the_non_nilpotent_problems(capsys):
    """`kinorrt bench geometry`'s rows for the non-nilpotent problems: certified and dense
    sampling side by side on the same edges."""
    from types import SimpleNamespace
    from kinorrt.bench import geometry as bench
    bench._linear_rows(SimpleNamespace(linear_edges=6, repeats=1), np.random.default_rng(0))
    out = capsys.readouterr().out
    for name in PROBLEMS:
        assert f"{name} linear (" in out
    assert out.count("dense") >= 6 and "certified" in out


@pytest.mark.parametrize("name", ["spring_mass_2d", "cartpole_upright", "clohessy_wiltshire",
                                  "double_integrator_drag_2d"])
def test_own_evaluation_matches_the_models_trajectory(name):
    """The samples CertifiedSampling evaluates itself (first grid forward, or from both ends
    at anchors; a split sample's children) are the model's closed-form trajectory to 1e-10
    of the edge's magnitude."""
    model = kinorrt.load_model(name)
    cs = CertifiedSampling(model.A, model.B, model.R, model.c, model.unstable_rate)
    rng = np.random.default_rng(4)
    x0, tg = pairs(model, "fixed", "nearby", 12, rng)
    b = model.steer("fixed", x0, tg)
    checked = 0
    for i in range(12):
        tf = float(b.tf[i])
        if not np.isfinite(tf):
            continue
        t = np.linspace(0.0, tf, cs.intervals(tf) + 1)
        if model.two_sided:
            def ev(s, i=i):
                return model.trajectory_ends(x0[i], b.xf[i], tf, s)
            assert cs.anchors(t.size - 1, t[1] - t[0]).size < t.size
            _, X, U, M = cs.coarse(x0[i], b.lam[i], tf, t.size - 1, ev)
            Xr, Ur, Mr = ev(t)
        else:
            _, X, U, M = cs.coarse(x0[i], b.lam[i], tf, t.size - 1)
            if X is None:
                continue
            Xr, Ur = model.trajectory(x0[i], b.lam[i], tf, t)
            Mr = cs.costates(b.lam[i], tf, t)
        scale = max(1.0, np.abs(Xr).max(), np.abs(Mr).max())
        np.testing.assert_allclose(X, Xr, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(M, Mr, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(U, Ur, rtol=0, atol=1e-10 * max(1.0, np.abs(Ur).max()))
        off = 0.5 * (t[1] - t[0]) * np.array([-0.75, -0.25, 0.25, 0.75])
        Xc, Mc = cs.children(X, M, off)
        tc = (t[:, None] + off[None]).ravel()
        keep = (tc >= 0) & (tc <= tf)
        if model.two_sided:
            Xcr = model.trajectory_ends(x0[i], b.xf[i], tf, tc[keep])[0]
        else:
            Xcr = model.trajectory(x0[i], b.lam[i], tf, tc[keep])[0]
        np.testing.assert_allclose(Xc.reshape(-1, model.n)[keep], Xcr, rtol=0,
                                   atol=1e-10 * scale)
        checked += 1
    assert checked >= 6
