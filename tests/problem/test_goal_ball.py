"""goal.radius: a Euclidean ball on the position, used by the goal test, by the planner's
goal connection (nodes inside the ball are solutions) and by the refinement."""
import numpy as np
import pytest

from kinorrt.errors import ProblemError
from kinorrt.problem.load import BUNDLED_DIR, Goal, load_problem

BALL = (BUNDLED_DIR / "di2d.toml").read_text()


def _with_goal(tmp_path, goal: str):
    head, rest = BALL.split("[goal]", 1)
    tail = rest[rest.index("\n[") :]
    (tmp_path / "ball.toml").write_text(head + goal + tail)
    return tmp_path / "ball.toml"


def test_ball_is_parsed_and_tested(tmp_path):
    p = load_problem(_with_goal(tmp_path, '[goal]\nstate = [18, 18, 0, 0]\nradius = 1.0\n'
                                          'tolerance = [0, 0, "inf", "inf"]\n'))
    g = p.goal
    assert g.radius == 1.0 and g.ball == (0, 1)
    np.testing.assert_array_equal(g.tolerance, [1, 1, np.inf, np.inf])
    assert g.contains([18.7, 18.7, 3, -2])            # |d| = 0.99
    assert not g.contains([18.9, 18.9, 0, 0])         # in the box, outside the ball
    for bad, match in [('radius = -1\n', "goal.radius: expected a positive"),
                       ('radius = 1\ntolerance = 0.1\n', "goal.radius .* or as a scalar")]:
        with pytest.raises(ProblemError, match=match):
            load_problem(_with_goal(tmp_path, f"[goal]\nstate = [18, 18, 0, 0]\n{bad}"))
    with pytest.raises(ProblemError, match="goal.radius"):
        Goal(np.zeros(2), np.zeros(2), radius=1.0)    # a ball needs its components


def test_planner_goal_connection_uses_the_ball(tmp_path):
    steering = pytest.importorskip("kinorrt.steering.model")
    from kinorrt.planners.core import make_planner
    from kinorrt.settings import Budget
    p = load_problem(_with_goal(tmp_path, '[goal]\nstate = [18, 18, 0, 0]\nradius = 1.5\n'
                                          'tolerance = [0, 0, "inf", "inf"]\n'))
    model = steering.load_model(p.model)
    planner = make_planner("kino", model, p, np.random.default_rng(3))
    edges = planner.goal
    assert edges.region and edges.in_region(np.array([19.0, 19.0, 5.0, 5.0]))
    assert not edges.in_region(np.array([19.2, 19.2, 0.0, 0.0]))   # box corner
    r = planner.solve(Budget(nodes=600))
    assert r.solved
    end = r.path[-1].x1 if r.path else p.start
    assert p.goal.contains(end)
