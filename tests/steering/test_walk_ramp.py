"""The scaled frame's tiny-tf ramp bound (codegen/walk_frame_ramp.py,
kinorrt/steering/walk_ramp.py): below the TRUE cost (tests/reference.py's mp_cost, mpmath,
not the float closed form, which is inaccurate below t ~ 0.03 on the cart-pole) on spans
left and right of anchors down to t = 1e-6, for the anchor's own costate, the exact one and
perturbed ones; tight at the anchor; the search's minima with it against the reference."""
import math

import numpy as np
import pytest

import kinorrt
from frame_models import SPECS, flag_search_check, frame_search, random_pairs
from kinorrt.steering.walk_frame import _FTable
from kinorrt.steering.walk_ramp import Ramp, lam_rows
from reference import mp_cost, mp_solve
from regimes import pairs


def _pairs(name, kind, ref, regime, count, seed):
    rng = np.random.default_rng(seed)
    if name in SPECS:
        return random_pairs(ref, kind, count, rng)
    return pairs(kinorrt.load_model(name), kind, regime, count, rng)


def _check(name, kind, regime, count, seed, nb=6):
    """Every span bound below mp_cost at points of its span; returns the tightness at the
    anchors (bound / J(b) with the anchor's own costate)."""
    ref, p, row = frame_search(name, kind)
    ft = _FTable(p)
    A, c = np.asarray(p["A"], float), np.asarray(p["c"], float)
    t_max = p["frame"]["ramp"]["t_max"]
    x0s, tgs = _pairs(name, kind, ref, regime, count, seed)
    rng = np.random.default_rng(seed + 1)
    tight, checked = [], 0
    for x0, xt in zip(x0s, tgs):
        cache = {}

        def J(t):
            if t not in cache:
                cache[t] = mp_cost(ref, kind, x0, xt, t)
            return cache[t]
        rp = Ramp(p, x0, xt, A @ x0 + c)
        for b in np.geomspace(2e-3, t_max, nb):
            b = float(b)
            lams = []
            lr = lam_rows(ft, row(b)[0], x0, xt)
            if np.all(np.isfinite(lr)):
                lams.append(("own", lr))
            if kind == "fixed":                   # the exact costate (mpmath)
                lams.append(("exact", -0.5 * mp_solve(ref, kind, x0, xt, b)[1]))
            base = lams[-1][1] if lams else rng.standard_normal(len(p["frame"]["ramp"]["rows"]))
            lams.append(("perturbed", base * (1.0 + 0.3 * rng.standard_normal(base.shape))))
            for what, lam in lams:
                d = rp.data(np.asarray(lam, float), b)
                if d is None:
                    continue
                if what == "own":
                    tight.append(rp.bound(d, b, b) / J(b))
                spans = [(f * b, b) for f in (0.0, 0.5, 0.9)] + [(1e-6, b)] + \
                    [(b, min(b * g, t_max)) for g in (1.1, 2.0, 5.0)]
                for tj, tm in spans:
                    if not tm > tj:
                        continue
                    lb = rp.bound(d, tj, tm)
                    for t in (max(tj, 1e-6), math.sqrt(max(tj, 1e-6) * tm), tm):
                        checked += 1
                        assert lb <= J(t) * (1.0 + 1e-12), (what, b, tj, tm, t, lb, J(t))
    assert checked > 0
    return tight


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_ramp_bound_is_below_the_true_cost_on_the_cartpole(kind):
    """Nominal and nearby pairs: every span's bound is below mpmath's cost, and the bound
    with the anchor's own costate is tight at the anchor where the row is accurate."""
    tight = []
    for regime, seed in (("nominal", 3), ("nearby", 4)):
        tight += _check("cartpole_upright", kind, regime, 1, seed, nb=5)
    assert len(tight) >= 6
    # not vacuous: at most anchors the bound is within 10% of J(b)
    assert np.median(tight) > 0.9, tight


@pytest.mark.parametrize("name,kind", [("pendulum_up", "pff"), ("twin_pend", "fixed"),
                                       ("twin_pend", "pff")] + [
    pytest.param(*nk, marks=pytest.mark.slow) for nk in (("pendulum_up", "fixed"),
                                                         ("spiral_up", "fixed"))])
def test_ramp_bound_is_below_the_true_cost_on_new_models(name, kind):
    """Models not in the repository (an upright pendulum, two upright pendulums with two
    coupled inputs and off-diagonal R, an unstable spiral with drift)."""
    tight = _check(name, kind, "nominal", 1, 7, nb=3)
    assert len(tight) > 0


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fixed", "pff"])
@pytest.mark.parametrize("regime", ["nominal", "nearby", "fast", "scaled_1e-3"])
def test_ramp_bound_sweep_on_the_cartpole(kind, regime):
    _check("cartpole_upright", kind, regime, 6, 11, nb=8)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_ramp_bound_on_the_mixed_model(kind):
    _check("mixed6", kind, "nominal", 3, 5, nb=5)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_ramp_search_minima_and_fewer_probes(kind, monkeypatch):
    """The twin's search with the ramp bound: the same minima as without it (and the
    reference's), with fewer exact probes on bench-like pairs."""
    ref, p, row = frame_search("cartpole_upright", kind)
    rng = np.random.default_rng(0)
    n, samp, N = ref.n, ref.sampled, 3
    x0 = rng.uniform(-1, 1, (N, n))
    x1 = rng.uniform(-1, 1, (N, n))
    x0[:, samp] = rng.uniform(0, 20, (N, len(samp)))
    x1[:, samp] = x0[:, samp] + rng.uniform(-4, 4, (N, len(samp)))
    tg = x1 if kind == "fixed" else x1[:, samp]
    flag_search_check(monkeypatch, "RAMP", ref, p, row, kind, x0, tg, 0.8)
