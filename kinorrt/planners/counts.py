"""The planners' counters, declared once.

`Count` names every counter a planner keeps in ``planner.counts`` (and so in
``Result.counts``): a namespace of plain string constants (``Count.REWIRES == "rewires"``;
not an `enum.Enum`, whose member lookup costs about 0.2 us in Python 3.11, several times per
iteration of the hot loop), with the groups `PLANNER_COUNTS`, `NLP_COUNTS` and
`ANYTIME_COUNTS` listing every name once. `new_counts` makes the dict of a
planner (the NLP counters only with NLP edges). The compiled kernels gather their own counts
in C (the C_* enum of ``kinorrt/kernels/csrc``); `kinorrt.planners.kernels` adds them to
these names.
"""
from __future__ import annotations


class Count:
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
    NAN_COSTS = "nan_costs"                # steered rows whose cost is NaN (rejected)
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
    # the converging planner (`kinorrt.planners.informed`)
    INFORMED_REJECTED = "informed_rejected"  # samples outside the informed set
    INFORMED_EXHAUSTED = "informed_exhausted"  # draws that found no informed sample
    BNB_PRUNED = "bnb_pruned"              # parent candidates cut by branch and bound
    BNB_REWIRE = "bnb_rewire"              # rewire targets cut by branch and bound
    REFINE_RUNS = "refine_runs"            # route refinements of improved solutions
    REFINE_KEPT = "refine_kept"            # ... valid and cheaper
    REFINE_OTHER = "refine_other"          # refinements of another route than the best's
    REFINE_NODES = "refine_nodes"          # refined states fed back into the tree
    REFINE_FINER = "refine_finer"          # finer transcriptions taken up
    REFINE_SECONDS = "refine_seconds"      # float
    # the delayed variants' optional fallback (``PlannerSettings.fallback``)
    FALLBACK_PARENTS = "fallback_parents"  # parents found at optimal times, none at heuristic


_ALL = tuple(v for k, v in vars(Count).items() if k.isupper())
PLANNER_COUNTS = _ALL[:_ALL.index(Count.NLP_SOLVES)]
NLP_COUNTS = _ALL[_ALL.index(Count.NLP_SOLVES):_ALL.index(Count.INFORMED_REJECTED)]
ANYTIME_COUNTS = _ALL[_ALL.index(Count.INFORMED_REJECTED):_ALL.index(Count.REFINE_SECONDS) + 1]
FALLBACK_COUNTS = (Count.FALLBACK_PARENTS,)
FLOAT_COUNTS = (Count.NLP_SECONDS, Count.REFINE_SECONDS)


def new_counts(nlp: bool = False, anytime: bool = False,
               fallback: bool = False) -> dict[str, int | float]:
    """Zeroed counters of a planner, keyed by the plain names: the planner's, then the NLP
    edges' (``nlp``), the converging planner's (``anytime``) and the delayed fallback's."""
    groups = PLANNER_COUNTS + (NLP_COUNTS if nlp else ()) + \
        (ANYTIME_COUNTS if anytime else ()) + (FALLBACK_COUNTS if fallback else ())
    return {c: 0.0 if c in FLOAT_COUNTS else 0 for c in groups}
