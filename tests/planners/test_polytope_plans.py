"""Plans among convex polygons / polytopes, verified independently: the bundled problems
(nilpotent: exact polynomial checks), a non-nilpotent model (sampled edges with the proven
speed bound), route refinement, and the OMPL C++ peer's validity checker."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from kinorrt.nlp import refine as rf
from kinorrt.planners.core import Budget, make_planner
from kinorrt.problem.load import load_problem, parse_problem
from kinorrt.steering.model import load_model
from kinorrt.world.geometry import World
from kinorrt.world.polytope import Polytope


def _inside_hull(V, X, slack=0.0):
    """Points of X strictly inside the convex hull of V (Qhull's facets of the vertices)."""
    eq = ConvexHull(V).equations
    return (X @ eq[:, :-1].T + eq[:, -1]).max(1) < slack


def clear_of_true_obstacles(problem, P):
    """No point of P (K, d) inside a polytope or within the robot radius of it (2-D: the
    distance to its boundary segments), from the obstacles' vertices alone; spheres by
    their distance. Touching within the world's tolerance is allowed."""
    w = problem.world
    r, tol = w.robot_radius, w.tol
    for ob in w.obstacles:
        if isinstance(ob, Polytope):
            V = ob.vertices
            if r > 0:         # 2-D only: shrink the polygon by tol, then distance < r - tol
                H = V[ConvexHull(V).vertices]
                dist = np.full(len(P), np.inf)
                for i in range(len(H)):
                    a, b = H[i], H[(i + 1) % len(H)]
                    s = np.clip(((P - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
                    dist = np.minimum(dist, np.linalg.norm(P - a - s[:, None] * (b - a), axis=1))
                bad = _inside_hull(V, P, -2 * tol) | (dist < r - 2 * tol)
            else:
                bad = _inside_hull(V, P, -2 * tol)
            if bad.any():
                return False
        else:
            if (np.linalg.norm(P - ob.center, axis=1) < ob.radius + r - 2 * tol).any():
                return False
    return True


def _dense(model, path, position, per_edge=800):
    for e in path:
        ts = np.linspace(0.0, e.tf, per_edge)
        yield model.trajectory(e.x0, e.lam, e.tf, ts)[0][:, position]


@pytest.mark.parametrize("name,planner,seed", [("di2d_polygons", "kino", 0),
                                                ("di2d_polygons", "kino-delayed", 1),
                                                ("di3d_polytope", "kino", 2)])
def test_bundled_polytope_problems_plan_valid_paths(name, planner, seed):
    problem = load_problem(name)
    assert any(isinstance(o, Polytope) for o in problem.world.obstacles)
    model = load_model(problem.model)
    res = make_planner(planner, model, problem, np.random.default_rng(seed)).solve(
        Budget(nodes=900))
    assert res.solved, res.counts
    pos = np.asarray(problem.position)
    for P in _dense(model, res.path, pos):
        assert clear_of_true_obstacles(problem, P)
        assert problem.world.points_free(P).all()
    assert np.all(np.abs(res.path[-1].x1 - problem.goal.state) <= problem.goal.tolerance + 1e-6)


def test_a_non_nilpotent_model_among_polygons_plans_valid_sampled_edges():
    """spring_mass (non-nilpotent: edges checked at samples with a proven speed bound, the
    polytope depth being 1-Lipschitz) with its obstacles replaced by polygons."""
    base = load_problem("spring_mass")
    lo, hi = base.world.lower, base.world.upper        # triangles where its circles are
    polys = [Polytope.from_vertices([[-6, 2], [-2, 2], [-4, 6]]),
             Polytope.from_vertices([[2, -6], [6, -6], [4, -2]])]
    problem = replace(base, world=World(lo, hi, polys, base.world.robot_radius))
    model = load_model(problem.model)
    assert not getattr(model, "nilpotent", True)
    res = make_planner("kino", model, problem, np.random.default_rng(3)).solve(
        Budget(nodes=60))
    assert res.solved and res.counts["checker_rejected_obstacle"] > 0, res.counts
    for P in _dense(model, res.path, np.asarray(problem.position), 3000):
        assert clear_of_true_obstacles(problem, P) and problem.world.points_free(P).all()


def test_route_refinement_keeps_clear_of_polygons():
    """refine (one transcription per call) and RouteNlp (faces as parameters) both give a
    verified, cheaper trajectory through the polygon problem; its dense samples are clear."""
    raw = {"name": "two_polygons", "model": "double_integrator_2d", "start": [1, 1, 0, 0],
           "robot_radius": 0.1, "domain": {"lower": [0, 0], "upper": [10, 10]},
           "obstacles": [{"type": "polygon", "vertices": [[3, 2], [6, 3], [4.5, 6]]},
                         {"type": "polytope", "A": [[1, 1], [-1, -1], [1, -1], [-1, 1]],
                          "b": [15, -11, 1.5, 1.5]}],
           "goal": {"state": [9, 9, 0, 0], "tolerance": 0.1},
           "sampling": {"lower": [-2, -2], "upper": [2, 2]}}
    problem = parse_problem(raw)
    model = load_model(problem.model)
    res = make_planner("kino", model, problem, np.random.default_rng(3)).solve(
        Budget(nodes=400))
    assert res.solved
    for r in (rf.refine(res.path, model, problem),
              rf.RouteNlp(model, problem, 60).refine(res.path)):
        assert r.valid and r.cost < res.cost, (r.status, r.margin)
        A, B, c = model.A, model.B, model.c
        Cx, _ = rf.interval_polys(model, r.X[:-1], r.U)
        s = np.linspace(0, r.h, 30)
        P = np.concatenate([(C @ s[None] ** np.arange(C.shape[1])[:, None]).T for C in Cx])
        assert clear_of_true_obstacles(problem, P[:, :2])


def test_the_ompl_peer_checks_polytopes():
    """The C++ peer reads the polytopes (one line each) and its validity checker refuses
    states inside them: its solutions on di2d_polygons, re-checked by our exact checker and
    dense evaluator, have no invalid segment."""
    from kinorrt.bench import ompl_cpp
    from kinorrt.result import Status
    problem = load_problem("di2d_polygons")
    text = ompl_cpp.problem_text("ompl-cpp-rrt", problem, np.eye(2), np.array([2, 3]), 1.0,
                                 0, 0.5)
    rows = [line.split() for line in text.splitlines() if line.startswith("polytope ")]
    assert len(rows) == 5 and [int(r[1]) for r in rows] == [4, 3, 6, 4, 3]
    assert all(len(r) == 2 + int(r[1]) * 3 for r in rows)
    why = ompl_cpp.available()
    if why is not None:
        pytest.skip(f"C++ OMPL peers unavailable: {why}")
    model = load_model(problem.model)
    r = ompl_cpp.solve("ompl-cpp-rrt", problem, model, Budget(time=2.0), seed=2,
                       goal_threshold=0.05)
    assert r.status is Status.EXACT, r.counts
    c = r.counts
    assert c["exact_invalid_segments"] == 0 and c["solutions_clipped"] == 0
