"""Dynobench's result format: a solution as `states` and `actions` at Dynobench's `dt`.

Dynobench (and db-CBS) check a trajectory by stepping its forward Euler rule,
``x[k+1] = x[k] + dt * f(x[k], u[k])`` (``Model_robot::step`` with the robot's ``calcV``:
``f = [v, u]`` for the double integrators, ``f = u`` for the single integrator), and score it
by time only: ``cost = dt * len(actions)``. The written file is what its
``Trajectory::read_from_yaml`` reads::

    cost: 5.3                       # dt * number of actions (s)
    feasible: 1                     # every state free and within bounds, goal reached
    num_states: 54
    num_actions: 53
    states: [[x, y, vx, vy], ...]   # num_actions + 1 rows; states[0] is the start
    actions: [[ax, ay], ...]
    info: {...}                     # kinorrt's own keys: robot type, dt, the planned
                                    # duration and cost, how far the Euler states stay from
                                    # the planned continuous trajectory, goal distance

How the continuous solution becomes Euler steps: the planned trajectory x(t) (duration T) is
evaluated on the grid t_k = min(k dt, T), k = 0..N with N = ceil(T / dt); each action is
chosen so that one Euler step from the current (rolled-out) state lands the input-driven
components (the velocity of a double integrator, the position of a single integrator) on
x(t_{k+1}) exactly: ``u_k = (x(t_{k+1})[-d:] - x_k[-d:]) / dt`` (then clipped to the input
bounds, which only the last, shorter interval can need). The states are that roll-out, so
re-integrating the file with Dynobench's rule reproduces them to rounding. For a double
integrator u_k is the mean planned acceleration over the step, the velocities are exact at
the grid and the positions stay within about dt/2 * |v| of the planned path; for the single
integrator the positions are exact at the grid.
"""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np
import yaml

from kinorrt.errors import OutputError

GOAL_SLACK = 1e-6     # rounding allowance on the goal test of the Euler end state (exact
                      # components: the velocity the roll-out reaches up to rounding)


def path_states(path, model, t) -> np.ndarray:
    """The planned trajectory of a path of Edges at global times t (sorted, within
    [0, duration]): (len(t), n)."""
    t = np.asarray(t, float)
    out = np.empty((t.size, int(model.n)))
    t0, done = 0.0, 0
    for k, e in enumerate(path):
        tf = float(e.tf)
        last = k == len(path) - 1
        upto = t.size if last else int(np.searchsorted(t, t0 + tf, side="right"))
        if upto > done:
            local = np.clip(t[done:upto] - t0, 0.0, tf)
            dense = getattr(e, "dense", None)
            if dense is not None:
                x = dense.states(local)
            else:
                x, _ = model.trajectory(np.asarray(e.x0, float), np.asarray(e.lam, float), tf,
                                        local, x1=np.asarray(e.x1, float))
            out[done:upto] = np.atleast_2d(np.asarray(x, float))
            done = upto
        t0 += tf
    return out


def euler_solution(result, model, problem, robot) -> dict:
    """The Dynobench result dict of a solved Result (see the module docstring).

    robot: the `kinorrt.problem.dynobench.RobotType` planned (dt, order, dim, rate)."""
    if not result.solved or not result.path:
        raise OutputError("--dynobench-out", f"no solution to write (status {result.status.name})")
    dt, d = float(robot.dt), int(robot.dim)
    T = float(result.duration)
    N = max(1, int(math.ceil(T / dt - 1e-9)))
    grid = np.minimum(np.arange(N + 1) * dt, T)
    ref = path_states(result.path, model, grid)
    bound = np.asarray(problem.input_upper, float)
    X = np.empty_like(ref)
    U = np.empty((N, d))
    X[0] = ref[0]
    for k in range(N):
        U[k] = np.clip((ref[k + 1, -d:] - X[k, -d:]) / dt, -bound, bound)
        X[k + 1] = X[k] + dt * robot.euler_rate(X[k], U[k])
    pos = np.asarray(problem.position)
    free = bool(problem.world.points_free(X[:, pos]).all())
    in_bounds = bool(np.all((X >= problem.state_lower - 1e-9)
                            & (X <= problem.state_upper + 1e-9)))
    goal = problem.goal
    reached = bool(np.all(np.abs(X[-1] - goal.state) <= goal.tolerance + GOAL_SLACK))
    return {"cost": float(N * dt), "feasible": int(free and in_bounds and reached),
            "num_states": int(N + 1), "num_actions": int(N),
            "states": X.tolist(), "actions": U.tolist(),
            "info": {"writer": "kinorrt", "dt": dt, "planned_duration": T,
                     "planned_cost": float(result.cost), "planner": result.planner,
                     "seed": result.seed, "problem": problem.name,
                     "max_position_deviation": float(np.max(np.linalg.norm(
                         X[:, pos] - ref[:, pos], axis=1))),
                     "goal_distance": float(np.linalg.norm(X[-1] - goal.state)),
                     "collision_free": free, "within_bounds": in_bounds, "goal_reached": reached}}


def write_dynobench(path: str | Path, result, model, problem, robot) -> dict:
    """Write Dynobench's result YAML of result to path (atomically); returns the dict."""
    data = euler_solution(result, model, problem, robot)
    path = Path(path)
    text = yaml.safe_dump(data, default_flow_style=None, sort_keys=False, width=120)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError("--dynobench-out", f"cannot write {path}: {exc}") from None
    return data
