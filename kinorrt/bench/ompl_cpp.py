"""OMPL's control SST and control RRT in C++ (system OMPL 1.5, ``apt-get install libompl-dev``)
as peers: ``ompl-cpp-sst`` and ``ompl-cpp-rrt``, scored by our evaluator.

The planner is `cppsrc/ompl_peer.cpp` (see its header for the setup), compiled with ``g++``
(``$CXX``) into the content-hash cache (`kinorrt.steering.artifacts.cache_dir`) on first use;
where the compiler, the headers or the library are missing, `build` raises `OmplCppUnavailable`
naming what to install. One solve = one child process of that binary: the problem goes in as
"key values" lines on stdin (`problem_text`), every improved solution comes out as a JSON line
with OMPL's states, controls and durations, and each is re-propagated exactly and re-checked
densely by `kinorrt.bench.ompl_peer.evaluate` (the Python peers' evaluator) and exactly by the
planners' own edge checker (`exact_invalid_segments`). A solution counts only if both pass
(no clipped segment, bounds respected): the best cost and the progress history are over those.

Differences from the Python-binding peers (`ompl-sst`, `ompl-rrt`, kept as they are):
propagator, validity checker and goal in C++; the objective is our cost (time + control energy,
carried in the state, see the C++ header), not path length; the propagation step is small
enough that the robot moves at most half its radius between validity checks; the goal region
is ours grown by `GOAL_THRESHOLD` x the largest domain edge (random controls never hit an
exact velocity); the SST radii come from a small sweep per problem (`SST_RADII`, rerun with
``python -m kinorrt.bench.ompl_cpp --sweep``).

Timing: one ``solve()`` call runs the whole budget (as an OMPL user calls it); SST's improved
solutions are written the moment SST has them (OMPL 1.5's control SST has no
intermediate-solution callback: the termination condition, evaluated before each iteration,
reads SST's best cost and path through a subclass), the tree's size every
``progress_interval`` seconds (O(1)); the time of that output is taken off the peer's clock.
(Before: solve slices with ``getPlannerData`` after each, which on 30 s runs cost SST a third
of its motions and timed improvements at slice ends.) With ``Budget.clock == "cpu"`` the
peer's clock is its process CPU time (CLOCK_PROCESS_CPUTIME_ID).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kinorrt.bench.ompl_peer import (CPU_TIMEOUT_FACTOR, OmplError, double_integrator_axes,
                                     evaluate, limits)
from kinorrt.errors import BuildError, UsageError
from kinorrt.problem.load import load_problem
from kinorrt.result import Result, Status
from kinorrt.settings import Budget
from kinorrt.steering.artifacts import cache_dir, find_tool
from kinorrt.steering.model import load_model
from kinorrt.world.geometry import EdgeChecker

SOURCE = Path(__file__).parent / "cppsrc" / "ompl_peer.cpp"
INCLUDE = Path("/usr/include/ompl-1.5")
CXXFLAGS = ("-O2", "-std=c++17", f"-I{INCLUDE}", "-I/usr/include/eigen3")
LIBS = ("-lompl", "-lpthread")
NAMES = {"ompl-cpp-sst": "sst", "ompl-cpp-rrt": "rrt"}
CONTROL_TIME = (0.1, 1.0)     # s: shortest / longest control (OMPL: whole propagation steps)
MAX_STEP = 0.1                # s: propagation step at most this (Dynobench's dt)
GOAL_THRESHOLD = 0.025        # x largest domain edge: the goal region's growth
GOAL_BIAS = 0.05
# SST (selection, pruning) radius as fractions of the largest domain edge, from
# `python -m kinorrt.bench.ompl_cpp --sweep` (docs/benchmarks.md, "C++ OMPL peers"); problems
# not listed use DEFAULT_RADII.
DEFAULT_RADII = (0.05, 0.025)
# Sweep of 17 December 2026: 3 seeds x 3 s per pair, pairs (0.01, 0.005) ... (0.2, 0.1); the
# pair solving most seeds, then the lowest median final cost (docs/benchmarks.md). Redone for
# the one-solve peer on CPU time: di2d_rect_bounded, di2d_region (3 seeds x 10 CPU-s, 17
# December), di2d (3 x 10 CPU-s) and the Dynobench instances (3 x 5 CPU-s), 24 December.
# Keys are `Problem.name` (a Dynobench instance's robot is part of it).
SST_RADII: dict[str, tuple[float, float]] = {
    "di2d": (0.1, 0.05), "di2d_region": (0.1, 0.05), "di2d_rect_bounded": (0.1, 0.05),
    "Integrator2_2d_v0-empty": (0.05, 0.025), "Integrator2_2d_v0-park": (0.1, 0.05),
    "dbcbs_forest.robot0": (0.1, 0.05)}


class OmplCppUnavailable(OmplError):
    """The C++ compiler, OMPL's headers or its library are missing."""


