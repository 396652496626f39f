"""Planner invariants over many seeded runs: tree costs consistent after every iteration
(and so after every rewire and delayed update), best cost never increasing, deterministic
results per seed, budgets, goal rules, and paths whose edges chain and add up."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from kinorrt.world.geometry import Sphere, World
from kinorrt.world.nearest import NearestIndex
from kinorrt.planners.core import make_planner
from kinorrt.planners.goal import GoalEdges
from kinorrt.problem.load import Goal, Problem
from kinorrt.result import Status
from kinorrt.settings import PLANNERS, Budget, PlannerSettings
from kinorrt.steering.protocol import SteerKind


# ---------------------------------------------------------------- test doubles

class SingleIntegrator:
    """x = [px, py, q], xdot = u, R = I, cost = tf + int |u|^2. sampled = [px, py],
    free = [q]. fixed: tf* = |dx|, cost 2|dx|; PFF: q stays (lambda_q = 0). u = -lam / 2."""
    name = "fake_single_integrator"
    n, m = 3, 3
    sampled = np.array([0, 1])
    free = np.array([2])
    kinds = ("fixed", "pff")
    nilpotent = True
    A, B, R, c = np.zeros((3, 3)), np.eye(3), np.eye(3), np.zeros(3)

    def _batch(self, kind, x0, target, tf=None):
        x0 = np.atleast_2d(np.asarray(x0, float))
        target = np.atleast_2d(np.asarray(target, float))
        if kind == "fixed":
            xf = target.copy()
        else:
            xf = x0.copy()
            xf[:, self.sampled] = target
        delta = xf - x0
        d2 = np.einsum("ki,ki->k", delta, delta)
        tf = np.sqrt(d2) if tf is None else np.asarray(tf, float)
        tf = np.maximum(tf, 1e-9)
        running = tf + d2 / tf
        return SimpleNamespace(tf=tf, cost=running, running=running,
                               penalty=np.zeros(len(tf)), lam=-2 * delta / tf[:, None], xf=xf)

    def steer(self, kind, x0, target):
        return self._batch(kind, x0, target)

    def cost_at(self, kind, x0, target, tf):
        return self._batch(kind, x0, target, tf)

    def poly(self, x0, lam, tf):
        u = -0.5 * np.asarray(lam, float)
        return np.stack([np.asarray(x0, float), u], axis=1), u[:, None]

    def trajectory(self, x0, lam, tf, t, x1=None):
        u = -0.5 * np.asarray(lam, float)
        t = np.asarray(t, float)
        return x0[None, :] + t[:, None] * u[None, :], np.repeat(u[None, :], len(t), 0)


class SampledOnly(SingleIntegrator):
    """The same system declared non-nilpotent: edges are checked by dense sampling."""
    nilpotent = False

    def poly(self, x0, lam, tf):
        raise AssertionError("poly() must not be called for a non-nilpotent model")


class BruteIndex:
    """Brute-force NearestIndex."""

    def __init__(self, dim):
        self.P = np.zeros((0, dim))

    def add(self, p):
        self.P = np.vstack([self.P, np.asarray(p, float)[None]])
        return len(self.P) - 1

    def nearest(self, q):
        return int(np.argmin(np.sum((self.P - q) ** 2, axis=1)))

    def within(self, q, r):
        return np.flatnonzero(np.sum((self.P - q) ** 2, axis=1) <= r * r)

    def __len__(self):
        return len(self.P)


def fake_problem(goal_tol=(0.0, 0.0, 0.0), start=(1, 1, 0), goal=(9, 9, 0), **planner):
    world = World([0, 0], [10, 10], obstacles=(Sphere([5, 5], 2.0), Sphere([2, 7], 1.0)))
    n = 3
    return Problem(name="fake", model="fake", world=world, start=np.array(start, float),
                   goal=Goal(np.array(goal, float), np.array(goal_tol, float)),
                   sample_lower=np.array([0, 0, -1.0]), sample_upper=np.array([10, 10, 1.0]),
                   position=np.array([0, 1]),
                   planner=PlannerSettings(**{"step": 2.0, "radius": 2.0, **planner}),
                   state_lower=np.full(n, -np.inf), state_upper=np.full(n, np.inf),
                   input_lower=np.full(n, -np.inf), input_upper=np.full(n, np.inf))


def fake_planner(name, seed, problem=None, **planner):
    problem = problem or fake_problem(**planner)
    model = SingleIntegrator()
    return make_planner(name, model, problem, np.random.default_rng(seed),
                        index=BruteIndex(2))


def check_invariants(planner, last_best):
    tree = planner.tree
    assert tree.max_cost_error() < 1e-9
    assert np.all(tree.edge_cost[1:tree.n] > 0)
    best = planner.goal.best_cost
    assert best <= last_best
    if planner.goal.best_node >= 0:
        b = planner.goal.best_node
        assert best == pytest.approx(tree.cost[b] + planner.goal.cost[b], rel=1e-12)
    return best


def check_path(result, problem):
    assert result.solved
    assert np.allclose(result.path[0].x0, problem.start)
    for a, b in zip(result.path[:-1], result.path[1:]):
        np.testing.assert_allclose(a.x1, b.x0, atol=1e-12)
    end = result.path[-1].x1
    assert problem.goal.contains(end)
    assert result.cost == pytest.approx(sum(e.cost for e in result.path), rel=1e-9)
    assert all(e.tf > 0 and e.cost >= e.tf for e in result.path)


# ---------------------------------------------------------------- fake-model tests

@pytest.mark.parametrize("name", PLANNERS)
@pytest.mark.parametrize("seed", range(6))
def test_fake_invariants_every_iteration(name, seed):
    planner = fake_planner(name, seed, update_every=25)
    best = math.inf
    for _ in range(150):
        planner.solve(Budget(iterations=1))
        best = check_invariants(planner, best)
    planner.tree.check_structure()
    res = planner.solve(Budget(iterations=1))
    assert res.counts["rewires"] > 0
    if name.endswith("delayed"):
        assert res.counts["updates"] >= 2
        assert np.all(planner.tree.optimal[:planner.tree.n])
    if res.solved:
        check_path(res, planner.problem)
        # history: non-increasing best costs, ends with the final cost
        costs = [h[2] for h in res.history]
        assert all(b <= a for a, b in zip(costs, costs[1:]))
        assert costs[-1] == pytest.approx(res.cost)


def test_fake_converges_near_optimum():
    # straight-line optimum around the obstacles: cost of the single integrator is 2*length
    res = fake_planner("kino", 0).solve(Budget(nodes=600))
    assert res.solved
    lower = 2 * math.dist((1, 1), (9, 9))
    assert lower <= res.cost < 1.15 * lower + 2


@pytest.mark.parametrize("name", PLANNERS)
def test_fake_same_seed_same_result(name):
    a = fake_planner(name, 7).solve(Budget(nodes=120))
    b = fake_planner(name, 7).solve(Budget(nodes=120))
    assert a.cost == b.cost and a.nodes == b.nodes == 120 and a.iterations == b.iterations
    np.testing.assert_array_equal(a.tree_states, b.tree_states)
    np.testing.assert_array_equal(a.tree_parents, b.tree_parents)
    assert [h[1:] for h in a.history] == [h[1:] for h in b.history]
    c = fake_planner(name, 8).solve(Budget(nodes=120))
    assert not np.array_equal(a.tree_states, c.tree_states)


def test_fake_budgets():
    p = fake_planner("kino", 1)
    r = p.solve(Budget(iterations=30))
    assert r.iterations == 30
    r = p.solve(Budget(iterations=20))     # continues the same tree
    assert r.iterations == 50
    r = fake_planner("kino", 1).solve(Budget(nodes=50))
    assert r.nodes == 50
    r = fake_planner("kino", 1).solve(Budget(time=0.05))
    assert 0.05 <= r.elapsed < 1.0
    r = fake_planner("kino", 1).solve(Budget(target_cost=40.0, iterations=5000))
    assert r.solved and r.cost <= 40.0 and r.iterations < 5000


def test_fake_invalid_start_and_goal():
    r = fake_planner("kino", 0, problem=fake_problem(start=(5, 5, 0))).solve(Budget(nodes=10))
    assert r.status is Status.INVALID_START and not r.path and r.cost == math.inf
    r = fake_planner("kino", 0, problem=fake_problem(goal=(5, 5.5, 0))).solve(Budget(nodes=10))
    assert r.status is Status.INVALID_GOAL


def test_fake_goal_rules():
    # free component exact -> fixed steering to the goal state, final q == 0.5
    prob = fake_problem(goal=(9, 9, 0.5))
    r = fake_planner("kino", 2, problem=prob).solve(Budget(nodes=200))
    assert r.path[-1].kind == "fixed" and r.path[-1].x1[2] == 0.5
    # free component free -> PFF to the goal position
    prob = fake_problem(goal=(9, 9, 0.5), goal_tol=(0, 0, np.inf))
    r = fake_planner("kino", 2, problem=prob).solve(Budget(nodes=200))
    assert r.path[-1].kind == "pff" and np.allclose(r.path[-1].x1[:2], (9, 9))
    # finite tolerance: PFF accepted only within it (q stays at its sampled-free value 0)
    prob = fake_problem(goal=(9, 9, 0.5), goal_tol=(0, 0, 0.6))
    r = fake_planner("kino", 2, problem=prob).solve(Budget(nodes=200))
    assert r.path[-1].kind == "pff"
    prob = fake_problem(goal=(9, 9, 0.5), goal_tol=(0, 0, 0.4))
    r = fake_planner("kino", 2, problem=prob).solve(Budget(nodes=200))
    assert r.path[-1].kind == "fixed" and r.path[-1].x1[2] == 0.5
    # kinodynamic RRT*: fixed everywhere
    prob = fake_problem(goal=(9, 9, 0.5), goal_tol=(0, 0, np.inf))
    r = fake_planner("kinodynamic", 2, problem=prob).solve(Budget(nodes=200))
    assert all(e.kind == "fixed" for e in r.path)
    # a goal region in position: a node inside it is a solution with no extra edge
    prob = fake_problem(goal=(9, 9, 0.0), goal_tol=(1.5, 1.5, np.inf))
    r = fake_planner("kino", 2, problem=prob).solve(Budget(nodes=300))
    check_path(r, prob)


def test_fake_non_nilpotent_uses_sampled_checks():
    problem = fake_problem()
    planner = make_planner("kino", SampledOnly(), problem, np.random.default_rng(4),
                           index=BruteIndex(2))
    res = planner.solve(Budget(nodes=150))
    assert res.solved and res.counts["edges_rejected"] > 0
    check_path(res, problem)
    assert res.counts["checker_checks"] == res.counts["collision_checks"]


def test_fake_shrinking_radius_and_bad_args():
    p = fake_planner("kino", 0, shrinking_radius=True, gamma=5.0)
    p.solve(Budget(nodes=200))
    assert p.near_radius() < 2.0
    from kinorrt.errors import UsageError
    with pytest.raises(UsageError, match="^planner: unknown planner 'rrt'"):
        make_planner("rrt", SingleIntegrator(), fake_problem(), np.random.default_rng(0))
    with pytest.raises(UsageError, match="^rng: .*Generator, got int"):
        make_planner("kino", SingleIntegrator(), fake_problem(), 0)
    with pytest.raises(UsageError, match="^budget: .*Budget, got int"):
        fake_planner("kino", 0).solve(10)
    four = SingleIntegrator()
    four.n = 4
    with pytest.raises(UsageError, match="^model: .*4 states"):
        make_planner("kino", four, fake_problem(), np.random.default_rng(0))

    class Shifted(NearestIndex):            # ids out of step with the tree's nodes
        def add(self, z):
            return super().add(z) + 1
    with pytest.raises(UsageError, match="^index: returned id 1 for the root"):
        make_planner("kino", SingleIntegrator(), fake_problem(), np.random.default_rng(0),
                     index=Shifted(2)).solve(Budget(nodes=10))


# ---------------------------------------------------------------- real steering and geometry

# di2d and quad: (problem, model) session fixtures of tests/conftest.py

def real_planner(name, setup, seed, **settings):
    from dataclasses import replace
    problem, model = setup
    s = replace(problem.planner, **settings) if settings else None
    return make_planner(name, model, problem, np.random.default_rng(seed), settings=s)


def independent_path_check(result, problem, model):
    """Integrate each edge's control with scipy from the start; compare the states at the
    knots (1e-6), recompute each edge cost by quadrature (1e-6 relative), and sample the
    path densely against the obstacles."""
    from scipy.integrate import quad, solve_ivp
    A, B, c, R = model.A, model.B, model.c, model.R
    x = np.array(problem.start, float)
    world = problem.world
    for e in result.path:
        def u_of(s, e=e):
            return model.trajectory(e.x0, e.lam, e.tf, np.array([s]))[1][0]
        sol = solve_ivp(lambda s, y: A @ y + B @ u_of(s) + c, (0.0, e.tf), x,
                        rtol=1e-11, atol=1e-11)
        x = sol.y[:, -1]
        np.testing.assert_allclose(x, e.x1, atol=1e-6 * max(1.0, np.abs(e.x1).max()))
        energy = quad(lambda s: float(u_of(s) @ R @ u_of(s)), 0.0, e.tf, limit=200,
                      epsabs=1e-12, epsrel=1e-10)[0]
        assert e.tf + energy == pytest.approx(e.cost, rel=1e-6)
        ts = np.linspace(0.0, e.tf, 400)
        X = model.trajectory(e.x0, e.lam, e.tf, ts)[0]
        P = X[:, np.asarray(problem.position)]
        assert world.points_free(P).all()
    assert np.all(np.abs(x - problem.goal.state) <= problem.goal.tolerance + 1e-6)


@pytest.mark.parametrize("name", PLANNERS)
@pytest.mark.parametrize("seed", range(4))
def test_di2d_invariants_every_iteration(di2d, name, seed):
    planner = real_planner(name, di2d, seed, update_every=40)
    best = math.inf
    for _ in range(160):
        planner.solve(Budget(iterations=1))
        best = check_invariants(planner, best)
    planner.tree.check_structure()
    res = planner.solve(Budget(iterations=1))
    assert res.counts["rewires"] > 0
    if name.endswith("delayed"):
        assert res.counts["updates"] >= 2 and res.counts["update_replaced"] > 0
        assert np.all(planner.tree.optimal[:planner.tree.n])


@pytest.mark.parametrize("name", PLANNERS)
def test_di2d_solution_is_independently_valid(di2d, name):
    problem, model = di2d
    res = real_planner(name, di2d, 3).solve(Budget(nodes=500))
    assert res.solved, res.counts
    check_path(res, problem)
    independent_path_check(res, problem, model)
    assert res.cost >= 10.0           # straight-line lower bounds are well below this
    costs = [h[2] for h in res.history]
    assert all(b <= a for a, b in zip(costs, costs[1:]))


@pytest.mark.parametrize("name", ["kino", "kinodynamic-delayed"])
def test_di2d_same_seed_same_result(di2d, name):
    a = real_planner(name, di2d, 11).solve(Budget(nodes=250))
    b = real_planner(name, di2d, 11).solve(Budget(nodes=250))
    assert a.cost == b.cost and a.iterations == b.iterations
    np.testing.assert_array_equal(a.tree_states, b.tree_states)
    np.testing.assert_array_equal(a.tree_parents, b.tree_parents)
    assert [(e.tf, e.cost) for e in a.path] == [(e.tf, e.cost) for e in b.path]


@pytest.mark.parametrize("name", ["kino", "kinodynamic"])
def test_di2d_pruning_is_exact(di2d, name):
    """The cost-bound pruning of ChooseParent / Rewire candidates changes nothing."""
    full = real_planner(name, di2d, 5)
    full.prune = False
    pruned = real_planner(name, di2d, 5)
    for _ in range(8):
        a, b = full.solve(Budget(iterations=60)), pruned.solve(Budget(iterations=60))
        np.testing.assert_array_equal(a.tree_parents, b.tree_parents)
        np.testing.assert_allclose(full.tree.cost[:a.nodes], pruned.tree.cost[:b.nodes],
                                   rtol=1e-12)
        assert a.cost == b.cost
    assert b.counts["candidates"] < a.counts["candidates"]
    assert b.counts["bound_pruned"] > 0 and a.counts["bound_pruned"] == 0


def test_quadrotor_pruning_is_exact(quad):
    """The same with the terminal penalty (PFF "pffs": the test leaves the penalty out)."""
    full = real_planner("kino", quad, 2)
    full.prune = False
    pruned = real_planner("kino", quad, 2)
    a, b = full.solve(Budget(nodes=150)), pruned.solve(Budget(nodes=150))
    np.testing.assert_array_equal(a.tree_parents, b.tree_parents)
    np.testing.assert_allclose(full.tree.cost[:a.nodes], pruned.tree.cost[:b.nodes],
                               rtol=1e-12)
    assert a.cost == b.cost and b.counts["candidates"] < a.counts["candidates"]


def test_fake_pruning_is_exact():
    full = fake_planner("kino", 9)
    full.prune = False
    pruned = fake_planner("kino", 9)
    a, b = full.solve(Budget(nodes=300)), pruned.solve(Budget(nodes=300))
    np.testing.assert_array_equal(a.tree_parents, b.tree_parents)
    assert a.cost == b.cost and b.counts["bound_pruned"] > 0


def test_di2d_kino_beats_kinodynamic_early(di2d):
    """The paper's claim in miniature: at 400 nodes Kino-RRT* is cheaper (median, 3 seeds)."""
    kino = np.median([real_planner("kino", di2d, s).solve(Budget(nodes=400)).cost
                      for s in range(3)])
    base = np.median([real_planner("kinodynamic", di2d, s).solve(Budget(nodes=400)).cost
                      for s in range(3)])
    assert kino < base


