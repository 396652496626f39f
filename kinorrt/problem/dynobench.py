"""Dynobench / db-CBS YAML instances -> `Problem`, for the robot types a bundled model
represents exactly (`ROBOT_TYPES`).

Format (instances bundled in kinorrt/problem/bundled/dynobench/, see SOURCES.md there)::

    name: Integrator2_2d_v0-park        # optional, default: the file's stem
    environment:
      min: [0.0, -0.5]                  # domain of the robot centre (2 or 3 numbers)
      max: [3.5, 2.5]
      obstacles:                        # optional
        - {type: box, center: [0.7, 0.2], size: [0.5, 0.25]}   # size = FULL edge lengths
    robots:                             # robots[robot] is planned (default the first)
      - {type: integrator2_2d_v0, start: [x, y, vx, vy], goal: [x, y, vx, vy]}

Robot types (Dynobench's defaults, from its C++ parameter structs; db-CBS's
`double_integrator_0` is Dynobench's `integrator2_2d_v0`, as db-CBS converts it)::

    type                  model                 state          bounds
    integrator2_2d_v0     double_integrator_2d  [x, y, vx, vy] |v_i| <= 0.5, |a_i| <= 2
    double_integrator_0   double_integrator_2d  [x, y, vx, vy] |v_i| <= 0.5, |a_i| <= 2
    integrator2_3d_v0     double_integrator_3d  [x,y,z,vx,vy,vz] |v_i| <= 0.5, |a_i| <= 2
    integrator1_2d_v0     single_integrator_2d  [x, y]         |u_i| = |v_i| <= 0.5

A Dynobench model file ``model_<type>.yaml`` next to the instance (keys `dynamics`, `shape`,
`radius`, `size`, `max_vel`, `min_vel`, `max_acc`, `min_acc`, `dt`, `distance_weights`), when
present, overrides those numbers. kinorrt plans sphere robots (obstacles inflated by the
radius); a box-shaped robot (Dynobench's default shape for the last two types) is planned
only in an instance without obstacles, where its shape does not matter (Dynobench bounds the
centre by the environment box), and refused otherwise. The goal is the goal state with the
velocity exact and a position tolerance of `GOAL_TOLERANCE`. Planner settings are the
paper's scaled to the domain size L (largest edge; the paper's DI has L = 20, step 4,
radius 3, gamma 60): step = 0.2 L, radius = 0.15 L, gamma = 3 L, avg_speed = half the
velocity limit.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from kinorrt.errors import ProblemError
from kinorrt.problem.core import Goal, Problem, check_endpoints, model_info_for
from kinorrt.problem.parse import build_world, table, vector
from kinorrt.settings import PlannerSettings
from kinorrt.world.geometry import Box

GOAL_TOLERANCE = 0.05
MODEL_KEYS = {"dynamics", "shape", "radius", "size", "max_vel", "min_vel", "max_acc",
              "min_acc", "dt", "distance_weights"}


@dataclass(frozen=True)
class RobotType:
    """A Dynobench robot type that a bundled model represents exactly.

    order 1: u is the velocity (bounded by max_vel); order 2: x = [p, v], u the acceleration.
    shape "sphere" (radius) or "box" (planned only without obstacles)."""
    model: str
    dim: int
    order: int
    max_vel: float = 0.5
    max_acc: float = 2.0
    radius: float = 0.1
    shape: str = "sphere"
    dt: float = 0.1

    @property
    def n(self) -> int:
        return self.dim * self.order

    def euler_rate(self, x, u) -> np.ndarray:
        """Dynobench's calcV: the state derivative f(x, u) its Euler rule steps with."""
        x, u = np.asarray(x, float), np.asarray(u, float)
        return u.copy() if self.order == 1 else np.r_[x[self.dim:], u]


ROBOT_TYPES = {
    "integrator2_2d_v0": RobotType("double_integrator_2d", 2, 2),
    "double_integrator_0": RobotType("double_integrator_2d", 2, 2),      # db-CBS
    "integrator2_3d_v0": RobotType("double_integrator_3d", 3, 2, shape="box"),
    "integrator1_2d_v0": RobotType("single_integrator_2d", 2, 1, shape="box"),
}
# the constants of the 2-D double integrator (kinorrt.bench and older callers use these)
MODEL, ROBOT_RADIUS, MAX_VEL, MAX_ACC = "double_integrator_2d", 0.1, 0.5, 2.0


