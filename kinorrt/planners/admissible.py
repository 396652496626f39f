"""Admissible cost bounds of the converging planner ``kino-informed``.

Solution costs are running costs
``tf + int u^T R u``, and the closed form is the unconstrained optimum, so for a state whose
sampled part is z:
``lb_come(z) = PFF(start -> z)`` (penalty-free "pff": the optimum over the free final
state and tf) bounds any cost-to-come from below; ``lb_go(z)`` bounds any cost-to-go from
(z, any free state) to the goal region from below. For linear models that are
time-reversible (c = 0 and a diagonal D = +-1 with ``D A D = -A``, ``D B = B S``,
``S R S = R``: chains of integrators) and separable (every chain of coupled components
holds at most one sampled component), reversing time turns the cost-to-go into a PFF cost
from the goal: ``lb_go(z) = PFF(D g -> D clamp(z, goal box))``, exact when the goal's
non-sampled components are exact and their drift leaves the sampled part in place (a goal
at rest); when every non-sampled goal component is free, ``lb_go = 0`` (the infimum:
coast in). Otherwise ``lb_go = 0`` (still admissible).

`NodeBounds` keeps every tree node's ``lb_go``.
"""
from __future__ import annotations

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.steering.protocol import SteerKind


def _reversal(model):
    """(D, S): the state and input sign flips that reverse time, or None."""
    A, B, R, c = (np.asarray(v, float) for v in (model.A, model.B, model.R, model.c))
    n = A.shape[0]
    if np.any(c != 0) or np.any(np.diag(A) != 0):
        return None
    D = np.zeros(n)
    for root in list(model.sampled) + list(range(n)):
        if D[root]:
            continue
        D[root], stack = 1.0, [root]
        while stack:
            i = stack.pop()
            for j in np.flatnonzero((A[i] != 0) | (A[:, i] != 0)):
                if not D[j]:
                    D[j] = -D[i]
                    stack.append(j)
    if not np.array_equal(D[:, None] * A * D[None, :], -A):
        return None
    S = np.ones(B.shape[1])
    for k in range(B.shape[1]):
        rows = np.flatnonzero(B[:, k])
        if len(rows):
            if not np.all(D[rows] == D[rows[0]]):
                return None
            S[k] = D[rows[0]]
    if not np.array_equal(S[:, None] * R * S[None, :], R):
        return None
    return D, S


def _separable(model) -> bool:
    """Every group of coupled components (through A, a shared input, or R) holds at most
    one sampled component."""
    A, B, R = (np.asarray(v, float) for v in (model.A, model.B, model.R))
    n = A.shape[0]
    link = (A != 0) | (A.T != 0)
    inputs = (B != 0).astype(float)
    link |= (inputs @ ((R != 0).astype(float)) @ inputs.T) > 0
    group = -np.ones(n, dtype=int)
    for root in range(n):
        if group[root] >= 0:
            continue
        group[root], stack = root, [root]
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(link[i]):
                if group[j] < 0:
                    group[j] = root
                    stack.append(j)
    g = group[np.asarray(model.sampled)]
    return len(set(g.tolist())) == len(g)


class CostBounds:
    """Admissible lower bounds of the cost-to-come and cost-to-go of a sampled point (see
    the module doc); steering through ``edges`` (counted)."""

    def __init__(self, model, edges, start, goal):
        if SteerKind.PFF not in model.kinds:
            raise UsageError("model", f"kino-informed needs the penalty-free PFF kind; "
                                        f"the model has {list(model.kinds)}")
        self.edges = edges
        self.start = np.asarray(start, float)
        sampled = np.asarray(model.sampled)
        free = np.asarray(model.free)
        state, tol = np.asarray(goal.state, float), np.asarray(goal.tolerance, float)
        self.lo, self.hi = (state - tol)[sampled], (state + tol)[sampled]
        self.mode = "zero"
        rev = _reversal(model)
        if np.all(np.isinf(tol[free])):
            self.mode = "zero"             # the infimum: coast into the goal
        elif rev is not None and _separable(model) and np.all(tol[free] == 0):
            D = rev[0]
            Ak, drift = np.eye(model.n), True
            for _ in range(model.n):
                Ak = Ak @ np.asarray(model.A, float)
                drift &= bool(np.allclose((Ak @ (D * state))[sampled], 0.0))
            if drift:
                self.mode = "reversed"
                self.from_goal = D * state
                self.d_sampled = D[sampled]
                self.sampled = sampled

    def come(self, Z) -> np.ndarray:
        Z = np.atleast_2d(Z)
        return self.edges.steer(SteerKind.PFF, np.repeat(self.start[None], len(Z), 0), Z).cost

    def go(self, Z) -> np.ndarray:
        Z = np.atleast_2d(Z)
        if self.mode == "zero":
            return np.zeros(len(Z))
        x0 = np.repeat(self.from_goal[None], len(Z), 0)      # D g, at the nearest goal point
        x0[:, self.sampled] = self.d_sampled * np.clip(Z, self.lo, self.hi)
        return self.edges.steer(SteerKind.PFF, x0, self.d_sampled * Z).cost


class NodeBounds:
    """``lb_go`` of every tree node's sampled part, grown with the tree."""

    def __init__(self, bounds: CostBounds, tree, sampled, space=None):
        self.bounds, self.tree, self.space = bounds, tree, space
        self.go = np.zeros(tree.cap)
        self.go[0] = float(bounds.go(tree.states[0][np.asarray(sampled)])[0])

    def added(self, i: int, z) -> None:
        self.room(i)
        self.go[i] = self.of(z)

    def room(self, i: int) -> None:
        """Room for node i's bound in ``go``."""
        if i >= len(self.go):
            grown = np.zeros(max(2 * len(self.go), i + 1))
            grown[:len(self.go)] = self.go
            self.go = grown

    def of(self, z) -> float:
        """``lb_go`` of the sampled part z of a new node."""
        space = self.space
        if space is not None and z is space.last_z:      # the sample itself: known already
            return space.last_go
        return float(self.bounds.go(z)[0])
