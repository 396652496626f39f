"""Route refinement (kinorrt.nlp.refine): every returned trajectory is checked independently
(scipy integration of the controls, dense obstacle sampling, quadrature cost), the
transcription converges to the closed-form optimum where there are no obstacles, and bad
input is refused with the field named."""
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from kinorrt.nlp import refine as rf
from kinorrt.bench.refine import load_routes, run
from kinorrt.errors import ProblemError, UsageError
from kinorrt.planners.core import make_planner
from kinorrt.problem.load import parse_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model

ROOT = Path(__file__).resolve().parents[2]
ONE_CIRCLE = {"name": "one_circle", "model": "double_integrator_2d", "start": [1, 1, 0, 0],
              "robot_radius": 0.1, "domain": {"lower": [0, 0], "upper": [10, 10]},
              "obstacles": [{"type": "sphere", "center": [5, 5], "radius": 2}],
              "goal": {"state": [9, 9, 0, 0], "tolerance": 0.1},
              "sampling": {"lower": [-2, -2], "upper": [2, 2]}}
EMPTY = dict(ONE_CIRCLE, name="empty", obstacles=[], goal={"state": [9, 6, 0, 0],
                                                           "tolerance": 0})


def independent_check(model, problem, r: rf.Refined):
    """Integrate the zero-order-hold controls with scipy from the start: knots within 1e-6,
    obstacles and the domain on a dense grid, the goal, and the cost by quadrature."""
    A, B, c, R = (np.asarray(v, float) for v in (model.A, model.B, model.c, model.R))
    x = np.asarray(problem.start, float)
    world, pos = problem.world, np.asarray(problem.position)
    energy = 0.0
    for k, u in enumerate(r.U):
        sol = solve_ivp(lambda t, y: A @ y + B @ u + c, (0, r.h), x, method="DOP853",
                        rtol=1e-12, atol=1e-12, dense_output=True)
        x = sol.y[:, -1]
        assert np.abs(x - r.X[k + 1]).max() < 1e-6, k
        dense = sol.sol(np.linspace(0, r.h, 41)).T[:, pos]
        for ob in world.obstacles:
            if hasattr(ob, "center"):
                clear = np.linalg.norm(dense - ob.center, axis=1) - ob.radius
            else:
                clear = np.linalg.norm(dense - np.clip(dense, ob.lo, ob.hi), axis=1)
            clear = clear - world.robot_radius
            assert (clear >= -world.tol).all(), k
        assert ((dense >= world.lower - world.tol) & (dense <= world.upper + world.tol)).all()
        energy += quad(lambda t: u @ R @ u, 0, r.h)[0]
    assert problem.goal.contains(np.where(problem.goal.tolerance == 0, problem.goal.state, x))
    assert np.abs(x - problem.goal.state)[problem.goal.tolerance == 0].max() < 1e-6
    assert abs(r.duration + energy - r.cost) <= 1e-6 * r.cost


def test_refined_planner_path_is_valid_and_cheaper(di_model):
    problem = parse_problem(ONE_CIRCLE)
    res = make_planner("kino", di_model, problem,
                       np.random.default_rng(3)).solve(Budget(nodes=300))
    assert res.solved
    r = rf.refine(res.path, di_model, problem)
    assert r.valid and r.cost < res.cost
    independent_check(di_model, problem, r)


def test_route_optimum_converges_to_closed_form_without_obstacles(di_model):
    """No obstacles: the optimum of the transcription is the steering optimum from above
    (zero-order hold is a restriction), and close to it."""
    problem = parse_problem(EMPTY)
    exact = di_model.steer("fixed", problem.start, problem.goal.state).cost[0]
    costs = []
    for n in (20, 80):
        r = rf.optimise_route([[5, 3]], di_model, problem, intervals=n)
        assert r.valid
        independent_check(di_model, problem, r)
        costs.append(r.cost)
    assert exact <= costs[1] <= costs[0]
    assert costs[1] - exact < 2e-3 * exact


