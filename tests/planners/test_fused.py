"""The converging planner's fused step (`kinorrt.planners.fused`, ``csrc/step.c``) against the
path it replaces: the same tree, costs and counts, under every kind of budget."""
import math

import numpy as np
import pytest

from kinorrt import kernels
from kinorrt.planners.core import make_planner
from kinorrt.planners.counts import Count
from kinorrt.planners.termination import FREE_RUN, TIMED_RUN, Termination
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering import artifacts
from kinorrt.steering.model import load_model

pytestmark = pytest.mark.skipif(artifacts.compiler() is None or not kernels.enabled(),
                                reason="no C compiler, or KINORRT_KERNELS=0")


def _pair(name, seed, budgets, progress=False):
    """kino-informed on ``name`` with the fused step and without it, through the same
    sequence of budgets; the two planners and their progress calls."""
    problem = load_problem(name)
    m = load_model(problem.model)
    out = []
    for fuse in (True, False):
        p = make_planner("kino-informed", m, problem, np.random.default_rng(seed))
        p.fused = fuse
        assert p.fused == fuse
        calls = []
        for b in budgets:
            p.solve(b, (lambda *a, c=calls: c.append(a)) if progress else None)
        out.append((p, calls))
    return out


def _same(a, b):
    n = a.tree.n
    assert n == b.tree.n and a.iterations == b.iterations
    np.testing.assert_array_equal(a.tree.parent[:n], b.tree.parent[:n])
    np.testing.assert_array_equal(a.tree.states[:n], b.tree.states[:n])
    np.testing.assert_array_equal(a.tree.cost[:n], b.tree.cost[:n])
    assert a.goal.best_cost == b.goal.best_cost
    ca, cb = ({k: v for k, v in p.counts.items() if k != Count.REFINE_SECONDS} for p in (a, b))
    assert ca == cb and a.checker.counts == b.checker.counts


@pytest.mark.parametrize("name,seed,nodes", [("di2d", 0, 4000), ("di2d_region", 1, 2500),
                                             ("di2d_rect_bounded", 3, 2500),
                                             ("quadrotor_code", 2, 300)])
