"""Planning problem files: `load_problem` (a file or a bundled name) and `parse_problem`; the
frozen, validated `Goal` / `Problem` they return are in `kinorrt.problem.core`.

Problem file format (TOML, or the same keys in YAML; a YAML file with top-level
``environment`` and ``robots`` keys is read as a Dynobench instance, see
`kinorrt.problem.dynobench`)::

    name = "di2d"                     # optional, default: the file's stem
    description = "..."               # optional free text
    model = "double_integrator_2d"    # bundled model name, or a path to a generated model
                                      # folder (relative paths: relative to this file)
    robot_radius = 0.1                # optional, default 0: obstacles are inflated by it
                                      # (polygons/polytopes: their faces move out by it)
    start = [2, 2, 0, 0]              # full start state, n numbers
    position = [0, 1]                 # optional: state indices (or names) of the d position
                                      # coordinates, default the first d

    [domain]                          # box for the robot centre, d = len(lower)
    lower = [0, 0]
    upper = [20, 20]

    [[obstacles]]                     # any number; d-dimensional
    type = "sphere"                   # a circle in 2-D
    center = [6, 6]                   # ("centre" is accepted too)
    radius = 3
    [[obstacles]]
    type = "box"
    lo = [6, 0]                       # corners ...
    hi = [8, 5]
    # ... or:  center = [7, 2.5]  size = [2, 5]   (full edge lengths)
    [[obstacles]]
    type = "polygon"                  # 2-D: a convex polygon, vertices in order (either way)
    vertices = [[4, 4], [8, 4], [6, 8]]
    [[obstacles]]
    type = "polytope"                 # any d: a bounded convex polytope A p <= b ...
    A = [[1, 0], [-1, 0], [0, 1], [0, -1]]
    b = [2, -1, 2, -1]
    # ... or:  vertices = [[...], ...]  (points in convex position; their hull)

    [goal]
    state = [18, 18, 0, 0]            # n numbers
    tolerance = 0.1                   # a scalar: on the position components, the others exact;
                                      # or a list of n: 0 = exact, "inf" = free component
    # radius = 0.5                    # instead of a scalar tolerance: a Euclidean ball on the
                                      # position (with a list tolerance for the others)

    [sampling]                        # uniform sampling box of the full state
    lower = [-2, -2]                  # all n components, or only the n - d non-position ones
    upper = [2, 2]                    # (position components default to the domain; a missing
                                      #  table defaults to finite state bounds)

    [bounds]                          # optional; each given vector replaces the model's
    state_lower = [...]               # n numbers, "-inf"/"inf" for unbounded
    state_upper = [...]
    input_lower = [...]               # m numbers
    input_upper = [...]

    [planner]                         # -> PlannerSettings.from_dict (step, radius, gamma, ...)
    step = 4                          # step, radius, gamma not given: 0.2 L, 0.15 L, 3 L for
                                      # the largest domain edge L (the paper's 4, 3, 60 at 20)

Numbers may be written as integers, floats or the strings "inf" / "-inf" where unbounded
values make sense. Unknown keys anywhere are rejected with the list of known ones.
"""
from __future__ import annotations

import logging
import tomllib
from pathlib import Path

import numpy as np
import yaml

from kinorrt.errors import ProblemError, SettingsError
from kinorrt.problem.core import (  # noqa: F401 - also kinorrt.problem.load.<name>
    Goal, Problem, check_endpoints, model_info_for)
from kinorrt.problem.dynobench import parse_dynobench
from kinorrt.problem.parse import (  # field-level helpers; also kinorrt.problem.load.<name>
    BOUND_KEYS, _model_bounds, _obstacle, _position, _sampling, build_world, number, table,
    vector)
from kinorrt.settings import PlannerSettings

BUNDLED_DIR = Path(__file__).parent / "bundled"
MAX_COORD = 1e12        # |domain coordinates|: beyond this, squared distances lose all precision
LOG = logging.getLogger("kinorrt.problem")
TOP_KEYS = {"name", "description", "model", "robot_radius", "start", "position", "domain",
            "obstacles", "goal", "sampling", "bounds", "planner"}


# ---------------------------------------------------------------- parsing

