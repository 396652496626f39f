"""Every solve ends, and says why: budgets, the no-progress stall and the wall-clock cap."""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from kinorrt.errors import SettingsError
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem, model_info_for
from kinorrt import settings as settings_module
from kinorrt.settings import DEFAULT_STALL, DEFAULT_TIME_CAP, Budget


@pytest.fixture(scope="module")
def di2d():
    problem = load_problem("di2d")
    return problem, model_info_for(problem.model)


def _stuck(problem):
    """|v| <= 0.01: every edge from the resting root violates the state bound."""
    lo = np.array([-np.inf, -np.inf, -0.01, -0.01])
    return dataclasses.replace(problem, state_lower=lo, state_upper=-lo,
                               sample_lower=np.r_[problem.sample_lower[:2], -0.01, -0.01],
                               sample_upper=np.r_[problem.sample_upper[:2], 0.01, 0.01])


def test_budget_limits_are_named(di2d):
    problem, model = di2d
    for budget, reason in ((Budget(nodes=40), "nodes"), (Budget(iterations=30), "iterations"),
                           (Budget(time=0.2, nodes=10**6), "time")):
        r = make_planner("kino", model, problem, np.random.default_rng(0)).solve(budget)
        assert r.stopped_by == reason and r.stop_detail


def test_a_stuck_tree_stops_on_the_stall_naming_the_cause(di2d):
    problem, model = di2d
    r = make_planner("kino", model, _stuck(problem), np.random.default_rng(0)).solve(
        Budget(nodes=800, stall=300))
    assert r.nodes == 1 and not r.solved
    assert r.stopped_by == "stall" and r.iterations == 300
    assert "300 iterations without a new node" in r.stop_detail
    assert "state bounds" in r.stop_detail


def test_the_time_cap_ends_a_run_and_a_time_budget_lifts_it(di2d):
    problem, model = di2d
    r = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(nodes=10**6, time_cap=0.3))
    assert r.stopped_by == "time_cap"
    r = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(time=0.4, time_cap=0.1))
    assert r.stopped_by == "time" and r.elapsed >= 0.35


def test_defaults_and_validation():
    b = Budget(nodes=10)
    assert (b.stall, b.time_cap) == (DEFAULT_STALL, DEFAULT_TIME_CAP)
    for bad in ({"stall": 0}, {"stall": True}, {"time_cap": -1}, {"time_cap": "1"}):
        with pytest.raises(SettingsError):
            Budget(nodes=10, **bad)


def test_a_cpu_clock_budget_counts_the_budget_clock_everywhere(di2d, monkeypatch):
    """Budget(clock="cpu"): the time limit, elapsed and the history times all read the
    budget's clock (here a fake one that advances 1 ms per reading), the time cap stays wall."""
    problem, model = di2d
    ticks = iter(range(10**9))
    monkeypatch.setitem(settings_module.CLOCKS, "cpu", lambda: next(ticks) * 1e-3)
    r = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(time=0.5, clock="cpu"))
    assert r.stopped_by == "time"
    assert r.elapsed == pytest.approx(0.5, abs=2e-3)       # ~500 readings, whatever the wall
    assert all(0 <= t <= r.elapsed for t, _, _ in r.history)
    assert r.iterations < 500
    with pytest.raises(SettingsError, match="Budget.clock"):
        Budget(time=1.0, clock="gpu")
    with pytest.raises(SettingsError, match="Budget.clock"):
        Budget(time=1.0, clock=["cpu"])


def test_a_cpu_clock_budget_stops_on_process_time(di2d):
    problem, model = di2d
    c0 = time.process_time()
    r = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(time=0.3, clock="cpu"))
    used = time.process_time() - c0
    assert r.stopped_by == "time" and 0.3 <= r.elapsed <= used + 1e-6
