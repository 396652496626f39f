"""The converging planner ``kino-informed`` (kinorrt.planners.informed): admissible cost
bounds, informed sampling, branch and bound, route refinement fed back into the tree, the
Karaman-Frazzoli radius; and the delayed variants under velocity bounds (issue 14 item 5)."""
import math
from dataclasses import replace

import numpy as np
import pytest

from kinorrt.planners.core import make_planner
from kinorrt.planners.informed import (KaramanFrazzoliRadius, _reversal, _separable,
                                       _to_polyline, kf_gamma, unit_ball_volume)
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model
from kinorrt.steering.protocol import SteerKind
from kinorrt.world.geometry import EdgeChecker


@pytest.fixture(scope="module")
def di2d():
    problem = load_problem("di2d")
    return problem, load_model(problem.model)


@pytest.fixture(scope="module")
def region():
    problem = load_problem("di2d_region")
    return problem, load_model(problem.model)


def _planner(setup, seed, name="kino-informed"):
    problem, model = setup
    return make_planner(name, model, problem, np.random.default_rng(seed))


def _check_tree(planner, last_best):
    tree, goal = planner.tree, planner.goal
    assert tree.max_cost_error() < 1e-9
    assert np.all(tree.edge_cost[1:tree.n] > 0)
    assert goal.best_cost <= last_best
    if goal.best_node >= 0:
        b = goal.best_node
        assert goal.best_cost == pytest.approx(tree.cost[b] + goal.cost[b], rel=1e-12)
    return goal.best_cost


def _check_solution(res, problem, model):
    """Edges chain from the start to the goal region, costs add up, and every edge passes a
    fresh exact edge check (obstacles, domain, bounds)."""
    assert res.solved and np.allclose(res.path[0].x0, problem.start)
    for a, b in zip(res.path[:-1], res.path[1:]):
        np.testing.assert_allclose(a.x1, b.x0, atol=1e-12)
    assert problem.goal.contains(res.path[-1].x1)
    assert res.cost == pytest.approx(sum(e.cost for e in res.path), rel=1e-9)
    checker = EdgeChecker.for_problem(problem)
    for e in res.path:
        assert e.tf > 0 and e.cost >= e.tf
        cx, cu = model.poly(e.x0, e.lam, e.tf)
        assert checker.poly_valid(cx, cu, e.tf)
        x1 = model.trajectory(e.x0, e.lam, e.tf, np.array([e.tf]))[0][0]
        np.testing.assert_allclose(x1, e.x1, atol=1e-6 * max(1.0, np.abs(e.x1).max()))


@pytest.mark.parametrize("setup", ["di2d", "region"])
def test_invariants_through_refinements(setup, request):
    """Tree costs consistent and the best cost never increasing after every iteration,
    including the iterations that refine a solution and feed its knots into the tree."""
    planner = _planner(request.getfixturevalue(setup), 1)
    best = math.inf
    while planner.tree.n < 420:
        planner.solve(Budget(iterations=5))
        best = _check_tree(planner, best)
    planner.tree.check_structure()
    c = planner.counts
    assert c["refine_runs"] >= 1 and c["refine_kept"] >= 1 and c["refine_nodes"] > 0
    assert c["bnb_pruned"] > 0
    res = planner.solve(Budget(iterations=1))
    costs = [h[2] for h in res.history]
    assert all(b <= a for a, b in zip(costs, costs[1:]))


def test_same_seed_same_tree(di2d):
    a = _planner(di2d, 4).solve(Budget(nodes=400))
    b = _planner(di2d, 4).solve(Budget(nodes=400))
    assert a.cost == b.cost and a.iterations == b.iterations and a.counts == {
        **b.counts, "refine_seconds": a.counts["refine_seconds"]}
    np.testing.assert_array_equal(a.tree_states, b.tree_states)
    np.testing.assert_array_equal(a.tree_parents, b.tree_parents)


@pytest.mark.parametrize("setup", ["di2d", "region"])
def test_returned_trajectories_are_valid_and_cheaper_than_kino(setup, request):
    s = request.getfixturevalue(setup)
    res = _planner(s, 2).solve(Budget(nodes=600))
    _check_solution(res, *s)
    assert res.counts["refine_kept"] >= 1
    base = _planner(s, 2, "kino").solve(Budget(nodes=600))
    assert res.cost < base.cost


