"""The four planners of `kinorrt.settings.PLANNERS`, one `solve(budget) -> Result` interface.

* ``kinodynamic`` -- Kinodynamic RRT* (Webb and van den Berg): full-state samples,
  fixed-final-state free-final-time steering for ChooseParent, Rewire and the goal.
* ``kino`` -- Kino-RRT* (paper Algorithms 1-3): samples only ``x1 = model.sampled``;
  ChooseParent uses PFF steering ("pffs" when the model has a terminal penalty, else "pff"),
  which fixes the new node's free state; Rewire uses fixed steering to the near node's
  full state. The tree cost is the running cost (tf + control energy); the penalty only
  shapes the free state (parents are ranked by cost-to-come + total PFF cost, penalty
  included) and is reported on the edge.
* ``kino-delayed`` / ``kinodynamic-delayed`` -- the paper's delayed, intermittent update
  (section IV-A): edges are grown at a heuristic arrival time ``tf = |dz| / avg_speed``
  (distance in the sampled subspace, `model.cost_at`, no root finding); every
  ``update_every`` nodes, and once at the end of `solve`, every edge not yet solved at its
  optimal time is re-solved with `model.steer`. The re-solve uses *fixed* steering to the
  child's current full state, so no node state changes (re-solving a PFF edge with PFF
  would move the child's free state and invalidate its children's edges); the new edge
  replaces the old one only if it is cheaper and valid (collision and bounds), else the
  old edge stays. Costs are then propagated to all descendants. Goal edges are re-solved
  the same way.

Per iteration: sample; Nearest (Euclidean, sampled subspace, `NearestIndex`); Shrink to
``step``; point check of the new sampled part; Near within ``radius`` (or the shrinking
``min(radius, gamma (log n / n)^(1/d))``), plus the nearest node (one `within` query serves
as Nearest and Near when a node lies within the radius of the sample); the TRUE steering
cost of the candidates in batched calls; candidates collision-checked lazily in increasing
cost-to-come + edge cost until one is valid (the node is added if any candidate edge is
valid -- a superset of the paper's "nearest edge must be valid"); Rewire with one batched
fixed-steering call from the new node to the other candidates (the fixed goal edge rides in
the same batch); a rewired node's whole subtree gets its cost shifted (`Tree.set_edge`).

Exact pruning (``prune``, on by default; the tree is the same as without it, tested): for
chains of integrators (`kinorrt.planners.exact.ExactCost`: "can this edge cost less than a
slack?" decided by the sign of a polynomial on (0, slack)), ChooseParent orders the
candidates by cost-to-come + an estimated edge cost and steers them in batches of CHUNK
(doubling) until one is valid; its total U leaves only the candidates that can beat it,
steered in one more batch.
Other nilpotent models use the relaxed bound `kinorrt.planners.bound.CostBound` (edge cost
>= 0, Gramian monotonicity, Bernstein bound): the STAGE1 most promising candidates are
steered first, then those whose bound can beat U. Rewire steers only near nodes j whose
test allows cost(new) + edge < cost(j). Up to SMALL candidates are steered untested (a
batch that small costs less than the test). The delayed variants skip the tests (their
fixed-time evaluations cost less) and the staging.

Edges are checked exactly with ``checker.poly_valid(*model.poly(x0, lam, tf), tf)`` for
nilpotent models, else by dense sampling of `model.trajectory` every SAMPLED_DT seconds
(``checker.sampled_valid``, which inflates obstacles by speed x half the step; the speed
bound is SPEED_MARGIN times the largest centre speed at the samples -- a heuristic bound,
not a proof, for smooth edges sampled this densely).
`solve` may be called again to continue growing the same tree; budgets on iterations and
time count per call, the node budget is the tree size.

Nonlinear dynamics (``nlp``, a `kinorrt.nlp.solver.NlpSteer` on f; ``model`` is then the closed form
of f's linearization): ``nlp_mode`` "accepted" solves f only for the edges about to be
accepted, "every" for every candidate edge; see `kinorrt.planners.nlp`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from kinorrt.errors import ProblemError
from kinorrt.planners.bound import CostBound
from kinorrt.planners.exact import SAFETY, ExactCost
from kinorrt.planners.connect import (  # noqa: F401 - STAGE1 re-exported
    MIN_TF, SMALL, STAGE1, choose_parent, parent_batch, rewire_and_goal)
from kinorrt.planners.goal import GoalEdges
from kinorrt.planners.result import build_result
from kinorrt.result import Result, Status
from kinorrt.planners.sampling import Sampler, shrink
from kinorrt.settings import PLANNERS, Budget, PlannerSettings
from kinorrt.planners.tree import KIND_CODE, Tree

SAMPLED_DT = 0.01      # time step of the dense-sampling fallback (non-nilpotent models)
PROGRESS_EVERY = 100   # iterations between progress(...) calls
SPEED_MARGIN = 1.5     # sampled checks: bound on the centre speed = 1.5 x the sampled maximum


def make_planner(name: str, model, problem, rng: np.random.Generator, checker=None,
                 settings: PlannerSettings | None = None, index=None, nlp=None,
                 nlp_mode: str = "accepted"):
    """A planner ``name`` (one of `kinorrt.settings.PLANNERS`) for ``problem``.

    checker: an `EdgeChecker` (built from the problem's world and bounds when None);
    settings: overrides ``problem.planner``; index: a `NearestIndex`-like object over the
    sampled subspace (a fresh `kinorrt.world.nearest.NearestIndex` when None); nlp: None (edges
    are the closed form's) or a `kinorrt.nlp.solver.NlpSteer` on the nonlinear dynamics, used per
    ``nlp_mode`` "accepted" or "every" (`kinorrt.planners.nlp`; not for delayed planners)."""
    if name not in PLANNERS:
        raise ValueError(f"make_planner: unknown planner {name!r}; known: {list(PLANNERS)}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"make_planner: expected a numpy.random.Generator, got "
                        f"{type(rng).__name__}")
    return Planner(name, model, problem, rng, checker, settings, index, nlp, nlp_mode)


class Planner:
    """One of the four RRT* variants over a generated steering model (see module doc)."""

    def __init__(self, name, model, problem, rng, checker=None, settings=None, index=None,
                 nlp=None, nlp_mode="accepted"):
        self.name = name
        self.model, self.problem, self.rng = model, problem, rng
        self.settings = s = settings if settings is not None else problem.planner
        self.full = name.startswith("kinodynamic")
        self.delayed = name.endswith("-delayed")
        self.pff_kind = "pffs" if "pffs" in model.kinds else "pff"
        self.parent_kind = "fixed" if self.full else self.pff_kind
        self.sampled = np.asarray(model.sampled, dtype=np.int64)
        self.d = len(self.sampled)
        # the sampled part as a basic slice (a view, no copy) when it is a prefix
        self._zsel = slice(0, self.d) if np.array_equal(self.sampled, np.arange(self.d)) \
            else self.sampled
        if getattr(model, "n", problem.n) != problem.n:
            raise ProblemError("model", f"the model has {model.n} states, the problem "
                                        f"{problem.n} (start {list(problem.start)})")
        if checker is None:
            from kinorrt.world.geometry import EdgeChecker
            checker = EdgeChecker.for_problem(problem)
        if index is None:
            from kinorrt.world.nearest import NearestIndex
            index = NearestIndex(self.d)
        self.checker, self.index, self.world = checker, index, problem.world
        from kinorrt.kernels import EdgeKernel
        self.edge_kernel = EdgeKernel.for_planner(checker, model)
        pos = [int(p) for p in problem.position]
        where = {int(k): j for j, k in enumerate(self.sampled)}
        # positions inside the sampled part: CollisionPoint(z_new) (paper line 6)
        self.point_sel = np.array([where[p] for p in pos]) if all(p in where for p in pos) \
            else None
        self.nilpotent = bool(getattr(model, "nilpotent", True))
        self.step, self.radius = float(s.step), float(s.radius)
        self.prune = True
        self.parent_rows = np.arange(model.n) if self.full else self.sampled
        if self.delayed:        # fixed-time evaluations are cheaper than the bound
            self.bound_parent = self.bound_rewire = None
        else:
            self.bound_parent = ExactCost.for_model(model, self.parent_rows) or \
                CostBound.for_model(model, self.parent_rows)
            self.bound_rewire = ExactCost.for_model(model, np.arange(model.n)) or \
                CostBound.for_model(model, np.arange(model.n))
        self.tree = Tree(problem.start, capacity=1024)
        self.sampler = Sampler(problem.sample_lower, problem.sample_upper, self.sampled,
                               problem.goal.state, rng, full=self.full, goal_bias=s.goal_bias)
        tol = np.asarray(problem.goal.tolerance, dtype=float)
        mode = "fixed" if self.full or np.all(tol[np.asarray(model.free)] == 0) else "pff"
        self.goal = GoalEdges(self, problem.goal, model, mode, self.pff_kind)
        self.counts = dict(steer_calls=0, candidates=0, collision_checks=0, edges_rejected=0,
                           rewires=0, bound_pruned=0, samples_rejected=0, no_parent=0, updates=0,
                           update_replaced=0, update_kept=0, goal_checks=0)
        self.nlp = None
        if nlp is not None:
            from kinorrt.planners.nlp import NlpEdges
            self.nlp = NlpEdges(self, nlp, nlp_mode)
            if self.nlp.every:   # closed-form bounds do not bound costs on f
                self.bound_parent = self.bound_rewire = None
        from kinorrt.planners.kernels import ChooseKernel, RewireKernel
        self.choose_kernel = ChooseKernel.for_planner(self)
        self.rewire_kernel = RewireKernel.for_planner(self)
        self.history: list[tuple[float, int, float]] = []
        self.iterations = 0
        self.elapsed = 0.0
        self._t0 = None
        self._status = None
        self._started = False

    @property
    def exact_parent(self) -> bool:
        """ChooseParent uses the exact cost test (`kinorrt.planners.exact`)."""
        return self.prune and isinstance(self.bound_parent, ExactCost)

    # ---------------------------------------------------------------- primitives
    def _steer(self, kind, x0, target, tf=None):
        """Batched steering; with ``tf`` (delayed variants) at those arrival times."""
        c = self.counts
        c["steer_calls"] += 1
        c["candidates"] += len(x0)
        if tf is None:
            return self.model.steer(kind, x0, target)
        return self.model.cost_at(kind, x0, target, tf)

    def _valid(self, x0, lam, tf) -> bool:
        """Collision and bound check of the edge from x0 with costate lam, duration tf."""
        self.counts["collision_checks"] += 1
        ek = self.edge_kernel
        if ek is not None:
            ok = ek.valid(x0, lam, tf)
            if ok is not None:
                if not ok:
                    self.counts["edges_rejected"] += 1
                return ok
        if self.nilpotent:
            ok = self._poly_valid(x0, lam, tf)
        else:
            t = np.linspace(0.0, tf, max(2, int(math.ceil(tf / SAMPLED_DT)) + 1))
            x, u = self.model.trajectory(x0, lam, tf, t)
            ok = self.checker.sampled_valid(t, x, u, SPEED_MARGIN * self._speed(x, u, t))
        if not ok:
            self.counts["edges_rejected"] += 1
        return bool(ok)

    def _poly_valid(self, x0, lam, tf) -> bool:
        """`EdgeChecker.poly_valid` of the polynomial edge (nilpotent models)."""
        cx, cu = self.model.poly(x0, lam, tf)
        return self.checker.poly_valid(cx, cu, tf)

    def _speed(self, x, u, t) -> float:
        """Largest speed of the robot centre at the samples, from the dynamics
        (p' = A_p x + B_p u + c_p) when the model has A, B, c, else from secants."""
        pos = np.asarray(self.problem.position)
        m = self.model
        if all(hasattr(m, k) for k in ("A", "B", "c")):
            pdot = x @ m.A[pos].T + u @ m.B[pos].T + m.c[pos]
        else:
            pdot = np.diff(x[:, pos], axis=0) / np.diff(t)[:, None]
        return float(np.max(np.linalg.norm(pdot, axis=1))) if len(pdot) else 0.0

    def _radius(self) -> float:
        s = self.settings
        n = self.tree.n
        if not s.shrinking_radius or n < 2:
            return self.radius
        return min(self.radius, s.gamma * (math.log(n) / n) ** (1.0 / self.d))

    def _improved(self):
        now = self.elapsed + (time.perf_counter() - self._t0 if self._t0 else 0.0)
        self.history.append((now, self.tree.n, self.goal.best_cost))

    # ---------------------------------------------------------------- one iteration
    def _iterate(self):
        tree, step, zsel = self.tree, self.step, self._zsel
        self.iterations += 1
        xr = self.sampler.sample()
        zr = xr[zsel] if self.full else xr
        radius = self._radius()
        cand = None
        if radius <= step:
            # One index query in the common case: if some node lies within the Near radius
            # of the sample, the nearest node is the closest of them, Shrink leaves the
            # sample as it is, and Near(z_new) is that same set.
            near = self.index.within(zr, radius)
            if len(near):
                if self.point_sel is not None and \
                        not self.world.point_free(zr[self.point_sel]):
                    self.counts["samples_rejected"] += 1
                    return
                cand = near if near.dtype == np.int64 else near.astype(np.int64)
                x0 = tree.states[cand]
                xnew, znew = xr, zr
        if cand is None:
            inear = self.index.nearest(zr)
            zn = tree.states[inear][zsel]
            if self.full:
                xnew, znew = shrink(tree.states[inear], xr, zn, zr, step)
            else:
                xnew = znew = shrink(zn, zr, zn, zr, step)[1]
            if self.point_sel is not None and \
                    not self.world.point_free(znew[self.point_sel]):
                self.counts["samples_rejected"] += 1
                return
            near = np.asarray(self.index.within(znew, radius), dtype=np.int64)
            cand = near if np.any(near == inear) else np.append(near, inear)
            x0 = tree.states[cand]
        dist = None            # sampled distances: for the heuristic times and the staging
        if self.delayed or not self.exact_parent:
            t = x0[:, zsel] - znew
            dist = np.sqrt((t * t).sum(axis=1))
        c0 = tree.cost[cand]       # unchanged until the rewires below (i is not in cand)
        if self.nlp is not None and self.nlp.every:
            found = self.nlp.choose_parent(cand, x0, xnew, parent_batch(self, x0, xnew, dist))
        else:
            found = choose_parent(self, cand, x0, xnew, dist, c0)
        if found is None:
            self.counts["no_parent"] += 1
            return
        j, b, q, e = found
        if e is None:
            state = xnew if self.full else b.xf[q]
            i = tree.add(state, int(cand[j]), float(b.running[q]), float(b.tf[q]), b.lam[q],
                         KIND_CODE[self.parent_kind], float(b.penalty[q]), not self.delayed)
        else:               # the edge solved on f
            state = self.nlp.node_state(e, self.parent_kind, xnew)
            i = tree.add(state, int(cand[j]), float(e.running), float(e.tf), b.lam[q],
                         KIND_CODE[self.parent_kind], float(e.penalty), True)
            self.nlp.tree[i] = e
        if self.goal.cap < tree.cap:
            self.goal._alloc(i, tree.cap)
        id_ = self.index.add(znew)
        if id_ != i:
            raise RuntimeError(f"NearestIndex returned id {id_} for tree node {i}")
        # Rewire candidates: an edge cost is positive, so only nodes dearer than the new
        # one can improve (exact pruning, no steering spent on the others)
        ci = tree.cost[i]
        rk = self.rewire_kernel
        if rk is not None and self.prune:      # selection and steering in C
            goal = self.goal
            fixed_goal = goal.needs_edge(state)
            gs = goal.state if fixed_goal else None
            if self.delayed:
                sel, b = rk.rewire(x0, state, c0, float(ci), j, gs, dist=dist,
                                   speed=self.settings.avg_speed, min_tf=MIN_TF,
                                   goal_dist=goal.distance(znew))
            else:
                sel, b = rk.rewire(x0, state, c0, float(ci), j, gs, small=SMALL,
                                   safety=SAFETY)
            rewire_and_goal(self, i, state, znew, cand[sel], x0[sel], None, c0[sel],
                            batch=(b, fixed_goal))
        else:
            keep = c0 > ci if self.prune else np.ones(len(cand), bool)
            keep[j] = False
            sel = keep.nonzero()[0]        # ascending, as the boolean selection
            if self.prune and self.bound_rewire is not None and len(sel) > SMALL:
                ok = self.bound_rewire.can_matter(state, x0[sel], c0[sel] - ci)
                self.counts["bound_pruned"] += len(sel) - int(np.count_nonzero(ok))
                sel = sel[ok]
            rewire_and_goal(self, i, state, znew, cand[sel], x0[sel],
                            dist[sel] if self.delayed else None, c0[sel])
        if self.delayed and tree.n % self.settings.update_every == 0:
            from kinorrt.planners.update import delayed_update
            delayed_update(self)

    def _valid_goal(self, i: int) -> bool:
        """Validity of node i's goal edge (with NLP: its edge on f, `NlpEdges.goal_valid`)."""
        if self.nlp is not None:
            return self.nlp.goal_valid(i)
        g = self.goal
        return self._valid(self.tree.states[i], g.lam[i], g.tf[i])

    # ---------------------------------------------------------------- solve
    def _check_endpoints(self) -> Status | None:
        p = self.problem
        pos = np.asarray(p.position)

        def ok(x):
            return bool(self.world.point_free(np.asarray(x, float)[pos])) and \
                bool(np.all(x >= p.state_lower) and np.all(x <= p.state_upper))
        if not ok(p.start):
            return Status.INVALID_START
        if not ok(p.goal.state):
            return Status.INVALID_GOAL
        return None

    def solve(self, budget: Budget, progress=None) -> Result:
        """Grow the tree until the first budget limit; ``progress(iterations, nodes,
        best_cost)`` is called every few iterations when given."""
        if not isinstance(budget, Budget):
            raise TypeError(f"solve: expected a kinorrt.settings.Budget, got "
                            f"{type(budget).__name__}")
        self._t0 = t0 = time.perf_counter()
        if not self._started:
            self._started = True
            self._status = self._check_endpoints()
            if self._status is None:
                i = self.index.add(self.tree.states[0][self.sampled])
                if i != 0:
                    raise RuntimeError(f"NearestIndex returned id {i} for the root")
                self._connect_root()
        if self._status is not None:
            self.elapsed += time.perf_counter() - t0
            self._t0 = None
            return self._result(self._status)
        it_limit = budget.iterations
        node_limit = budget.nodes
        deadline = t0 + budget.time if budget.time is not None else math.inf
        target = budget.target_cost if budget.target_cost is not None else -math.inf
        tree, goal = self.tree, self.goal
        it = 0
        while True:
            if it_limit is not None and it >= it_limit:
                break
            if node_limit is not None and tree.n >= node_limit:
                break
            if goal.best_cost <= target:
                break
            if time.perf_counter() >= deadline:
                break
            self._iterate()
            it += 1
            if progress is not None and it % PROGRESS_EVERY == 0:
                progress(self.iterations, tree.n, goal.best_cost)
        if self.delayed:
            from kinorrt.planners.update import delayed_update
            delayed_update(self)
        for k in (self.choose_kernel, self.rewire_kernel):
            if k is not None:
                k.flush()
        if progress is not None:
            progress(self.iterations, tree.n, goal.best_cost)
        self.elapsed += time.perf_counter() - t0
        self._t0 = None
        self.history.append((self.elapsed, tree.n, goal.best_cost))
        status = Status.EXACT if goal.best_node >= 0 else Status.TIMEOUT
        return self._result(status)

    def _connect_root(self):
        """The start itself may already reach the goal."""
        x = self.tree.states[0]
        rewire_and_goal(self, 0, x, x[self.sampled], np.zeros(0, dtype=np.int64),
                              np.zeros((0, len(x))), np.zeros(0))

    def _result(self, status: Status) -> Result:
        return build_result(self, status)
