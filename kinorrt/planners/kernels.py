"""ChooseParent and Rewire of `kinorrt.planners.core` in single C calls: the planner's side
of `kinorrt.kernels.ChooseCall` and `kinorrt.kernels.RewireCall`.

`ChooseKernel` runs `kinorrt.planners.connect._choose_exact` (exact test, estimate order,
growing steering batches, edge checks) in ``kr_choose``, or for the delayed variants
`choose_parent`'s heuristic-time batch in ``kr_choose_at``; `RewireKernel` runs Rewire's
candidate selection and its fixed-steering batch in ``kr_rewire`` / ``kr_rewire_at``. This
module decides when they apply (compiled steering without NLP edges, where the kernels are
enabled), hands them their collaborators explicitly -- the `CompiledSteering` model's batch
loops, the `ExactCost` bound's exact kernel, the `EdgeKernel` and, for the edges it leaves
undecided, the closed-form edge solver (`kinorrt.planners.edges.ClosedFormEdges.poly_valid`) --
and adds the counts they gather in C (`flush`, by name) to the planner's and its checker's
count tables. The trees and counts equal the numpy path's (tests/kernels/test_kernels.py).
"""
from __future__ import annotations

import numpy as np

from kinorrt.kernels import ChooseCall, EdgeKernel, ExactKernel, RewireCall, enabled, library
from kinorrt.kernels.layout import NOUT_MAX
from kinorrt.planners.connect import CHUNK
from kinorrt.planners.counts import Count
from kinorrt.planners.exact import SAFETY, ExactCost
from kinorrt.steering.protocol import CompiledSteering, SteerKind

STEER_OUTPUTS = ("tf", "cost", "running", "penalty", "lam", "xf")    # <kind>_opt
COST_OUTPUTS = STEER_OUTPUTS[1:]                                        # <kind>_cost
# the kernels' counts (kinorrt.kernels.layout.COUNTS) -> the planner's and the checker's
PLANNER_COUNTS = {"C_STEER": ("steer_calls",), "C_CAND": ("candidates",),
                  "C_CHECK": ("collision_checks",), "C_REJ_KERNEL": ("edges_rejected",),
                  "C_REJ_CB": ("edges_rejected",), "C_REJ_DOMAIN": ("edges_rejected",),
                  "C_REJ_STATE": ("edges_rejected",), "C_REJ_INPUT": ("edges_rejected",),
                  "C_PRUNED": ("bound_pruned",), "C_KERNEL": (), "C_NAN": ("nan_costs",)}
CHECKER_COUNTS = {"C_KERNEL": "checks", "C_REJ_KERNEL": "rejected_obstacle",
                  "C_REJ_DOMAIN": "rejected_domain", "C_REJ_STATE": "rejected_state_bound",
                  "C_REJ_INPUT": "rejected_input_bound"}


def _batch_fn(model, name: str, outputs: tuple):
    """(address, output widths) of the model's compiled ``kr_batch_<name>`` when its
    outputs begin with ``outputs`` (at most NOUT_MAX outputs), else None (also when the
    model is not a `CompiledSteering`)."""
    if not isinstance(model, CompiledSteering):
        return None
    found = model.batch_function(name)
    if found is None:
        return None
    sig = model.manifest["functions"][name]
    if tuple(o[0] for o in sig["outputs"][:len(outputs)]) != outputs or \
            len(sig["outputs"]) > NOUT_MAX:
        return None
    return found


def _parts(model, kind: str, bound, delayed: bool):
    """(exact kernel, (steering address, widths)) of a kernel for ``kind``: ``delayed``, no
    exact kernel and ``kr_batch_<kind>_cost``; else the exact kernel of ``bound`` (an
    `ExactCost`) and ``kr_batch_<kind>_opt``. None when something is missing."""
    if delayed:
        exact, steer = None, _batch_fn(model, f"{kind}_cost", COST_OUTPUTS)
    else:
        exact = bound.kernel if isinstance(bound, ExactCost) else None
        if exact is None:
            return None
        steer = _batch_fn(model, f"{kind}_opt", STEER_OUTPUTS)
    return None if steer is None else (exact, steer)


def _flush(counts: dict, planner_counts: dict, checker_counts: dict) -> None:
    """Add the counts a kernel gathered in C (by name) to the planner's and its checker's."""
    c, cc = planner_counts, checker_counts
    for name, value in counts.items():
        for k in PLANNER_COUNTS[name]:
            c[k] += value
        if name in CHECKER_COUNTS:
            cc[CHECKER_COUNTS[name]] += value


