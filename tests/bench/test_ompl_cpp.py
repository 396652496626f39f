"""C++ OMPL peers (kinorrt.bench.ompl_cpp): the input the binary gets (no OMPL needed) and, where
libompl-dev and g++ are installed, SST and RRT planning di2d and the bounded rectangle world
with solutions that pass an independent check."""
import math

import numpy as np
import pytest

from kinorrt.bench import ompl_cpp
from kinorrt.errors import KinorrtError
from kinorrt.problem.load import load_problem
from kinorrt.result import Status
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model
from kinorrt.world.geometry import EdgeChecker

UNAVAILABLE = ompl_cpp.available()
needs_cpp = pytest.mark.skipif(UNAVAILABLE is not None,
                               reason=f"C++ OMPL peers unavailable: {UNAVAILABLE}")


@pytest.fixture(scope="module")
def di2d():
    return load_problem("di2d")


def parse(text: str) -> dict:
    out = {}
    for line in text.splitlines():
        key, *vals = line.split()
        out.setdefault(key, []).append(vals)
    return out


def test_problem_text_carries_world_bounds_and_goal(di2d):
    vel = np.array([2, 3])
    t = parse(ompl_cpp.problem_text("ompl-cpp-sst", di2d, np.eye(2), vel, 2.0, 4, 0.25))
    assert t["planner"] == [["sst"]] and t["seed"] == [["5"]]          # OMPL refuses seed 0
    assert len(t["sphere"]) == 5 and "box" not in t
    c, r = np.array(t["sphere"][0], float)[:2], float(t["sphere"][0][2])
    assert any(np.allclose(c, o.center) and r == pytest.approx(o.radius + 0.1, abs=1e-6)
               for o in di2d.world.obstacles)
    assert [float(v) for v in t["vmax"][0]] == [2.0, 2.0]            # sampling box: v free
    assert t["goal_tolerance"] == [["0.1", "0.1", "0.0", "0.0"]]
    step = float(t["step"][0][0])
    assert step * math.hypot(2, 2) <= 0.05 + 1e-12                  # half the robot radius
    lo, hi = (int(v) for v in t["control_steps"][0])
    assert lo * step == pytest.approx(0.1) and hi * step == pytest.approx(1.0)
    rect = load_problem("di2d_rect_bounded")
    t = parse(ompl_cpp.problem_text("ompl-cpp-rrt", rect, np.eye(2), vel, 1.0, 0, 0.1))
    assert len(t["box"]) == 6 and [float(v) for v in t["amax"][0]] == [1.5, 1.5]
    assert [float(v) for v in t["vmax"][0]] == [1.5, 1.5]


@pytest.mark.parametrize("name", ["di2d", "di2d_region", "di2d_rect_bounded",
                                  "dynobench/integrator2_2d_v0_empty",
                                  "dynobench/integrator2_2d_v0_park", "dynobench/dbcbs_forest"])
def test_swept_radii_are_found_by_problem_name(name):
    """Every problem of the radius sweep finds its own entry in SST_RADII (keyed by
    `Problem.name`: a key spelled otherwise silently gave the default radii)."""
    problem = load_problem(name)
    assert problem.name in ompl_cpp.SST_RADII
    assert ompl_cpp.radii(problem) == ompl_cpp.SST_RADII[problem.name]
    assert set(ompl_cpp.SST_RADII) <= {load_problem(n).name for n in (
        "di2d", "di2d_region", "di2d_rect_bounded", "dynobench/integrator2_2d_v0_empty",
        "dynobench/integrator2_2d_v0_park", "dynobench/dbcbs_forest")}


def test_problem_text_names_the_clock(di2d):
    vel = np.array([2, 3])
    for clock, flag in (("wall", "0"), ("cpu", "1")):
        t = parse(ompl_cpp.problem_text("ompl-cpp-sst", di2d, np.eye(2), vel, 2.0, 0, 0.25,
                                        clock=clock))
        assert t["clock_cpu"] == [[flag]]


@needs_cpp
def test_cpp_peer_on_a_cpu_time_budget(di2d):
    """clock "cpu": the peer stops on its own process CPU time and reports times on it."""
    r = ompl_cpp.solve("ompl-cpp-sst", di2d, load_model(di2d.model),
                       Budget(time=0.6, clock="cpu"), seed=1, progress_interval=0.2)
    c = r.counts
    assert 0.6 <= c["peer_cpu_seconds"] <= 0.6 + 0.5
    assert r.elapsed <= c["peer_cpu_seconds"] + 1e-6 and r.elapsed >= 0.6
    assert c["peer_wall_seconds"] >= c["peer_cpu_seconds"] - 0.05
    assert all(t <= r.elapsed for t, _, _ in r.history)


def test_exact_check_rejects_a_segment_through_an_obstacle(di2d):
    checker = EdgeChecker.for_problem(di2d)
    pos, vel = np.array([0, 1]), np.array([2, 3])
    start = [2.0, 2.0, 0.0, 0.0]
    ok = ompl_cpp.exact_invalid_segments(di2d, checker, start, [[0.5, -0.2]], [1.0], pos, vel)
    assert ok == 0
    # (2, 2) -> (8, 8) straight through the circle at (6, 6)
    bad = ompl_cpp.exact_invalid_segments(di2d, checker, start, [[12.0, 12.0]], [1.0], pos, vel)
    assert bad == 1


