"""Structured planner results: status, path of edges, cost, counts, seed, cost history."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class Status(enum.Enum):
    """Outcome of solve(); values follow OMPL's PlannerStatus order for the benchmark DB."""
    UNKNOWN = 0
    INVALID_START = 1
    INVALID_GOAL = 2
    TIMEOUT = 4           # budget exhausted with no solution
    APPROXIMATE = 5       # reserved: closest approach only
    EXACT = 6             # a solution reaching the goal region
    CRASH = 7


@dataclass(frozen=True)
class DenseTrajectory:
    """An edge known at its nodes, e.g. an NLP solution on nonlinear dynamics
    (`kinorrt.nlp.solver.NlpEdge`): times t (K,) from 0 to tf, states X (K, n), their derivatives dX
    (K, n) = f(X, U), inputs U (K, m). Between the nodes the state is the cubic Hermite
    interpolant (error O(h^4)) and the input is linear (the NLP's piecewise-linear control)."""
    t: np.ndarray
    X: np.ndarray
    dX: np.ndarray
    U: np.ndarray

    def states(self, t) -> np.ndarray:
        """States (T, n) at times t (T,) in [0, tf]."""
        from scipy.interpolate import CubicHermiteSpline
        return CubicHermiteSpline(self.t, self.X, self.dX, axis=0)(np.asarray(t, dtype=float))

    def inputs(self, t) -> np.ndarray:
        """Inputs (T, m) at times t (T,), linear between the nodes."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([np.interp(t, self.t, self.U[:, j]) for j in range(self.U.shape[1])],
                        axis=1)


@dataclass(frozen=True)
class Edge:
    """One steering segment: from x0 (full state) to x1 (full state) in time tf.

    lam is the costate at tf that generates the control; kind is the steering kind used
    ("fixed", "pff", "pffs"); cost = running cost (tf + control energy); penalty is the PFF
    terminal penalty of the segment if any (reported, not part of the tree cost).
    dense: the edge as solved on the nonlinear dynamics (planner NLP modes), or None when
    the closed form (x0, lam, tf) is the edge; lam is then only the closed form's warm start."""
    x0: np.ndarray
    x1: np.ndarray
    tf: float
    cost: float
    lam: np.ndarray
    kind: str = "fixed"
    penalty: float = 0.0
    dense: DenseTrajectory | None = None


@dataclass
class Result:
    """What solve() returns.

    history: list of (elapsed seconds, nodes, best cost) appended whenever the best cost
    improves (and once at the end). tree_states / tree_parents: the tree for plots
    (parent -1 for the root). counts: named counters (steer_calls, collision_checks,
    rewires, edges_rejected, ...)."""
    status: Status
    planner: str
    seed: int | None
    cost: float                     # math.inf when there is no solution
    path: list[Edge]
    nodes: int
    iterations: int
    elapsed: float
    history: list[tuple[float, int, float]] = field(default_factory=list)
    tree_states: np.ndarray | None = None
    tree_parents: np.ndarray | None = None
    counts: dict[str, int | float] = field(default_factory=dict)
    stopped_by: str = ""            # the limit that ended solve(): iterations, nodes, time,
    #                                 target_cost, stall, time_cap (kinorrt.planners.termination)
    stop_detail: str = ""           # a sentence on it (stall: the dominant rejection cause)

    @property
    def solved(self) -> bool:
        return self.status is Status.EXACT

    @property
    def duration(self) -> float:
        return float(sum(e.tf for e in self.path))
