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
