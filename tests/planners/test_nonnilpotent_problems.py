"""The bundled non-nilpotent problems planned end to end; every returned edge checked by an
independent integrator (scipy solve_ivp from the start of each stretch, quadrature cost,
dense obstacle sampling)."""
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from kinorrt.planners.core import Budget, make_planner
from kinorrt.problem.load import load_problem
from kinorrt.steering.model import load_model


@pytest.mark.parametrize("name,nodes,seed", [("cartpole", 120, 3), ("spring_mass", 150, 3),
                                             ("cw_rendezvous", 120, 3)])
def test_problem_solved_and_independently_valid(name, nodes, seed):
    problem = load_problem(name)
    model = load_model(problem.model)
    res = make_planner("kino", model, problem, np.random.default_rng(seed)).solve(
        Budget(nodes=nodes))
    assert res.solved, res.counts
    A, B, c, R = model.A, model.B, model.c, model.R
    x = np.array(problem.start, float)
    for e in res.path:
        # each edge from its own start (the path is continuous): integrating an unstable
        # model across edges would amplify the integrator's own 1e-11 by e^{4.65 t}
        np.testing.assert_allclose(e.x0, x, atol=1e-6 * max(1.0, np.abs(x).max()))
        x = np.array(e.x0, float)

        def u_of(s, e=e):
            return model.trajectory(e.x0, e.lam, e.tf, np.array([s]), x1=e.x1)[1][0]
        # segment by segment (|A| h <= 1/2) from the edge's own states, first from x0, the
        # last one to x1: integrating an unstable edge whole would amplify the integrator's
        # 1e-11 by e^{4.65 tf}; this checks every stretch of (x, u) against the dynamics
        steps = max(1, int(np.ceil(e.tf * 2 * np.abs(np.linalg.eigvals(A)).max())))
        knots = np.linspace(0.0, e.tf, steps + 1)
        X = model.trajectory(e.x0, e.lam, e.tf, knots, x1=e.x1)[0]
        X[0], X[-1] = e.x0, e.x1
        for k in range(steps):
            sol = solve_ivp(lambda s, y: A @ y + B @ u_of(s) + c, (knots[k], knots[k + 1]),
                            X[k], rtol=1e-11, atol=1e-11)
            np.testing.assert_allclose(sol.y[:, -1], X[k + 1],
                                       atol=1e-6 * max(1.0, np.abs(X[k + 1]).max()))
        x = np.array(e.x1, float)
        energy = quad(lambda s: float(u_of(s) @ R @ u_of(s)), 0.0, e.tf, limit=400,
                      epsabs=1e-12, epsrel=1e-10)[0]
        assert e.tf + energy == pytest.approx(e.cost, rel=1e-6)
        ts = np.linspace(0.0, e.tf, 2000)
        P = model.trajectory(e.x0, e.lam, e.tf, ts, x1=e.x1)[0][:, np.asarray(problem.position)]
        assert problem.world.points_free(P).all()
    assert np.all(np.abs(x - problem.goal.state) <= problem.goal.tolerance + 1e-6)
