"""The campaign database follows OMPL's benchmark schema and reads back through it."""
import csv
import math
import sqlite3

import pytest

from kinorrt.bench.campaign import RunRecord, RunSpec, parse_campaign, run_campaign, synthetic_run
from kinorrt.bench.ompl_db import (EXPERIMENT_COLUMNS, STATUS_NAMES, BenchmarkDB, column_name,
                             export_csv)

CAMPAIGN = {
    "name": "schema",
    "planners": ["kino", "kinodynamic-delayed"],
    "seeds": [3, 4, 5],
    "problems": [{"problem": "di2d", "label": "di-a"}, {"problem": "di2d", "label": "di-b"}],
    "budgets": [{"nodes": 300}, {"time": 0.01}],
    "options": {"executor": "inline", "progress_interval": 0.002,
                "planner_prefix": "control_"},
}


@pytest.fixture()
def db(tmp_path):
    c = parse_campaign(CAMPAIGN, text="# campaign text")
    path = tmp_path / "out" / "schema.db"
    s = run_campaign(c, run_fn=synthetic_run, db_path=str(path), progress=False)
    assert (s.total, s.done, s.skipped, s.crashed) == (24, 24, 0, 0)
    conn = sqlite3.connect(path)
    yield conn, path
    conn.close()


def cols(conn, table):
    return [(r[1], r[2]) for r in conn.execute(f"PRAGMA table_info({table})")]


def test_tables_and_standard_columns(db):
    conn, _ = db
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"experiments", "plannerConfigs", "runs", "progress", "enums"} <= tables
    exp = cols(conn, "experiments")
    assert [n for n, _ in exp] == [n for n, _ in EXPERIMENT_COLUMNS]   # no parameter varies
    ours = dict(cols(conn, "kinorrt_experiments"))
    assert ours["problem"] == "TEXT" and ours["node_limit"] == "INTEGER"
    assert cols(conn, "plannerConfigs") == [("id", "INTEGER"), ("name", "VARCHAR(512)"),
                                            ("settings", "TEXT")]
    runs = cols(conn, "runs")
    assert [n for n, _ in runs[:3]] == ["id", "experimentid", "plannerid"]
    types = dict(runs)
    for name, kind in (("time", "REAL"), ("memory", "REAL"), ("status", "ENUM"),
                       ("solved", "BOOLEAN"), ("best_cost", "REAL"), ("cost", "REAL"),
                       ("graph_states", "INTEGER"), ("iterations", "INTEGER"),
                       ("seed", "INTEGER"), ("steer_calls", "INTEGER"), ("rewires", "INTEGER")):
        assert types[name] == kind, name
    prog = dict(cols(conn, "progress"))
    assert prog == {"runid": "INTEGER", "time": "REAL", "best_cost": "REAL",
                    "iterations": "INTEGER", "nodes": "INTEGER"}
    pk = [r[1] for r in conn.execute("PRAGMA table_info(progress)") if r[5] > 0]
    assert pk == ["runid", "time"]


def test_enums_and_rows(db):
    conn, _ = db
    rows = conn.execute("SELECT value, description FROM enums WHERE name='status' "
                        "ORDER BY value").fetchall()
    assert rows == list(enumerate(STATUS_NAMES))
    assert rows[6] == (6, "Exact solution") and rows[4] == (4, "Timeout")
    # 2 problems x 2 budgets = 4 experiments; 3 seeds each
    exps = conn.execute("SELECT name, timelimit, runcount, version, seed, setup, node_limit, "
                        "memorylimit FROM experiments e JOIN kinorrt_experiments k ON "
                        "k.experimentid = e.id ORDER BY id").fetchall()
    assert len(exps) == 4
    assert {e[2] for e in exps} == {3} and all(e[3].startswith("kinorrt ") for e in exps)
    assert {e[4] for e in exps} == {"3..5"} and {e[5] for e in exps} == {"# campaign text"}
    assert sorted((e[1], e[6]) for e in exps if e[1] == 0) == [(0.0, 300)] * 2  # 0: no limit
    assert sorted((e[1], e[6]) for e in exps if e[1] != 0) == [(0.01, None)] * 2
    assert {e[7] for e in exps} == {0.0}                       # memorylimit: 0 = unlimited
    names = [r[0] for r in conn.execute("SELECT name FROM plannerConfigs ORDER BY name")]
    assert names == ["control_kino", "control_kinodynamic-delayed"]   # budget is not a setting
    n, solved, statuses = conn.execute("SELECT COUNT(*), SUM(solved), "
                                       "GROUP_CONCAT(DISTINCT status) FROM runs").fetchone()
    assert (n, solved, statuses) == (24, 24, "6")
    keys = {r[0] for r in conn.execute("SELECT run_key FROM runs")}
    assert "di-a/kino/3/nodes=300" in keys and "di-b/kinodynamic-delayed/5/time=0.01" in keys
    # a node budget gives exactly that many tree states in the synthetic run
    g = conn.execute("SELECT DISTINCT r.graph_states FROM runs r JOIN kinorrt_experiments k ON "
                     "r.experimentid = k.experimentid WHERE k.node_limit = 300").fetchall()
    assert g == [(300,)]


