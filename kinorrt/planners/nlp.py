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
valid total so far, and a rewire target with slack <= tf_min, is not solved. The closed-form
cost bounds (`kinorrt.planners.bound`) do not bound costs on f and are not used. Goal edges
are solved on f when the node is added (one solve per node), checked lazily.

Counts (`kinorrt.planners.counts.Count`, in ``planner.counts``): nlp_solves, nlp_failures
(ipopt did not converge), nlp_unverified, nlp_invalid (collision or bounds on dense
samples), nlp_rejected (edges dropped for any of these three reasons), nlp_not_better (a
converged edge that does not improve: rewires, goal tolerance), nlp_cold (no closed-form
warm start), nlp_seconds, nlp_iterations. The delayed planners have no NLP mode.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.nlp.edge import NlpGuess
from kinorrt.nlp.verify import EdgeCheck, check_edge, dense_trajectory
from kinorrt.planners.counts import Count
from kinorrt.planners.goal import INVALID, UNKNOWN
from kinorrt.planners.parts import ParentChoice
from kinorrt.steering.protocol import SteerKind, same_split

MODES = ("accepted", "every")
TOL = 1e-4        # verify_edge: max |x(t_k) - X_k| under scipy
DT = 0.01         # dense collision samples
_REASON = {EdgeCheck.UNVERIFIED: Count.NLP_UNVERIFIED, EdgeCheck.INVALID: Count.NLP_INVALID}


