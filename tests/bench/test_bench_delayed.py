"""`kinorrt bench delayed`: the numeric steering route and the delayed-vs-non-delayed table."""
import numpy as np
import pytest

from kinorrt.bench import delayed
from kinorrt.cli.main import main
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
    assert route._call is None and route.n == 4          # kernels off, the rest delegated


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
