"""Benchmark campaigns: problems x planners x seeds x budgets, run in parallel, resumable.

Campaign file (TOML)::

    name = "paper"                    # optional, default: the file's stem
    planners = ["kino", "kinodynamic", "kino-delayed", "kinodynamic-delayed"]
    seeds = {start = 0, count = 10}   # or an explicit list: seeds = [0, 1, 2]

    [[problems]]
    problem = "di2d"                  # bundled name ("dynobench/<stem>" too), or a path
                                      # (relative to this file)
    label = "di2d"                    # optional, default: the problem's stem; must be unique
    model = "quadrotor_10d_code"      # optional: plan with another model of the same shape
    planner = {goal_bias = 0.05}      # optional PlannerSettings overrides
    budgets = [{nodes = 2000}]        # optional: replaces the campaign's budgets here

    [[budgets]]                       # each a kinorrt.settings.Budget; needed unless every
                                      # problem has its own
    nodes = 4000                      # iterations / nodes / time (s) / target_cost
    time = 60

    [options]
    workers = 2                       # default: os.cpu_count()
    executor = "local"                # "local" (processes), "inline" (this process), "dask"
    address = ""                      # dask scheduler; empty: a LocalCluster
    db = "bench-results/paper.db"     # relative to the current directory
    csv = "bench-results/paper.csv"   # default: the db path with .csv
    progress_interval = 0.5           # s between progress samples (0: improvements only)
    planner_prefix = "control_"       # prefix of plannerConfigs names (Planner Arena style)
    order = "seed"                    # run order: "seed" (seed-major: an early stop leaves
                                      # whole seeds done) or "problem" (problem-major: whole
                                      # problems done, every seed)

A run = load problem + model, make_planner(name, model, problem, rng(seed)),
solve(budget), record. Runs are keyed by problem/planner/seed/budget in the database, so
``--resume`` skips finished ones. The run function is pluggable (``run_fn``): it takes a
`RunSpec` and returns a `RunRecord`, and must be a picklable top-level function; the run
functions themselves live in kinorrt.bench.run (re-exported here).
"""
from __future__ import annotations

import os
import time
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable

from tqdm import tqdm

from kinorrt.bench.executors import make_executor
from kinorrt.bench.ompl_db import BenchmarkDB, export_csv
from kinorrt.bench.run import (  # noqa: F401 - re-exported: the old import paths
    PEER_PLANNERS, ProgressSampler, RunRecord, RunSpec, budget_label, crash_record,
    load_run_problem, peak_memory_mb, progress_rows, record_from_result, run_planner,
    synthetic_run)
from kinorrt.errors import CampaignError, KinorrtError, checked_table  # noqa: F401
from kinorrt.io.paths import check_output_file
from kinorrt.result import Status
from kinorrt.settings import PLANNERS, Budget, PlannerSettings
from kinorrt.problem.load import bundled_path

EXECUTORS = ("local", "inline", "dask")
ORDERS = ("seed", "problem")


def _table(raw, where: str, known: set[str], required: tuple[str, ...] = ()) -> dict:
    """`kinorrt.errors.checked_table` raising CampaignError."""
    return checked_table(raw, where, known, required, CampaignError)


@dataclass(frozen=True)
class ProblemEntry:
    """label: name in the DB; ref: bundled name or absolute path; model: override or None;
    settings: PlannerSettings overrides as sorted (key, value) pairs; budgets: replaces the
    campaign's budgets for this problem when not empty."""
    label: str
    ref: str
    model: str | None = None
    settings: tuple[tuple[str, Any], ...] = ()
    budgets: tuple[tuple[tuple[str, Any], ...], ...] = ()


@dataclass(frozen=True)
class Options:
    workers: int | None = None
    executor: str = "local"
    address: str = ""
    db: str = ""
    csv: str = ""
    progress_interval: float = 0.5
    planner_prefix: str = ""
    order: str = "seed"

    def __post_init__(self):
        if self.order not in ORDERS:
            raise CampaignError("options.order", f"expected one of {ORDERS}, got "
                                                 f"{self.order!r}")
        if self.workers is not None and (not isinstance(self.workers, int) or self.workers < 1):
            raise CampaignError("options.workers", f"expected a positive integer, got "
                                                   f"{self.workers!r}")
        if self.executor not in EXECUTORS:
            raise CampaignError("options.executor", f"expected one of {EXECUTORS}, got "
                                                    f"{self.executor!r}")
        if not (isinstance(self.progress_interval, (int, float)) and self.progress_interval >= 0):
            raise CampaignError("options.progress_interval", f"expected seconds >= 0, got "
                                                             f"{self.progress_interval!r}")


@dataclass(frozen=True)
class Campaign:
    name: str
    problems: tuple[ProblemEntry, ...]
    planners: tuple[str, ...]
    seeds: tuple[int, ...]
    budgets: tuple[tuple[tuple[str, Any], ...], ...]   # each: sorted Budget (key, value) pairs
    options: Options = field(default_factory=Options)
    source: str = ""
    text: str = ""

    @property
    def db_path(self) -> str:
        return self.options.db or os.path.join("bench-results", f"{self.name}.db")

    @property
    def csv_path(self) -> str:
        return self.options.csv or str(Path(self.db_path).with_suffix(".csv"))

    @property
    def seeds_label(self) -> str:
        s = self.seeds
        if s == tuple(range(s[0], s[0] + len(s))):
            return f"{s[0]}..{s[-1]}" if len(s) > 1 else str(s[0])
        return ",".join(map(str, s))