class NlpEdges:
    """The NLP edge solver of one planner (`kinorrt.planners.parts.EdgeSolver`): solves,
    checks, counts and the edges kept. Collaborators: the NLP steering ``nlp``, the
    closed-form ``model`` and its ``edges`` (`kinorrt.planners.edges.ClosedFormEdges`: the
    tree, the checker, the closed-form check), the planner's ``counts``, the robot's
    ``position`` components, and the parent and PFF kinds."""

    def __init__(self, nlp, mode: str, model, edges, counts: dict, position,
                 parent_kind: SteerKind, pff_kind: SteerKind, tol: float = TOL,
                 dt: float = DT):
        if mode not in MODES:
            raise UsageError("nlp_mode", f"expected one of {MODES}, got {mode!r}")
        if not same_split(nlp, model):
            raise UsageError("nlp", f"expected an NlpSteer with n={model.n}, m={model.m}, "
                                      f"sampled {list(model.sampled)}, free "
                                      f"{list(model.free)}; got n={nlp.n}, m={nlp.m}, sampled "
                                      f"{list(nlp.sampled)}, free {list(nlp.free)}")
        missing = {parent_kind, pff_kind, SteerKind.FIXED} - set(nlp.kinds)
        if missing:
            raise UsageError("nlp", f"the NlpSteer lacks kind(s) {sorted(missing)}; it has "
                                      f"{list(nlp.kinds)}")
        self.nlp, self.mode, self.model, self.edges = nlp, mode, model, edges
        self.graph, self.counts, self.checker = edges.tree, counts, edges.checker
        self.position = position
        self.sampled = np.asarray(model.sampled, dtype=np.int64)
        self.parent_kind = parent_kind
        self.every = mode == "every"
        self.tol, self.dt = float(tol), float(dt)
        self.tf_min = float(nlp.settings.tf_min)
        self.tree: dict[int, object] = {}       # child node -> NlpEdge of its parent edge
        self.goal: dict[int, object] = {}       # node -> NlpEdge of its goal edge

    # ---------------------------------------------------------------- solve and check
    def _guess(self, x0, tf, lam, xf=None) -> NlpGuess | None:
        tf = float(tf)
        if not (math.isfinite(tf) and tf > 0 and np.all(np.isfinite(lam))):
            return None
        X, U = self.model.trajectory(x0, lam, tf, self.nlp.grid(tf), x1=xf)
        return NlpGuess(tf, np.asarray(X, float), np.asarray(U, float))

    def solve(self, kind: str, x0, target, tf, lam, xf=None):
        """The NLP edge from x0 to target, warm-started from the closed form (tf, lam; xf
        its full final state)."""
        c = self.counts
        guess = self._guess(x0, tf, lam, xf)
        c[Count.NLP_COLD] += guess is None
        e = self.nlp.solve(kind, x0, target, warm=guess)
        c[Count.NLP_SOLVES] += 1
        c[Count.NLP_SECONDS] += e.seconds
        c[Count.NLP_ITERATIONS] += e.iterations
        if not e.success:
            c[Count.NLP_FAILURES] += 1
            c[Count.NLP_REJECTED] += 1
        return e

    def check(self, e) -> bool:
        """`check_edge` of a converged edge, counting the reason of a rejection."""
        r = check_edge(self.nlp, e, self.checker, self.position, self.dt, self.tol)
        if r is EdgeCheck.OK:
            return True
        c = self.counts
        if r is not EdgeCheck.FAILED:    # failures were counted by solve
            c[_REASON[r]] += 1
            c[Count.NLP_REJECTED] += 1
        return False

    def accept(self, kind: str, x0, target, tf, lam, xf=None):
        """Solve and check; the edge, or None when it is rejected."""
        e = self.solve(kind, x0, target, tf, lam, xf=xf)
        return e if e.success and self.check(e) else None

    def node_state(self, e, kind: str, target) -> np.ndarray:
        """The full state of a node reached by edge e: the target itself ("fixed"), else the
        NLP end state with its sampled part set to the target (they agree within ipopt's
        constraint tolerance)."""
        if kind == SteerKind.FIXED:
            return np.asarray(target, dtype=float).copy()
        x = np.asarray(e.X[-1], dtype=float).copy()
        x[self.sampled] = target
        return x

    def dense(self, e):
        return None if e is None else dense_trajectory(self.nlp.f, e)

    # ---------------------------------------------------------------- EdgeSolver
    def accept_parent(self, kind, x0, x, b, q):
        """(valid, NlpEdge or None) of row q of a ChooseParent batch: the closed-form check,
        then the edge solved on f and checked (mode "accepted")."""
        if not self.edges.valid(x0, b.lam[q], b.tf[q], b.xf[q]):
            return False, None
        e = self.accept(kind, x0, x, float(b.tf[q]), b.lam[q], b.xf[q])
        return e is not None, e

    def add_node(self, state, choice: ParentChoice, parent: int, kind: SteerKind, x,
                 optimal: bool) -> int:
        e, b, q = choice.nlp_edge, choice.batch, choice.row
        i = self.graph.add(self.node_state(e, kind, x), parent, float(e.running), float(e.tf),
                           b.lam[q], kind.code, float(e.penalty), True)
        self.tree[i] = e
        return i

    # ---------------------------------------------------------------- mode "every"
    def choose_parent(self, cand, x0, xnew, b):
        """ChooseParent on f: the valid candidate of least cost-to-come + NLP cost (penalty
        included, as the closed form ranks). b: the closed-form batch (order, warm starts).
        Returns a `ParentChoice` (index, b, row, NlpEdge) or None."""
        c0 = self.graph.cost[cand]
        cf = c0 + b.cost
        order = np.argsort(np.where(np.isfinite(cf), cf, np.inf), kind="stable")
        best, win = math.inf, None
        for q in order.tolist():
            if c0[q] + self.tf_min >= best:
                continue
            e = self.solve(self.parent_kind, x0[q], xnew, b.tf[q], b.lam[q], xf=b.xf[q])
            if not e.success:
                continue
            tot = c0[q] + e.cost
            if tot < best and self.check(e):
                best, win = tot, ParentChoice(q, b, q, e)
        return win

    # ---------------------------------------------------------------- rewire (both modes)
    def rewire(self, goal, i: int, xnew, others, x_others, b, k: int, c_others=None,
               optimal: bool = True):
        """Rewire the near nodes ``others`` through the new node i with NLP edges. b: the
        closed-form fixed batch from xnew (rows 0..k-1 for others)."""
        tree = self.graph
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
                if not (c > 0 and c < slack) or \
                        not self.edges.valid(xnew, b.lam[q], b.tf[q], b.xf[q]):
                    continue
            e = self.solve(SteerKind.FIXED, xnew, x_others[q], b.tf[q], b.lam[q], xf=b.xf[q])
            if not e.success:
                continue
            if not e.running < slack:
                self.counts[Count.NLP_NOT_BETTER] += 1
                continue
            if not self.check(e):
                continue
            sub = tree.set_edge(node, i, float(e.running), float(e.tf), b.lam[q], 0, 0.0, True)
            self.tree[node] = e
            self.counts[Count.REWIRES] += 1
            goal.offer(sub)

    # ---------------------------------------------------------------- goal edges
    def goal_edge(self, g, i: int):
        """Solve node i's goal edge (kind and closed-form warm start as stored in the goal
        arrays g) on f and store its cost, tf and end state there. The edge, or None (ipopt
        failed, or a PFF end state outside the goal tolerance)."""
        kind = SteerKind.of_code(g.kind[i])
        x0 = self.graph.states[i]
        e = self.solve(kind, x0, g.state if kind == SteerKind.FIXED else g.z, g.tf[i],
                       g.lam[i], xf=g.xf[i])
        if not e.success:
            return None
        if kind == SteerKind.FIXED:
            xf = g.state.copy()
        else:
            xf = self.node_state(e, kind, g.z)
            if not (g.free_unbounded or np.all(np.abs(xf[g.free] - g.state[g.free])
                                               <= g.free_tol)):
                self.counts[Count.NLP_NOT_BETTER] += 1
                return None
        g.cost[i], g.pen[i], g.tf[i], g.xf[i] = e.running, e.penalty, e.tf, xf
        self.goal[i] = e
        return e

    def goal_added(self, g, i: int):
        """Mode "every": node i's new goal edge is solved on f now (its cost is the NLP's)."""
        if self.every and g.status[i] == UNKNOWN and g.kind[i] >= 0 and \
                self.goal_edge(g, i) is None:
            g.cost[i], g.status[i] = math.inf, INVALID

    def goal_valid(self, g, i: int) -> bool:
        """Validity of node i's goal edge: in mode "accepted", the closed-form check, then
        the NLP solve; then `check` of the NLP edge."""
        if self.every:
            e = self.goal.get(i)
        else:
            if not self.edges.valid(self.graph.states[i], g.lam[i], g.tf[i], g.xf[i]):
                return False
            e = self.goal_edge(g, i)
        return e is not None and self.check(e)


class NlpChoose:
    """ChooseParent of mode "every" (`NlpEdges.choose_parent`), ranked by NLP costs; the
    closed-form batch only orders and warm-starts the solves."""
    needs_dist = False

    def __init__(self, nlp: NlpEdges, edges, kind: SteerKind):
        self.nlp, self.edges, self.kind = nlp, edges, kind

    def choose(self, c) -> ParentChoice | None:
        b = self.edges.steer(self.kind, c.x0, np.repeat(c.x[None, :], len(c.x0), axis=0))
        return self.nlp.choose_parent(c.ids, c.x0, c.x, b)
