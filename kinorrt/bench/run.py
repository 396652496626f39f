"""Campaign runs: one RunSpec in, one RunRecord out.

The run functions a campaign dispatches to (see kinorrt.bench.campaign): `run_planner` (a kinorrt
planner, or an OMPL peer for ``ompl-*``: ``ompl-cpp-*`` in C++, ``ompl-sst`` / ``ompl-rrt``
through the Python bindings) and `synthetic_run` (a deterministic stand-in for
tests and ``kinorrt bench --dry-run``), plus what they share: loading a run's problem,
progress sampling and rows, and turning a Result into a RunRecord. A run function must be a
picklable top-level function.
"""
from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache
from typing import Any

import numpy as np

from kinorrt.bench import ompl_cpp, ompl_peer
from kinorrt.bench.memory import peak_memory_mb, reset_peak_memory  # noqa: F401 - re-exported
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.result import Result, Status
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model

PYTHON_PEERS = ("ompl-sst", "ompl-rrt")            # OMPL through its Python bindings
CPP_PEERS = ("ompl-cpp-sst", "ompl-cpp-rrt")       # OMPL 1.5 in C++ (kinorrt.bench.ompl_cpp)
PEER_PLANNERS = PYTHON_PEERS + CPP_PEERS


def budget_label(budget: tuple[tuple[str, Any], ...]) -> str:
    return ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in budget)



@dataclass(frozen=True)
class RunSpec:
    """One run: everything a worker needs (picklable, plain values)."""
    campaign: str
    problem: str                      # label
    ref: str                          # bundled name or absolute path
    model: str | None
    settings: tuple[tuple[str, Any], ...]
    planner: str
    seed: int
    budget: tuple[tuple[str, Any], ...]
    progress_interval: float = 0.5

    @property
    def budget_label(self) -> str:
        return budget_label(self.budget)

    @property
    def key(self) -> str:
        return f"{self.problem}/{self.planner}/{self.seed}/{self.budget_label}"


@dataclass(frozen=True)
class RunRecord:
    """What a run reports (plain values). progress: (time, best_cost, nodes, iterations)
    rows, best_cost inf before the first solution, None where unknown."""
    status: int
    solved: bool
    time: float
    best_cost: float = math.inf
    cost: float = math.inf
    time_cost: float = math.inf
    approximate: bool = False
    memory: float | None = None
    graph_states: int | None = None
    iterations: int | None = None
    solution_duration: float | None = None
    solution_segments: int | None = None
    counters: dict[str, int | float] = field(default_factory=dict)
    progress: tuple[tuple, ...] = ()
    error: str | None = None
    stopped_by: str | None = None       # Result.stopped_by: the limit that ended the run
    settings: dict[str, Any] = field(default_factory=dict)
    problem_info: dict[str, Any] = field(default_factory=dict)


def progress_rows(history, elapsed: float, nodes: int, iterations: int | None,
                  interval: float, samples=()) -> tuple[tuple, ...]:
    """Progress rows (time, best cost, nodes, iterations) of one run.

    interval > 0: one row per run in every time bin [k interval, (k + 1) interval), like
    OMPL's progress thread with ``timeBetweenUpdates``, so Planner Arena and
    ``ompl_benchmark_statistics.py`` see one measurement per run per bin: t = 0 (the root),
    then the planner's callback samples (t, best cost, nodes, iterations), the first one in
    each later bin at its measured time (as OMPL's thread measures at its own times; exact
    grid times tied across runs make Planner Arena's loess smoothing singular). OMPL peers
    give samples too, measured by their own clock at the end of each solve slice (one
    slice per interval; iterations NULL). Without samples (a synthetic run): rows at
    t = k * interval, nodes interpolated linearly between recorded events, iterations
    NULL. A run shorter than one interval also gets a
    row at its end. The best cost at a row's time is exact (the step function of history,
    (t, nodes, best cost) at every improvement).
    interval = 0: a row at every improvement and sample, plus t = 0 and the end.
    Times are unique (PRIMARY KEY (runid, time))."""
    events = sorted((float(t), int(n), float(c)) for t, n, c in history)
    ts = [0.0] + [t for t, _, _ in events] + [float(elapsed)]
    ns = [1] + [n for _, n, _ in events] + [int(nodes)]
    samples = sorted((float(t), float(c), int(n), it) for t, c, n, it in samples)

    def best_at(t):
        return min((c for et, _, c in events if et <= t), default=math.inf)

    if interval <= 0:
        rows: dict[float, tuple] = {0.0: (0.0, math.inf, 1, None)}
        best = math.inf
        for t, n, c in events:
            best = min(best, c)
            rows[t] = (t, best, n, None)
        for t, c, n, it in samples:
            if t not in rows and t < elapsed:
                rows[t] = (t, min(c, best_at(t)), n, it)
        rows[float(elapsed)] = (float(elapsed), best_at(math.inf), int(nodes), iterations)
        return tuple(rows[t] for t in sorted(rows))
    out = [(0.0, best_at(0.0), 1, None)]
    if samples:
        seen = {0}
        for t, c, n, it in samples:
            b = int(math.floor(t / interval))
            if b not in seen and 0 < t <= elapsed:
                seen.add(b)
                out.append((t, min(c, best_at(t)), n, it))
    else:
        k = 1
        while k * interval <= elapsed + 1e-12:
            t = round(k * interval, 9)
            out.append((t, best_at(t), int(round(float(np.interp(t, ts, ns)))), None))
            k += 1
    if len(out) == 1 and elapsed > 0:
        out.append((float(elapsed), best_at(math.inf), int(nodes), iterations))
    return tuple(out)