def test_solve_refuses_bad_requests(di2d):
    model = load_model(di2d.model)
    with pytest.raises(KinorrtError, match="time only"):
        ompl_cpp.solve("ompl-cpp-sst", di2d, model, Budget(nodes=10), 0)
    with pytest.raises(KinorrtError, match="unknown C.. OMPL peer"):
        ompl_cpp.solve("ompl-cpp-kpiece", di2d, model, Budget(time=1.0), 0)


def independent_check(problem, r_states, controls, durations):
    """Re-propagate the controls with our own closed form and check 50 points per segment
    against the world, the goal ball and the bounds; returns (cost, end state)."""
    x = np.asarray(r_states[0], float)
    cost = 0.0
    for u, d in zip(controls, durations):
        u = np.asarray(u, float)
        s = np.linspace(0, d, 50)[:, None]
        p = x[:2] + x[2:] * s + 0.5 * u * s * s
        v = x[2:] + u * s
        assert problem.world.points_free(p).all()
        assert (np.abs(u) <= 2.0 + 1e-12).all() and (np.abs(v) <= 2.0 + 1e-9).all()
        cost += d * (1 + u @ u)
        x = np.concatenate([p[-1], v[-1]])
    return cost, x


@needs_cpp
@pytest.mark.parametrize("planner", ["ompl-cpp-rrt", "ompl-cpp-sst"])
def test_cpp_peer_plans_di2d_and_passes_the_check(di2d, planner, monkeypatch):
    model = load_model(di2d.model)
    kept = []
    real = ompl_cpp.evaluate

    def spy(problem, R, states, controls, durations, *rest):
        kept.append((states, controls, durations))
        return real(problem, R, states, controls, durations, *rest)

    monkeypatch.setattr(ompl_cpp, "evaluate", spy)
    budget = 4.0 if planner == "ompl-cpp-sst" else 1.5      # SST's first solution: ~1-3 s
    r = ompl_cpp.solve(planner, di2d, model, Budget(time=budget), seed=2, progress_interval=0.25,
                       goal_threshold=0.05)
    assert r.status is Status.EXACT and math.isfinite(r.cost), r.counts
    c = r.counts
    assert c["propagation_error"] < 1e-9 and c["exact_invalid_segments"] == 0
    assert c["correct_solution"] == 1 and c["solutions_clipped"] <= c["solutions_checked"]
    assert r.cost == pytest.approx(c["ompl_cost"], rel=1e-9)     # SST optimises our cost
    assert r.cost > c["solution_duration"] > 0
    # the best solution, checked independently of the evaluator
    best = min(kept, key=lambda k: abs(independent_check(di2d, *k)[0] - r.cost))
    cost, end = independent_check(di2d, *best)
    assert cost == pytest.approx(r.cost, rel=1e-9)
    grown = 0.05 * 20
    excess = np.maximum(np.abs(end - di2d.goal.state) - di2d.goal.tolerance, 0)
    assert np.linalg.norm(excess) <= grown + 1e-9
    assert r.history and r.history[-1][2] == pytest.approx(r.cost)
    assert 0 < r.elapsed < budget + 1.0 and r.nodes > 1


@needs_cpp
def test_cpp_sst_progress_rows_are_measured(one_campaign_run, measured_progress):
    """SST's progress rows: one per 0.1 s slice, at the peer's measured slice ends."""
    rows = measured_progress(one_campaign_run("ompl-cpp-sst", 1.0, 0.1), 0.1)
    assert len(rows) >= 5


@needs_cpp
def test_cpp_sst_respects_bounds_in_the_rect_world():
    rect = load_problem("di2d_rect_bounded")
    # 3 s of the peer's CPU time: under load, 3 s of wall time gave it under 1 CPU-s
    budget = Budget(time=3.0, clock="cpu")
    r = ompl_cpp.solve("ompl-cpp-sst", rect, load_model(rect.model), budget, seed=1)
    assert r.status is Status.EXACT
    assert r.counts["clipped_samples"] == 0 and r.counts["exact_invalid_segments"] == 0


@needs_cpp
def test_cpp_peer_in_a_campaign(one_campaign_run, measured_progress):
    conn = one_campaign_run("ompl-cpp-rrt", 3.0, 0.1)
    measured_progress(conn, 0.1)
    r = conn.execute("SELECT * FROM runs").fetchone()
    assert r["status"] == 6 and r["solved"] == 1 and r["cost"] > r["time_cost"] > 0
    assert r["exact_invalid_segments"] == 0 and r["solutions_checked"] >= 1
    # the run's last progress row carries its final cost (RRT ends in the bin of its last sample)
    last = conn.execute("SELECT best_cost FROM progress ORDER BY time DESC").fetchone()
    assert last[0] == pytest.approx(r["best_cost"])
    cfg = conn.execute("SELECT name, settings FROM plannerConfigs").fetchone()
    assert cfg["name"] == "ompl-cpp-rrt" and "C++ RRT (OMPL 1.5)" in cfg["settings"]