def _goal(raw, n: int, position: np.ndarray) -> Goal:
    raw = table(raw, "goal", {"state", "tolerance", "radius"}, ("state",))
    state = vector(raw["state"], "goal.state", n)
    tol_raw = raw.get("tolerance", 0.0)
    if isinstance(tol_raw, list):
        tol = vector(tol_raw, "goal.tolerance", n, allow_inf=True)
    else:
        tol = np.zeros(n)
        tol[position] = number(tol_raw, "goal.tolerance", allow_inf=True)
    if np.any(tol < 0):
        raise ProblemError("goal.tolerance", f"expected numbers >= 0 or 'inf', got {tol_raw!r}")
    if "radius" in raw:
        r = number(raw["radius"], "goal.radius")
        if not r > 0:
            raise ProblemError("goal.radius", f"expected a positive number, got {r}")
        if "tolerance" in raw and not isinstance(tol_raw, list):
            raise ProblemError("goal", "give the position's tolerance as goal.radius (a ball) "
                                       "or as a scalar goal.tolerance (a box), not both")
        return Goal(state, tol, radius=r, ball=tuple(int(i) for i in position))
    return Goal(state, tol)


def scaled_defaults(lower, upper, given: dict, source: str = "") -> dict:
    """step, radius and gamma that a problem does not give, scaled to its domain: the
    paper's 4, 3 and 60 belong to a 20-wide domain, so 0.2 L, 0.15 L and 3 L for the largest
    domain edge L (the same numbers for the bundled 20-wide problems). Says so (logger
    kinorrt.problem, shown by the CLI) when they differ from the unscaled defaults."""
    size = float(np.max(np.asarray(upper, float) - np.asarray(lower, float)))
    scaled = {"step": round(0.2 * size, 9), "radius": round(0.15 * size, 9),
              "gamma": round(3.0 * size, 9)}
    out = {k: v for k, v in scaled.items() if k not in given}
    default = PlannerSettings()
    changed = {k: v for k, v in out.items() if v != getattr(default, k)}
    if changed:
        LOG.info("%s: planner %s not given: scaled to the domain (largest edge %g): %s",
                 Path(source).name if source else "problem", "/".join(changed), size,
                 ", ".join(f"{k} {v:g}" for k, v in changed.items()))
    return out


def parse_problem(raw: dict, source: str = "", model_info=None, base: Path | None = None
                  ) -> Problem:
    """A Problem from a parsed problem file (dict); see the module docstring for the format."""
    raw = table(raw, "problem", TOP_KEYS, ("model", "domain", "start", "goal"), prefix="")
    model = raw["model"]
    if not isinstance(model, str) or not model:
        raise ProblemError("model", f"expected a model name or folder path, got {model!r}")
    if base is not None and ("/" in model or model.startswith(".")):
        model = str((base / model).resolve())
    info = model_info_for(model, model_info)
    n, m, names = int(info.n), int(info.m), tuple(info.state_names)

    dom = table(raw["domain"], "domain", {"lower", "upper"}, ("lower", "upper"))
    lower = vector(dom["lower"], "domain.lower")
    d = len(lower)
    upper = vector(dom["upper"], "domain.upper", d)
    if d == 0 or d > n or np.any(lower >= upper):
        raise ProblemError("domain", f"expected 1..{n} axes with lower < upper, got "
                                     f"{lower.tolist()} / {upper.tolist()}")
    if np.max(np.abs(np.r_[lower, upper])) > MAX_COORD or not np.all(np.isfinite(upper - lower)):
        raise ProblemError("domain", f"expected coordinates within +-{MAX_COORD:g}, got "
                                     f"{lower.tolist()} / {upper.tolist()}")
    sampled = getattr(info, "sampled", None)
    if raw.get("position") is None and sampled is not None and d != len(sampled):
        raise ProblemError("domain", f"expected {len(sampled)} axes (one per sampled state "
                                     f"component {[names[i] for i in sampled]}), got {d}; or "
                                     "name the axes' state components in `position`")
    position = _position(raw.get("position"), d, names)
    radius = number(raw.get("robot_radius", 0.0), "robot_radius")
    if radius < 0:
        raise ProblemError("robot_radius", f"expected a number >= 0, got {radius}")
    obs_raw = raw.get("obstacles", [])
    if not isinstance(obs_raw, list):
        raise ProblemError("obstacles", "expected a list of [[obstacles]] tables")
    obstacles = [_obstacle(o, f"obstacles[{i}]", d) for i, o in enumerate(obs_raw)]
    world = build_world(lower, upper, obstacles, radius)

    start = vector(raw["start"], "start", n)
    goal = _goal(raw["goal"], n, position)
    bounds = _model_bounds(info, n, m)
    given = table(raw.get("bounds", {}), "bounds", set(BOUND_KEYS))
    for key, value in given.items():
        bounds[key] = vector(value, f"bounds.{key}", n if key.startswith("state") else m, True)
    s_lo, s_hi = _sampling(raw.get("sampling"), n, position, lower, upper,
                           bounds["state_lower"], bounds["state_upper"], names)
    if not isinstance(raw.get("planner", {}), dict):
        raise ProblemError("planner", f"expected a table, got {raw['planner']!r}")
    given = raw.get("planner", {})
    try:        # a problem file's [planner] table: its errors are the file's
        planner = PlannerSettings.from_dict({**scaled_defaults(lower, upper, given, source),
                                             **given})
    except SettingsError as exc:
        raise ProblemError(exc.field, exc.detail) from None
    check_endpoints(world, position, start, goal, bounds["state_lower"], bounds["state_upper"],
                    names)
    name = raw.get("name", Path(source).stem if source else "problem")
    if not isinstance(name, str):
        raise ProblemError("name", f"expected a string, got {name!r}")
    return Problem(name=name, model=model, world=world, start=start, goal=goal,
                   sample_lower=s_lo, sample_upper=s_hi, position=position, planner=planner,
                   source=source, **bounds)


