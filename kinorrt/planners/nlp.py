"""NLP modes of the planners: tree and goal edges solved on the nonlinear dynamics f.

The steering model of a planner is then the closed form of the LINEARIZATION of f (for
``quadrotor_nonlinear``, the paper's 10-D model); `kinorrt.nlp.solver.NlpSteer` solves the same
two-point boundary value problem on f itself. Every NLP solve is warm-started from the closed
form of the edge (its tf and x(t), u(t) on the NLP grid; cold when the closed form has no
finite tf), and an NLP edge enters the tree only if `kinorrt.nlp.verify.check_edge` passes: ipopt
converged, scipy (DOP853) under f reproduces the node states within ``tol`` (1e-4), and the
dense Hermite samples (every ``dt`` = 0.01 s) pass the collision and bound check. The tree
then stores the NLP's running cost, arrival time and (for PFF) its free end state, and
`NlpEdges.tree` / `NlpEdges.goal` keep the NLP edge for the Result's path.

mode "accepted": ChooseParent, Rewire and the goal rank candidates with the closed form
exactly as without NLP (including the certified pruning); the candidate about to be
accepted (it passed the closed-form check) is solved on f and checked; if that fails, the
edge is rejected (counted) and the next candidate in closed-form cost order is tried. A
rewire also needs the NLP cost to improve the node. The tree costs are NLP costs, the
ranking is the closed form's, so the chosen parent is the closed form's best acceptable one,
not necessarily the best on f.

mode "every": every candidate edge is solved on f and ranked by its NLP cost; the closed
form only orders the solves and warm-starts them. Pruning is exact for f: an NLP edge costs
at least tf_min > 0, so a ChooseParent candidate with cost-to-come + tf_min >= the best
valid total so far, and a rewire target with slack <= tf_min, is not solved. The
closed-form cost bounds (`kinorrt.planners.bound`) do not bound costs on f and are not used. Goal
edges are solved on f when the node is added (one solve per node), checked lazily.

Counts (in ``planner.counts``): nlp_solves, nlp_failures (ipopt did not converge),
nlp_unverified, nlp_invalid (collision or bounds on dense samples), nlp_rejected (edges
dropped for any of these three reasons), nlp_not_better (a converged edge that does not
improve: rewires, goal tolerance), nlp_cold (no closed-form warm start), nlp_seconds,
nlp_iterations. The delayed planners have no NLP mode.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.nlp.edge import NlpGuess
from kinorrt.nlp.verify import EdgeCheck, check_edge, dense_trajectory
from kinorrt.planners.goal import INVALID, UNKNOWN
from kinorrt.planners.tree import KINDS

MODES = ("accepted", "every")
TOL = 1e-4        # verify_edge: max |x(t_k) - X_k| under scipy
DT = 0.01         # dense collision samples


class NlpEdges:
    """The NLP side of one planner: solves, checks, counts and the edges kept."""

    def __init__(self, planner, nlp, mode: str, tol: float = TOL, dt: float = DT):
        if mode not in MODES:
            raise UsageError("nlp_mode", f"expected one of {MODES}, got {mode!r}")
        model = planner.model
        if planner.delayed:
            raise UsageError("nlp", f"planner {planner.name!r} has no NLP mode; use 'kino' "
                                     "or 'kinodynamic'")
        if (nlp.n, nlp.m) != (model.n, model.m) or \
                list(nlp.sampled) != list(model.sampled) or list(nlp.free) != list(model.free):
            raise UsageError("nlp", f"expected an NlpSteer with n={model.n}, m={model.m}, "
                                      f"sampled {list(model.sampled)}, free "
                                      f"{list(model.free)}; got n={nlp.n}, m={nlp.m}, sampled "
                                      f"{list(nlp.sampled)}, free {list(nlp.free)}")
        missing = {planner.parent_kind, planner.pff_kind, "fixed"} - set(nlp.kinds)
        if missing:
            raise UsageError("nlp", f"the NlpSteer lacks kind(s) {sorted(missing)}; it has "
                                      f"{list(nlp.kinds)}")
        self.p, self.nlp, self.mode = planner, nlp, mode
        self.every = mode == "every"
        self.tol, self.dt = float(tol), float(dt)
        self.tf_min = float(nlp.settings.tf_min)
        self.tree: dict[int, object] = {}       # child node -> NlpEdge of its parent edge
        self.goal: dict[int, object] = {}       # node -> NlpEdge of its goal edge
        for k in ("solves", "failures", "unverified", "invalid", "rejected", "not_better",
                  "cold", "iterations"):
            planner.counts[f"nlp_{k}"] = 0
        planner.counts["nlp_seconds"] = 0.0

    # ---------------------------------------------------------------- solve and check
    def _guess(self, x0, tf, lam) -> NlpGuess | None:
        tf = float(tf)
        if not (math.isfinite(tf) and tf > 0 and np.all(np.isfinite(lam))):
            return None
        X, U = self.p.model.trajectory(x0, lam, tf, self.nlp.grid(tf))
        return NlpGuess(tf, np.asarray(X, float), np.asarray(U, float))

    def solve(self, kind: str, x0, target, tf, lam):
        """The NLP edge from x0 to target, warm-started from the closed form (tf, lam)."""
        c = self.p.counts
        guess = self._guess(x0, tf, lam)
        c["nlp_cold"] += guess is None
        e = self.nlp.solve(kind, x0, target, warm=guess)
        c["nlp_solves"] += 1
        c["nlp_seconds"] += e.seconds
        c["nlp_iterations"] += e.iterations
        if not e.success:
            c["nlp_failures"] += 1
            c["nlp_rejected"] += 1
        return e

    def check(self, e) -> bool:
        """`check_edge` of a converged edge, counting the reason of a rejection."""
        r = check_edge(self.nlp, e, self.p.checker, self.p.problem.position, self.dt, self.tol)
        if r is EdgeCheck.OK:
            return True
        c = self.p.counts
        if r is not EdgeCheck.FAILED:    # failures were counted by solve
            c[f"nlp_{r.value}"] += 1
            c["nlp_rejected"] += 1
        return False

    def accept(self, kind: str, x0, target, tf, lam):
        """Solve and check; the edge, or None when it is rejected."""
        e = self.solve(kind, x0, target, tf, lam)
        return e if e.success and self.check(e) else None

    def node_state(self, e, kind: str, target) -> np.ndarray:
        """The full state of a node reached by edge e: the target itself ("fixed"), else the
        NLP end state with its sampled part set to the target (they agree within ipopt's
        constraint tolerance)."""
        if kind == "fixed":
            return np.asarray(target, dtype=float).copy()
        x = np.asarray(e.X[-1], dtype=float).copy()
        x[self.p.sampled] = target
        return x

    def dense(self, e):
        return None if e is None else dense_trajectory(self.nlp.f, e)

    # ---------------------------------------------------------------- mode "every"
    def choose_parent(self, cand, x0, xnew, b):
        """ChooseParent on f: the valid candidate of least cost-to-come + NLP cost (penalty
        included, as the closed form ranks). b: the closed-form batch (order, warm starts).
        Returns (candidate index, b, row, NlpEdge) or None."""
        p = self.p
        c0 = p.tree.cost[cand]
        cf = c0 + b.cost
        order = np.argsort(np.where(np.isfinite(cf), cf, np.inf), kind="stable")
        best, win = math.inf, None
        for q in order.tolist():
            if c0[q] + self.tf_min >= best:
                continue
            e = self.solve(p.parent_kind, x0[q], xnew, b.tf[q], b.lam[q])
            if not e.success:
                continue
            tot = c0[q] + e.cost
            if tot < best and self.check(e):
                best, win = tot, (q, b, q, e)
        return win

    # ---------------------------------------------------------------- rewire (both modes)
    def rewire(self, i: int, xnew, others, x_others, b, k: int):
        """Rewire the near nodes ``others`` through the new node i with NLP edges. b: the
        closed-form fixed batch from xnew (rows 0..k-1 for others)."""
        p = self.p
        tree = p.tree
        cost_i = float(tree.cost[i])
        cf = cost_i + b.cost[:k]
        if self.every:
            order = np.argsort(np.where(np.isfinite(cf), cf, np.inf), kind="stable")
        else:
            better = np.flatnonzero(cf < tree.cost[others])
            order = better[np.argsort(cf[better], kind="stable")]
        for q in order.tolist():
            node = int(others[q])
            slack = float(tree.cost[node]) - cost_i
            if not slack > self.tf_min:
                continue
            if not self.every:
                c = float(b.cost[q])
                if not (c > 0 and c < slack) or not p._valid(xnew, b.lam[q], b.tf[q]):
                    continue
            e = self.solve("fixed", xnew, x_others[q], b.tf[q], b.lam[q])
            if not e.success:
                continue
            if not e.running < slack:
                p.counts["nlp_not_better"] += 1
                continue
            if not self.check(e):
                continue
            sub = tree.set_edge(node, i, float(e.running), float(e.tf), b.lam[q], 0, 0.0, True)
            self.tree[node] = e
            p.counts["rewires"] += 1
            p.goal.offer(sub)

    # ---------------------------------------------------------------- goal edges
    def goal_edge(self, i: int):
        """Solve node i's goal edge (kind and closed-form warm start as stored in the goal
        arrays) on f and store its cost, tf and end state there. The edge, or None (ipopt
        failed, or a PFF end state outside the goal tolerance)."""
        p, g = self.p, self.p.goal
        kind = KINDS[int(g.kind[i])]
        x0 = p.tree.states[i]
        e = self.solve(kind, x0, g.state if kind == "fixed" else g.z, g.tf[i], g.lam[i])
        if not e.success:
            return None
        if kind == "fixed":
            xf = g.state.copy()
        else:
            xf = self.node_state(e, kind, g.z)
            if not (g.free_unbounded or np.all(np.abs(xf[g.free] - g.state[g.free])
                                               <= g.free_tol)):
                p.counts["nlp_not_better"] += 1
                return None
        g.cost[i], g.pen[i], g.tf[i], g.xf[i] = e.running, e.penalty, e.tf, xf
        self.goal[i] = e
        return e

    def goal_added(self, i: int):
        """Mode "every": node i's new goal edge is solved on f now (its cost is the NLP's)."""
        g = self.p.goal
        if g.status[i] == UNKNOWN and g.kind[i] >= 0 and self.goal_edge(i) is None:
            g.cost[i], g.status[i] = math.inf, INVALID

    def goal_valid(self, i: int) -> bool:
        """Validity of node i's goal edge: in mode "accepted", the closed-form check, then
        the NLP solve; then `check` of the NLP edge."""
        p, g = self.p, self.p.goal
        if self.every:
            e = self.goal.get(i)
        else:
            if not p._valid(p.tree.states[i], g.lam[i], g.tf[i]):
                return False
            e = self.goal_edge(i)
        return e is not None and self.check(e)