def planner_settings(lower, upper, max_vel: float = MAX_VEL) -> PlannerSettings:
    """The paper's DI settings scaled from a 20-wide domain to this one."""
    size = float(np.max(np.asarray(upper, float) - np.asarray(lower, float)))
    return PlannerSettings(step=round(0.2 * size, 9), radius=round(0.15 * size, 9),
                           gamma=round(3.0 * size, 9), avg_speed=round(0.5 * float(max_vel), 9))


def robot_type(name, field: str = "robots[0].type") -> RobotType:
    """The `RobotType` of a type name; a ProblemError naming the supported ones otherwise."""
    if not isinstance(name, str) or name not in ROBOT_TYPES:
        raise ProblemError(field, f"robot type {name!r} is not supported; expected one of "
                                  f"{sorted(ROBOT_TYPES)}")
    return ROBOT_TYPES[name]


def _positive(raw, key: str, field: str, default: float, allow_zero: bool = False) -> float:
    v = float(vector([raw.get(key, default)], f"{field}.{key}")[0])
    if v < 0 or (v == 0 and not allow_zero):
        raise ProblemError(f"{field}.{key}", f"expected a positive number, got {v}")
    return v


def _with_model_file(source: str, name: str, rt: RobotType) -> RobotType:
    """rt with a sibling model_<type>.yaml's numbers, when there is one."""
    if not source:
        return rt
    path = Path(source).parent / f"model_{name}.yaml"
    if not path.is_file():
        return rt
    field = path.name
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ProblemError(field, f"cannot read {path}: {exc}") from None
    raw = table(raw, field, MODEL_KEYS)
    shape = raw.get("shape", rt.shape)
    if shape not in ("sphere", "box"):
        raise ProblemError(f"{field}.shape", f"expected 'sphere' or 'box', got {shape!r}")
    out = replace(rt, shape=shape, radius=_positive(raw, "radius", field, rt.radius, True),
                  max_vel=_positive(raw, "max_vel", field, rt.max_vel),
                  max_acc=_positive(raw, "max_acc", field, rt.max_acc),
                  dt=_positive(raw, "dt", field, rt.dt))
    for key, top in (("min_vel", out.max_vel), ("min_acc", out.max_acc)):
        if key in raw and float(vector([raw[key]], f"{field}.{key}")[0]) != -top:
            raise ProblemError(f"{field}.{key}", f"expected -max ({-top}): kinorrt reads "
                                                 "symmetric bounds")
    return out


def robot_count(raw: dict) -> int:
    """How many robots a parsed instance has (0 when malformed)."""
    robots = raw.get("robots") if isinstance(raw, dict) else None
    return len(robots) if isinstance(robots, list) else 0


