"""Shared test setup. pytest puts this folder on sys.path, so the subfolders' tests import the
independent references (`reference`, `regimes`) by name.

Session fixtures for the bundled problems and models: `bundled(name)` gives a bundled
problem with its generated model, each read once per test session (problems are frozen and
models are stateless between calls, so sharing them cannot couple tests); `di2d` and `quad`
are the two most used, `di_model` the 2-D double integrator alone."""
from __future__ import annotations

import sqlite3
from functools import lru_cache

import pytest

from kinorrt.bench.campaign import parse_campaign, run_campaign
from kinorrt.problem.load import load_problem
from kinorrt.steering.model import load_model


@pytest.fixture()
def one_campaign_run(tmp_path):
    """run(planner, seconds, interval): one inline campaign run of ``planner`` on di2d with
    a time budget, checked done and not crashed; returns the database's connection (rows as
    sqlite3.Row), closed after the test."""
    conns = []

    def run(planner: str, seconds: float, interval: float) -> sqlite3.Connection:
        c = parse_campaign({"planners": [planner], "seeds": [0], "problems": ["di2d"],
                            "budgets": [{"time": seconds}],
                            "options": {"executor": "inline", "progress_interval": interval}})
        s = run_campaign(c, db_path=str(tmp_path / "o.db"), progress=False)
        assert (s.done, s.crashed) == (1, 0), s.first_error
        conn = sqlite3.connect(tmp_path / "o.db")
        conn.row_factory = sqlite3.Row
        conns.append(conn)
        return conn
    yield run
    for conn in conns:
        conn.close()


@pytest.fixture
def measured_progress():
    """check(conn, interval) -> rows: the progress rows of the database's one run are
    measured like OMPL's timeBetweenUpdates rows: t = 0, then at most one per interval
    bin, at times of the peer's own clock (not all on the exact grid), nodes never
    decreasing, iterations NULL (but on the run's end row, added when no sample falls after
    the first bin), none after the run's end."""
    def check(conn, interval: float):
        end = conn.execute("SELECT time FROM runs").fetchone()[0]
        rows = conn.execute("SELECT time, nodes, iterations FROM progress ORDER BY time"
                            ).fetchall()
        times = [r[0] for r in rows]
        assert times[0] == 0.0 and len(times) >= 2, rows
        bins = [int(t // interval) for t in times[1:]]
        assert len(bins) == len(set(bins)), times
        assert any(abs(t / interval - round(t / interval)) > 1e-6 for t in times[1:]), times
        assert all(a <= b for a, b in zip([r[1] for r in rows], [r[1] for r in rows][1:]))
        assert all(r[2] is None for r in rows[1:] if r[0] != end) and times[-1] <= end + 1e-9
        return rows
    return check


@pytest.fixture(scope="session")
def bundled():
    """name -> (Problem, Model) of a bundled problem, loaded once per session."""
    @lru_cache(maxsize=None)
    def get(name: str):
        problem = load_problem(name)
        return problem, load_model(problem.model)
    return get


@pytest.fixture(scope="session")
def di2d(bundled):
    """(problem, model) of the bundled di2d (the paper's 2-D double integrator world)."""
    return bundled("di2d")


@pytest.fixture(scope="session")
def quad(bundled):
    """(problem, model) of the bundled quadrotor problem."""
    return bundled("quadrotor")


@pytest.fixture(scope="session")
def di_model():
    """The generated double_integrator_2d model."""
    return load_model("double_integrator_2d")
