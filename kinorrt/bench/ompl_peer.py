"""OMPL's control planners (SST, control RRT) on our double-integrator problems, scored by
our own evaluator. Optional extra ``ompl`` (``pip install 'kinorrt[ompl]'``, ompl 1.7.0).

Setup: state space = the problem's full state (positions bounded by the domain, velocities by
the problem's state bounds, else its sampling box); control space = accelerations bounded by
the problem's input bounds, else ``DEFAULT_ACCEL`` per axis; state validity =
``World.point_free`` of the position plus the velocity bounds; the propagator integrates the
double integrator exactly (piecewise-constant acceleration). OMPL checks states only every
propagation step, so its solutions may clip obstacles in between: `evaluate` re-propagates
OMPL's controls exactly, re-checks the path densely and reports the cost J = sum d (1 + u'Ru)
(ours), the time cost sum d (Dynobench's), clipped segments and the goal error.

Why a subprocess: the ompl 1.7.0 wheel corrupts the heap when its modules are finalized
("corrupted size vs. prev_size" on interpreter exit, even after a bare
``import ompl.control``). Each solve runs in ``python -m kinorrt.bench.ompl_peer`` (pickle in on
stdin, pickle out on stdout), which leaves with ``os._exit`` once its answer is flushed, so
campaign workers stay healthy. ompl 2.0.x cannot be used: ``control.SST`` has no constructor
in its bindings (see docs/benchmarks.md).
"""
from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import traceback

import numpy as np

from kinorrt.errors import KinorrtError, UsageError
from kinorrt.result import Result, Status
from kinorrt.bench.memory import peak_memory_mb
from kinorrt.settings import CLOCKS

DEFAULT_ACCEL = 2.0          # per-axis |a| when the problem leaves inputs unbounded
PROPAGATION_STEP = 0.1       # s (Dynobench integrates at dt = 0.1 too)
CONTROL_STEPS = (1, 10)      # min / max propagation steps per control
GOAL_THRESHOLD = 0.05       # x largest domain edge: OMPL's goal ball (state-space distance)
SST_RADII = (0.05, 0.025)    # selection / pruning radius, x largest domain edge
NAMES = {"ompl-sst": "SST", "ompl-rrt": "RRT"}
CPU_TIMEOUT_FACTOR = 20.0     # a CPU-time budget's child may take this many times as long


class OmplError(KinorrtError, RuntimeError):
    """An OMPL peer could not plan: its child process failed."""


class OmplUnavailable(OmplError):
    """The ompl package is missing or unusable."""


def settings_of(planner: str) -> dict:
    s = {"ompl_planner": NAMES[planner], "propagation_step": PROPAGATION_STEP,
         "control_steps": list(CONTROL_STEPS), "goal_threshold_rel": GOAL_THRESHOLD,
         "default_accel": DEFAULT_ACCEL}
    if planner == "ompl-sst":
        s["sst_radii_rel"] = list(SST_RADII)
    return s


def double_integrator_axes(problem, model) -> np.ndarray:
    """Velocity index of each position index; raises unless xdot = [v, u] exactly."""
    A, B = np.asarray(model.A, float), np.asarray(model.B, float)
    n, m = B.shape
    pos = np.asarray(problem.position)
    vel = []
    for i in pos:
        js = np.flatnonzero(A[i])
        if len(js) != 1 or A[i, js[0]] != 1.0:
            raise UsageError("model", f"ompl peers plan double integrators only; {model.name} "
                                      f"row {i} of A is {A[i].tolist()}")
        vel.append(int(js[0]))
    vel = np.array(vel)
    if not (m == len(pos) and n == 2 * m and np.allclose(A[vel], 0)
            and np.allclose(B[vel], np.eye(m)) and np.allclose(B[pos], 0)
            and np.allclose(np.asarray(getattr(model, "c", np.zeros(n)), float), 0)):
        raise UsageError("model", "ompl peers plan double integrators only (xdot = [v, u]); "
                                  f"{getattr(model, 'name', 'model')} is not one")
    return vel