def test_fused_step_grows_the_same_tree(name, seed, nodes):
    """Node budgets, continued in three calls: the same tree, costs, counts and iterations;
    the fused step ran (runs of idle iterations, the nearest as the one candidate)."""
    (a, _), (b, _) = _pair(name, seed, [Budget(nodes=nodes // 3), Budget(nodes=nodes // 2),
                                        Budget(nodes=nodes)])
    _same(a, b)
    assert a.goal.best_cost < math.inf and a.counts[Count.BNB_PRUNED] > 0


def test_fused_step_under_iteration_and_stall_budgets_and_progress():
    """An iteration budget ends at the same iteration (a run of idle iterations stops at
    it), progress is called at the same iterations with the same figures, and a stall
    budget stops at the same place with the same reason."""
    (a, pa), (b, pb) = _pair("di2d", 5, [Budget(iterations=3001), Budget(iterations=2500)],
                             progress=True)
    _same(a, b)
    assert pa == pb and len(pa) > 50
    assert a.iterations == 5501
    problem = load_problem("di2d")
    m = load_model(problem.model)
    res = []
    for fuse in (True, False):
        p = make_planner("kino-informed", m, problem, np.random.default_rng(2))
        p.fused = fuse
        p.solve(Budget(nodes=1500))
        res.append((p, [p.solve(Budget(stall=s, nodes=2500)) for s in (6, 8, 10, 12)]))
    (a, ra), (b, rb) = res
    _same(a, b)
    assert [(r.stopped_by, r.stop_detail) for r in ra] == \
        [(r.stopped_by, r.stop_detail) for r in rb]
    assert "stall" in [r.stopped_by for r in ra]


def test_fused_step_under_a_time_budget_is_a_valid_planner():
    """Under a deadline the runs are short (TIMED_RUN); the solution is valid and the
    tree consistent."""
    problem = load_problem("di2d")
    p = make_planner("kino-informed", load_model(problem.model), problem,
                     np.random.default_rng(0))
    assert p.fused
    r = p.solve(Budget(time=0.5))
    assert r.status.name == "EXACT" and math.isfinite(r.cost)
    tree = p.tree
    n = tree.n
    par = tree.parent[1:n]
    np.testing.assert_allclose(tree.cost[1:n], tree.cost[par] + tree.edge_cost[1:n],
                               rtol=1e-9, atol=1e-9)


def test_free_run_bounds():
    """free_run stops at the iteration limit, the stall limit and its snapshot, the next
    progress report, FREE_RUN, and TIMED_RUN under a deadline."""
    problem = load_problem("di2d")
    p = make_planner("kino-informed", load_model(problem.model), problem,
                     np.random.default_rng(0))
    t = Termination(Budget(nodes=10), p, 0.0)
    assert t.free_run(0) == FREE_RUN and t.free_run(30, 100) == 70
    t = Termination(Budget(iterations=50), p, 0.0)
    assert t.free_run(45) == 5 and t.free_run(49, 100) == 1
    t = Termination(Budget(stall=40, nodes=10**6), p, 0.0)
    t.check(0)
    assert t.free_run(0) == 40 and t.free_run(30) == 10     # the stall limit
    t._counts = None    # as after a new node: the rejection counts' snapshot at stall // 2
    assert t.free_run(0) == 20 and t.free_run(25) == 15
    t = Termination(Budget(time=10.0), p, p._clock())
    assert t.free_run(0) == TIMED_RUN


def test_fused_step_is_off_without_the_kernels(monkeypatch):
    """KINORRT_KERNELS=0: no fused step (the numpy path is its twin; the equality of the
    two is tests/kernels/test_kernels.py's converging-planner test)."""
    monkeypatch.setenv("KINORRT_KERNELS", "0")
    problem = load_problem("di2d")
    p = make_planner("kino-informed", load_model(problem.model), problem,
                     np.random.default_rng(0))
    assert not p.fused
    q = make_planner("kino", load_model(problem.model), problem, np.random.default_rng(0))
    assert not q.fused


def test_a_failed_step_kernel_raises_the_steering_error_or_an_artifact_error():
    from kinorrt.errors import ArtifactError
    problem = load_problem("di2d")
    p = make_planner("kino-informed", load_model(problem.model), problem,
                     np.random.default_rng(0))
    assert p.fused
    call = p._fused.call
    call.c._error = ValueError("the steering's own error")
    with pytest.raises(ValueError, match="own error"):
        call._choose_failed()
    assert call.c._error is None        # taken, not left for the next call
    with pytest.raises(ArtifactError, match="step kernel"):
        call._choose_failed()


def _same_arrays(a, b):
    """Every node array of the tree, the goal edges, the node bounds and the grid's points."""
    _same(a, b)
    n = a.tree.n
    for k in a.tree._FLOAT1 + a.tree._INT1 + ("states", "lam", "kind", "optimal"):
        np.testing.assert_array_equal(getattr(a.tree, k)[:n], getattr(b.tree, k)[:n], k)
    for k in ("cost", "tf", "pen", "lam", "xf", "kind", "status", "opt"):
        np.testing.assert_array_equal(getattr(a.goal, k)[:n], getattr(b.goal, k)[:n], k)
    np.testing.assert_array_equal(a.anytime.nodes.go[:n], b.anytime.nodes.go[:n])
    assert a.index._n == b.index._n == n
    np.testing.assert_array_equal(a.index._X[:, :n], b.index._X[:, :n])


@pytest.mark.parametrize("name,seed,nodes,radius", [("di2d", 0, 3000, 0.0),
                                                    ("di2d", 1, 2000, 0.3),
                                                    ("di2d_region", 1, 2000, 0.4)])
def test_the_grown_node_and_its_goal_edge_are_those_of_the_python_path(name, seed, nodes,
                                                                       radius):
    """kr_step_grow (the node added to the tree, the grid and the bounds, Rewire, the goal
    edge in FIXED mode): every array equal to the Python path's, for a FIXED goal (di2d),
    a FIXED goal with a ball (the region decided in Python) and a PFF goal with a ball
    (di2d_region: the goal edge set in Python, nodes inside the region)."""
    import dataclasses
    problem = load_problem(name)
    if radius:
        problem = dataclasses.replace(problem, goal=dataclasses.replace(
            problem.goal, radius=radius, ball=(0, 1)))
    m = load_model(problem.model)
    out = []
    for fuse in (True, False):
        p = make_planner("kino-informed", m, problem, np.random.default_rng(seed))
        p.fused = fuse
        p.solve(Budget(nodes=nodes // 2))
        p.solve(Budget(nodes=nodes))
        out.append(p)
    a, b = out
    assert a._fused._goal.ball == bool(radius)
    assert a._fused._connect_here == (name == "di2d")
    _same_arrays(a, b)
    assert a.goal.best_cost < math.inf


def test_a_short_answer_buffer_grows_without_counting_twice():
    """A grid answer buffer too short for a query (ROOM) is grown and the run resumed at
    that sample: the idle iterations before it are not run, nor counted, twice."""
    problem = load_problem("di2d")
    m = load_model(problem.model)
    out = []
    for fuse in (True, False):
        p = make_planner("kino-informed", m, problem, np.random.default_rng(4))
        p.fused = fuse
        g = p.index
        for n in range(500, 3001, 100):            # with a solution: runs of idle samples
            g._out, g._pos = np.empty(2, dtype=np.int64), np.empty(2, dtype=np.int64)
            g._params()
            p.solve(Budget(nodes=n))
            assert len(g._out) > 2                 # the buffer was grown
        out.append(p)
    _same(*out)
