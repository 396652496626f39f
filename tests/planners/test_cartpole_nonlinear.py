"""The nonlinear cart-pole (models/cartpole_nonlinear.toml) planned with ``--nlp accepted``.

Its linearization about upright must be the bundled cartpole_upright model exactly. The
reference dynamics are written out here in numpy from the Lagrangian (not from the spec's
strings), and every returned path edge is integrated with scipy under them: interval by
interval from the NLP's node states (the discretisation error, within 1e-6) and over the
whole edge from its start (within 1e-3: the upright pole amplifies the NLP's 1e-8 RK4 error
by up to e^{4.65 tf}); its dense states avoid the obstacles and keep |th| <= 0.6, the
path is continuous, reaches the goal and costs tf + int u^T R u (quadrature).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from kinorrt.codegen.spec import load_spec
from kinorrt.nlp.solver import load_nlp
from kinorrt.planners.core import make_planner
from kinorrt.problem.load import load_problem, parse_problem
from kinorrt.settings import Budget
from kinorrt.steering.artifacts import locate
from kinorrt.steering.model import load_model
from kinorrt.world.geometry import EdgeChecker

ROOT = Path(__file__).resolve().parents[2]
M, MP, L, G = 1.0, 0.1, 0.5, 9.81      # cart mass, pole point mass, pole length, gravity
SMALL = {"name": "cartpole_nl_small", "model": "cartpole_nonlinear", "start": [-1.0, 0, 0, 0],
         "domain": {"lower": [-2.5, -0.6], "upper": [2.5, 0.6]},
         "obstacles": [{"type": "box", "lo": [-0.2, 0.15], "hi": [0.2, 0.6]}],
         "goal": {"state": [1.0, 0, 0, 0], "tolerance": 0.1},
         "sampling": {"lower": [-3, -3], "upper": [3, 3]},
         "planner": {"step": 1.0, "radius": 1.5, "goal_bias": 0.3}}


def f_ref(x, u):
    """Cart-pole: (M + m) p'' + m l cos(th) th'' - m l sin(th) om^2 = f and
    l th'' + cos(th) p'' = g sin(th), solved for p'' and th''."""
    _, th, v, om = x
    s, c = math.sin(th), math.cos(th)
    det = M + MP * s * s
    pdd = (u[0] + MP * L * s * om * om - MP * G * s * c) / det
    return np.array([v, om, pdd, (G * s - c * pdd) / L])


def test_linearization_is_the_bundled_cartpole_upright():
    nl = load_spec(ROOT / "models" / "cartpole_nonlinear.toml")
    lin = load_spec(ROOT / "models" / "cartpole_upright.toml")
    assert nl.A == lin.A and nl.B == lin.B and nl.c == lin.c and nl.R == lin.R
    assert (nl.state, nl.input, nl.sampled, nl.free) == \
        (lin.state, lin.input, lin.sampled, lin.free)
    a, b = load_model("cartpole_nonlinear"), load_model("cartpole_upright")
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.B, b.B)
    x0, x1 = np.array([-1.0, 0.1, 0.5, -0.2]), np.array([1.0, -0.05, 0.0, 0.3])
    assert a.steer("fixed", x0, x1).cost[0] == b.steer("fixed", x0, x1).cost[0]


def test_generated_f_is_the_lagrangian_model():
    nlp = load_nlp(locate("cartpole_nonlinear"))
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, u = rng.uniform(-1, 1, 4) * [3, 0.6, 3, 3], rng.uniform(-10, 10, 1)
        got = np.asarray(nlp.f(x, u), dtype=float).ravel()
        np.testing.assert_allclose(got, f_ref(x, u), rtol=1e-13, atol=1e-13)
    # and its Jacobian at upright is the linear model's A, B (central differences)
    A, B = load_model("cartpole_upright").A, load_model("cartpole_upright").B
    h, z = 1e-6, np.zeros(4)
    J = np.stack([(f_ref(z + h * e, [0.0]) - f_ref(z - h * e, [0.0])) / (2 * h)
                  for e in np.eye(4)], axis=1)
    np.testing.assert_allclose(J, A, atol=1e-8)
    np.testing.assert_allclose((f_ref(z, [h]) - f_ref(z, [-h])) / (2 * h), B[:, 0], atol=1e-8)


def verify_path(res, problem, model):
    """The checks of the module docstring; returns (worst interval error, worst edge miss)."""
    assert res.solved and res.path
    assert np.array_equal(res.path[0].x0, problem.start)
    assert problem.goal.contains(res.path[-1].x1)
    assert math.isclose(res.cost, sum(e.cost for e in res.path), rel_tol=1e-12)
    checker = EdgeChecker.for_problem(problem)
    R = model.R
    worst_seg = worst_edge = 0.0
    for k, e in enumerate(res.path):
        if k:
            assert np.array_equal(e.x0, res.path[k - 1].x1)
        d = e.dense
        assert d is not None and math.isclose(d.t[-1], e.tf)

        def rhs(t, x, d=d):
            return f_ref(x, d.inputs([t])[0])
        for j in range(len(d.t) - 1):
            sol = solve_ivp(rhs, (d.t[j], d.t[j + 1]), d.X[j], method="DOP853", rtol=1e-12,
                            atol=1e-12)
            worst_seg = max(worst_seg, float(np.max(np.abs(sol.y[:, -1] - d.X[j + 1]))))
        sol = solve_ivp(rhs, (0.0, e.tf), e.x0, method="DOP853", rtol=1e-12, atol=1e-12)
        worst_edge = max(worst_edge, float(np.max(np.abs(sol.y[:, -1] - e.x1))))
        t = np.linspace(0.0, e.tf, int(math.ceil(e.tf / 0.002)) + 1)
        X, U = d.states(t), d.inputs(t)
        assert checker.sampled_valid(t, X, U, 0.0)
        assert np.all(np.abs(X[:, 1]) <= 0.6 + 1e-6)
        energy = sum(quad(lambda s: float(d.inputs([s])[0] @ R @ d.inputs([s])[0]),
                          d.t[j], d.t[j + 1], epsabs=1e-13, epsrel=1e-12)[0]
                     for j in range(len(d.t) - 1))
        assert e.tf + energy == pytest.approx(e.cost, rel=1e-6, abs=1e-9)
    assert worst_seg < 1e-6 and worst_edge < 1e-3
    return worst_seg, worst_edge


def test_small_cartpole_planned_on_f_and_verified():
    problem = parse_problem(SMALL)
    model = load_model("cartpole_nonlinear")
    nlp = load_nlp(locate("cartpole_nonlinear"))
    res = make_planner("kino", model, problem, np.random.default_rng(2), nlp=nlp,
                       nlp_mode="accepted").solve(Budget(nodes=12))
    c = res.counts
    assert c["nlp_solves"] > 0
    assert c["nlp_rejected"] == c["nlp_failures"] + c["nlp_invalid"] + c["nlp_unverified"]
    verify_path(res, problem, model)


@pytest.mark.slow
def test_bundled_cartpole_nonlinear_planned_and_verified():
    problem = load_problem("cartpole_nonlinear")
    model = load_model(problem.model)
    nlp = load_nlp(locate(problem.model))
    res = make_planner("kino", model, problem, np.random.default_rng(0), nlp=nlp,
                       nlp_mode="accepted").solve(Budget(nodes=120))
    verify_path(res, problem, model)
