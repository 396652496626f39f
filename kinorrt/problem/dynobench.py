"""Dynobench / db-CBS YAML instances -> `Problem` (2-D double integrator).

Format (see /work/shared/problems/dynobench/SOURCES.md)::

    name: Integrator2_2d_v0-park        # optional, default: the file's stem
    environment:
      min: [0.0, -0.5]                  # domain of the robot centre
      max: [3.5, 2.5]
      obstacles:                        # optional
        - {type: box, center: [0.7, 0.2], size: [0.5, 0.25]}   # size = FULL edge lengths
    robots:                             # robots[robot] is planned (default the first)
      - {type: integrator2_2d_v0, start: [x, y, vx, vy], goal: [x, y, vx, vy]}

The robot ``type`` is required and must be one of `ROBOT_TYPES` (else a ProblemError naming
the supported types).

Robot: a sphere of radius 0.1 with per-axis |v| <= 0.5 (state bounds) and |a| <= 2.0 (input
bounds), planned with the `double_integrator_2d` model. A Dynobench model file
``model_<robot type>.yaml`` next to the instance (keys radius, max_vel, max_acc), when present,
overrides those numbers. The goal is the goal state with velocity exact and a position
tolerance of `GOAL_TOLERANCE`. Planner settings are the paper's scaled to the domain size L
(largest edge of the domain; the paper's DI has L = 20, step 4, radius 3, gamma 60):
step = 0.2 L, radius = 0.15 L, gamma = 3 L, avg_speed = half the velocity limit.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from kinorrt.errors import ProblemError
from kinorrt.problem.core import Goal, Problem, check_endpoints, model_info_for
from kinorrt.problem.parse import build_world, table, vector
from kinorrt.world.geometry import Box
from kinorrt.settings import PlannerSettings

MODEL = "double_integrator_2d"
# Dynobench robot type -> the kinorrt model that plans it: the one table of supported types
ROBOT_TYPES = {"integrator2_2d_v0": MODEL,       # Dynobench
               "double_integrator_0": MODEL}     # db-CBS's name of the same robot
ROBOT_RADIUS = 0.1
MAX_VEL = 0.5
MAX_ACC = 2.0
GOAL_TOLERANCE = 0.05


def planner_settings(lower, upper, max_vel: float = MAX_VEL) -> PlannerSettings:
    """The paper's DI settings scaled from a 20-wide domain to this one."""
    size = float(np.max(np.asarray(upper, float) - np.asarray(lower, float)))
    return PlannerSettings(step=round(0.2 * size, 9), radius=round(0.15 * size, 9),
                           gamma=round(3.0 * size, 9), avg_speed=round(0.5 * float(max_vel), 9))


def robot_type(value, field: str) -> str:
    """The kinorrt model of a Dynobench robot type; ProblemError naming the supported ones."""
    if not isinstance(value, str) or value not in ROBOT_TYPES:
        raise ProblemError(field, f"unsupported robot type {value!r}; supported: "
                                  f"{', '.join(sorted(ROBOT_TYPES))}")
    return ROBOT_TYPES[value]


def _robot_params(source: str, robot_type) -> tuple[float, float, float]:
    """radius, max_vel, max_acc: defaults, or a sibling model_<type>.yaml."""
    if not source or not isinstance(robot_type, str):
        return ROBOT_RADIUS, MAX_VEL, MAX_ACC
    path = Path(source).parent / f"model_{robot_type}.yaml"
    if not path.is_file():
        return ROBOT_RADIUS, MAX_VEL, MAX_ACC
    field = path.name
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ProblemError(field, f"cannot read {path}: {exc}") from None
    if not isinstance(raw, dict):
        raise ProblemError(field, "expected a mapping with radius, max_vel, max_acc")
    vals = []
    for key, default in (("radius", ROBOT_RADIUS), ("max_vel", MAX_VEL), ("max_acc", MAX_ACC)):
        v = vector([raw.get(key, default)], f"{field}.{key}")[0]
        if v < 0 or (key != "radius" and v == 0):
            raise ProblemError(f"{field}.{key}", f"expected a positive number, got {v}")
        vals.append(float(v))
    return tuple(vals)