class ChooseKernel:
    """ChooseParent in one C call. Non-delayed (``kr_choose``):
    `kinorrt.planners.connect._choose_exact`'s exact test, estimate order and growing
    steering batches (the model's compiled ``kr_batch_<kind>_opt``); delayed
    (``kr_choose_at``): every candidate at its heuristic arrival time (``<kind>_cost``), in
    increasing total. Edges are checked by `EdgeKernel`, with ``edges.poly_valid`` (the
    closed-form edge solver's `EdgeChecker.poly_valid`) called back for undecided ones. Same
    parent, same counts as the numpy path."""

    def __init__(self, lib, model, kind, exact: ExactKernel | None, edge: EdgeKernel, steer,
                 edges, counts: dict, checker_counts: dict):
        self.edges, self.counts, self.checker_counts = edges, counts, checker_counts
        self.delayed = exact is None
        self.n = n = model.n
        tw = n if kind == "fixed" else len(model.sampled)
        address, widths = steer
        self._call = ChooseCall(lib, exact, edge, address, widths, n, tw, self._undecided)
        self._chunk, self._safety = CHUNK, SAFETY

    @classmethod
    def build(cls, model, kind, bound, delayed: bool, edges, edge_kernel, counts: dict,
              checker_counts: dict):
        """The ChooseParent kernel for ``kind`` on a `CompiledSteering` ``model`` with an
        `EdgeKernel`, the closed-form edge solver ``edges`` (no NLP edges) and, non-delayed,
        the `ExactCost` ``bound`` (the exact test) or, ``delayed``, the heuristic arrival
        times; else None."""
        if edge_kernel is None:
            return None
        parts = _parts(model, kind, bound, delayed)
        lib = library() if parts is not None else None
        return None if lib is None else cls(lib, model, kind, parts[0], edge_kernel, parts[1],
                                            edges, counts, checker_counts)

    def _undecided(self, x0, lam, tf):
        return self.edges.poly_valid(x0, lam, tf)

    def flush(self):
        """Add the counts gathered in C since the last flush to the planner's and checker's."""
        _flush(self._call.counts.take(), self.counts, self.checker_counts)

    def choose(self, x0, target, c0, tf=None):
        """(candidate index, the chosen edge as a one-row batch, 0, None), or None; the
        delayed kernel takes the candidates' arrival times ``tf``. The counts gather in C
        until `flush`."""
        try:
            found = self._call.choose(x0, target, c0, self._chunk, self._safety, tf)
        except BaseException:
            self.flush()
            raise
        if found is None:
            return None
        j, o = found
        n = self.n                                  # the chosen edge as a one-row batch
        return j, _Batch(o[0:1], o[1:2], o[2:3], o[3:4], o[4:4 + n].reshape(1, n),
                         o[4 + n:4 + 2 * n].reshape(1, n)), 0, None


class RewireKernel:
    """Rewire's candidates (nodes dearer than the new one; non-delayed: then the exact
    test) and their fixed-steering batch from the new node, goal row last, in one C call:
    ``kr_rewire`` (optimal arrival times, ``fixed_opt``) or, delayed, ``kr_rewire_at``
    (heuristic arrival times, ``fixed_cost``)."""

    def __init__(self, lib, model, exact: ExactKernel | None, steer, counts: dict,
                 checker_counts: dict):
        self.counts, self.checker_counts = counts, checker_counts
        self.delayed = exact is None
        address, widths = steer
        self._call = RewireCall(lib, exact, address, widths, model.n)

    @classmethod
    def build(cls, model, bound, delayed: bool, counts: dict, checker_counts: dict):
        """The Rewire kernel on a `CompiledSteering` ``model``'s fixed steering (no NLP
        edges) with the exact test of the `ExactCost` ``bound`` (non-delayed) or the
        heuristic times (``delayed``), or None."""
        if not enabled():
            return None
        parts = _parts(model, SteerKind.FIXED, bound, delayed)
        lib = library() if parts is not None else None
        return None if lib is None else cls(lib, model, *parts, counts, checker_counts)

    def flush(self):
        """Add the counts gathered in C since the last flush to the planner's."""
        _flush(self._call.counts.take(), self.counts, self.checker_counts)

    def rewire(self, x0, start, c0, ci, j, goal, small=0, safety=0.0, dist=None, speed=1.0,
               min_tf=0.0, goal_dist=0.0):
        """(indices of the Rewire candidates among the rows of x0, their fixed-steering
        batch from ``start`` with the goal's row last when ``goal`` is not None, or None
        when there are no rows); the arguments as `kinorrt.kernels.RewireCall.rewire`'s."""
        try:
            sel, out = self._call.rewire(x0, start, c0, ci, j, goal, small, safety, dist,
                                         speed, min_tf, goal_dist)
        except BaseException:
            self.flush()
            raise
        if out is None:
            return sel, None
        b = _Batch(*out)
        nan = int(np.count_nonzero(np.isnan(b.cost)))
        if nan:
            self.counts[Count.NAN_COSTS] += nan
        return sel, b


class _Batch:
    """Steering results of K rows, with the fields of `kinorrt.steering.model.SteerBatch`."""
    __slots__ = ("tf", "cost", "running", "penalty", "lam", "xf")

    def __init__(self, tf, cost, running, penalty, lam, xf):
        self.tf, self.cost, self.running, self.penalty, self.lam, self.xf = \
            tf, cost, running, penalty, lam, xf

    def __len__(self) -> int:
        return self.tf.shape[0]
