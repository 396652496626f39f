"""Planner settings and budgets: frozen, validated dataclasses with documented defaults."""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, fields

from kinorrt.errors import SettingsError, checked_table

PAPER_PLANNERS = ("kino", "kinodynamic", "kino-delayed", "kinodynamic-delayed")
PLANNERS = PAPER_PLANNERS + ("kino-informed",)     # the converging planner (issue 14)


@dataclass(frozen=True)
class PlannerSettings:
    """Tuning of all four planners (paper defaults for the 2-D double integrator).

    step: Shrink length in the sampled subspace (paper: 4 for DI and quadrotor, 5 for 3-D DI).
    radius: constant Near radius in the sampled subspace (paper: 3, 4, 5).
    shrinking_radius: if true, radius = min(radius, gamma * (log n / n) ** (1 / d)).
    gamma: constant of the shrinking radius (paper: 60).
    goal_bias: probability of sampling the goal's sampled part instead of a uniform sample.
    avg_speed: the delayed variants' heuristic arrival time is distance / avg_speed.
    update_every: the delayed variants re-solve every edge at its optimal time every N nodes.
    fallback: the delayed variants steer the ChooseParent candidates at their optimal arrival
        times when none is valid at the heuristic times (an edge too fast for a state or
        input bound); off by default (the paper's variants).
    """
    step: float = 4.0
    radius: float = 3.0
    shrinking_radius: bool = False
    gamma: float = 60.0
    goal_bias: float = 0.0
    avg_speed: float = 1.0
    update_every: int = 500
    fallback: bool = False

    def __post_init__(self):
        for f in ("step", "radius", "gamma", "avg_speed"):
            v = getattr(self, f)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0 \
                    or not math.isfinite(v):
                raise SettingsError(f"planner.{f}", f"expected a positive number, got {v!r}")
        if not (isinstance(self.goal_bias, (int, float)) and 0 <= self.goal_bias < 1):
            raise SettingsError("planner.goal_bias", f"expected a number in [0, 1), got "
                                                    f"{self.goal_bias!r}")
        if not isinstance(self.update_every, int) or isinstance(self.update_every, bool) \
                or self.update_every < 1:
            raise SettingsError("planner.update_every", f"expected a positive integer, got "
                                                       f"{self.update_every!r}")
        for f in ("shrinking_radius", "fallback"):
            if not isinstance(getattr(self, f), bool):
                raise SettingsError(f"planner.{f}", "expected true or false")

    @classmethod
    def from_dict(cls, raw: dict, field: str = "planner") -> "PlannerSettings":
        return cls(**checked_table(raw, field, {f.name for f in fields(cls)},
                                   error=SettingsError))


DEFAULT_STALL = 5000          # iterations without a new node that end a solve
DEFAULT_TIME_CAP = 3600.0     # seconds: the wall-clock cap of a solve unless lifted
# Budget.clock: what a time budget, the elapsed time and the progress / history times count.
# "wall": time.perf_counter; "cpu": the process's CPU time (time.process_time, all its
# threads; CLOCK_PROCESS_CPUTIME_ID in the C++ OMPL peers), which on a shared, loaded machine
# gives every planner the same amount of computation whatever else runs.
CLOCKS = {"wall": _time.perf_counter, "cpu": _time.process_time}


@dataclass(frozen=True)
class Budget:
    """When solve() stops: the first limit reached. At least one must be given.

    iterations: sampling iterations; nodes: tree size; time: seconds of `clock`;
    target_cost: stop as soon as a solution of at most this cost is found.
    Iteration and node budgets are deterministic for a given seed; time is not.
    clock: "wall" (default) or "cpu" (process CPU time, see CLOCKS): what ``time``, the
    Result's elapsed and history times and the campaigns' progress times count. The stall
    and time_cap guards are unaffected (time_cap stays wall-clock).

    Two guards make every solve end even when its budget cannot be reached (a tree stuck at
    its root never reaches a node budget): stall, stop after this many consecutive
    iterations without a new node (None: never); time_cap, a wall-clock cap in seconds
    (None: none). `Result.stopped_by` says which limit ended the run
    (`kinorrt.planners.termination`).
    """
    iterations: int | None = None
    nodes: int | None = None
    time: float | None = None
    target_cost: float | None = None
    stall: int | None = DEFAULT_STALL
    time_cap: float | None = DEFAULT_TIME_CAP
    clock: str = "wall"

    def __post_init__(self):
        if not isinstance(self.clock, str) or self.clock not in CLOCKS:
            raise SettingsError("Budget.clock", f"expected one of {sorted(CLOCKS)}, got "
                                                f"{self.clock!r}")
        if all(v is None for v in (self.iterations, self.nodes, self.time, self.target_cost)):
            raise SettingsError("Budget", "give at least one of iterations, nodes, time, "
                                          "target_cost")
        for f in ("iterations", "nodes"):
            v = getattr(self, f)
            if v is not None and (not isinstance(v, int) or v < 1):
                raise SettingsError(f"Budget.{f}", f"expected a positive integer, got {v!r}")
        if self.time is not None and not self.time > 0:
            raise SettingsError("Budget.time", f"expected positive seconds, got {self.time!r}")
        if self.stall is not None and (not isinstance(self.stall, int)
                                       or isinstance(self.stall, bool) or self.stall < 1):
            raise SettingsError("Budget.stall", f"expected a positive integer or None, got "
                                                f"{self.stall!r}")
        if self.time_cap is not None and not (isinstance(self.time_cap, (int, float))
                                              and self.time_cap > 0):
            raise SettingsError("Budget.time_cap", f"expected positive seconds or None, got "
                                                   f"{self.time_cap!r}")

    @property
    def now(self):
        """The clock function of `clock` (seconds, arbitrary origin)."""
        return CLOCKS[self.clock]
