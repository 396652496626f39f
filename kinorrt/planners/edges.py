"""The closed-form edge solver: batched steering, the edge check, and how accepted edges
enter the tree (`kinorrt.planners.parts.EdgeSolver`).

Edges are checked exactly with ``checker.poly_valid(*model.poly(x0, lam, tf), tf)`` for
nilpotent models (through `kinorrt.kernels.EdgeKernel` when it is enabled), else by
`kinorrt.world.linear.CertifiedSampling` (in C: `kinorrt.kernels.CertKernel`, where the
kernels are enabled): samples of the edge on a coarse grid,
each covering a neighbourhood whose margins are proven from the state-costate system, halved
where a margin touches an obstacle or a bound, so an accepted edge is valid. A model with
unstable modes (``two_sided``) is evaluated from both ends of the edge
(`Model.trajectory_ends`, given the edge's full final state x1), its costate too; without
x1, edges the model refuses to propagate (NaN: unstable growth) are rejected.
"""
from __future__ import annotations

import numpy as np

from kinorrt.planners.counts import Count
from kinorrt.planners.parts import ParentChoice
from kinorrt.steering.protocol import KIND_CODE, SteerKind, two_sided
from kinorrt.kernels import CertKernel
from kinorrt.world.linear import CertifiedSampling


def count_nan(b, counts: dict):
    """b, with its NaN costs counted in counts[Count.NAN_COSTS]."""
    nan = int(np.count_nonzero(np.isnan(b.cost)))
    if nan:
        counts[Count.NAN_COSTS] += nan
    return b


class ClosedFormEdges:
    """Steering and edge checks on a `ClosedFormSteering` model, counted in ``counts``;
    accepted edges are the closed form's."""

    def __init__(self, model, checker, position, counts: dict, tree, edge_kernel=None):
        self.model, self.checker, self.counts, self.tree = model, checker, counts, tree
        self.position = np.asarray(position)
        self.edge_kernel = edge_kernel
        self.nilpotent = bool(model.nilpotent)
        self._sampling = None   # CertifiedSampling of a non-nilpotent model, on first use
        self._cert = None       # ... and its compiled twin (kinorrt.kernels.CertKernel)
        self.two_sided = two_sided(model)

    # ---------------------------------------------------------------- steering
    # A NaN cost (a spec the generator's conditioning checks let through, states far
    # outside the model's scale, or a non-nilpotent tf search stopped by its limits before
    # it could certify its minimum: codegen/walk.py) is never accepted: every comparison with it is false and
    # the sorts put it last (numpy and kernels/csrc/choose.c alike). It is counted here
    # (Count.NAN_COSTS; in C as C_NAN, and after the Rewire kernel's batches).
    def steer(self, kind, x0, target):
        """Batched steering at the optimal arrival times."""
        c = self.counts
        c[Count.STEER_CALLS] += 1
        c[Count.CANDIDATES] += len(x0)
        return count_nan(self.model.steer(kind, x0, target), c)

    def steer_at(self, kind, x0, target, tf):
        """Batched steering at the arrival times ``tf``."""
        c = self.counts
        c[Count.STEER_CALLS] += 1
        c[Count.CANDIDATES] += len(x0)
        return count_nan(self.model.cost_at(kind, x0, target, tf), c)

    # ---------------------------------------------------------------- checks
    def valid(self, x0, lam, tf, x1=None) -> bool:
        """Collision and bound check of the edge from x0 with costate lam, duration tf
        (x1: its full final state, which a two-sided model evaluates the edge from)."""
        c = self.counts
        c[Count.COLLISION_CHECKS] += 1
        ek = self.edge_kernel
        if ek is not None:
            ok = ek.valid(x0, lam, tf)
            if ok is not None:
                if not ok:
                    c[Count.EDGES_REJECTED] += 1
                return ok
        if self.nilpotent:
            ok = self.poly_valid(x0, lam, tf)
        else:
            ok = self.sampled_valid(x0, lam, tf, x1)
        if not ok:
            c[Count.EDGES_REJECTED] += 1
        return bool(ok)

    def poly_valid(self, x0, lam, tf) -> bool:
        """`EdgeChecker.poly_valid` of the polynomial edge (nilpotent models)."""
        cx, cu = self.model.poly(x0, lam, tf)
        return self.checker.poly_valid(cx, cu, tf)

    def sampled_valid(self, x0, lam, tf, x1=None) -> bool:
        """`CertifiedSampling.valid` of the edge (non-nilpotent models); NaN states (the
        model refuses an edge it cannot propagate accurately: unstable modes) reject it."""
        m = self.model
        if self._sampling is None:
            self._sampling = CertifiedSampling(m.A, m.B, m.R, m.c,
                                               getattr(m, "unstable_rate", None))
            self._cert = CertKernel.for_model(self.checker, m, self._sampling)
        if self._cert is not None:
            ok = self._cert.valid(x0, lam, tf, x1 if self.two_sided else None)
            if ok is not None:
                return ok
        evaluate = None
        if x1 is not None and self.two_sided:
            def evaluate(t):
                return m.trajectory_ends(x0, x1, tf, t)
        return self._sampling.valid(self.checker, x0, lam, tf, evaluate)

    # ---------------------------------------------------------------- EdgeSolver
    def accept_parent(self, kind, x0, x, b, q):
        """(valid, None): row q of a ChooseParent batch passes the edge check."""
        return self.valid(x0, b.lam[q], b.tf[q], b.xf[q]), None

    def add_node(self, state, choice: ParentChoice, parent: int, kind: SteerKind,
                 x, optimal: bool) -> int:
        b, q = choice.batch, choice.row
        return self.tree.add(state, parent, float(b.running[q]), float(b.tf[q]), b.lam[q],
                             KIND_CODE[kind], float(b.penalty[q]), optimal)

    def rewire(self, goal, i, x, others, x_others, b, k, c_others, optimal: bool):
        """Re-parent the nodes ``others`` (costs ``c_others``, looked up when None) to node i
        where the fixed edge (rows 0..k-1 of b) is cheaper and valid, cheapest first."""
        tree = self.tree
        cost_i = tree.cost[i]
        newc = cost_i + b.cost[:k]
        better = (newc < (tree.cost[others] if c_others is None else c_others)).nonzero()[0]
        if not len(better):
            return
        for q in better[np.argsort(newc[better], kind="stable")].tolist():
            node = int(others[q])
            c = float(b.cost[q])
            if not (c > 0 and cost_i + c < tree.cost[node]):
                continue   # an earlier rewire in this loop already lowered it
            if self.valid(x, b.lam[q], b.tf[q], b.xf[q]):
                sub = tree.set_edge(node, i, float(b.running[q]), float(b.tf[q]), b.lam[q],
                                    0, 0.0, optimal)
                self.counts[Count.REWIRES] += 1
                goal.offer(sub)

    def goal_valid(self, goal, i: int) -> bool:
        return self.valid(self.tree.states[i], goal.lam[i], goal.tf[i], goal.xf[i])

    def goal_added(self, goal, i: int) -> None:
        """Nothing to do: closed-form goal edges are checked lazily."""