def test_verify_rejects_a_trajectory_through_an_obstacle(di_model):
    problem = parse_problem(ONE_CIRCLE)
    n = 40
    h = 0.3
    X = np.zeros((n + 1, 4))
    X[:, :2] = np.linspace([1, 1], [9, 9], n + 1)     # straight through the circle
    X[:, 2:] = 8 / (n * h)
    X[0, 2:] = X[-1, 2:] = 0
    valid, _ = rf.verify(di_model, problem, X, np.zeros((n, 2)), h)
    assert not valid


def test_interval_poly_matches_integration(di_model):
    rng = np.random.default_rng(0)
    x, u, h = rng.normal(size=4), rng.normal(size=2), 0.7
    Cx, Cu = rf.interval_poly(di_model, x, u)
    sol = solve_ivp(lambda t, y: di_model.A @ y + di_model.B @ u, (0, h), x, rtol=1e-12,
                    atol=1e-12)
    assert np.allclose(Cx @ h ** np.arange(Cx.shape[1]), sol.y[:, -1], atol=1e-9)
    assert np.array_equal(Cu[:, 0], u)


def test_bundled_routes_file_parses():
    problem, routes = load_routes(ROOT / "campaigns" / "di2d_routes.toml")
    assert problem == "di2d" and len(routes) >= 8


def test_bad_input_names_the_field(di2d, tmp_path):
    problem, di_model = di2d
    with pytest.raises(UsageError, match="via"):
        rf.optimise_route([[1, 2, 3]], di_model, problem)
    for via in ([["a", 2]], [[1, 2], [3]], [[1, float("nan")]]):
        with pytest.raises(UsageError, match="via: expected a list of points"):
            rf.optimise_route(via, di_model, problem)
    with pytest.raises(UsageError, match="path"):
        rf.refine([], di_model, problem)
    drag = load_model("double_integrator_drag_2d")
    with pytest.raises(UsageError, match="nilpotent"):
        rf.optimise_route([[5, 5]], drag, problem)
    bad = tmp_path / "routes.toml"
    bad.write_text('problem = "di2d"\n[[route]]\nname = "x"\n')
    with pytest.raises(ProblemError, match=r"route\[0\]"):
        load_routes(bad)
    bad.write_text('problem = "di2d"\n[[route]]\nname = "x"\nvia = [["a", 2]]\n')
    with pytest.raises(ProblemError, match=r"^route 'x'\.via: expected"):
        run(SimpleNamespace(routes=str(bad), intervals=20))
    bad.write_text("not toml = = ")
    with pytest.raises(ProblemError, match="routes"):
        load_routes(bad)


def test_bernstein_certificates_bound_the_polynomials():
    """The Bernstein coefficients of a piece of [0, 1] (and of a product) have the
    polynomial's end values at their ends and enclose its values (convex hull)."""
    rng = np.random.default_rng(0)
    for q in (1, 2, 4):
        a, b = rng.normal(size=q + 1), rng.normal(size=q + 1)
        for t0, t1 in ((0.0, 1.0), (0.0, 0.5), (0.5, 1.0), (0.2, 0.7)):
            M = rf.bernstein_matrix(q, t0, t1)
            ca_, cb = M @ a, M @ b
            t = np.linspace(t0, t1, 201)
            pa, pb = np.polyval(a[::-1], t), np.polyval(b[::-1], t)
            assert ca_[0] == pytest.approx(pa[0]) and ca_[-1] == pytest.approx(pa[-1])
            assert ca_.min() - 1e-12 <= pa.min() and pa.max() <= ca_.max() + 1e-12
            prod = np.einsum("kij,i,j->k", rf.product_weights(q), ca_, cb)
            assert prod[0] == pytest.approx(pa[0] * pb[0])
            assert prod.min() - 1e-12 <= (pa * pb).min() and \
                (pa * pb).max() <= prod.max() + 1e-12
    n = rf.plane_normals(3)
    assert n.shape == (26, 3) and np.allclose(np.linalg.norm(n, axis=1), 1)


