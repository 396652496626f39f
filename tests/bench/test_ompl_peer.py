"""OMPL peers: our evaluator (no OMPL needed) and, when ompl is installed, SST and RRT."""
import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from kinorrt.bench import ompl_peer
from kinorrt.errors import UsageError
from kinorrt.problem.load import BUNDLED_DIR, load_problem
from kinorrt.result import Status
from kinorrt.settings import Budget


def di_model(d=2, R=None):
    n = 2 * d
    A = np.zeros((n, n))
    A[np.arange(d), np.arange(d, n)] = 1
    B = np.zeros((n, d))
    B[np.arange(d, n), np.arange(d)] = 1
    return SimpleNamespace(name=f"double_integrator_{d}d", n=n, m=d, sampled=np.arange(d),
                           free=np.arange(d, n), state_names=tuple(f"x{i}" for i in range(n)),
                           A=A, B=B, c=np.zeros(n), R=np.eye(d) if R is None else R)


@pytest.fixture(scope="module")
def di2d():
    return load_problem("di2d", model_info=di_model())


def test_axes_and_limits(di2d):
    vel = ompl_peer.double_integrator_axes(di2d, di_model())
    assert vel.tolist() == [2, 3]
    vmax, amax = ompl_peer.limits(di2d, vel)
    assert vmax.tolist() == [2.0, 2.0]                      # the sampling box (unbounded v)
    assert amax.tolist() == [ompl_peer.DEFAULT_ACCEL] * 2   # unbounded inputs
    drag = di_model()
    drag.A = drag.A.copy()
    drag.A[2, 2] = -0.5
    with pytest.raises(UsageError, match="double integrators only"):
        ompl_peer.double_integrator_axes(di2d, drag)


def test_propagate_is_exact():
    x = np.array([1.0, 2.0, 0.5, -1.0])
    X = ompl_peer.propagate(x, np.array([2.0, 1.0]), [0.0, 1.0, 2.0], [0, 1], [2, 3])
    assert np.allclose(X[0], x)
    assert np.allclose(X[2], [1 + 1 + 4, 2 - 2 + 2, 0.5 + 4, -1 + 2])


def test_evaluate_scores_cost_and_finds_clipping(di2d):
    # from (2, 2) at rest: accelerate along the diagonal for 2 s, brake for 2 s; the line
    # y = x passes through the circle at (6, 6) radius 3
    u = np.array([1.0, 1.0])
    states = [di2d.start, np.array([4.0, 4.0, 2.0, 2.0]), np.array([6.0, 6.0, 0.0, 0.0])]
    R = np.diag([1.0, 2.0])
    ev = ompl_peer.evaluate(di2d, R, states, [u, -u], [2.0, 2.0], np.array([0, 1]),
                            np.array([2, 3]), resolution=0.01)
    assert ev["cost"] == pytest.approx(2 * 2.0 * (1 + 3.0))
    assert ev["time_cost"] == pytest.approx(4.0) and ev["segments"] == 2
    assert ev["propagation_error"] == pytest.approx(0.0, abs=1e-12)
    assert ev["clipped_segments"] == 2 and ev["clipped_samples"] > 0
    assert ev["correct_solution"] == 0 and ev["reaches_goal"] == 0
    assert ev["goal_position_error"] == pytest.approx(np.hypot(12, 12))
    # endpoints free, middle inside an obstacle: only a dense check sees it
    assert di2d.world.point_free([2, 2]) and not di2d.world.point_free([6, 6])
    # a clean, slow path in free space along the bottom edge
    ok = ompl_peer.evaluate(di2d, np.eye(2), [di2d.start, np.array([2.5, 2.0, 0.5, 0.0])],
                            [np.array([0.5, 0.0])], [1.0], np.array([0, 1]), np.array([2, 3]),
                            resolution=0.01)
    assert ok["correct_solution"] == 1 and ok["clipped_segments"] == 0
    assert ok["cost"] == pytest.approx(1.25)


def test_velocity_overshoot_is_flagged(di2d):
    ev = ompl_peer.evaluate(di2d, np.eye(2), [di2d.start], [np.array([2.0, 0.0])], [1.5],
                            np.array([0, 1]), np.array([2, 3]), resolution=0.05)
    assert ev["clipped_segments"] == 0 and ev["clipped_samples"] == 1   # |v| = 3 > 2
    assert ev["correct_solution"] == 0


def test_time_budget_required(di2d):
    with pytest.raises(UsageError, match="time only"):
        ompl_peer.solve("ompl-sst", di2d, di_model(), Budget(nodes=10), 0)
    with pytest.raises(UsageError, match="unknown OMPL peer"):
        ompl_peer.solve("ompl-kpiece", di2d, di_model(), Budget(time=1.0), 0)


needs_ompl = pytest.mark.skipif(importlib.util.find_spec("ompl") is None,
                                reason="the optional extra 'ompl' is not installed: "
                                       "pip install -e '.[ompl]' (ompl==1.7.0)")


DYNOBENCH = BUNDLED_DIR / "dynobench"


@needs_ompl
@pytest.mark.parametrize("planner", ["ompl-rrt", "ompl-sst"])
def test_ompl_planners_solve_di2d(di2d, planner):
    r = ompl_peer.solve(planner, di2d, di_model(), Budget(time=1.5), seed=3,
                        progress_interval=0.25, goal_threshold=0.05)
    assert r.status is Status.EXACT and np.isfinite(r.cost)
    c = r.counts
    assert c["solution_duration"] > 0 and c["solution_segments"] >= 1
    assert r.cost > c["solution_duration"]                 # time + control energy
    assert c["propagation_error"] < 1e-9                   # our exact flow = its propagator
    assert c["goal_position_error"] <= 0.05 * 20 + 1e-9
    assert c["clipped_segments"] >= 0 and c["dense_samples"] > c["solution_segments"]
    assert r.nodes > 1 and 0 < r.elapsed < 1.5 + 0.5
    assert r.history and r.history[-1][2] == pytest.approx(r.cost)
    assert all(a[2] >= b[2] for a, b in zip(r.history, r.history[1:]))


@needs_ompl
def test_ompl_rrt_on_dynobench_respects_bounds():
    p = load_problem(DYNOBENCH / "integrator2_2d_v0_empty.yaml", model_info=di_model())
    r = ompl_peer.solve("ompl-rrt", p, di_model(), Budget(time=2.0), seed=1,
                        progress_interval=0.5, goal_threshold=0.1)
    assert r.status is Status.EXACT
    # velocity |v| <= 0.5 and |a| <= 2 hold along the whole re-propagated path
    assert r.counts["clipped_samples"] == 0 and r.counts["correct_solution"] == 1
    assert r.counts["goal_position_error"] <= 0.1 * 3.5 + 1e-9


@needs_ompl
def test_ompl_peer_in_a_campaign(one_campaign_run, measured_progress):
    conn = one_campaign_run("ompl-rrt", 1.5, 0.25)
    measured_progress(conn, 0.25)
    r = conn.execute("SELECT * FROM runs").fetchone()
    assert r["status"] == 6 and r["solved"] == 1 and r["cost"] > r["time_cost"] > 0
    assert r["clipped_segments"] >= 0 and r["correct_solution"] in (0, 1)
    assert r["ompl_cost"] > 0 and r["graph_states"] > 1
    cfg = conn.execute("SELECT name, settings FROM plannerConfigs").fetchone()
    assert cfg["name"] == "ompl-rrt" and '"ompl_planner": "RRT"' in cfg["settings"]
