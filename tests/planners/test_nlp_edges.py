"""Planner NLP modes on the nonlinear quadrotor (kinorrt.planners.nlp).

The reference dynamics are written out here in numpy from models/quadrotor_nonlinear.toml,
independently of the generated CasADi function; every path edge is integrated from its start
with scipy under them and must reach its end state within 1e-4.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kinorrt.errors import UsageError
from kinorrt.nlp.solver import NlpSettings, NlpSteer, load_nlp
from kinorrt.planners.core import make_planner
from kinorrt.problem.load import parse_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model

Z7 = [0.0] * 7
SMALL = {"name": "quad_nl_small", "model": "quadrotor_nonlinear", "start": [1, 1, 1] + Z7,
         "domain": {"lower": [0, 0, 0], "upper": [10, 6, 6]},
         "obstacles": [{"type": "box", "lo": [4, 0, 0], "hi": [5, 3, 6]}],
         "goal": {"state": [8, 4, 4] + Z7, "tolerance": 0.1},
         "sampling": {"lower": [-2, -2, -2, -1, -1, -4, -4], "upper": [2, 2, 2, 1, 1, 4, 4]},
         "planner": {"step": 4.0, "radius": 4.0, "goal_bias": 0.2}}
G, MASS, ARM, INERTIA = 9.81, 0.26, 0.125, 0.003507
ITERATIONS = 30


def f_ref(x, u):
    """The nonlinear quadrotor, x = [p, v, r, w], u = [thrust, roll, pitch torque]."""
    rx, ry = x[6], x[7]
    a = G + u[0] / MASS
    return np.array([x[3], x[4], x[5], a * math.cos(rx) * math.sin(ry), -a * math.sin(rx),
                     a * math.cos(rx) * math.cos(ry) - G, x[8], x[9],
                     ARM / INERTIA * u[1], ARM / INERTIA * u[2]])


@pytest.fixture(scope="module")
def nlp_steer():
    from kinorrt.steering.artifacts import locate
    return load_nlp(locate("quadrotor_nonlinear"))


def _problem_and_model():
    return parse_problem(SMALL), load_model("quadrotor_nonlinear")


def _end_error(edge, control) -> float:
    """|x(tf) - x1|_inf with x integrated from x0 under f_ref and the given control."""
    sol = solve_ivp(lambda t, x: f_ref(x, control(t)), (0.0, edge.tf), edge.x0,
                    method="DOP853", rtol=1e-11, atol=1e-11)
    assert sol.success
    return float(np.max(np.abs(sol.y[:, -1] - edge.x1)))


def _check_tree(planner):
    tree, kept = planner.tree, planner.nlp.tree
    assert tree.max_cost_error() < 1e-9
    tree.check_structure()
    for i in range(1, tree.n):       # every tree edge is an NLP edge from the current parent
        e = kept[i]
        assert np.allclose(e.X[0], tree.states[tree.parent[i]], atol=1e-7)
        assert np.allclose(e.X[-1], tree.states[i], atol=1e-7)
        assert tree.edge_cost[i] == e.running and tree.tf[i] == e.tf


def _check_path(result, problem):
    assert result.solved and result.path
    assert np.array_equal(result.path[0].x0, problem.start)
    assert problem.goal.contains(result.path[-1].x1)
    assert math.isclose(result.cost, sum(e.cost for e in result.path), rel_tol=1e-12)
    checker = _checker(problem)
    for k, e in enumerate(result.path):
        if k:
            assert np.array_equal(e.x0, result.path[k - 1].x1)
        assert e.dense is not None and math.isclose(e.dense.t[-1], e.tf)
        assert _end_error(e, lambda t: e.dense.inputs([t])[0]) < 1e-4
        t = np.linspace(0.0, e.tf, int(math.ceil(e.tf / 0.005)) + 1)
        X, U = e.dense.states(t), e.dense.inputs(t)
        assert checker.sampled_valid(t, X, U, 0.0)
        assert np.all(np.abs(X[:, 6:8]) <= 1.0 + 1e-6)     # roll and pitch bounds


def _checker(problem):
    from kinorrt.world.geometry import EdgeChecker
    return EdgeChecker(problem.world, problem.position, problem.state_lower,
                       problem.state_upper, problem.input_lower, problem.input_upper)


@pytest.mark.parametrize("mode, seed", [("accepted", 0), ("every", 3)])
def test_nlp_mode_paths_are_exact_for_f(nlp_steer, mode, seed):
    problem, model = _problem_and_model()
    planner = make_planner("kino", model, problem, np.random.default_rng(seed), nlp=nlp_steer,
                           nlp_mode=mode)
    best = math.inf
    for _ in range(ITERATIONS):
        res = planner.solve(Budget(iterations=1))
        _check_tree(planner)
        assert res.cost <= best
        best = res.cost
    _check_path(res, problem)
    c = res.counts
    assert c["nlp_solves"] > 0 and c["nlp_seconds"] > 0
    assert c["nlp_rejected"] == c["nlp_failures"] + c["nlp_invalid"] + c["nlp_unverified"]


def test_every_mode_picks_the_cheapest_valid_parent_on_f(nlp_steer):
    """Mode "every": of the candidates solved in a ChooseParent, none that converged and
    passes the checks has a lower cost-to-come + NLP cost than the chosen one."""
    from kinorrt.nlp.solver import EdgeCheck, check_edge
    problem, model = _problem_and_model()
    planner = make_planner("kino", model, problem, np.random.default_rng(3), nlp=nlp_steer,
                           nlp_mode="every")
    side, solve, choose = planner.nlp, planner.nlp.solve, planner.nlp.choose_parent
    seen, compared = [], []

    def spy_solve(kind, x0, target, tf, lam, xf=None):
        e = solve(kind, x0, target, tf, lam, xf=xf)
        seen.append((np.asarray(x0).copy(), e))
        return e

    def spy_choose(cand, x0, xnew, b):
        seen.clear()
        win = choose(cand, x0, xnew, b)
        if win is not None:
            j, _, _, e = win
            best = planner.tree.cost[cand[j]] + e.cost
            for x, other in seen:
                node = int(np.flatnonzero(np.all(planner.tree.states[:planner.tree.n] == x,
                                                 axis=1))[0])
                ok = check_edge(nlp_steer, other, planner.checker, problem.position)
                if ok is EdgeCheck.OK:
                    compared.append(planner.tree.cost[node] + other.cost >= best - 1e-12)
        return win
    side.solve, side.choose_parent = spy_solve, spy_choose
    planner.solve(Budget(iterations=ITERATIONS))
    assert len(compared) > planner.tree.n and all(compared)


def test_closed_form_edges_are_not_exact_for_f(nlp_steer):
    """The check above is not vacuous: closed-form (linearized) edges miss their end state
    under the nonlinear f by far more than 1e-4."""
    problem, model = _problem_and_model()
    res = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(iterations=ITERATIONS))
    assert res.solved
    errors = []
    for e in res.path:
        def u(t, e=e):
            return model.trajectory(e.x0, e.lam, e.tf, np.array([t]))[1][0]
        errors.append(_end_error(e, u))
    assert max(errors) > 1e-3


def test_injected_ipopt_failures_are_rejected_not_raised(nlp_steer, monkeypatch):
    problem, model = _problem_and_model()
    calls = {"n": 0, "failed": 0}
    solve = nlp_steer.solve

    def flaky(kind, x0, target, warm=None):
        e = solve(kind, x0, target, warm=warm)
        calls["n"] += 1
        if calls["n"] % 3 == 0:        # every third solve "does not converge"
            calls["failed"] += 1
            return dataclasses.replace(e, success=False, status="Injected_Failure")
        return e
    monkeypatch.setattr(nlp_steer, "solve", flaky)
    planner = make_planner("kino", model, problem, np.random.default_rng(0), nlp=nlp_steer)
    res = planner.solve(Budget(iterations=ITERATIONS))
    c = res.counts
    assert calls["failed"] > 0 and c["nlp_failures"] == calls["failed"]
    assert c["nlp_solves"] == calls["n"] and c["nlp_rejected"] >= calls["failed"]
    _check_tree(planner)
    if res.solved:
        _check_path(res, problem)


def test_ipopt_iteration_limit_fails_every_edge_without_crashing():
    from kinorrt.steering.artifacts import locate
    problem, model = _problem_and_model()
    one = load_nlp(locate("quadrotor_nonlinear"), NlpSettings(intervals=30, substeps=4,
                                                              max_iter=1))
    res = make_planner("kino", model, problem, np.random.default_rng(0), nlp=one,
                       nlp_mode="accepted").solve(Budget(iterations=5))
    c = res.counts
    assert not res.solved and res.nodes == 1 and res.path == []
    assert c["nlp_solves"] > 0 and c["nlp_failures"] == c["nlp_solves"] == c["nlp_rejected"]


def test_kinodynamic_nlp_mode_keeps_invariants(nlp_steer):
    problem, model = _problem_and_model()
    planner = make_planner("kinodynamic", model, problem, np.random.default_rng(1),
                           nlp=nlp_steer, nlp_mode="accepted")
    planner.solve(Budget(iterations=15))
    _check_tree(planner)


def test_bad_nlp_arguments(nlp_steer):
    problem, model = _problem_and_model()
    rng = np.random.default_rng(0)
    with pytest.raises(UsageError, match="no NLP mode"):
        make_planner("kino-delayed", model, problem, rng, nlp=nlp_steer)
    with pytest.raises(UsageError, match="nlp_mode: expected one of"):
        make_planner("kino", model, problem, rng, nlp=nlp_steer, nlp_mode="sometimes")
    di = NlpSteer.linear(np.zeros((4, 4)), np.vstack([np.zeros((2, 2)), np.eye(2)]),
                         R=np.eye(2), sampled=[0, 1], free=[2, 3])
    with pytest.raises(UsageError, match="expected an NlpSteer with n=10"):
        make_planner("kino", model, problem, rng, nlp=di)


def test_trajectory_file_uses_the_dense_nlp_samples(nlp_steer, tmp_path):
    from kinorrt.io.trajectory import read_trajectory, write_trajectory
    problem, model = _problem_and_model()
    res = make_planner("kino", model, problem, np.random.default_rng(0), nlp=nlp_steer).solve(
        Budget(iterations=ITERATIONS))
    assert res.solved
    write_trajectory(tmp_path / "traj.json", res, model, problem)
    data = read_trajectory(tmp_path / "traj.json")
    assert all(e["dense"] for e in data["edges"])
    s = data["samples"]
    for k, e in enumerate(res.path):
        sel = s["edge"] == k
        t = s["t"][sel] - data["edges"][k]["t0"]
        assert np.allclose(s["x"][sel], e.dense.states(t), atol=1e-12)
        assert np.allclose(s["u"][sel], e.dense.inputs(t), atol=1e-12)
    assert np.allclose(s["x"][-1], res.path[-1].x1, atol=1e-6)
    assert data["counts"]["nlp_solves"] == res.counts["nlp_solves"]


def test_plan_cli_nlp_flag(tmp_path, capsys):
    from kinorrt.cli.main import main
    path = tmp_path / "small.toml"
    path.write_text(_toml(SMALL))
    rc = main(["plan", str(path), "--nlp", "accepted", "--iterations", str(ITERATIONS),
               "--out", str(tmp_path / "t.json")])
    out = capsys.readouterr().out
    assert rc == 0 and "status EXACT" in out and "nlp: " in out and "solves" in out


def _toml(raw: dict) -> str:
    """A tiny TOML writer for the problem above (flat tables, lists of numbers)."""
    def val(v):
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)
    lines, tables = [], []
    for k, v in raw.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                tables.append((f"[{k}]", item))
        else:
            lines.append(f"{k} = {val(v)}")
    for name, t in tables:
        lines.append(f"[{name}]")
        lines += [f"{k} = {val(v)}" for k, v in t.items()]
    return "\n".join(lines) + "\n"