def compiler() -> str | None:
    """The C++ compiler: $CXX, g++ or c++."""
    return find_tool("CXX", "g++", "c++")


def build() -> Path:
    """The peer binary, compiled once per content hash of the source and flags."""
    cxx = compiler()
    if cxx is None:
        raise OmplCppUnavailable("the C++ OMPL peers need a C++ compiler (g++; set $CXX)")
    if not (INCLUDE / "ompl" / "control" / "planners" / "sst" / "SST.h").is_file():
        raise OmplCppUnavailable(f"the C++ OMPL peers need OMPL 1.5's headers in {INCLUDE}: "
                                 "apt-get install libompl-dev")
    text = SOURCE.read_bytes()
    key = hashlib.sha256(text + " ".join((cxx, *CXXFLAGS, *LIBS)).encode()).hexdigest()[:24]
    out_dir = cache_dir() / key
    exe = out_dir / "ompl_peer"
    if exe.is_file():
        return exe
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".build-")
    os.close(fd)
    try:
        proc = subprocess.run([cxx, *CXXFLAGS, "-o", tmp, str(SOURCE), *LIBS],
                              capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            if "cannot find -lompl" in proc.stderr:
                raise OmplCppUnavailable("the C++ OMPL peers need libompl: "
                                         "apt-get install libompl-dev")
            raise BuildError(f"compiling {SOURCE} failed (exit {proc.returncode}):\n"
                             f"{proc.stderr.strip()[-3000:]}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, exe)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return exe


def available() -> str | None:
    """None when the peers can run here, else the reason they cannot."""
    try:
        build()
    except OmplCppUnavailable as exc:
        return str(exc)
    return None


def propagation_step(problem, vmax: np.ndarray) -> float:
    """Largest step (<= MAX_STEP, dividing 0.1 s evenly) that moves the robot at most half
    its radius at top speed between two validity checks."""
    speed = float(np.linalg.norm(vmax))
    r = float(problem.world.robot_radius)
    if r <= 0 or speed <= 0:
        return MAX_STEP
    return MAX_STEP / max(1, math.ceil(MAX_STEP * speed / (0.5 * r)))


def radii(problem) -> tuple[float, float]:
    return SST_RADII.get(problem.name, DEFAULT_RADII)


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


def problem_text(planner: str, problem, R, vel, time_budget: float, seed: int, slice_: float,
                 goal_threshold: float = GOAL_THRESHOLD,
                 sst_radii: tuple[float, float] | None = None, clock: str = "wall") -> str:
    """The binary's input: one "key values" line per field (see cppsrc/ompl_peer.cpp)."""
    pos = np.asarray(problem.position)
    vmax, amax = limits(problem, vel)
    w = problem.world
    L = float(np.max(w.upper - w.lower))
    step = propagation_step(problem, vmax)
    sel, prune = sst_radii or radii(problem)
    lines = [f"planner {NAMES[planner]}", f"n {problem.n}", f"pos {_fmt(pos)}",
             f"vel {_fmt(vel)}", f"vmax {_fmt(vmax)}", f"amax {_fmt(amax)}",
             f"R {_fmt(np.asarray(R, float))}",
             f"domain_lower {_fmt(w.lower - w.tol)}", f"domain_upper {_fmt(w.upper + w.tol)}",
             f"start {_fmt(problem.start)}", f"goal {_fmt(problem.goal.state)}",
             "goal_tolerance " + " ".join("inf" if math.isinf(t) else repr(float(t))
                                          for t in problem.goal.tolerance),
             f"goal_threshold {goal_threshold * L!r}", f"step {step!r}",
             f"control_steps {round(CONTROL_TIME[0] / step)} {round(CONTROL_TIME[1] / step)}",
             f"selection_radius {sel * L!r}", f"pruning_radius {prune * L!r}",
             f"goal_bias {GOAL_BIAS!r}", f"time {float(time_budget)!r}",
             f"seed {int(seed) + 1}", f"slice {float(slice_)!r}",
             f"clock_cpu {int(clock == 'cpu')}"]
    for c, r in zip(w.sphere_centers, w.sphere_radii):
        lines.append(f"sphere {_fmt(c)} {max(float(r), 0.0)!r}")
    for lo, hi, r in zip(w.box_lower, w.box_upper, w.box_radii):
        lines.append(f"box {_fmt(lo)} {_fmt(hi)} {float(r)!r}")
    for h in w.polytopes:               # faces, then rows of d + 1: unit normal, offset
        lines.append(f"polytope {len(h.b)} {_fmt(np.hstack([h.A, h.b[:, None]]))}")
    return "\n".join(lines) + "\n"


def settings_of(planner: str, problem=None) -> dict:
    s = {"ompl_planner": f"C++ {NAMES[planner].upper()} (OMPL 1.5)",
         "control_time": list(CONTROL_TIME), "goal_threshold_rel": GOAL_THRESHOLD,
         "goal_bias": GOAL_BIAS, "objective": "time + control energy"}
    if problem is not None:
        vel = np.flatnonzero(~np.isin(np.arange(problem.n), problem.position))
        s["propagation_step"] = propagation_step(problem, limits(problem, vel)[0])
        if planner == "ompl-cpp-sst":
            s["sst_radii_rel"] = list(radii(problem))
    return s


def exact_invalid_segments(problem, checker, start, controls, durations, pos, vel) -> int:
    """Segments of a piecewise-constant-control path (re-propagated from ``start``) that the
    planners' own exact edge checker (`kinorrt.world.geometry.EdgeChecker`, polynomial
    certificates: domain, obstacles, state and input bounds) rejects."""
    x = np.asarray(start, float).copy()
    n = x.shape[0]
    bad = 0
    for u, d in zip(controls, durations):
        u, d = np.asarray(u, float), float(d)
        Cx = np.zeros((n, 3))
        Cx[pos, 0], Cx[pos, 1], Cx[pos, 2] = x[pos], x[vel], 0.5 * u
        Cx[vel, 0], Cx[vel, 1] = x[vel], u
        bad += not checker.poly_valid(Cx, u[:, None], d)
        x = Cx @ np.array([1.0, d, d * d])
    return bad


def solve(planner: str, problem, model, budget, seed: int, progress_interval: float = 0.25,
          goal_threshold: float = GOAL_THRESHOLD, sst_radii: tuple[float, float] | None = None,
          timeout_margin: float = 60.0, progress=None):
    """Plan with the C++ peer for `budget.time` seconds; returns a kinorrt Result whose cost,
    history and counts come from our evaluator. ``progress(t, iterations, nodes, best_cost)``
    (e.g. `kinorrt.bench.run.ProgressSampler.at`) gets the peer's progress events: its
    graph size every ``progress_interval`` seconds, t measured by its own clock (iterations
    None; the best cost the verified one by then, so that the sample at the run's end, in the
    same bin as the one before it, carries the final cost). The budget's
    ``clock`` ("cpu": the peer process's CPU time, CLOCK_PROCESS_CPUTIME_ID) is the peer's
    clock for its time budget and every time it reports."""
    if planner not in NAMES:
        raise UsageError("planner", f"unknown C++ OMPL peer {planner!r}; known: {sorted(NAMES)}")
    if budget.time is None:
        raise UsageError("budget", "OMPL peers stop on time only: give the budget a time")
    vel = double_integrator_axes(problem, model)
    pos = np.asarray(problem.position)
    R = np.asarray(model.R, float)
    exe = build()
    slice_ = max(0.02, progress_interval if progress_interval > 0 else budget.time / 20)
    clock = budget.clock
    text = problem_text(planner, problem, R, vel, budget.time, seed, slice_, goal_threshold,
                        sst_radii, clock)
    started = time.perf_counter()
    # a CPU-time budget may take several times as long on a loaded machine
    timeout = budget.time * (CPU_TIMEOUT_FACTOR if clock == "cpu" else 1.0) + timeout_margin
    proc = subprocess.run([str(exe)], input=text, capture_output=True, text=True,
                          timeout=timeout)
    if proc.returncode != 0:
        raise OmplError(f"C++ OMPL peer failed (exit {proc.returncode}): "
                           f"{proc.stderr.strip()[-2000:]}")
    events = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    done = next((e for e in events if e["event"] == "done"), None)
    if done is None:
        raise OmplError(f"C++ OMPL peer ended without its 'done' line: "
                           f"{proc.stdout[-500:]!r}")
    improved = [e for e in events if e["event"] == "improved"]
    resolution = 0.002 * float(np.max(problem.world.upper - problem.world.lower))
    checker = EdgeChecker.for_problem(problem)
    best, best_eval, history = math.inf, None, []
    clipped = checked = 0
    for e in events:
        if e["event"] != "solution":
            continue
        ev = evaluate(problem, R, e["states"], e["controls"], e["durations"], pos, vel,
                      resolution)
        ev["exact_invalid_segments"] = exact_invalid_segments(
            problem, checker, e["states"][0], e["controls"], e["durations"], pos, vel)
        checked += 1
        if not ev["correct_solution"] or ev["exact_invalid_segments"]:
            clipped += 1
            continue
        if ev["cost"] < best:
            # the time SST found it: its last intermediate-solution callback with that cost
            t = min((i["t"] for i in improved if abs(i["cost"] - e["cost"]) <= 1e-9 *
                     max(1.0, abs(e["cost"])) and i["t"] <= e["t"]), default=e["t"])
            best, best_eval = ev["cost"], dict(ev, ompl_cost=float(e["cost"]))
            history.append((float(t), None, best))
    if progress is not None:         # with the verified best cost by then: a sample later in
        for e in events:             # the same bin with a lower cost replaces the bin's first
            if e["event"] == "progress":
                t = float(e["t"])
                progress(t, None, int(e["nodes"]),
                         min((c for ht, _, c in history if ht <= t), default=math.inf))
    nodes = int(done["nodes"])
    elapsed = float(done["t"])
    # nodes at each improvement unknown: spread linearly in time (progress rows interpolate)
    history = [(t, max(1, int(round(nodes * t / elapsed))) if elapsed > 0 else nodes, c)
               for t, _, c in history]
    counts = {"graph_motions": nodes, "solutions_checked": checked,
              "solutions_clipped": clipped, "wall_with_process": time.perf_counter() - started,
              "peer_wall_seconds": float(done.get("wall", math.nan)),
              "peer_cpu_seconds": float(done.get("cpu", math.nan)),
              "peer_paused_seconds": float(done.get("paused", 0.0))}
    if best_eval is not None:
        counts.update({k: v for k, v in best_eval.items() if k != "cost"})
        counts["solution_duration"] = counts.pop("time_cost")
        counts["solution_segments"] = counts.pop("segments")
    status = Status.EXACT if best_eval is not None else Status.TIMEOUT
    return Result(status=status, planner=planner, seed=seed, cost=best, path=[], nodes=nodes,
                  iterations=nodes, elapsed=elapsed, history=history, counts=counts)


def sweep(problems=("di2d", "di2d_region", "di2d_rect_bounded"), seeds=(0, 1, 2),
          time_budget: float = 3.0,
          grid=((0.01, 0.005), (0.025, 0.0125), (0.05, 0.025), (0.1, 0.05), (0.2, 0.1)),
          clock: str = "cpu") -> dict:
    """Final cost of C++ SST per problem and radius pair over seeds, each run `time_budget`
    seconds of `clock` (default the peer's CPU time: the same work whatever the load); prints
    a table and returns {problem: the pair solving most seeds, then with the lowest median
    cost}."""
    out = {}
    for name in problems:
        problem = load_problem(name)
        model = load_model(problem.model)
        best = ((0, -math.inf), None)
        for pair in grid:
            costs = [solve("ompl-cpp-sst", problem, model, Budget(time=time_budget, clock=clock),
                           s, sst_radii=pair).cost for s in seeds]
            med = float(np.median(costs))
            solved = sum(math.isfinite(c) for c in costs)
            print(f"{problem.name:24s} selection {pair[0]:<6g} pruning {pair[1]:<7g} "
                  f"median {med:8.3f}  solved {solved}/{len(seeds)}  costs "
                  f"{[round(c, 3) for c in costs]}", flush=True)
            if (solved, -med) > best[0]:                 # most solved, then lowest median
                best = ((solved, -med), pair)
        out[problem.name] = best[1]
        print(f"{problem.name:24s} best {best[1]} (solved {best[0][0]}/{len(seeds)}, median "
              f"{-best[0][1]:.3f})", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kinorrt.bench.ompl_cpp",
                                 description="Build the C++ OMPL peer; --sweep tunes SST radii")
    ap.add_argument("--sweep", action="store_true")
    ap.add_argument("--problems", default="di2d,di2d_region,di2d_rect_bounded")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--time", type=float, default=3.0)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="cpu",
                    help="what --time counts (default cpu: the peer's process CPU time)")
    a = ap.parse_args(argv)
    try:
        print(build())
    except OmplCppUnavailable as exc:
        print(f"skipped: {exc}", file=sys.stderr)
        return 1
    if a.sweep:
        sweep(tuple(a.problems.split(",")), tuple(range(a.seeds)), a.time, clock=a.clock)
    return 0


if __name__ == "__main__":
    sys.exit(main())