def bundled_problems() -> list[str]:
    """Names of the problems shipped in kinorrt/problem/bundled/: the TOML files' stems and
    ``dynobench/<stem>`` for the Dynobench / db-CBS instances in bundled/dynobench/."""
    return sorted([p.stem for p in BUNDLED_DIR.glob("*.toml")]
                  + [f"dynobench/{p.stem}" for p in (BUNDLED_DIR / "dynobench").glob("*.yaml")
                     if not p.stem.startswith("model_")])


def bundled_path(name: str | Path) -> Path | None:
    """The file of a bundled problem name ("di2d", "dynobench/integrator2_2d_v0_park"), or
    None when name is not one."""
    if str(name) in bundled_problems():
        for suffix in (".toml", ".yaml"):
            if (BUNDLED_DIR / f"{name}{suffix}").is_file():
                return BUNDLED_DIR / f"{name}{suffix}"
    return None


def resolve(path_or_name: str | Path) -> Path:
    """A problem file path: an existing path, or a bundled name such as "di2d"."""
    path = Path(path_or_name)
    if path.is_file():
        return path
    found = bundled_path(path_or_name)
    if found is not None:
        return found
    raise ProblemError("problem", f"no file {str(path_or_name)!r} and no bundled problem of that "
                                  f"name; bundled: {bundled_problems()}")


def load_problem(path_or_name: str | Path, model_info=None, robot: int | None = None
                 ) -> Problem:
    """Read a problem file (TOML or YAML; Dynobench YAML is detected) or a bundled name.

    model_info: object with .n, .m, .sampled, .free, .state_names (and optional .bounds)
    standing in for the model; None loads it with kinorrt.steering.model.load_model.
    robot: the robot a multi-robot Dynobench instance plans (default 0); refused for
    other problem files."""
    path = resolve(path_or_name)
    try:
        text = path.read_text()
        if path.suffix.lower() in (".yaml", ".yml"):
            raw = yaml.safe_load(text)
        else:
            raw = tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, yaml.YAMLError) as exc:
        raise ProblemError("problem", f"cannot read {path}: {exc}") from None
    if not isinstance(raw, dict):
        raise ProblemError("problem", f"expected a table of keys in {path}, got {type(raw)}")
    if "dynamics" in raw and "environment" not in raw:
        raise ProblemError("problem", f"{path} is a Dynobench robot model file, not a problem; "
                                      "expected an instance with 'environment' and 'robots'")
    if "environment" in raw and "robots" in raw:
        return parse_dynobench(raw, source=str(path), model_info=model_info,
                               robot=0 if robot is None else robot)
    if robot is not None:
        raise ProblemError("--robot", f"{path} is not a Dynobench instance; --robot selects a "
                                      "robot of a multi-robot Dynobench file")
    return parse_problem(raw, source=str(path), model_info=model_info, base=path.parent)
