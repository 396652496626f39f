"""Benchmark results in OMPL's SQLite schema (what Planner Arena and
``ompl_benchmark_statistics.py`` read), plus a tidy CSV.

Tables (see ``shared/ompl_benchmark_db.md``):

- ``experiments``: OMPL's 12 standard columns (``timelimit`` and ``memorylimit`` numeric, 0
  meaning none: a node or iteration budget has no time limit), then, as Planner Arena reads
  columns 13.. as parameters to filter the experiments of one name by, only the parameters
  that vary between experiments of the same name (added when the campaign closes; none in
  a campaign, whose experiment names are unique). One experiment = one problem under one
  budget, as in OMPL (one time limit per experiment).
- ``kinorrt_experiments``: our description of each experiment (campaign, problem, model,
  budget, node/iteration limits, dimensions, obstacle count), keyed by experiment id.
- ``plannerConfigs``: planner name (optionally prefixed, e.g. ``control_kino``), settings as
  JSON text.
- ``runs``: id, experimentid, plannerid, then OMPL's run properties (time, memory, status,
  solved, ...), our own (cost, time_cost, seed, stopped_by: the limit that ended the run,
  ...) and one column per planner counter,
  added on first sight (``ALTER TABLE``), like OMPL's per-planner properties.
- ``progress``: (runid, time) primary key, best_cost, iterations, nodes: one row every
  ``progress_interval`` seconds, like OMPL's ``timeBetweenUpdates`` (see
  `kinorrt.bench.run.progress_rows`).
- ``enums``: the status enum, values 0..9 in ``ompl::base::PlannerStatus`` order.

``runs.status`` is declared ``ENUM`` as OMPL's parser declares it (its values index the
``enums`` rows); ``runs.memory`` is the run's own peak resident memory (MB).

One writer: only the parent process of a campaign opens the database for writing (WAL mode
while it runs, one transaction per run, so an interrupted campaign keeps every finished run);
`close` returns it to DELETE journal mode, so a read-only copy opens without its -wal file.
"""
from __future__ import annotations

import csv
import json
import math
import os
import platform
import re
import socket
import sqlite3
import time
from typing import TYPE_CHECKING, Any, Iterable

from kinorrt import __version__
from kinorrt.errors import OutputError
from kinorrt.io.paths import check_output_file

if TYPE_CHECKING:  # pragma: no cover
    from kinorrt.bench.campaign import RunRecord, RunSpec

STATUS_NAMES = ("Unknown status", "Invalid start", "Invalid goal", "Unrecognized goal type",
                "Timeout", "Approximate solution", "Exact solution", "Crash", "Abort",
                "Infeasible")

EXPERIMENT_COLUMNS = (  # the 12 standard columns, in OMPL's order
    ("id", "INTEGER PRIMARY KEY AUTOINCREMENT"), ("name", "VARCHAR(512)"),
    ("totaltime", "REAL"), ("timelimit", "REAL"), ("memorylimit", "REAL"),
    ("runcount", "INTEGER"), ("version", "VARCHAR(128)"), ("hostname", "VARCHAR(1024)"),
    ("cpuinfo", "TEXT"), ("date", "DATETIME"), ("seed", "VARCHAR(24)"), ("setup", "TEXT"))
EXPERIMENT_PARAMETERS = (  # kinorrt_experiments; promoted to experiments columns when varying
    ("campaign", "TEXT"), ("problem", "TEXT"), ("model", "TEXT"), ("budget", "TEXT"),
    ("node_limit", "INTEGER"), ("iteration_limit", "INTEGER"), ("state_dim", "INTEGER"),
    ("control_dim", "INTEGER"), ("num_obstacles", "INTEGER"))
RUN_COLUMNS = (  # after id, experimentid, plannerid
    ("time", "REAL"), ("memory", "REAL"), ("status", "ENUM"), ("solved", "BOOLEAN"),
    ("approximate_solution", "BOOLEAN"), ("best_cost", "REAL"), ("cost", "REAL"),
    ("time_cost", "REAL"), ("solution_duration", "REAL"), ("solution_segments", "INTEGER"),
    ("graph_states", "INTEGER"), ("iterations", "INTEGER"), ("seed", "INTEGER"),
    ("run_key", "TEXT UNIQUE"), ("error", "TEXT"), ("stopped_by", "TEXT"))