def _budget(raw, where: str) -> tuple[tuple[str, Any], ...]:
    raw = _table(raw, where, {f.name for f in fields(Budget)})
    try:
        Budget(**raw)
    except (TypeError, ValueError) as exc:
        raise CampaignError(where, str(exc)) from None
    return tuple(sorted((k, float(v) if k in ("time", "target_cost") else v)
                        for k, v in raw.items()))


def _seeds(raw) -> tuple[int, ...]:
    if isinstance(raw, dict):
        raw = _table(raw, "seeds", {"start", "count"}, ("count",))
        start, count = raw.get("start", 0), raw["count"]
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (start, count)) \
                or count < 1:
            raise CampaignError("seeds", f"expected integers start and count >= 1, got {raw}")
        return tuple(range(start, start + count))
    if not isinstance(raw, list) or not raw or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
        raise CampaignError("seeds", f"expected a non-empty list of integers >= 0 or "
                                     f"{{start, count}}, got {raw!r}")
    if len(set(raw)) != len(raw):
        raise CampaignError("seeds", f"duplicate seeds in {raw}")
    return tuple(raw)


def _problem(raw, i: int, base: Path) -> ProblemEntry:
    where = f"problems[{i}]"
    if isinstance(raw, str):
        raw = {"problem": raw}
    raw = _table(raw, where, {"problem", "label", "model", "planner", "budgets"},
                 ("problem",))
    ref = raw["problem"]
    if not isinstance(ref, str) or not ref:
        raise CampaignError(f"{where}.problem", f"expected a name or path, got {ref!r}")
    if (base / ref).is_file():
        ref = str((base / ref).resolve())
    elif Path(ref).is_file():
        ref = str(Path(ref).resolve())
    elif bundled_path(ref) is None and ("/" in ref or "." in Path(ref).name):
        raise CampaignError(f"{where}.problem", f"no file {ref!r} (relative to {base} or the "
                                                f"current directory)")
    label = raw.get("label", Path(ref).stem)
    model = raw.get("model")
    if model is not None and (not isinstance(model, str) or not model):
        raise CampaignError(f"{where}.model", f"expected a model name, got {model!r}")
    settings = raw.get("planner", {})
    _table(settings, f"{where}.planner", {f.name for f in fields(PlannerSettings)})
    budgets = raw.get("budgets", [])
    if not isinstance(budgets, list):
        raise CampaignError(f"{where}.budgets", "expected an array of budget tables")
    return ProblemEntry(label=label, ref=ref, model=model,
                        settings=tuple(sorted(settings.items())),
                        budgets=tuple(_budget(b, f"{where}.budgets[{j}]")
                                      for j, b in enumerate(budgets)))


def parse_campaign(raw: dict, source: str = "", text: str = "", base: Path | None = None,
                   ) -> Campaign:
    base = base or Path.cwd()
    raw = _table(raw, "campaign", {"name", "planners", "seeds", "problems", "budgets",
                                   "options"}, ("planners", "seeds", "problems"))
    planners = raw["planners"]
    known = PLANNERS + PEER_PLANNERS
    if not isinstance(planners, list) or not planners or any(p not in known for p in planners):
        raise CampaignError("planners", f"expected a non-empty list from {list(known)}, got "
                                        f"{planners!r}")
    if not isinstance(raw["problems"], list) or not raw["problems"]:
        raise CampaignError("problems", "expected a non-empty array of tables [[problems]]")
    problems = tuple(_problem(p, i, base) for i, p in enumerate(raw["problems"]))
    labels = [p.label for p in problems]
    if len(set(labels)) != len(labels):
        raise CampaignError("problems", f"labels must be unique, got {labels}")
    raw_budgets = raw.get("budgets", [])
    if not isinstance(raw_budgets, list) or (not raw_budgets and not all(p.budgets
                                                                        for p in problems)):
        raise CampaignError("budgets", "expected a non-empty array of tables [[budgets]] "
                                       "(or budgets in every [[problems]] entry)")
    budgets = tuple(_budget(b, f"budgets[{i}]") for i, b in enumerate(raw_budgets))
    if any(p in PEER_PLANNERS for p in planners):
        for where, bs in [("budgets", budgets)] + [(f"problems[{i}].budgets", p.budgets)
                                                   for i, p in enumerate(problems)]:
            for i, b in enumerate(bs):
                if "time" not in dict(b):
                    raise CampaignError(f"{where}[{i}]", "OMPL planners (ompl-*) stop on "
                                                         "time only: give every budget a time")
    opts = _table(raw.get("options", {}), "options", {f.name for f in fields(Options)})
    name = raw.get("name", Path(source).stem if source else "campaign")
    return Campaign(name=name, problems=problems, planners=tuple(planners),
                    seeds=_seeds(raw["seeds"]), budgets=budgets, options=Options(**opts),
                    source=source, text=text)


