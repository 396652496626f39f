"""No NaN reaches a tree: a steered row whose cost is NaN is a rejected candidate, counted
in ``nan_costs`` (kinorrt.planners.edges.count_nan)."""
from dataclasses import replace

import numpy as np

from kinorrt.planners.core import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model


class NanEveryThird:
    """The real double integrator, with the cost of every third steered row NaN (and its
    running cost and costate, as a broken evaluation would give); no compiled loops, so the numpy paths run."""

    def __init__(self, model):
        self.inner = model
        for k in ("name", "n", "m", "state_names", "input_names", "sampled", "free", "A", "B",
                  "c", "R", "S", "nilpotent", "kinds", "bounds", "degrees", "poly_degrees"):
            setattr(self, k, getattr(model, k))
        self.poisoned = 0

    def _poison(self, b):
        rows = np.arange(len(b))[(np.arange(len(b)) + self.poisoned) % 3 == 0]
        self.poisoned += len(b)
        cost, running, lam = b.cost.copy(), b.running.copy(), b.lam.copy()
        cost[rows], running[rows], lam[rows] = np.nan, np.nan, np.nan
        return replace(b, cost=cost, running=running, lam=lam)

    def steer(self, kind, x0, target):
        return self._poison(self.inner.steer(kind, x0, target))

    def cost_at(self, kind, x0, target, tf):
        return self._poison(self.inner.cost_at(kind, x0, target, tf))

    def trajectory(self, x0, lam, tf, t, x1=None):
        return self.inner.trajectory(x0, lam, tf, t)

    def poly(self, x0, lam, tf):
        return self.inner.poly(x0, lam, tf)

    def batch_function(self, name):
        return None


def test_nan_costs_are_rejected_and_counted():
    problem = load_problem("di2d")
    model = NanEveryThird(load_model(problem.model))
    planner = make_planner("kino", model, problem, np.random.default_rng(0))
    res = planner.solve(Budget(nodes=150))
    tree = planner.tree
    assert res.counts["nan_costs"] > 0
    assert np.isfinite(tree.cost[:tree.n]).all() and np.isfinite(tree.lam[:tree.n]).all()
    assert tree.max_cost_error() < 1e-9
    if res.solved:
        assert np.isfinite(res.cost) and all(np.isfinite(e.cost) for e in res.path)