@pytest.mark.parametrize("name", ["kino", "kino-delayed", "kinodynamic"])
def test_quadrotor_invariants(quad, name):
    planner = real_planner(name, quad, 0, update_every=30)
    best = math.inf
    for _ in range(80):
        planner.solve(Budget(iterations=1))
        best = check_invariants(planner, best)
    planner.tree.check_structure()
    if name.startswith("kino"):
        kinds = set(planner.tree.kind[1:planner.tree.n].tolist())
        assert kinds <= {0, 2}     # PFF with the terminal penalty ("pffs") and fixed


@pytest.mark.parametrize("model_name", ["double_integrator_2d", "quadrotor_10d"])
def test_cost_bound_is_below_every_cost_up_to_the_slack(model_name):
    """CostBound.lower <= min over t in (0, s] of the generated cost at t, and never prunes
    an edge whose optimal cost is below the slack."""
    from kinorrt.planners.bound import CostBound
    from kinorrt.steering.model import load_model
    m = load_model(model_name)
    rng = np.random.default_rng(2)
    n, d, K = m.n, len(m.sampled), 60
    for kind in m.kinds:
        rows = np.arange(n) if kind == "fixed" else m.sampled
        cb = CostBound.for_model(m, rows)
        x0, x1 = rng.uniform(-1, 1, (K, n)), rng.uniform(-1, 1, (K, n))
        x0[:, :d], x1[:, :d] = rng.uniform(0, 3, (K, d)), rng.uniform(0, 3, (K, d))
        tg = x1 if kind == "fixed" else x1[:, m.sampled]
        opt = m.steer(kind, x0, tg).cost
        s = opt * rng.uniform(0.2, 3.0, K)
        lb = cb.lower(x0, tg, s)
        ts = np.linspace(1e-3, 1.0, 300)
        for q in range(K):
            c = m.cost_at(kind, np.repeat(x0[q][None], len(ts), 0),
                          np.repeat(tg[q][None], len(ts), 0), ts * s[q]).cost
            assert lb[q] <= c.min() * (1 + 1e-9) + 1e-12
        keep = cb.can_matter(x0, tg, s)
        assert np.all(keep[opt < s]) and not np.all(keep)