def load_campaign(path: str | os.PathLike) -> Campaign:
    path = Path(path)
    if not path.is_file():
        raise CampaignError("campaign", f"no campaign file {str(path)!r}")
    text = path.read_text()
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError("campaign", f"cannot parse {path}: {exc}") from None
    return parse_campaign(raw, source=str(path), text=text, base=path.parent)


def expand(campaign: Campaign) -> list[RunSpec]:
    """All runs, seed-major (an early stop leaves whole seeds done) or, with options.order =
    "problem", problem-major (an early stop leaves whole problems done)."""
    def spec(p, seed, b, planner):
        return RunSpec(campaign.name, p.label, p.ref, p.model, p.settings, planner, seed, b,
                       float(campaign.options.progress_interval))
    if campaign.options.order == "problem":
        return [spec(p, seed, b, planner) for p in campaign.problems for seed in campaign.seeds
                for b in (p.budgets or campaign.budgets) for planner in campaign.planners]
    return [spec(p, seed, b, planner) for seed in campaign.seeds for p in campaign.problems
            for b in (p.budgets or campaign.budgets) for planner in campaign.planners]

@dataclass
class Summary:
    total: int
    skipped: int
    done: int = 0
    crashed: int = 0
    wall: float = 0.0
    first_error: str | None = None


def run_campaign(campaign: Campaign, *, run_fn: Callable[[RunSpec], RunRecord] = run_planner,
                 executor: str | None = None, workers: int | None = None,
                 address: str | None = None, resume: bool = False, overwrite: bool = False,
                 retry_crashed: bool = False,
                 db_path: str | None = None, csv_path: str | None = None,
                 progress: bool = True) -> Summary:
    """Run every run not yet in the database; the parent process is the only DB writer.
    retry_crashed (with resume): runs recorded as CRASH are deleted and run again. The CSV is
    exported at the end, also after an interruption (Ctrl-C, SIGTERM)."""
    db_path = db_path or campaign.db_path
    csv_path = csv_path or (str(Path(db_path).with_suffix(".csv")) if db_path !=
                            campaign.db_path else campaign.csv_path)
    if os.path.exists(db_path) and not (resume or overwrite):
        raise CampaignError("db", f"{db_path} exists: pass --resume to continue it or "
                                  f"--overwrite to start afresh")
    if overwrite:
        for suffix in ("", "-wal", "-shm"):
            if os.path.exists(db_path + suffix):
                os.remove(db_path + suffix)
    specs = expand(campaign)
    if run_fn is run_planner:
        check_problems(campaign)            # a bad problem is exit 2 now, not N crashed runs
    check_output_file(csv_path, "csv")
    started = time.perf_counter()
    try:
        summary = _run(campaign, specs, run_fn, executor, workers, address, retry_crashed,
                       db_path, progress, started)
    except (KeyboardInterrupt, SystemExit):   # interrupted: the CSV holds the runs so far
        if os.path.exists(db_path):
            export_csv(db_path, csv_path)
        raise
    export_csv(db_path, csv_path)
    return summary


def check_problems(campaign: Campaign) -> None:
    """Load every problem of the campaign once (with its model override), before any run:
    a problem that cannot be planned (a start in collision, a bad file) is a CampaignError
    naming the entry."""
    for i, p in enumerate(campaign.problems):
        spec = RunSpec(campaign.name, p.label, p.ref, p.model, p.settings,
                       campaign.planners[0], 0, (), 0.0)
        try:
            load_run_problem(spec)
        except KinorrtError as exc:
            raise CampaignError(f"problems[{i}]", f"{p.label} ({p.ref}) cannot be planned: "
                                                  f"{exc}") from None


def _run(campaign, specs, run_fn, executor, workers, address, retry_crashed, db_path,
         progress, started) -> Summary:
    with BenchmarkDB(db_path, planner_prefix=campaign.options.planner_prefix) as db:
        if retry_crashed:
            db.delete_crashed()
        done = db.finished_keys()
        todo = [s for s in specs if s.key not in done]
        summary = Summary(total=len(specs), skipped=len(specs) - len(todo))
        kind = executor or campaign.options.executor
        n = workers or campaign.options.workers or os.cpu_count() or 1
        bar = tqdm(total=len(specs), initial=summary.skipped, desc=campaign.name, unit="run",
                   disable=not progress, dynamic_ncols=True)
        try:
            if todo:
                with make_executor(kind, min(n, len(todo)),
                                   address or campaign.options.address) as ex:
                    for spec, record in ex.imap_unordered(run_fn, todo):
                        db.write_run(spec, record, runcount=len(campaign.seeds),
                                     setup=campaign.text, seeds=campaign.seeds_label)
                        summary.done += 1
                        if record.status == Status.CRASH.value:
                            summary.crashed += 1
                            summary.first_error = summary.first_error or \
                                f"{spec.key}: {record.error}"
                            bar.set_postfix(crashed=summary.crashed)
                        bar.update(1)
        finally:
            bar.close()
            summary.wall = time.perf_counter() - started
    return summary