PROGRESS_COLUMNS = (("best_cost", "REAL"), ("iterations", "INTEGER"), ("nodes", "INTEGER"))

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS experiments ({', '.join(f'{n} {t}' for n, t in EXPERIMENT_COLUMNS)});
CREATE TABLE IF NOT EXISTS kinorrt_experiments (experimentid INTEGER PRIMARY KEY,
  {', '.join(f'{n} {t}' for n, t in EXPERIMENT_PARAMETERS)},
  FOREIGN KEY (experimentid) REFERENCES experiments(id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS plannerConfigs (id INTEGER PRIMARY KEY AUTOINCREMENT,
  name VARCHAR(512) NOT NULL, settings TEXT);
CREATE TABLE IF NOT EXISTS enums (name VARCHAR(512), value INTEGER, description TEXT,
  PRIMARY KEY (name, value));
CREATE TABLE IF NOT EXISTS runs (id INTEGER PRIMARY KEY AUTOINCREMENT, experimentid INTEGER,
  plannerid INTEGER, {', '.join(f'{n} {t}' for n, t in RUN_COLUMNS)},
  FOREIGN KEY (experimentid) REFERENCES experiments(id) ON DELETE CASCADE,
  FOREIGN KEY (plannerid) REFERENCES plannerConfigs(id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS progress (runid INTEGER, time REAL,
  {', '.join(f'{n} {t}' for n, t in PROGRESS_COLUMNS)}, PRIMARY KEY (runid, time),
  FOREIGN KEY (runid) REFERENCES runs(id) ON DELETE CASCADE);
"""

_IDENT = re.compile(r"[^0-9a-zA-Z_]+")


def column_name(prop: str) -> str:
    """OMPL's rule: spaces (and other non-identifier characters) -> '_'."""
    name = _IDENT.sub("_", prop.strip()).strip("_").lower()
    return name if name and not name[0].isdigit() else f"p_{name}"


def _num(v) -> float | None:
    """NULL for missing, nan or inf values, as OMPL's parser does."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _cpuinfo() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            models = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        if models:
            return f"{models[0]} x {len(models)}"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} x {os.cpu_count()}"


class BenchmarkDB:
    """Writer of one campaign database. Use as a context manager; one instance per process."""

    def __init__(self, path: str | os.PathLike, planner_prefix: str = ""):
        self.path = os.fspath(path)
        self.planner_prefix = planner_prefix
        parent = os.path.dirname(os.path.abspath(self.path))
        self.conn = None
        try:
            os.makedirs(parent, exist_ok=True)
            self.conn = sqlite3.connect(self.path, timeout=30.0)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA foreign_keys=ON")
            with self.conn:
                self.conn.executescript(_SCHEMA)
                self.conn.executemany(
                    "INSERT OR IGNORE INTO enums (name, value, description) "
                    "VALUES ('status', ?, ?)", list(enumerate(STATUS_NAMES)))
            self._run_cols = {r[1] for r in self.conn.execute("PRAGMA table_info(runs)")}
            if "stopped_by" not in self._run_cols:     # a database from before the column
                with self.conn:
                    self.conn.execute("ALTER TABLE runs ADD COLUMN stopped_by TEXT")
                self._run_cols.add("stopped_by")
        except (OSError, sqlite3.Error) as exc:
            if self.conn is not None:
                self.conn.close()
            raise OutputError("db", f"cannot use {self.path} as the campaign database: "
                                    f"{getattr(exc, 'strerror', None) or exc} (expected a "
                                    "writable SQLite file, or a new path)") from None
        self._experiments: dict[tuple, int] = {}
        self._planners: dict[tuple, int] = {}

    def close(self):
        """Promote varying parameters, leave WAL for DELETE journal mode, close."""
        try:
            with self.conn:
                self.promote_varying_parameters()
            self.conn.execute("PRAGMA journal_mode=DELETE")
        finally:
            self.conn.close()

    def promote_varying_parameters(self) -> list[str]:
        """Copy into ``experiments`` (columns 13..) the parameters whose value differs
        between experiments of the same name: Planner Arena offers them as filters of that
        problem. Returns the promoted column names."""
        have = {r[1] for r in self.conn.execute("PRAGMA table_info(experiments)")}
        promoted = []
        for col, kind in EXPERIMENT_PARAMETERS:
            varies = self.conn.execute(
                f"SELECT 1 FROM experiments e JOIN kinorrt_experiments k ON k.experimentid = e.id "
                f"GROUP BY e.name HAVING COUNT(DISTINCT k.{col}) > 1 OR "
                f"(COUNT(DISTINCT k.{col}) = 1 AND SUM(k.{col} IS NULL) > 0) LIMIT 1").fetchone()
            if varies is None:
                continue
            if col not in have:
                self.conn.execute(f"ALTER TABLE experiments ADD COLUMN {col} {kind}")
            self.conn.execute(f"UPDATE experiments SET {col} = (SELECT k.{col} FROM "
                              f"kinorrt_experiments k WHERE k.experimentid = experiments.id)")
            promoted.append(col)
        return promoted

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def finished_keys(self) -> set[str]:
        """Run keys already in the database: a resumed campaign skips these."""
        return {k for (k,) in self.conn.execute("SELECT run_key FROM runs")}

    def delete_crashed(self) -> int:
        """Remove CRASH runs (and their progress) so a resumed campaign runs them again."""
        with self.conn:
            return self.conn.execute("DELETE FROM runs WHERE status = 7").rowcount

    def _experiment_id(self, spec: "RunSpec", record: "RunRecord", runcount: int,
                       setup: str, seeds: str) -> int:
        key = (spec.campaign, spec.problem, spec.budget_label)
        if key in self._experiments:
            return self._experiments[key]
        row = self.conn.execute("SELECT experimentid FROM kinorrt_experiments WHERE campaign=? "
                                "AND problem=? AND budget=?", key).fetchone()
        if row is None:
            budget = dict(spec.budget)
            info = record.problem_info
            cur = self.conn.execute(
                "INSERT INTO experiments (name, totaltime, timelimit, memorylimit, runcount, "
                "version, hostname, cpuinfo, date, seed, setup) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (f"{spec.problem} {spec.budget_label}", 0.0, float(budget.get("time") or 0.0),
                 0.0, runcount, f"kinorrt {__version__}", socket.gethostname(), _cpuinfo(),
                 time.strftime("%Y-%m-%d %H:%M:%S"), seeds[:24], setup))
            eid = cur.lastrowid
            self.conn.execute(
                "INSERT INTO kinorrt_experiments (experimentid, campaign, problem, model, budget,"
                " node_limit, iteration_limit, state_dim, control_dim, num_obstacles) "
                "VALUES (?,?,?,?,?,?,?,?,?,?)",
                (eid, spec.campaign, spec.problem, info.get("model"), spec.budget_label,
                 budget.get("nodes"), budget.get("iterations"), info.get("state_dim"),
                 info.get("control_dim"), info.get("num_obstacles")))
        else:
            eid = row[0]
        self._experiments[key] = eid
        return eid

    def _planner_id(self, name: str, settings: dict) -> int:
        text = json.dumps(settings, sort_keys=True)
        key = (self.planner_prefix + name, text)
        if key not in self._planners:
            row = self.conn.execute("SELECT id FROM plannerConfigs WHERE name=? AND settings=?",
                                    key).fetchone()
            self._planners[key] = row[0] if row else self.conn.execute(
                "INSERT INTO plannerConfigs (name, settings) VALUES (?, ?)", key).lastrowid
        return self._planners[key]

    def _ensure_counter_columns(self, counters: dict[str, Any]) -> dict[str, Any]:
        out = {}
        for k, v in counters.items():
            col = column_name(k)
            if col not in self._run_cols:
                kind = "INTEGER" if isinstance(v, (bool, int)) else "REAL"
                self.conn.execute(f"ALTER TABLE runs ADD COLUMN {col} {kind}")
                self._run_cols.add(col)
            out[col] = v
        return out

    def write_run(self, spec: "RunSpec", record: "RunRecord", runcount: int = 1,
                  setup: str = "", seeds: str = "") -> int:
        """Insert one run and its progress in one transaction; returns the run id.

        runcount, setup and seeds describe the experiment (seeds per planner, the campaign
        text, the seed list) and are used when its row is first created."""
        with self.conn:
            eid = self._experiment_id(spec, record, runcount, setup, seeds)
            pid = self._planner_id(spec.planner, record.settings)
            extra = self._ensure_counter_columns(record.counters)
            cols = ["experimentid", "plannerid"] + [n for n, _ in RUN_COLUMNS] + list(extra)
            vals = [eid, pid, record.time, record.memory, record.status, int(record.solved),
                    int(record.approximate), _num(record.best_cost), _num(record.cost),
                    _num(record.time_cost), _num(record.solution_duration),
                    record.solution_segments, record.graph_states, record.iterations,
                    spec.seed, spec.key, record.error, record.stopped_by]
            vals += [v if isinstance(v, (bool, int)) else _num(v) for v in extra.values()]
            rid = self.conn.execute(
                f"INSERT INTO runs ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                vals).lastrowid
            # duplicate (runid, time) samples are dropped, as OMPL's parser does
            self.conn.executemany(
                "INSERT OR IGNORE INTO progress (runid, time, best_cost, iterations, nodes) "
                "VALUES (?, ?, ?, ?, ?)",
                [(rid, float(t), _num(c), it, n) for t, c, n, it in record.progress])
            self.conn.execute("UPDATE experiments SET totaltime = totaltime + ? WHERE id = ?",
                              (record.time, eid))
        return rid


CSV_FIXED = ("campaign", "problem", "model", "budget", "planner", "seed", "status",
             "status_name", "solved", "cost", "best_cost", "time_cost", "time", "memory",
             "graph_states", "iterations", "solution_duration", "solution_segments", "error",
             "stopped_by")


def export_csv(db_path: str | os.PathLike, csv_path: str | os.PathLike) -> int:
    """One row per run (tidy: one observation per row, one variable per column), counters
    after the fixed columns. Returns the number of rows written."""
    check_output_file(csv_path, "csv")
    conn = sqlite3.connect(os.fspath(db_path))
    try:
        known = {n for n, _ in RUN_COLUMNS} | {"id", "experimentid", "plannerid"}
        cols = [r[1] for r in conn.execute("PRAGMA table_info(runs)")]
        counters = [c for c in cols if c not in known]
        stopped = "r.stopped_by" if "stopped_by" in cols else "NULL"   # older databases
        rows = conn.execute(
            "SELECT k.campaign, k.problem, k.model, k.budget, p.name, r.seed, r.status, "
            "en.description, r.solved, r.cost, r.best_cost, r.time_cost, r.time, r.memory, "
            "r.graph_states, r.iterations, r.solution_duration, r.solution_segments, r.error, "
            + stopped
            + "".join(f", r.{c}" for c in counters) +
            " FROM runs r JOIN kinorrt_experiments k ON r.experimentid = k.experimentid "
            "JOIN plannerConfigs p ON r.plannerid = p.id "
            "LEFT JOIN enums en ON en.name = 'status' AND en.value = r.status "
            "ORDER BY k.problem, k.budget, p.name, r.seed").fetchall()
    finally:
        conn.close()
    parent = os.path.dirname(os.path.abspath(os.fspath(csv_path)))
    os.makedirs(parent, exist_ok=True)
    tmp = f"{os.fspath(csv_path)}.tmp"
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_FIXED + tuple(counters))
        w.writerows(rows)
    os.replace(tmp, csv_path)
    return len(rows)


def read_progress(conn: sqlite3.Connection, runid: int) -> list[tuple]:
    """(time, best_cost, nodes, iterations) of one run, in time order; best_cost None = no
    solution yet."""
    return conn.execute("SELECT time, best_cost, nodes, iterations FROM progress WHERE runid=? "
                        "ORDER BY time", (runid,)).fetchall()


def iter_runs(conn: sqlite3.Connection) -> Iterable[sqlite3.Row]:
    """Every run joined with its experiment and planner (sqlite3.Row objects)."""
    conn.row_factory = sqlite3.Row
    return conn.execute(
        "SELECT r.*, k.problem AS problem, k.budget AS budget, k.model AS model, "
        "k.node_limit AS node_limit, NULLIF(e.timelimit, 0) AS timelimit, p.name AS planner "
        "FROM runs r JOIN experiments e ON r.experimentid = e.id "
        "JOIN kinorrt_experiments k ON k.experimentid = e.id "
        "JOIN plannerConfigs p ON r.plannerid = p.id ORDER BY r.id")
