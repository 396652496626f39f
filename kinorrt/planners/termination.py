"""When a solve ends, and why: the budget's limits plus two guards every solve can reach.

A node budget alone may never be reached (a tree whose every candidate edge is rejected stays
at its root), so besides ``iterations``, ``nodes``, ``time`` and ``target_cost`` a solve also
stops after ``Budget.stall`` consecutive iterations without a new node (naming the rejection
cause that grew most meanwhile) and at the wall-clock cap ``Budget.time_cap`` (which does
not apply when the budget has its own ``time``). `Termination.check` is called once per
iteration by the solve loop; `Termination.annotate` writes ``stopped_by`` and
``stop_detail`` into the Result.
"""
from __future__ import annotations

import dataclasses
import math
import time

from kinorrt.settings import Budget

# rejection counters (planner counts, and the edge checker's with a "checker_" prefix) and
# how a message names them
CAUSES = {
    "checker_rejected_obstacle": "edge in collision",
    "checker_rejected_domain": "edge leaves the domain",
    "checker_rejected_state_bound": "edge violates the state bounds",
    "checker_rejected_input_bound": "edge violates the input bounds",
    "samples_rejected": "sample rejected (in collision or out of bounds)",
    "no_parent": "no feasible parent in reach",
    "bound_pruned": "candidate pruned by the cost bound",
    "edges_rejected": "edge rejected",
    "informed_rejected": "sample outside the informed set",
}
REASONS = {
    "iterations": "the iteration budget",
    "nodes": "the node budget",
    "time": "the time budget",
    "target_cost": "the target cost was reached",
    "stall": "no progress",
    "time_cap": "the wall-clock cap (Budget.time_cap; lift it with a time budget or "
                "--time-cap)",
}


# The stall's rejection causes are counted from this many iterations after the last new node
# (reading the counters at every new node cost 5% of a solve): the dominant cause over the
# rest of the stall window.
SNAPSHOT_AFTER = 64
FREE_RUN = 256         # iterations that add no node run without a check at most (free_run)
TIMED_RUN = 16         # ... under a deadline


def rejection_counts(planner) -> dict[str, float]:
    """The rejection counters of a planner now (planner counts and its checker's)."""
    out = {k: planner.counts.get(k, 0) for k in CAUSES if not k.startswith("checker_")}
    for k, v in planner.checker.counts.items():
        if f"checker_{k}" in CAUSES:
            out[f"checker_{k}"] = v
    return out


class Termination:
    """The limits of one solve() call, started at time t0 of the budget's clock
    (`Budget.now`); the time cap is wall-clock whatever the clock."""

    def __init__(self, budget: Budget, planner, t0: float):
        self.planner = planner
        self.it_limit, self.node_limit = budget.iterations, budget.nodes
        self.now = budget.now
        self.deadline = t0 + budget.time if budget.time is not None else math.inf
        self.cap = time.perf_counter() + budget.time_cap \
            if budget.time_cap is not None and budget.time is None else math.inf
        self.target = budget.target_cost if budget.target_cost is not None else -math.inf
        self.stall = budget.stall
        self.reason = ""
        self._nodes, self._since = planner.tree.n, 0
        self._counts = rejection_counts(planner)
        # free_run: no limit that idle iterations approach (the wall-clock guard time_cap
        # may be overshot by one run, a few milliseconds)
        self._plain = self.it_limit is None and self.stall is None and \
            self.deadline == math.inf

    def check(self, it: int) -> bool:
        """Whether the solve stops before iteration it (0-based count of this call's)."""
        p = self.planner
        n = p.tree.n
        if n != self._nodes:
            self._nodes, self._since, self._counts = n, it, None
        if self._counts is None and self.stall is not None \
                and it - self._since >= min(SNAPSHOT_AFTER, self.stall // 2):
            self._counts = rejection_counts(p)   # baseline of the stall's rejection causes
        if self.it_limit is not None and it >= self.it_limit:
            self.reason = "iterations"
        elif self.node_limit is not None and n >= self.node_limit:
            self.reason = "nodes"
        elif p.goal.best_cost <= self.target:
            self.reason = "target_cost"
        elif self.stall is not None and it - self._since >= self.stall:
            self.reason = "stall"
        elif self.deadline < math.inf and self.now() >= self.deadline:
            self.reason = "time"
        elif self.cap < math.inf and time.perf_counter() >= self.cap:
            self.reason = "time_cap"
        return bool(self.reason)

    def free_run(self, it: int, every: int = 0) -> int:
        """How many iterations from it may run with no `check` between them when none of
        them adds a node (then the tree, the best cost and so every limit but the
        iteration count, the stall count and the clock stay as they are): up to the
        iteration limit, the stall limit and its snapshot of the rejection counts, the next
        multiple of ``every`` (progress reports; 0: none), FREE_RUN, and TIMED_RUN with a
        deadline (a run overshoots it by at most that many idle iterations, the wall-clock
        guard ``time_cap`` by at most one run)."""
        if self._plain:
            return min(FREE_RUN, every - it % every) if every else FREE_RUN
        run = FREE_RUN
        if self.it_limit is not None:
            run = min(run, self.it_limit - it)
        if self.stall is not None:
            since = it - self._since if self.planner.tree.n == self._nodes else 0
            run = min(run, self.stall - since)
            snap = min(SNAPSHOT_AFTER, self.stall // 2) - since
            if self._counts is None and snap > 0:
                run = min(run, snap)
        if every:
            run = min(run, every - it % every)
        if self.deadline < math.inf:
            run = min(run, TIMED_RUN)
        return max(run, 1)

    def detail(self) -> str:
        """A sentence on what ended the run (for stall: the dominant rejection cause)."""
        if self.reason != "stall":
            return REASONS.get(self.reason, self.reason)
        now = rejection_counts(self.planner)
        base = self._counts or {}
        grown = {k: now.get(k, 0) - base.get(k, 0) for k in now}
        if any(grown[k] > 0 for k in grown if k.startswith("checker_")):
            grown.pop("edges_rejected", None)       # the sum of the checker's causes
        top = sorted((k for k in grown if grown[k] > 0), key=lambda k: (-grown[k], k))[:3]
        text = f"no progress: {self.stall} iterations without a new node"
        if top:
            text += f"; dominant rejection cause: {CAUSES[top[0]]} ({top[0]} " \
                    f"{int(grown[top[0]])})"
            if len(top) > 1:
                text += ", then " + ", ".join(f"{CAUSES[k]} ({k} {int(grown[k])})"
                                              for k in top[1:])
        return text

    def annotate(self, result):
        """The Result with stopped_by / stop_detail filled in."""
        return dataclasses.replace(result, stopped_by=self.reason, stop_detail=self.detail())