@pytest.mark.parametrize("name, intervals", [("di2d_rect_bounded", 30), ("di2d", 30)])
def test_route_nlp_certifies_every_interval(name, intervals):
    """RouteNlp's constraints certify every interval (boxes by a half-plane per interval,
    rounding corners; spheres by Bernstein coefficients of the squared distance), so the
    refinement verifies at the first margin where sampled constraints cut corners; the
    result passes the independent check and is cheaper than the planner's path."""
    from kinorrt.problem.load import load_problem
    problem = load_problem(name)
    model = load_model(problem.model)
    res = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(nodes=1500))
    assert res.solved
    nlp = rf.RouteNlp(model, problem, intervals, 200)
    r = nlp.refine(res.path)
    assert r.valid and r.margin == nlp.margins[0] and r.cost < 0.95 * res.cost
    X0, U0, T0, G = nlp.guess(res.path)
    assert G.shape == (intervals, 5, 2)
    np.testing.assert_allclose(G[:, 0], X0[:-1, :2], atol=1e-9)
    if name == "di2d_rect_bounded":
        assert np.all(np.abs(r.X[:, 2:]) <= 1.5 + 1e-9) and np.all(np.abs(r.U) <= 1.5 + 1e-9)
        polished = nlp.refine(res.path, polish=2)
        assert polished.valid and polished.cost <= r.cost
    independent_check(model, problem, r)


def test_bench_refine_certified():
    """`kinorrt bench refine --certified`: the planner's path refined by RouteNlp (valid,
    cheaper) on the rectangle world."""
    lines = []
    args = SimpleNamespace(routes=None, problem="di2d_rect_bounded", planners=["kino"],
                           nodes=800, seeds=1, intervals=30, certified=True, polish=1)
    assert run(args, out=lines.append) == 0
    assert "certified, polish 1" in lines[0]
    planned, refined, ratio = (float(v) for v in lines[2].split()[2:5])
    assert "invalid" not in lines[2] and refined < 0.95 * planned


def test_resample_is_exact_on_the_trajectory():
    """`resample` of a zero-order-hold trajectory gives its own states at the new knots
    (the interval polynomials) and its controls at the new midpoints."""
    model = load_model("double_integrator_2d")
    rng = np.random.default_rng(3)
    N, h = 7, 0.4
    U = rng.normal(size=(N, 2))
    X = np.zeros((N + 1, 4))
    for k in range(N):
        Cx, _ = rf.interval_poly(model, X[k], U[k])
        X[k + 1] = Cx @ h ** np.arange(Cx.shape[1])
    X0, U0, T = rf.resample(model, X, U, h, 2 * N)
    assert T == pytest.approx(N * h)
    np.testing.assert_allclose(X0[::2], X, atol=1e-12)
    np.testing.assert_array_equal(U0[::2], U)
    np.testing.assert_array_equal(U0[1::2], U)
    Cx, _ = rf.interval_poly(model, X[2], U[2])
    np.testing.assert_allclose(X0[5], Cx @ (h / 2) ** np.arange(Cx.shape[1]), atol=1e-12)


def test_free_plane_scout_moves_the_route():
    """The free-plane scout's solution (planes turning with the route) is a guess from which
    the fixed-plane transcription certifies a cheaper route than from the planner's path on
    the quadrotor's walls; the scout's own solution, when it verifies, is certified too
    (every plane separates the rounded box from the coefficients)."""
    from kinorrt.problem.load import load_problem
    problem = load_problem("quadrotor_code")
    model = load_model(problem.model)
    res = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(nodes=300))
    assert res.solved
    fixed = rf.RouteNlp(model, problem, 30, 100)
    scout = rf.RouteNlp(model, problem, 20, 60, free_planes=True)
    assert scout.free_planes and not fixed.free_planes
    plain = fixed.refine(res.path)
    scouted = fixed.refine(res.path, scout=scout)
    assert plain.valid and scouted.valid and scouted.cost < 0.95 * plain.cost
    independent_check(model, problem, scouted)
    X0, U0, T0, G = scout.guess(res.path)
    X, U, h = scout.solve(X0, U0, T0, scout.margins[0], G)
    ok, cost = rf.verify(model, problem, X, U, h)
    assert cost < plain.cost
    if ok:
        independent_check(model, problem, rf.Refined(X, U, h, cost, ok, 1e-6, "scout"))