def record_from_result(result, spec: RunSpec, problem=None, settings: dict | None = None,
                       samples=()) -> RunRecord:
    """A RunRecord from a kinorrt.result.Result (or the OMPL peer's equivalent)."""
    counts = dict(result.counts)
    duration = counts.pop("solution_duration", None)
    if duration is None and result.path:
        duration = result.duration
    best_cost = counts.pop("best_cost", result.cost)
    memory = counts.pop("peak_memory_mb", None)      # an OMPL peer's child process reports its own
    info = {}
    if problem is not None:
        info = {"model": problem.model, "state_dim": problem.n, "control_dim": problem.m,
                "num_obstacles": len(getattr(problem.world, "obstacles", ()))}
    solved = result.status is Status.EXACT
    return RunRecord(
        status=int(result.status.value), solved=solved, time=float(result.elapsed),
        best_cost=float(best_cost), cost=float(result.cost),
        time_cost=float(duration) if solved and duration is not None else math.inf,
        approximate=result.status is Status.APPROXIMATE,
        memory=peak_memory_mb() if memory is None else float(memory),
        graph_states=int(result.nodes), iterations=int(result.iterations),
        solution_duration=duration, solution_segments=counts.pop("solution_segments",
                                                                 len(result.path)),
        counters={k: v for k, v in sorted(counts.items()) if isinstance(v, (int, float))},
        progress=progress_rows(result.history, result.elapsed, result.nodes, result.iterations,
                               spec.progress_interval, samples),
        stopped_by=result.stopped_by or None, settings=settings or {}, problem_info=info)


@lru_cache(maxsize=8)
def _model(name: str):
    return load_model(name)


def load_run_problem(spec: RunSpec):
    """The spec's problem with its model override and planner settings applied."""
    problem = load_problem(spec.ref)
    if spec.model:
        problem = replace(problem, model=spec.model)
    if spec.settings:
        problem = replace(problem, planner=replace(problem.planner, **dict(spec.settings)))
    return problem


def crash_record(spec: RunSpec, started: float) -> RunRecord:
    return RunRecord(status=Status.CRASH.value, solved=False, time=time.perf_counter() - started,
                     memory=peak_memory_mb(), error=traceback.format_exc(limit=8))


class ProgressSampler:
    """The planner's progress(iterations, nodes, best_cost) callback: keeps the first call in
    each `interval`-second bin [k interval, (k + 1) interval) (every call when 0) as
    (t, best_cost, nodes, iterations), t measured at the call, replaced by a later call in
    the same bin that reports a lower best cost (the planner calls back after each new best:
    a long step after it, a refinement, must not hide it until the next bin). `at` records a
    sample measured elsewhere (an OMPL peer's own clock, seconds since its planning started)
    by the same rule. ``clock``: the run's `kinorrt.settings.Budget.now` (wall or process CPU
    time), so the samples' times count what the planner's time budget counts."""

    def __init__(self, interval: float, clock=time.perf_counter):
        self.interval = interval
        self.clock = clock
        self.t0 = clock()
        self.next = 0.0
        self.samples: list[tuple] = []

    def __call__(self, iterations: int, nodes: int, best_cost: float) -> None:
        self.at(self.clock() - self.t0, iterations, nodes, best_cost)

    def at(self, t: float, iterations, nodes: int, best_cost: float) -> None:
        if t >= self.next:
            self.samples.append((float(t), float(best_cost), int(nodes),
                                 None if iterations is None else int(iterations)))
            self.next = (math.floor(t / self.interval) + 1) * self.interval \
                if self.interval > 0 else t
        elif self.samples and best_cost < self.samples[-1][1]:
            self.samples[-1] = (float(t), float(best_cost), int(nodes),
                                None if iterations is None else int(iterations))


