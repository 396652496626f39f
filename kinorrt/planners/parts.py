"""The interfaces of a planner's parts, and the named results that travel between them.

One loop (`kinorrt.planners.core.Planner`) grows every variant; what differs is a set of
parts, each a small object:

* `SampleSpace` (`kinorrt.planners.sampling`) -- where samples live and how a new node's
  state follows from its parent edge: the sampled subspace (Kino-RRT*, PFF parent edges) or
  the full state (Kinodynamic RRT*, fixed parent edges);
* `ArrivalTime` (`kinorrt.planners.arrival`) -- the arrival times of new edges: optimal
  (global over tf > 0), or the delayed variants' heuristic time with the intermittent
  update;
* `ChooseParent` and `RewireSelect` (`kinorrt.planners.connect`) -- which candidates are
  steered and in what order (exact cost test, certified bound, plain, compiled kernels);
* `EdgeSolver` (`kinorrt.planners.edges`, `kinorrt.planners.nlp`) -- what an accepted edge
  is: the closed form's, or one solved on the nonlinear dynamics.

A new variant is a new part (or a new combination, `kinorrt.planners.core.VARIANTS`), not a
new flag tested in the loop.
"""
from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np


class ParentChoice(NamedTuple):
    """The chosen parent edge: candidate ``index``, its steering ``batch`` and ``row`` in
    it, and the edge solved on f (`kinorrt.nlp.solver.NlpEdge`) when the edges are NLP's."""
    index: int
    batch: Any
    row: int
    nlp_edge: Any = None


class ScoredChoice(NamedTuple):
    """A valid candidate and its total (cost-to-come + edge cost)."""
    choice: ParentChoice
    total: float


class GoalEdge(NamedTuple):
    """A goal edge as stored per node: running cost, terminal penalty, arrival time, costate,
    end state, kind code (-1: the node lies in the goal region, no edge)."""
    cost: float
    penalty: float
    tf: float
    lam: np.ndarray
    xf: np.ndarray
    kind: int


class RewireRows(NamedTuple):
    """Rewire targets (indices into the iteration's candidates); when ``steered``, also their
    fixed-steering batch from the new node (None: no rows), with the goal row last when
    ``goal_row``."""
    sel: np.ndarray
    batch: Any = None
    goal_row: bool = False
    steered: bool = False


class Candidates(NamedTuple):
    """One iteration's Near set: node ids, their states and costs-to-come, the new point
    (full state ``x``, sampled part ``z``) and the sampled distances to it (None when no
    part needs them)."""
    ids: np.ndarray
    x0: np.ndarray
    c0: np.ndarray
    x: np.ndarray
    z: np.ndarray
    dist: np.ndarray | None


class SampleSpace(Protocol):
    full: bool
    parent_kind: str
    parent_rows: np.ndarray

    def sample(self) -> tuple[np.ndarray, np.ndarray]: ...

    def extend(self, x_near, xr, z_near, zr, step: float) -> tuple[np.ndarray, np.ndarray]: ...

    def parent_target(self, x) -> np.ndarray: ...

    def node_state(self, x, batch, row: int) -> np.ndarray: ...


class ArrivalTime(Protocol):
    optimal: bool
    uses_bounds: bool
    on_growth: bool          # whether `grown` does anything (the loop skips the call if not)

    def steer(self, edges, kind: str, x0, target, dist): ...

    def times(self, dist) -> np.ndarray | None: ...

    def grown(self, n: int) -> None: ...

    def finish(self) -> None: ...


class ChooseParent(Protocol):
    needs_dist: bool

    def choose(self, c: Candidates) -> ParentChoice | None: ...


class RewireSelect(Protocol):
    def select(self, c: Candidates, j: int, state, ci: float, goal) -> RewireRows: ...


class EdgeSolver(Protocol):
    def accept_parent(self, kind: str, x0, x, batch, row: int) -> tuple[bool, Any]: ...

    def add_node(self, state, choice: ParentChoice, parent: int, kind: str, x,
                 optimal: bool) -> int: ...

    def rewire(self, goal, i: int, x, others, x_others, batch, k: int, c_others,
               optimal: bool) -> None: ...

    def goal_valid(self, goal, i: int) -> bool: ...

    def goal_added(self, goal, i: int) -> None: ...
