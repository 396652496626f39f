"""The validated problem types (`Goal`, `Problem`) and the checks that both readers of problem
files (`kinorrt.problem.load`, `kinorrt.problem.dynobench`) share: the model's description
(`model_info_for`) and the start / goal checks (`check_endpoints`)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinorrt.errors import KinorrtError, ProblemError
from kinorrt.settings import PlannerSettings
from kinorrt.steering.model import load_model


def _frozen(a, shape_len: int | None, field: str, dtype=float) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    if arr.ndim != 1 or (shape_len is not None and arr.shape[0] != shape_len):
        want = f"({shape_len},)" if shape_len is not None else "a vector"
        raise ProblemError(field, f"expected shape {want}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Goal:
    """Goal region: |x_i - state_i| <= tolerance_i (0 = exact, inf = free component), and,
    with radius > 0, the Euclidean ball ||x[ball] - state[ball]|| <= radius on the position
    components `ball` (whose tolerances are then the radius: the ball's bounding box)."""
    state: np.ndarray
    tolerance: np.ndarray
    radius: float = 0.0
    ball: tuple = ()

    def __post_init__(self):
        state = _frozen(self.state, None, "goal.state")
        tol = _frozen(self.tolerance, state.shape[0], "goal.tolerance")
        if not np.all(np.isfinite(state)):
            raise ProblemError("goal.state", "expected finite numbers")
        if np.any(np.isnan(tol)) or np.any(tol < 0):
            raise ProblemError("goal.tolerance", f"expected numbers >= 0 or 'inf', got {tol}")
        r = float(self.radius)
        if not (math.isfinite(r) and r >= 0):
            raise ProblemError("goal.radius", f"expected a finite number >= 0, got {self.radius!r}")
        ball = tuple(int(i) for i in self.ball)
        if r > 0 and (not ball or any(not 0 <= i < state.shape[0] for i in ball)):
            raise ProblemError("goal.radius", "expected the position components of the ball")
        if r > 0:
            tol = tol.copy()
            tol[list(ball)] = r
            tol.setflags(write=False)
        object.__setattr__(self, "state", state)
        object.__setattr__(self, "tolerance", tol)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "ball", ball if r > 0 else ())

    @property
    def free(self) -> np.ndarray:
        """Indices of the free (unconstrained) goal components."""
        return np.flatnonzero(np.isinf(self.tolerance))

    def contains(self, x) -> bool:
        """Whether the full state x lies in the goal region."""
        x = np.asarray(x, float)
        d = np.abs(x - self.state)
        inside = bool(np.all((d <= self.tolerance) | np.isinf(self.tolerance)))
        if inside and self.radius > 0:
            b = list(self.ball)
            inside = float(np.linalg.norm(x[b] - self.state[b])) <= self.radius
        return inside


@dataclass(frozen=True, eq=False)
class Problem:
    """A validated planning problem (arrays are read-only).

    world: a `kinorrt.world.geometry.World`; position: state indices of the world's d coordinates;
    sample_lower/upper: full-state sampling box; state/input bounds may hold +-inf;
    source: where it was read from (file path, or "" when built in code)."""
    name: str
    model: str
    world: Any
    start: np.ndarray
    goal: Goal
    sample_lower: np.ndarray
    sample_upper: np.ndarray
    position: np.ndarray
    planner: PlannerSettings
    state_lower: np.ndarray
    state_upper: np.ndarray
    input_lower: np.ndarray
    input_upper: np.ndarray
    source: str = ""

    def __post_init__(self):
        start = _frozen(self.start, None, "start")
        n = start.shape[0]
        if not isinstance(self.goal, Goal):
            raise ProblemError("goal", f"expected a Goal, got {type(self.goal).__name__}")
        if self.goal.state.shape[0] != n:
            raise ProblemError("goal.state", f"expected {n} numbers (the start has {n}), got "
                                             f"{self.goal.state.shape[0]}")
        for f in ("sample_lower", "sample_upper", "state_lower", "state_upper"):
            object.__setattr__(self, f, _frozen(getattr(self, f), n, f))
        object.__setattr__(self, "input_lower", _frozen(self.input_lower, None, "input_lower"))
        object.__setattr__(self, "input_upper", _frozen(self.input_upper,
                                                        self.input_lower.shape[0], "input_upper"))
        pos = _frozen(self.position, getattr(self.world, "dim", None), "position", dtype=int)
        if len(set(pos.tolist())) != len(pos) or np.any(pos < 0) or np.any(pos >= n):
            raise ProblemError("position", f"expected distinct indices in 0..{n - 1}, got "
                                           f"{pos.tolist()}")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "position", pos)
        if not np.all(np.isfinite(start)):
            raise ProblemError("start", "expected finite numbers")
        if not (np.all(np.isfinite(self.sample_lower)) and np.all(np.isfinite(self.sample_upper))
                and np.all(self.sample_lower <= self.sample_upper)):
            raise ProblemError("sampling", "expected finite lower <= upper for every component, "
                                           f"got {self.sample_lower} / {self.sample_upper}")
        for lo, hi in (("state_lower", "state_upper"), ("input_lower", "input_upper")):
            if np.any(getattr(self, lo) > getattr(self, hi)) or \
                    np.any(np.isnan(getattr(self, lo))) or np.any(np.isnan(getattr(self, hi))):
                raise ProblemError(f"bounds.{lo}", f"lower bound exceeds upper bound {hi}")
        if not isinstance(self.planner, PlannerSettings):
            raise ProblemError("planner", "expected PlannerSettings")

    @property
    def n(self) -> int:
        return int(self.start.shape[0])

    @property
    def m(self) -> int:
        return int(self.input_lower.shape[0])


def _load_model(name: str):
    return load_model(name)


def model_info_for(name: str, model_info=None):
    """The model's description (.n, .m, .sampled, .free, .state_names, optional .bounds)."""
    if model_info is not None:
        return model_info
    try:
        return _load_model(name)
    except (KinorrtError, FileNotFoundError, KeyError, ValueError) as exc:
        raise ProblemError("model", f"cannot load model {name!r}: {exc}") from None


def check_endpoints(world, position, start, goal: Goal, state_lo, state_hi, names,
                    fields=("start", "goal.state")) -> None:
    """Start and goal inside the domain, collision-free, and within the state bounds."""
    lower, upper = np.asarray(world.lower, float), np.asarray(world.upper, float)
    for field, x in zip(fields, (start, goal.state)):
        p = x[position]
        if np.any(p < lower) or np.any(p > upper):
            raise ProblemError(field, f"position {p.tolist()} is outside the domain "
                                      f"[{lower.tolist()}, {upper.tolist()}]")
        if not world.point_free(p):
            raise ProblemError(field, f"position {p.tolist()} is in collision with an obstacle "
                                      f"(robot radius {world.robot_radius})")
        out = [names[i] for i in range(len(x)) if not state_lo[i] <= x[i] <= state_hi[i]]
        if out:
            raise ProblemError(field, f"component(s) {out} outside the state bounds")