def test_cost_bounds_are_admissible(di2d):
    """lb_come(z) <= the cost of any edge from the start to a state with sampled part z,
    lb_go(z) <= the cost from any such state to the goal state (which lies in the goal
    region): random free components, 2,000 per point."""
    problem, model = di2d
    b = _planner(di2d, 0).space.bounds
    assert b.mode == "reversed"
    rng = np.random.default_rng(3)
    Z = rng.uniform(0, 20, (12, 2))
    come, go = b.come(Z), b.go(Z)
    assert np.all(go > 0) and np.all(come > 0)
    for q in range(len(Z)):
        X = np.zeros((2000, model.n))
        X[:, model.sampled] = Z[q]
        X[:, model.free] = rng.normal(0, 2, (2000, len(model.free)))
        to_goal = model.steer(SteerKind.FIXED, X, np.repeat(problem.goal.state[None], 2000, 0))
        from_start = model.steer(SteerKind.FIXED, np.repeat(problem.start[None], 2000, 0), X)
        assert go[q] <= to_goal.cost.min() + 1e-9
        assert come[q] <= from_start.cost.min() + 1e-9


def test_region_with_free_velocity_has_the_zero_bound(region):
    b = _planner(region, 0).space.bounds
    assert b.mode == "zero" and np.all(b.go(np.array([[1.0, 1.0], [18, 18]])) == 0)


def test_time_reversal_and_separability():
    m = load_model("double_integrator_2d")
    D, S = _reversal(m)
    np.testing.assert_array_equal(D, [1, 1, -1, -1])
    assert _separable(m)
    assert _separable(load_model("quadrotor_10d")) and _reversal(load_model("quadrotor_10d"))
    assert _reversal(load_model("double_integrator_drag_2d")) is None


def test_distance_to_polyline():
    line = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    P = np.array([[1.0, 1.0], [-1.0, 0.0], [3.0, 3.0], [1.0, 0.0], [2.5, 1.0]])
    np.testing.assert_allclose(_to_polyline(P, line),
                               [1.0, 1.0, math.sqrt(2.0), 0.0, 0.5], atol=1e-15)
    np.testing.assert_allclose(_to_polyline(P[:2], line[:1]), [math.sqrt(2.0), 1.0])


def test_other_routes_are_refined_too(region):
    """di2d_region seed 5: besides the best route, the cheapest solutions through other
    routes (other sides of the obstacles) are refined; none of them is kept at a cost
    below the best, which reaches the best known 13.49."""
    problem, model = region
    planner = _planner(region, 5)
    res = planner.solve(Budget(nodes=3000))
    assert res.counts["refine_other"] >= 3
    assert res.counts["refine_kept"] >= 2
    assert res.cost < 14.0
    _check_tree(planner, math.inf)
    _check_solution(res, problem, model)
    routes = planner.anytime.tried
    assert all(cost >= res.cost and opt >= res.cost for _, cost, opt in routes)


def test_a_route_is_not_refined_again_above_its_optimum(di2d):
    """di2d seed 0: the first solution's route (refined to 22.245) is left once a cheaper
    route is the best; before, it was refined four more times, to the same optimum, each
    time the tree's path through it got 1% cheaper. Every refined route keeps its path and
    its refined path (the knots the tree is fed)."""
    planner = _planner(di2d, 0)
    res = planner.solve(Budget(nodes=3000))
    assert res.counts["refine_other"] == 1 and res.cost < 17.2
    tried = planner.anytime.tried
    assert len(tried) == res.counts["refine_runs"]
    optima = sorted(round(opt, 3) for _, _, opt in tried)
    assert optima.count(22.245) == 1
    for paths, cost, opt in tried:
        assert paths[0].shape[1] == 2 and (len(paths) == 2) == math.isfinite(opt)


def test_karaman_frazzoli_radius(di2d):
    """gamma = 1.1 * 2 (1 + 1/d)^(1/d) (mu / zeta_d)^(1/d) over the sampled box."""
    problem, model = di2d
    r = _planner(di2d, 0).radius_policy
    assert r.d == 2 and r.measure == 400.0
    want = 1.1 * 2 * math.sqrt(1.5) * math.sqrt(400 / math.pi)
    assert r.gamma == pytest.approx(want) == pytest.approx(kf_gamma(400.0, 2))
    assert unit_ball_volume(3) == pytest.approx(4 / 3 * math.pi)
    assert r(1) == r.cap == problem.planner.radius
    n = 100000
    assert r(n) == pytest.approx(want * (math.log(n) / n) ** 0.5)
    assert KaramanFrazzoliRadius([0, 0], [20, 20], 4.0)(4000) < 4.0


def test_no_nlp_mode(di2d):
    problem, model = di2d
    with pytest.raises(ValueError, match="no NLP mode"):
        make_planner("kino-informed", model, problem, np.random.default_rng(0), nlp=object())