def parse_dynobench(raw: dict, source: str = "", model_info=None, robot: int = 0) -> Problem:
    """A Problem from a parsed Dynobench instance; plans robots[robot]."""
    raw = table(raw, "problem", {"name", "environment", "robots"}, ("environment", "robots"),
                prefix="")
    robots = raw["robots"]
    if not isinstance(robots, list) or not robots:
        raise ProblemError("robots", f"expected a non-empty list of robots, got {robots!r}")
    if not isinstance(robot, int) or not 0 <= robot < len(robots):
        raise ProblemError("--robot", f"expected a robot index in 0..{len(robots) - 1} "
                                      f"({len(robots)} robots), got {robot!r}")
    where = f"robots[{robot}]"
    rob = table(robots[robot], where, {"type", "start", "goal"}, ("type", "start", "goal"))
    rt = _with_model_file(source, rob["type"], robot_type(rob["type"], f"{where}.type"))
    d = rt.dim
    env = table(raw["environment"], "environment", {"min", "max", "obstacles"}, ("min", "max"))
    lower = vector(env["min"], "environment.min", d)
    upper = vector(env["max"], "environment.max", d)
    if np.any(lower >= upper):
        raise ProblemError("environment", f"expected min < max, got {lower} / {upper}")

    info = model_info_for(rt.model, model_info)
    n, m, names = int(info.n), int(info.m), tuple(info.state_names)
    if (n, m) != (rt.n, d):
        raise ProblemError("model", f"expected {rt.model} (n={rt.n}, m={d}) for robot type "
                                    f"{rob['type']}, got n={n}, m={m}")
    obstacles = []
    if not isinstance(env.get("obstacles") or [], list):
        raise ProblemError("environment.obstacles", f"expected a list of obstacles, got "
                                                    f"{env['obstacles']!r}")
    for i, o in enumerate(env.get("obstacles") or []):
        field = f"environment.obstacles[{i}]"
        o = table(o, field, {"type", "center", "size"}, ("type", "center", "size"))
        if o["type"] != "box":
            raise ProblemError(f"{field}.type", f"expected 'box', got {o['type']!r}")
        c = vector(o["center"], f"{field}.center", d)
        size = vector(o["size"], f"{field}.size", d)
        if np.any(size <= 0):
            raise ProblemError(f"{field}.size", f"expected positive full edge lengths, got {size}")
        obstacles.append(Box(c - size / 2, c + size / 2))
    if obstacles and rt.shape != "sphere":
        raise ProblemError(f"{where}.type", f"robot type {rob['type']} has a box shape (Dynobench's "
                                            "default); kinorrt plans sphere robots among "
                                            "obstacles: give shape: sphere and a radius in "
                                            f"model_{rob['type']}.yaml beside the instance")
    radius = rt.radius if rt.shape == "sphere" else 0.0
    world = build_world(lower, upper, obstacles, radius)
    position = np.arange(d)
    start = vector(rob["start"], f"{where}.start", n)
    tol = np.zeros(n)
    tol[:d] = GOAL_TOLERANCE
    goal = Goal(vector(rob["goal"], f"{where}.goal", n), tol)
    inf, v = np.inf, rt.max_vel
    if rt.order == 2:
        state_upper = np.r_[np.full(d, inf), np.full(d, v)]
        input_bound = rt.max_acc
        sample_lower, sample_upper = np.r_[lower, np.full(d, -v)], np.r_[upper, np.full(d, v)]
    else:
        state_upper = np.full(d, inf)
        input_bound = v
        sample_lower, sample_upper = lower, upper
    state_lower = -state_upper
    check_endpoints(world, position, start, goal, state_lower, state_upper, names,
                    fields=(f"{where}.start", f"{where}.goal"))
    name = raw.get("name") or (Path(source).stem if source else "dynobench")
    if len(robots) > 1:
        name = f"{name}.robot{robot}"
    return Problem(name=str(name), model=rt.model, world=world, start=start, goal=goal,
                   sample_lower=sample_lower, sample_upper=sample_upper, position=position,
                   planner=planner_settings(lower, upper, v),
                   state_lower=state_lower, state_upper=state_upper,
                   input_lower=np.full(m, -input_bound), input_upper=np.full(m, input_bound),
                   source=source)


def read_instance(path: str | Path) -> dict:
    """The parsed YAML of a Dynobench instance file (ProblemError when it is not one)."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ProblemError("problem", f"cannot parse {path}: {exc}") from None
    if not isinstance(raw, dict) or "environment" not in raw or "robots" not in raw:
        raise ProblemError("problem", f"{path} is not a Dynobench instance: expected top-level "
                                      "'environment' and 'robots' keys")
    return raw


def load_dynobench(path: str | Path, model_info=None, robot: int = 0) -> Problem:
    """Read a Dynobench YAML instance file."""
    return parse_dynobench(read_instance(path), source=str(path), model_info=model_info,
                           robot=robot)


def robot_of(path: str | Path, robot: int = 0) -> tuple[str, RobotType, int]:
    """(type name, RobotType with the sibling model file's numbers, robot count) of
    robots[robot] of a Dynobench instance file."""
    raw = read_instance(path)
    count = robot_count(raw)
    if not 0 <= robot < count:
        raise ProblemError("--robot", f"expected a robot index in 0..{count - 1}, got {robot}")
    rob = raw["robots"][robot]
    name = rob.get("type") if isinstance(rob, dict) else None
    rt = robot_type(name, f"robots[{robot}].type")
    return name, _with_model_file(str(path), name, rt), count
