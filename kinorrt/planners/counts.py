"""The planners' counters, declared once.

`Count` names every counter a planner keeps in ``planner.counts`` (and so in
``Result.counts``): a `str` enum, so ``counts[Count.REWIRES]`` and ``counts["rewires"]`` are
the same entry and the dict's keys stay plain strings. `new_counts` makes the dict of a
planner (the NLP counters only with NLP edges). The compiled kernels gather their own counts
in C (the C_* enum of ``kinorrt/kernels/csrc``); `kinorrt.planners.kernels` adds them to
these names.
"""
from __future__ import annotations

from enum import Enum


class Count(str, Enum):
    STEER_CALLS = "steer_calls"            # batched steering calls
    CANDIDATES = "candidates"              # rows steered in them
    COLLISION_CHECKS = "collision_checks"  # edge checks (collision and bounds)
    EDGES_REJECTED = "edges_rejected"      # ... that failed
    REWIRES = "rewires"
    BOUND_PRUNED = "bound_pruned"          # candidates the cost tests left unsteered
    SAMPLES_REJECTED = "samples_rejected"  # new points in collision
    NO_PARENT = "no_parent"                # iterations with no valid parent edge
    UPDATES = "updates"                    # delayed updates run
    UPDATE_REPLACED = "update_replaced"    # ... edges replaced by the optimal-time edge
    UPDATE_KEPT = "update_kept"            # ... optimal-time edges invalid, old one kept
    GOAL_CHECKS = "goal_checks"            # goal edges checked
    # NLP edges (`kinorrt.planners.nlp`)
    NLP_SOLVES = "nlp_solves"
    NLP_FAILURES = "nlp_failures"          # ipopt did not converge
    NLP_UNVERIFIED = "nlp_unverified"      # scipy under f disagrees with the NLP nodes
    NLP_INVALID = "nlp_invalid"            # collision or bounds on dense samples
    NLP_REJECTED = "nlp_rejected"          # dropped for any of these three reasons
    NLP_NOT_BETTER = "nlp_not_better"      # converged but no improvement
    NLP_COLD = "nlp_cold"                  # solved without a closed-form warm start
    NLP_ITERATIONS = "nlp_iterations"
    NLP_SECONDS = "nlp_seconds"            # float

    __str__ = str.__str__
    __format__ = str.__format__


PLANNER_COUNTS = tuple(c for c in Count if not c.value.startswith("nlp_"))
NLP_COUNTS = tuple(c for c in Count if c.value.startswith("nlp_"))


def new_counts(nlp: bool = False) -> dict[str, int | float]:
    """Zeroed counters of a planner, keyed by the plain names."""
    counts: dict[str, int | float] = {c.value: 0 for c in PLANNER_COUNTS}
    if nlp:
        counts.update({c.value: 0 for c in NLP_COUNTS})
        counts[Count.NLP_SECONDS.value] = 0.0
    return counts