def run_planner(spec: RunSpec) -> RunRecord:
    """The default run function: a kinorrt planner, or an OMPL peer (ompl-*) on the problem.
    An exception becomes a CRASH record carrying its traceback (never swallowed silently:
    the campaign counts and reports crashes)."""
    started = time.perf_counter()
    reset_peak_memory()
    try:
        problem = load_run_problem(spec)
        settings = {f.name: getattr(problem.planner, f.name) for f in fields(problem.planner)}
        if spec.model:
            settings["model"] = spec.model
        budget = Budget(**dict(spec.budget))
        sampler = ProgressSampler(spec.progress_interval, budget.now)
        wall, cpu = time.perf_counter(), time.process_time()
        if spec.planner in CPP_PEERS:        # peers: samples measured by their own clocks
            result = ompl_cpp.solve(spec.planner, problem, _model(problem.model), budget,
                                    spec.seed, spec.progress_interval, progress=sampler.at)
            settings.update(ompl_cpp.settings_of(spec.planner, problem))
        elif spec.planner in PYTHON_PEERS:
            result = ompl_peer.solve(spec.planner, problem, _model(problem.model), budget,
                                     spec.seed, spec.progress_interval, progress=sampler.at)
            settings = ompl_peer.settings_of(spec.planner)     # its own settings only
        else:
            planner = make_planner(spec.planner, _model(problem.model), problem,
                                   np.random.default_rng(spec.seed))
            result = planner.solve(budget, progress=sampler)
        # what the run took on both clocks (the C++ peers' CPU time is their child's: in
        # its counters), whatever clock its budget counted
        result = replace(result, counts={**result.counts,
                                         "run_wall_seconds": time.perf_counter() - wall,
                                         "run_cpu_seconds": time.process_time() - cpu})
        settings["clock"] = budget.clock
        return record_from_result(result, spec, problem, settings, sampler.samples)
    except Exception:  # noqa: BLE001 - recorded as a CRASH run with its traceback
        return crash_record(spec, started)


def synthetic_run(spec: RunSpec) -> RunRecord:
    """A deterministic stand-in run (no planner): cost decays with nodes, seeded noise.
    For tests and `kinorrt bench --dry-run` (checks a campaign's wiring end to end)."""
    rng = np.random.default_rng([spec.seed, sum(map(ord, spec.planner + spec.problem))])
    b = dict(spec.budget)
    nodes = int(b.get("nodes") or b.get("iterations") or 200)
    rate = 20000.0 * (2.0 if "delayed" in spec.planner else 1.0)
    elapsed = min(nodes / rate, b.get("time", math.inf))
    nodes = max(2, int(elapsed * rate))
    floor = 16.0 if spec.planner.startswith("kino") and "kinodynamic" not in spec.planner \
        else 25.0
    first = int(rng.integers(20, 60))
    history = []
    for n in range(first, nodes + 1, max(1, (nodes - first) // 8 or 1)):
        history.append((n / rate, n, floor * (1 + 3.0 * (first / n)) + rng.uniform(0, 0.1)))
    status = Status.EXACT if history else Status.TIMEOUT
    cost = min((c for _, _, c in history), default=math.inf)
    res = Result(status=status, planner=spec.planner, seed=spec.seed, cost=cost, path=[],
                 nodes=nodes, iterations=nodes + int(rng.integers(0, 10)), elapsed=elapsed,
                 history=history, counts={"steer_calls": 3 * nodes, "rewires": nodes // 10,
                                          "solution_duration": cost / 2.0,
                                          "solution_segments": 7})
    info = {"model": spec.model or "synthetic", "state_dim": 4, "control_dim": 2,
            "num_obstacles": 5}
    rec = record_from_result(res, spec, None, {"synthetic": True})
    return replace(rec, problem_info=info)