def test_drag_model_uses_dense_sampled_checks(di2d):
    """A non-nilpotent model (double integrator with drag): edges are checked by dense
    sampling of the generated trajectory; the tree stays consistent and the solution is
    collision free when re-sampled finer."""
    from dataclasses import replace

    from kinorrt.steering.model import load_model
    problem = replace(di2d[0], model="double_integrator_drag_2d")
    model = load_model(problem.model)
    assert not model.nilpotent
    planner = make_planner("kino", model, problem, np.random.default_rng(1))
    best = math.inf
    for _ in range(10):
        planner.solve(Budget(iterations=20))
        best = check_invariants(planner, best)
    assert planner.bound_parent is None            # no polynomial bound without nilpotency
    res = planner.solve(Budget(nodes=250))
    assert res.solved and res.counts["edges_rejected"] > 0
    check_path(res, problem)
    for e in res.path:
        X = model.trajectory(e.x0, e.lam, e.tf, np.linspace(0.0, e.tf, 2000))[0]
        assert problem.world.points_free(X[:, [0, 1]]).all()


@pytest.mark.parametrize("model_name", ["double_integrator_2d", "quadrotor_10d"])
def test_fused_cost_bound_matches_the_general_path(model_name):
    """The fused homogeneous bound (chains of integrators) equals the general one (per
    candidate Gramian solve) up to rounding, for a shared start, a shared target and
    per-candidate rows; large batches (row-blocked products) included."""
    from kinorrt.planners.bound import CostBound
    from kinorrt.steering.model import load_model
    m = load_model(model_name)
    rng = np.random.default_rng(5)
    n, d = m.n, len(m.sampled)
    for rows in (m.sampled, np.arange(n)):
        cb = CostBound.for_model(m, rows)
        assert cb.chain is not None
        general = cb.general()
        assert general.chain is None
        for K in (1, 7, 3000):
            x0, x1 = rng.uniform(-1, 1, (K, n)), rng.uniform(-1, 1, (K, n))
            x0[:, :d], x1[:, :d] = rng.uniform(0, 3, (K, d)), rng.uniform(0, 3, (K, d))
            tg = x1[:, rows]
            s = rng.uniform(0.5, 20.0, K)
            for a, t in ((x0, tg), (x0[0], tg), (x0, tg[0])):
                want = general.lower(np.broadcast_to(a, (K, n)), np.broadcast_to(t, tg.shape), s)
                got = cb.lower(a, t, s)
                np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


def test_goal_region_on_floats():
    goal = Goal(state=np.array([1.0, 2.0, 0.0]), tolerance=np.array([0.5, 0.5, np.inf]))
    g = GoalEdges(SimpleNamespace(cap=4), goal, SingleIntegrator(), SteerKind.PFF, SteerKind.PFF)
    assert g.in_region(np.array([1.5, 1.5, 7.0])) and g.in_region([1.0, 2.0, -1e9])
    assert not g.in_region(np.array([1.5000001, 2.0, 0.0]))
    assert not g.in_region(np.array([np.nan, 2.0, 0.0]))