def parse_dynobench(raw: dict, source: str = "", model_info=None, robot: int = 0) -> Problem:
    """A Problem from a parsed Dynobench instance; plans robots[robot]."""
    raw = table(raw, "problem", {"name", "environment", "robots"}, ("environment", "robots"),
                prefix="")
    env = table(raw["environment"], "environment", {"min", "max", "obstacles"}, ("min", "max"))
    lower = vector(env["min"], "environment.min", 2)
    upper = vector(env["max"], "environment.max", 2)
    if np.any(lower >= upper):
        raise ProblemError("environment", f"expected min < max, got {lower} / {upper}")
    robots = raw["robots"]
    if not isinstance(robots, list) or not 0 <= robot < len(robots):
        raise ProblemError("robots", f"expected a list with a robot {robot}, got {robots!r}")
    rob = table(robots[robot], f"robots[{robot}]", {"type", "start", "goal"},
                ("type", "start", "goal"))
    robot_type(rob["type"], f"robots[{robot}].type")
    radius, max_vel, max_acc = _robot_params(source, rob.get("type"))

    info = model_info_for(MODEL, model_info)
    n, m, names = int(info.n), int(info.m), tuple(info.state_names)
    if (n, m) != (4, 2):
        raise ProblemError("model", f"expected a 2-D double integrator (n=4, m=2), got "
                                    f"n={n}, m={m}")
    obstacles = []
    if not isinstance(env.get("obstacles") or [], list):
        raise ProblemError("environment.obstacles", f"expected a list of obstacles, got "
                                                    f"{env['obstacles']!r}")
    for i, o in enumerate(env.get("obstacles") or []):
        field = f"environment.obstacles[{i}]"
        o = table(o, field, {"type", "center", "size"}, ("type", "center", "size"))
        if o["type"] != "box":
            raise ProblemError(f"{field}.type", f"expected 'box', got {o['type']!r}")
        c = vector(o["center"], f"{field}.center", 2)
        size = vector(o["size"], f"{field}.size", 2)
        if np.any(size <= 0):
            raise ProblemError(f"{field}.size", f"expected positive full edge lengths, got {size}")
        obstacles.append(Box(c - size / 2, c + size / 2))
    world = build_world(lower, upper, obstacles, radius)
    position = np.array([0, 1])
    start = vector(rob["start"], f"robots[{robot}].start", n)
    goal = Goal(vector(rob["goal"], f"robots[{robot}].goal", n),
                np.array([GOAL_TOLERANCE, GOAL_TOLERANCE, 0.0, 0.0]))
    inf = np.inf
    state_lower = np.array([-inf, -inf, -max_vel, -max_vel])
    state_upper = -state_lower
    check_endpoints(world, position, start, goal, state_lower, state_upper, names,
                    fields=(f"robots[{robot}].start", f"robots[{robot}].goal"))
    name = raw.get("name") or (Path(source).stem if source else "dynobench")
    return Problem(name=str(name), model=MODEL, world=world, start=start, goal=goal,
                   sample_lower=np.r_[lower, -max_vel, -max_vel],
                   sample_upper=np.r_[upper, max_vel, max_vel], position=position,
                   planner=planner_settings(lower, upper, max_vel),
                   state_lower=state_lower, state_upper=state_upper,
                   input_lower=np.full(m, -max_acc), input_upper=np.full(m, max_acc),
                   source=source)


def load_dynobench(path: str | Path, model_info=None, robot: int = 0) -> Problem:
    """Read a Dynobench YAML instance file."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ProblemError("problem", f"cannot parse {path}: {exc}") from None
    if not isinstance(raw, dict) or "environment" not in raw or "robots" not in raw:
        raise ProblemError("problem", f"{path} is not a Dynobench instance: expected top-level "
                                      "'environment' and 'robots' keys")
    return parse_dynobench(raw, source=str(path), model_info=model_info, robot=robot)