def test_progress_ordered_and_consistent(db):
    conn, _ = db
    for (rid, final_cost, nodes, t) in conn.execute("SELECT id, best_cost, graph_states, time "
                                                    "FROM runs").fetchall():
        prog = conn.execute("SELECT time, best_cost, nodes, iterations FROM progress WHERE "
                            "runid=? ORDER BY time", (rid,)).fetchall()
        times = [p[0] for p in prog]
        assert times == sorted(set(times)) and times[0] == 0.0
        grid = [round(k * 0.002, 9) for k in range(len(times))]
        assert times == grid or (len(times) == 2 and times[1] == pytest.approx(t))
        assert times[-1] <= t + 1e-9
        costs = [p[1] for p in prog if p[1] is not None]
        assert all(a >= b for a, b in zip(costs, costs[1:]))   # never increases
        assert not costs or costs[-1] >= final_cost - 1e-12
        assert prog[0][1] is None                # no solution at t = 0: NULL, not inf
        ns = [p[2] for p in prog]
        assert ns == sorted(ns) and ns[-1] <= nodes


def test_primary_key_and_duplicate_samples(tmp_path):
    spec = RunSpec("c", "p", "di2d", None, (), "kino", 0, (("nodes", 10),), 0.0)
    rec = RunRecord(status=6, solved=True, time=1.0, best_cost=2.0, cost=2.0,
                    progress=((0.0, math.inf, 1, None), (0.5, 3.0, 5, None),
                              (0.5, 2.5, 6, None), (1.0, 2.0, 10, 12)),
                    counters={"steer calls": 7, "clip fraction": 0.25})
    with BenchmarkDB(tmp_path / "pk.db") as db:
        rid = db.write_run(spec, rec)
        rows = db.conn.execute("SELECT time, best_cost FROM progress WHERE runid=? ORDER BY "
                               "time", (rid,)).fetchall()
        assert rows == [(0.0, None), (0.5, 3.0), (1.0, 2.0)]   # duplicate time ignored
        with pytest.raises(sqlite3.IntegrityError):
            db.conn.execute("INSERT INTO progress (runid, time) VALUES (?, 0.5)", (rid,))
        with pytest.raises(sqlite3.IntegrityError):   # a run key is written once
            db.write_run(spec, rec)
        row = db.conn.execute("SELECT steer_calls, clip_fraction, typeof(clip_fraction) "
                              "FROM runs").fetchone()
        assert row == (7, 0.25, "real")
        assert db.conn.execute("PRAGMA journal_mode").fetchone() == ("wal",)   # while it runs
    with sqlite3.connect(tmp_path / "pk.db") as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone() == ("delete",)  # once closed
    assert not (tmp_path / "pk.db-wal").exists()
    assert column_name("solution length") == "solution_length"
    assert column_name("3d") == "p_3d"


def test_csv_is_tidy(db, tmp_path):
    conn, path = db
    out = tmp_path / "runs.csv"
    assert export_csv(path, out) == 24
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 24
    assert {"problem", "planner", "seed", "budget", "cost", "time", "steer_calls"} <= set(rows[0])
    assert {r["status_name"] for r in rows} == {"Exact solution"}
    assert len({(r["problem"], r["planner"], r["seed"], r["budget"]) for r in rows}) == 24
    assert path.with_suffix(".csv").is_file()        # run_campaign wrote one beside the DB


def test_stopped_by_column_and_csv(tmp_path):
    """Real runs record the limit that ended them (Result.stopped_by) in runs.stopped_by and
    the CSV; a database from before the column gets it when opened again."""
    c = parse_campaign({"name": "stop", "planners": ["kino"], "seeds": [0],
                        "problems": [{"problem": "di2d"}],
                        "budgets": [{"nodes": 40}, {"iterations": 30}],
                        "options": {"executor": "inline"}}, text="")
    path = tmp_path / "stop.db"
    s = run_campaign(c, db_path=str(path), progress=False)
    assert (s.total, s.done, s.crashed) == (2, 2, 0)
    conn = sqlite3.connect(path)
    got = dict(conn.execute("SELECT k.budget, r.stopped_by FROM runs r JOIN "
                            "kinorrt_experiments k ON r.experimentid = k.experimentid"))
    assert got == {"nodes=40": "nodes", "iterations=30": "iterations"}
    assert ("stopped_by", "TEXT") in cols(conn, "runs")
    out = tmp_path / "stop.csv"
    assert export_csv(path, out) == 2
    with open(out, newline="") as f:
        assert sorted(r["stopped_by"] for r in csv.DictReader(f)) == ["iterations", "nodes"]
    with conn:
        conn.execute("ALTER TABLE runs DROP COLUMN stopped_by")   # an older database
    assert export_csv(path, out) == 2                               # exports it, empty
    with open(out, newline="") as f:
        assert [r["stopped_by"] for r in csv.DictReader(f)] == ["", ""]
    BenchmarkDB(str(path)).close()
    assert "stopped_by" in dict(cols(conn, "runs"))
    conn.close()
