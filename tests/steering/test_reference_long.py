"""The large-tf Riccati reference (tests/reference_long.py) against mpmath and the float
reference, on the bundled cart-pole and on a 2-input unstable model with drift, off-diagonal R
and a terminal penalty (no generated code involved)."""
from types import SimpleNamespace

import numpy as np
import pytest

import kinorrt
from reference import NumericModel, mp_cost
from reference_long import HybridReference, LongReference, reference_for

# two coupled inverted pendulums on a cart-like base, a constant push c, R with coupling
TWO_INPUT = SimpleNamespace(
    A=[[0, 0, 1, 0], [0, 0, 0, 1], [2.0, 0.5, 0, 0], [0.3, 1.2, 0, -0.4]],
    B=[[0, 0], [0, 0], [1, 0.2], [0, 1]], c=[0.0, 0.1, -0.3, 0.2],
    R=[[1.0, 0.3], [0.3, 2.0]], sampled=[0, 1], free=[2, 3], S=np.diag([0.5, 2.0]),
    kinds=("fixed", "pff", "pffs"))


def _pairs(model, kind, scale, count, seed):
    rng = np.random.default_rng(seed)
    n = np.asarray(model.A).shape[0]
    x0 = rng.uniform(-1, 1, (count, n)) * scale
    x1 = rng.uniform(-1, 1, (count, n)) * scale
    return x0, (x1 if kind == "fixed" else x1[:, model.sampled])


def _models():
    return [("cartpole_upright", kinorrt.load_model("cartpole_upright")), ("two_input", TWO_INPUT)]


@pytest.mark.parametrize("name,model", _models())
def test_long_reference_matches_mpmath(name, model):
    """From t0 to 80 s (mpmath needs ~40 + 0.9 mu t digits: 400 at 80 s on the cart-pole),
    every kind and three scales, within 1e-9 relative."""
    for kind in model.kinds:
        ref = LongReference(model, str(kind))
        ts = np.array([ref.t0 * 1.3, 2 * ref.t0, 80.0])
        for scale in (1e-2, 1.0, 1e3):
            x0, tg = _pairs(model, str(kind), scale, 2, seed=3)
            got = ref.costs(x0, tg, ts)
            want = np.array([[mp_cost(model, str(kind), x0[k], tg[k], t) for t in ts]
                             for k in range(2)])
            assert np.abs(got - want).max() <= 1e-9 * np.abs(want).min(), (kind, scale)


def test_long_reference_is_consistent_where_the_float_one_drifts(monkeypatch):
    """At 1e5 s on the cart-pole (mpmath would need 4e5 digits) two independent integrations,
    LSODA from t0 and Radau from 2 t0, agree to 1e-10 relative, while the float doubling is
    off by more than the sweep's tolerance (1e-7)."""
    import reference_long
    m = kinorrt.load_model("cartpole_upright")
    t = np.array([1e5])
    for kind in m.kinds:
        x0, tg = _pairs(m, str(kind), 10.0, 3, seed=4)
        a = LongReference(m, str(kind)).costs(x0, tg, t)[:, 0]
        with monkeypatch.context() as mp:
            mp.setattr(reference_long, "METHOD", "Radau")
            ref = LongReference(m, str(kind), t0=2 * reference_long.default_t0(m.A))
            b = ref.costs(x0, tg, t)[:, 0]
        assert np.abs(a - b).max() <= 1e-10 * np.abs(a).min(), kind
        if kind == "fixed":
            flo = NumericModel.of(m).costs(str(kind), x0, tg, t)[:, 0]
            assert np.abs(flo - a).max() > 1e-7 * np.abs(a).max()


def test_hybrid_reference_joins_the_float_reference():
    """Between t_long and 300 s the float reference is sound on the cart-pole: the hybrid's two
    sides agree there to 1e-9 (every kind), and below t_long it is the float reference."""
    m = kinorrt.load_model("cartpole_upright")
    hyb = reference_for(m)
    assert isinstance(hyb, HybridReference) and not isinstance(
        reference_for(kinorrt.load_model("spring_mass_2d")), HybridReference)
    flo = NumericModel.of(m)
    t = np.geomspace(hyb.t_long, 60.0, 7)
    for kind in m.kinds:
        x0, tg = _pairs(m, str(kind), 5.0, 4, seed=5)
        a = hyb.costs(str(kind), x0, tg, t)
        b = flo.costs(str(kind), x0, tg, t)
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).min()
        lo = np.array([0.1, 1.0])
        assert np.array_equal(hyb.costs(str(kind), x0, tg, lo), flo.costs(str(kind), x0, tg, lo))
        at = hyb.costs_at(str(kind), x0, tg, np.array([0.5, 20.0, 40.0, 55.0]))
        assert np.allclose(at, [hyb.costs(str(kind), x0[k:k + 1], tg[k:k + 1], [s])[0, 0]
                                for k, s in enumerate([0.5, 20.0, 40.0, 55.0])], rtol=1e-12)


def test_hybrid_grid_reaches_long_times():
    hyb = reference_for(kinorrt.load_model("cartpole_upright"))
    g = hyb.search_grid(3e7)
    assert g.max() >= 3e7 * 0.99 and g.max() <= 3e7 and np.all(np.diff(np.log(g)) < 0.01)
    assert hyb.search_grid(500.0).max() <= 500.0
