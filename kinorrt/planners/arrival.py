"""Arrival-time policies of new edges (`kinorrt.planners.parts.ArrivalTime`).

* `OptimalArrival` -- every edge is steered at its optimal arrival time (global over tf > 0);
  the ChooseParent and Rewire cost tests apply.
* `HeuristicArrival` -- the paper's delayed variants (section IV-A): edges are grown at the
  heuristic arrival time ``tf = max(|dz| / avg_speed, MIN_TF)`` (distance in the sampled
  subspace, `model.cost_at`, no root finding) and marked not optimal; every ``update_every``
  nodes, and once at the end of `solve`, `kinorrt.planners.update.DelayedUpdate` re-solves
  them at their optimal times. Fixed-time evaluations cost less than the cost tests, so
  those are not used (``uses_bounds`` False). Under speed bounds the heuristic speed is
  lowered by `bounded_speed` (issue 14: with |v| <= 1 and avg_speed 1.5 nearly every
  heuristic edge broke the bound and the tree never left the root).
"""
from __future__ import annotations

import numpy as np

MIN_TF = 1e-6          # floor of the heuristic arrival time (coincident points)
PEAK = 1.5             # peak / mean speed of the rest-to-rest minimum-energy edge (cubic)


def bounded_speed(avg_speed: float, A, position, state_lower, state_upper) -> float:
    """The heuristic mean speed under state bounds: ``avg_speed``, lowered to
    ``vmax / PEAK`` where vmax is the smallest bound on a velocity component (a component
    whose value drives a position's rate through A): a minimum-energy edge between states at
    rest peaks at PEAK times its mean speed, so at the heuristic time
    ``|dz| / speed`` it keeps |v| <= vmax. Unbounded velocities: ``avg_speed`` unchanged."""
    A = np.asarray(A, float)
    lo, hi = np.asarray(state_lower, float), np.asarray(state_upper, float)
    vmax = np.inf
    for p in np.asarray(position, int):
        for k in np.flatnonzero(A[p]):
            if k != p:
                vmax = min(vmax, -lo[k], hi[k])
    if not (np.isfinite(vmax) and vmax > 0):
        return float(avg_speed)
    return min(float(avg_speed), float(vmax) / PEAK)


class OptimalArrival:
    optimal = True
    uses_bounds = True
    on_growth = False

    def steer(self, edges, kind, x0, target, dist):
        return edges.steer(kind, x0, target)

    def times(self, dist):
        return None

    def grown(self, n: int) -> None:
        pass

    def finish(self) -> None:
        pass


class HeuristicArrival:
    optimal = False
    uses_bounds = False
    on_growth = True

    def __init__(self, avg_speed: float, update_every: int, update):
        self.speed = float(avg_speed)
        self.every = int(update_every)
        self.update = update

    def times(self, dist):
        """The heuristic arrival times of edges spanning sampled distances ``dist``."""
        return np.maximum(dist / self.speed, MIN_TF)

    def time(self, dist: float) -> float:
        return max(dist / self.speed, MIN_TF)

    def steer(self, edges, kind, x0, target, dist):
        return edges.steer_at(kind, x0, target, self.times(dist))

    def grown(self, n: int) -> None:
        if n % self.every == 0:
            self.update.run()

    def finish(self) -> None:
        self.update.run()