@pytest.mark.parametrize("name", ["kino-delayed", "kinodynamic-delayed"])
def test_delayed_variants_grow_under_velocity_bounds(di2d, name):
    """|v| <= 1: the heuristic arrival time follows the bound (`bounded_speed`), so the
    delayed variants leave the root and solve (before: every edge broke the bound)."""
    problem, model = di2d
    inf = np.inf
    bounded = replace(problem, state_lower=np.array([-inf, -inf, -1.0, -1.0]),
                      state_upper=np.array([inf, inf, 1.0, 1.0]))
    planner = make_planner(name, model, bounded, np.random.default_rng(0))
    assert planner.arrival.speed == pytest.approx(1.0 / 1.5)
    res = planner.solve(Budget(iterations=1500))
    assert res.nodes > 100 and res.solved
    _check_solution(res, bounded, model)
    free = make_planner(name, model, problem, np.random.default_rng(0))
    assert free.arrival.speed == problem.planner.avg_speed


def test_delayed_fallback_to_optimal_times():
    """``fallback``: where no candidate is valid at the heuristic arrival times (the |v| and
    |u| bounds of the rectangle world), ChooseParent steers them at their optimal times; the
    tree stays valid and needs fewer iterations. Off (the default), the planner is the
    paper's variant: no fallback counter, and the same tree as before."""
    problem = load_problem("di2d_rect_bounded")
    model = load_model(problem.model)
    runs = {}
    for fb in (False, True):
        p = make_planner("kino-delayed", model, problem, np.random.default_rng(0),
                         settings=replace(problem.planner, fallback=fb))
        runs[fb] = (p, p.solve(Budget(nodes=600)))
    (off, res_off), (on, res_on) = runs[False], runs[True]
    assert "fallback_parents" not in off.counts and on.counts["fallback_parents"] > 0
    assert on.counts["no_parent"] < off.counts["no_parent"]
    assert on.iterations < off.iterations
    for p, res in runs.values():
        assert p.tree.max_cost_error() < 1e-9
        if res.solved:
            _check_solution(res, problem, model)
    assert not make_planner("kino-delayed", model, problem,
                            np.random.default_rng(0)).settings.fallback


def test_radius_from_the_informed_share_and_rewire_bound(di2d):
    """Once a solution exists the Karaman-Frazzoli measure is the informed share of the box
    (an upper bound of the free informed fraction, checked against fresh draws), the share
    never rises, and rewire targets that cannot carry a cheaper solution are cut."""
    from kinorrt.planners.counts import Count
    problem, model = di2d
    p = _planner(di2d, 1)
    assert p.space.informed_share() == 1.0
    shares = []
    for _ in range(6):
        p.solve(Budget(iterations=400))
        shares.append(p.space.informed_share())
    assert math.isfinite(p.goal.best_cost) and 0 < shares[-1] < 1
    assert all(a >= b for a, b in zip(shares, shares[1:]))
    rp, n = p.radius_policy, p.tree.n
    want = min(rp.cap, rp.gamma * shares[-1] ** 0.5 * (math.log(n) / n) ** 0.5)
    assert p.near_radius() == pytest.approx(want)
    rng = np.random.default_rng(9)
    s = p.sampler
    Z = s.lower + s.width * rng.random((4000, 2))
    bounds = p.space.bounds
    ok = problem.world.points_free(Z) & (bounds.come(Z) + bounds.go(Z) < p.goal.best_cost)
    assert ok.mean() <= shares[-1] <= 1.5 * ok.mean() + 0.05
    assert p.counts[Count.BNB_REWIRE] > 0 and p.tree.max_cost_error() < 1e-9


def test_the_coarse_transcription_leaves_the_cache_when_the_tree_goes_finer(di2d,
                                                                           monkeypatch):
    """Going finer, the planner drops its coarse transcription from the process's cache
    (its memory serves the finer one); the tree is the one grown with the coarse kept, and
    a later planner gets a coarse transcription again."""
    from kinorrt.nlp import route

    def grow():
        planner = _planner(di2d, 0)
        coarse = planner.anytime.nlp
        planner.anytime.next_finer = 1500
        res = planner.solve(Budget(nodes=2500))
        assert res.counts["refine_finer"] == 1 and planner.anytime.nlp is not coarse
        return planner, coarse, res

    planner, coarse, res = grow()
    cache = list(route._ROUTES.values())
    assert all(v is not coarse for v in cache) and any(v is planner.anytime.nlp for v in cache)
    again = _planner(di2d, 0).anytime.nlp
    assert again is not coarse and again.N == coarse.N
    monkeypatch.setattr(route.RouteNlp, "forget", staticmethod(lambda nlp: None))
    kept, _, res_kept = grow()
    n = planner.tree.n
    assert kept.tree.n == n and res_kept.cost == res.cost
    for name in ("states", "cost", "parent", "lam", "tf"):
        assert np.array_equal(getattr(kept.tree, name)[:n], getattr(planner.tree, name)[:n])
