"""The numeric comparison route of `kinorrt bench steer` (kinorrt.steering.numeric): what a
user would write without the generator. Its minima must be real costs, so that the bench's
"generated worse than numeric" count means something."""
import numpy as np
import pytest

from kinorrt.bench.steer import _pairs
from kinorrt.steering.model import load_model
from kinorrt.steering.numeric import NumericSteer


@pytest.mark.parametrize("name", ["double_integrator_2d", "double_integrator_drag_2d",
                                  "spring_mass_2d"])
def test_numeric_route_finds_real_costs(name):
    """On a nilpotent, a damped and an oscillating model: every cost the route returns is at
    least its tf (J(t) >= t), and it is never below the generated global minimum; on the
    damped model (where the Van Loan block's e^{-A^T t} once gave costs of -1e13 at t = 1000)
    it finds the generated minimum."""
    model = load_model(name)
    num = NumericSteer(model)
    x0, xt = _pairs(model, "fixed", 6, np.random.default_rng(3))
    gen = model.steer("fixed", x0, xt)
    for i in range(len(x0)):
        tf, cost = num.steer("fixed", x0[i], xt[i])
        assert np.isfinite(cost) and cost >= tf
        assert cost >= gen.cost[i] * (1 - 1e-9)
        if name == "double_integrator_drag_2d":
            assert cost == pytest.approx(gen.cost[i], rel=1e-6)


@pytest.mark.parametrize("user", ["damped4", "spiral4"])
def test_numeric_route_costs_are_the_reference_costs_on_a_users_model(user_models, user):
    """A user's stiffer damped model (poles -1, -2, -0.2 +- 2i; tests/user_specs.py) and an
    unstable spiral: each cost the route returns is the independent reference's cost at its
    tf, so never below the generated minimum (the single Van Loan exponential once gave 39
    where the cost is 1640, and `bench steer` reported 'generated worse than numeric on
    10/10')."""
    from reference import NumericModel
    model = load_model(user_models(user).folder)
    ref = NumericModel.of(model)
    num = NumericSteer(model)
    for kind in ("fixed", "pff"):
        x0, xt = _pairs(model, kind, 5, np.random.default_rng(0))
        gen = model.steer(kind, x0, xt)
        for i in range(len(x0)):
            tf, cost = num.steer(kind, x0[i], xt[i])
            want = ref.costs_at(kind, x0[i:i + 1], xt[i:i + 1], np.array([tf]))[0]
            assert cost == pytest.approx(want, rel=1e-6)
            assert cost >= gen.cost[i] * (1 - 1e-9)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_numeric_route_costs_are_the_reference_costs_on_the_cartpole(kind):
    """The cart-pole about upright (eigenvalues 0, 0, +-4.65): the route evaluates the cost in
    the modal split, so its costs are the independent reference's at any t of the scan (the
    plain formula's Gramian passes condition 1e16 within seconds: costs 2-10 times too low,
    and `bench steer` reported 'generated worse than numeric on 20/20'), and the minima it
    returns are never below the generated global minimum."""
    from reference import NumericModel
    model = load_model("cartpole_upright")
    ref = NumericModel.of(model)
    num = NumericSteer(model)
    x0, xt = _pairs(model, kind, 4, np.random.default_rng(0))
    for t in (0.2, 0.5, 3.0, 20.0, 150.0):
        want = ref.costs_at(kind, x0, xt, np.full(len(x0), t))
        got = [num.cost(kind, x0[i], xt[i], t) for i in range(len(x0))]
        np.testing.assert_allclose(got, want, rtol=1e-8)
    gen = model.steer(kind, x0, xt)
    for i in range(len(x0)):
        tf, cost = num.steer(kind, x0[i], xt[i])
        want = ref.costs_at(kind, x0[i:i + 1], xt[i:i + 1], np.array([tf]))[0]
        assert cost == pytest.approx(want, rel=1e-8)
        assert cost >= gen.cost[i] * (1 - 1e-9)