def limits(problem, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite per-axis velocity and acceleration limits (symmetric)."""
    vmax = np.minimum(-problem.state_lower[vel], problem.state_upper[vel])
    fallback = np.maximum(np.abs(problem.sample_lower[vel]), np.abs(problem.sample_upper[vel]))
    vmax = np.where(np.isfinite(vmax), vmax, fallback)
    amax = np.minimum(-problem.input_lower, problem.input_upper)
    amax = np.where(np.isfinite(amax), amax, DEFAULT_ACCEL)
    return vmax.astype(float), amax.astype(float)


def propagate(x: np.ndarray, u: np.ndarray, t, pos, vel) -> np.ndarray:
    """Exact double-integrator flow from state x (n,) under constant u (d,) for times t (T,)."""
    t = np.atleast_1d(np.asarray(t, float))[:, None]
    out = np.repeat(np.asarray(x, float)[None], t.shape[0], 0)
    out[:, pos] = x[pos] + x[vel] * t + 0.5 * u * t * t
    out[:, vel] = x[vel] + u * t
    return out


def evaluate(problem, R, states, controls, durations, pos, vel, resolution: float) -> dict:
    """Our score of a piecewise-constant-control path: exact re-propagation from states[0],
    cost sum d (1 + u'Ru), time cost sum d, dense collision re-check every `resolution`
    length units along the path (clipped segments / samples), goal error."""
    R = np.asarray(R, float)
    x = np.asarray(states[0], float)
    vmax, amax = limits(problem, vel)
    cost = dur = 0.0
    clipped = samples = bad = 0
    drift = 0.0
    for k, (u, d) in enumerate(zip(controls, durations)):
        u, d = np.asarray(u, float), float(d)
        speed = float(np.max(np.linalg.norm(np.stack([x[vel], x[vel] + u * d]), axis=1)))
        count = max(2, int(math.ceil(max(speed, 1e-9) * d / resolution)) + 1)
        X = propagate(x, u, np.linspace(0.0, d, count), pos, vel)
        free = problem.world.points_free(X[:, pos])
        samples += count
        if not free.all():
            clipped += 1
            bad += int((~free).sum())
        cost += d * (1.0 + float(u @ R @ u))
        dur += d
        x = X[-1]
        if k + 1 < len(states):
            drift = max(drift, float(np.max(np.abs(x - np.asarray(states[k + 1], float)))))
        over = (np.abs(X[:, vel]) > vmax * (1 + 1e-9)).any() or \
            (np.abs(u) > amax * (1 + 1e-9)).any()
        bad += int(over)
    goal = problem.goal.state
    return {"cost": cost, "time_cost": dur, "segments": len(durations),
            "clipped_segments": clipped, "clipped_samples": bad, "dense_samples": samples,
            "correct_solution": int(clipped == 0 and bad == 0),
            "goal_position_error": float(np.linalg.norm(x[pos] - goal[pos])),
            "goal_velocity_error": float(np.linalg.norm(x[vel] - goal[vel])),
            "reaches_goal": int(problem.goal.contains(x)), "propagation_error": drift}


def _solve_here(planner: str, problem, R, vel, time_budget: float, seed: int,
                interval: float, goal_threshold: float, clock: str = "wall"):
    """Plan in this process (imports ompl); returns a kinorrt Result. clock: the time
    budget's and every reported time's clock (`kinorrt.settings.CLOCKS`; "cpu": this
    process's CPU time; OMPL's solve(seconds) slices are wall time, each at most the CPU
    time left, so the budget is never overrun)."""
    from ompl import base as ob
    from ompl import control as oc
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_ERROR)
    ou.RNG.setSeed(int(seed) + 1)          # OMPL rejects seed 0
    pos, vel = np.asarray(problem.position), np.asarray(vel)
    n, d = problem.n, len(pos)
    vmax, amax = limits(problem, vel)
    L = float(np.max(problem.world.upper - problem.world.lower))
    space = ob.RealVectorStateSpace(n)
    b = ob.RealVectorBounds(n)
    for j, i in enumerate(pos):
        b.setLow(int(i), float(problem.world.lower[j]))
        b.setHigh(int(i), float(problem.world.upper[j]))
    for j, i in enumerate(vel):
        b.setLow(int(i), float(-vmax[j]))
        b.setHigh(int(i), float(vmax[j]))
    space.setBounds(b)
    cspace = oc.RealVectorControlSpace(space, d)
    cb = ob.RealVectorBounds(d)
    for j in range(d):
        cb.setLow(j, float(-amax[j]))
        cb.setHigh(j, float(amax[j]))
    cspace.setBounds(cb)
    ss = oc.SimpleSetup(cspace)
    world = problem.world
    pl, vl = [int(i) for i in pos], [int(i) for i in vel]

    def valid(s):
        if any(abs(s[i]) > vmax[j] for j, i in enumerate(vl)):
            return False
        return world.point_free([s[i] for i in pl])

    def prop(start, control, duration, result):
        for j in range(d):
            a, p, v = control[j], start[pl[j]], start[vl[j]]
            result[pl[j]] = p + v * duration + 0.5 * a * duration * duration
            result[vl[j]] = v + a * duration

    ss.setStateValidityChecker(ob.StateValidityCheckerFn(valid))
    ss.setStatePropagator(oc.StatePropagatorFn(prop))
    si = ss.getSpaceInformation()
    si.setPropagationStepSize(PROPAGATION_STEP)
    si.setMinMaxControlDuration(*CONTROL_STEPS)
    start, goal = ob.State(space), ob.State(space)
    for i in range(n):
        start()[i] = float(problem.start[i])
        goal()[i] = float(problem.goal.state[i])
    ss.setStartAndGoalStates(start, goal, goal_threshold * L)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    if planner == "ompl-sst":
        p = oc.SST(si)
        p.setSelectionRadius(SST_RADII[0] * L)
        p.setPruningRadius(SST_RADII[1] * L)
    else:
        p = oc.RRT(si)
    ss.setPlanner(p)
    resolution = 0.002 * L
    slice_ = interval if interval > 0 else time_budget / 20
    slice_ = max(0.05, min(slice_, time_budget))
    best, best_eval, history, samples = math.inf, None, [], []
    now = CLOCKS[clock]
    t0 = now()
    nodes = 1
    status = Status.TIMEOUT
    while True:
        left = time_budget - (now() - t0)
        if left <= 1e-3:
            break
        ss.solve(min(slice_, left))
        pd = ob.PlannerData(si)
        p.getPlannerData(pd)
        nodes = int(pd.numVertices())
        samples.append((now() - t0, nodes))       # measured, once per slice
        if ss.haveExactSolutionPath():
            path = ss.getSolutionPath()
            k = path.getControlCount()
            states = [[path.getState(i)[j] for j in range(n)] for i in range(k + 1)]
            controls = [[path.getControl(i)[j] for j in range(d)] for i in range(k)]
            durs = [path.getControlDuration(i) for i in range(k)]
            ev = evaluate(problem, R, states, controls, durs, pos, vel, resolution)
            # SST's own objective: path length in the state space (through the stored states)
            ev["ompl_cost"] = float(np.linalg.norm(np.diff(states, axis=0), axis=1).sum())
            if ev["cost"] < best:
                best, best_eval = ev["cost"], ev
                history.append((now() - t0, nodes, best))
            status = Status.EXACT
            if planner == "ompl-rrt":        # not an optimizing planner: first solution
                break
    elapsed = now() - t0
    counts = {"graph_motions": nodes}
    if best_eval is not None:
        counts.update({k: v for k, v in best_eval.items() if k not in ("cost",)})
        counts["solution_duration"] = counts.pop("time_cost")
        counts["solution_segments"] = counts.pop("segments")
    return Result(status=status, planner=planner, seed=seed, cost=best, path=[], nodes=nodes,
                  iterations=nodes, elapsed=elapsed, history=history, counts=counts), samples


def solve(planner: str, problem, model, budget, seed: int, progress_interval: float = 0.5,
          goal_threshold: float = GOAL_THRESHOLD, timeout_margin: float = 60.0, progress=None):
    """Plan with OMPL in a child process for `budget.time` seconds; returns a kinorrt Result.
    ``progress(t, iterations, nodes, best_cost)`` gets the graph size at the end of each
    solve slice, t measured in the child (iterations None, best cost inf: the rows take it
    from the evaluated history), as `kinorrt.bench.ompl_cpp.solve`.

    goal_threshold: radius of OMPL's goal ball (state-space distance to the goal state) as a
    fraction of the largest domain edge: random controls never hit a goal state exactly."""
    if planner not in NAMES:
        raise UsageError("planner", f"unknown OMPL peer {planner!r}; known: {sorted(NAMES)}")
    if budget.time is None:
        raise UsageError("budget", "OMPL peers stop on time only: give the budget a time")
    vel = double_integrator_axes(problem, model)
    payload = pickle.dumps((planner, problem, np.asarray(model.R, float), vel,
                            float(budget.time), int(seed), float(progress_interval),
                            float(goal_threshold), budget.clock))
    factor = CPU_TIMEOUT_FACTOR if budget.clock == "cpu" else 1.0     # loaded machine
    proc = subprocess.run([sys.executable, "-m", "kinorrt.bench.ompl_peer"], input=payload,
                          capture_output=True, timeout=budget.time * factor + timeout_margin)
    if proc.returncode != 0 or not proc.stdout:
        err = proc.stderr.decode(errors="replace")[-2000:]
        if "No module named 'ompl'" in err:
            raise OmplUnavailable("the OMPL peers need the optional extra: "
                                  "pip install 'kinorrt[ompl]' (ompl==1.7.0)")
        raise OmplError(f"OMPL child process failed (exit {proc.returncode}): {err}")
    result, samples = pickle.loads(proc.stdout)
    if progress is not None:         # with the best cost by then (as kinorrt.bench.ompl_cpp)
        for t, nodes in samples:
            progress(t, None, nodes, min((c for ht, _, c in result.history if ht <= t),
                                         default=math.inf))
    return result


def _child() -> None:
    args = pickle.loads(sys.stdin.buffer.read())
    try:
        result, samples = _solve_here(*args)
        result.counts["peak_memory_mb"] = peak_memory_mb()    # this child's own peak (runs.memory)
        out = pickle.dumps((result, samples))
    except BaseException as exc:  # noqa: BLE001 - reported to the parent on stderr
        sys.stderr.write(f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")
        sys.stderr.flush()
        os._exit(1)
    sys.stdout.buffer.write(out)
    sys.stdout.buffer.flush()
    os._exit(0)      # skip module finalization: the ompl 1.7.0 wheel crashes there


if __name__ == "__main__":
    _child()
