"""The exact cost test of `kinorrt.planners.exact` against the generated steering."""
import numpy as np
import pytest

from kinorrt.planners.bound import CostBound
from kinorrt.planners.exact import ExactCost
from kinorrt.steering.model import load_model


def _pairs(m, kind, K, rng):
    n, d = m.n, len(m.sampled)
    x0, x1 = rng.uniform(-2, 2, (K, n)), rng.uniform(-2, 2, (K, n))
    x0[:, :d], x1[:, :d] = rng.uniform(0, 3, (K, d)), rng.uniform(0, 3, (K, d))
    return x0, (x1 if kind == "fixed" else x1[:, m.sampled])


@pytest.mark.parametrize("model_name", ["double_integrator_2d", "double_integrator_3d",
                                        "quadrotor_10d"])
def test_exact_test_keeps_every_winner_and_little_else(model_name):
    """Never prunes an edge whose steered cost is below the slack (slacks from 0.3x to 6x
    the optimum, many right at it); keeps few others that lose by more than 0.1%
    (penalty-free kinds: under 2% of the winners)."""
    m = load_model(model_name)
    rng = np.random.default_rng(7)
    for kind in m.kinds:
        ex = ExactCost.for_model(m, np.arange(m.n) if kind == "fixed" else m.sampled)
        assert ex is not None
        x0, tg = _pairs(m, kind, 3000, rng)
        opt = m.steer(kind, x0, tg).cost
        s = np.concatenate([opt[:1000] * rng.uniform(0.3, 6.0, 1000),
                            opt[1000:2000] * (1 + rng.uniform(-1e-5, 1e-5, 1000)),
                            opt[2000:] * rng.uniform(0.9, 1.1, 1000)])
        keep = ex.can_matter(x0, tg, s)
        win = opt < s
        assert np.all(keep[win])
        clear = s < opt * (1 - 1e-3)        # losers not within a hair of the slack
        extra = np.count_nonzero(keep & clear)
        if kind == "pffs":   # the penalty is left out: a bound, tighter than the Gramian's
            old = CostBound.for_model(m, m.sampled).can_matter(x0, tg, s)
            assert extra < 0.8 * np.count_nonzero(old & clear)
        else:
            assert extra <= 0.02 * np.count_nonzero(win) + 5
        # one start shared by all (Rewire), one target shared by all (ChooseParent)
        np.testing.assert_array_equal(ex.can_matter(x0[0], tg, s),
                                      ex.can_matter(np.repeat(x0[:1], len(s), 0), tg, s))
        np.testing.assert_array_equal(ex.can_matter(x0, tg[0], s),
                                      ex.can_matter(x0, np.repeat(tg[:1], len(s), 0), s))


@pytest.mark.parametrize("model_name", ["double_integrator_2d", "quadrotor_10d"])
def test_polynomial_is_the_cost_and_estimate_bounds_it(model_name):
    """h(t) / t^(2b) is the generated cost at the optimal time (penalty-free kinds),
    and `estimate` (a cost on a time grid) is never below the optimum."""
    m = load_model(model_name)
    rng = np.random.default_rng(3)
    for kind in m.kinds:
        ex = ExactCost.for_model(m, np.arange(m.n) if kind == "fixed" else m.sampled)
        x0, tg = _pairs(m, kind, 500, rng)
        b = m.steer(kind, x0, tg)
        h = ex.h(x0, tg)
        c = (h.T * b.tf[:, None] ** (np.arange(h.shape[0]) - ex.b2)).sum(1)
        if kind != "pffs":
            np.testing.assert_allclose(c, b.cost, rtol=1e-9)
            assert np.all(ex.estimate(h) >= b.cost * (1 - 1e-9))
        else:
            assert np.all(c <= b.cost * (1 + 1e-9))


def test_not_for_models_outside_chains_of_integrators():
    assert ExactCost.for_model(load_model("double_integrator_drag_2d"), [0, 1]) is None
