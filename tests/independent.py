"""Independent checks of a planned path of a linear model (scipy only, no planner code):
every edge integrated stretch by stretch with solve_ivp under its own control, its cost by
quadrature, its positions sampled densely against the world, its states and inputs against
the problem's bounds, the path continuous from the start to the goal region."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp


def check_path(problem, model, res, samples=2000):
    """Assert that ``res`` (a solved `Result` of ``problem`` on the linear ``model``) is a
    valid path by the independent checks of the module docstring."""
    assert res.solved, res.counts
    A, B, c, R = model.A, model.B, model.c, model.R
    pos = np.asarray(problem.position)
    x = np.array(problem.start, float)
    for e in res.path:
        # each edge from its own start (the path is continuous): integrating an unstable
        # model across edges would amplify the integrator's own 1e-11 by e^{mu t}
        np.testing.assert_allclose(e.x0, x, atol=1e-6 * max(1.0, np.abs(x).max()))

        def u_of(s, e=e):
            return model.trajectory(e.x0, e.lam, e.tf, np.array([s]), x1=e.x1)[1][0]
        # segment by segment (|A| h <= 1/2) from the edge's own states, first from x0, the
        # last one to x1
        rate = max(float(np.abs(np.linalg.eigvals(A)).max()), 1e-3)
        steps = max(1, int(np.ceil(e.tf * 2 * rate)))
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
        ts = np.linspace(0.0, e.tf, samples)
        Xs, Us = model.trajectory(e.x0, e.lam, e.tf, ts, x1=e.x1)
        assert problem.world.points_free(Xs[:, pos]).all()
        for lo, hi, V in ((problem.state_lower, problem.state_upper, Xs),
                          (problem.input_lower, problem.input_upper, Us)):
            if lo is not None:
                slack = 1e-6 * np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, 0)))
                assert (V >= lo - slack).all() and (V <= hi + slack).all()
    goal = problem.goal
    assert np.all(np.abs(x - goal.state) <= goal.tolerance + 1e-6)
