"""The bundled non-nilpotent problems planned end to end; every returned edge checked by an
independent integrator (scipy solve_ivp from the start of each stretch, quadrature cost,
dense obstacle sampling)."""
import numpy as np
import pytest

from kinorrt.planners.core import Budget, make_planner
from kinorrt.problem.load import load_problem
from kinorrt.steering.model import load_model
from independent import check_path


@pytest.mark.parametrize("name,nodes,seed", [("cartpole", 120, 3), ("spring_mass", 150, 3),
                                             ("cw_rendezvous", 120, 3)])
def test_problem_solved_and_independently_valid(name, nodes, seed):
    problem = load_problem(name)
    model = load_model(problem.model)
    res = make_planner("kino", model, problem, np.random.default_rng(seed)).solve(
        Budget(nodes=nodes))
    check_path(problem, model, res)
