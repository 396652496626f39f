"""`kinorrt bench delayed`: the numeric steering route and the delayed-vs-non-delayed table."""
import numpy as np
import pytest

from kinorrt.bench import delayed
from kinorrt.cli.main import main
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model


@pytest.fixture(scope="module")
def di2d_model():
    return load_model("double_integrator_2d")


def test_numeric_route_matches_the_closed_form(di2d_model):
    route = delayed.NumericRoute(di2d_model)
    rng = np.random.default_rng(3)
    x0 = np.column_stack([rng.uniform(0, 20, (6, 2)), rng.uniform(-1, 1, (6, 2))])
    target = x0[:, :2] + rng.uniform(-4, 4, (6, 2))
    exact = di2d_model.steer("pff", x0, target)
    num = route.steer("pff", x0, target)
    np.testing.assert_allclose(num.tf, exact.tf, rtol=1e-5)
    np.testing.assert_allclose(num.cost, exact.cost, rtol=1e-8)
    at = route.cost_at("fixed", x0, np.column_stack([target, np.zeros((6, 2))]), 2.5)
    ref = di2d_model.cost_at("fixed", x0, np.column_stack([target, np.zeros((6, 2))]), 2.5)
    np.testing.assert_allclose(at.cost, ref.cost)
    assert route.numeric_calls == 12
    assert route.n == 4 and route.nilpotent              # the rest is delegated
    assert route.batch_function("pff_opt") is None and route.batch_function("fixed_cost") is None
    assert route.batch_function("poly") == di2d_model.batch_function("poly")


def test_numeric_route_keeps_the_steering_kernels_off(di2d_model):
    problem = load_problem("di2d")
    route = delayed.NumericRoute(di2d_model)
    for name in ("kino", "kino-delayed"):
        p = make_planner(name, route, problem, np.random.default_rng(0))
        assert p.choose_kernel is None and p.rewire_kernel is None
        calls = route.numeric_calls
        p.solve(Budget(nodes=6))
        assert route.numeric_calls > calls                 # steering went through the route


def test_bench_delayed_prints_both_routes(capsys):
    assert main(["bench", "delayed", "--problems", "di2d", "--seeds", "1", "--numeric-seeds",
                 "1", "--nodes", "30", "--numeric-nodes", "8", "--cap", "30"]) == 0
    out = capsys.readouterr().out
    for route in ("compiled", "numeric"):
        assert f"di2d {route}: kino-delayed per node" in out
        assert f"di2d {route}: kinodynamic-delayed per node" in out
    assert "paper: 3x" in out and out.count("di2d ") >= 8


def test_bench_delayed_rejects_unknown_route():
    with pytest.raises(SystemExit):
        main(["bench", "delayed", "--routes", "matlab"])
