"""`kinorrt bench nlp`: milliseconds per NLP steering solve (median over seeded random pairs).

Two models: the 2-D double integrator (f = A x + B u, where the NLP is exact) and the
nonlinear quadrotor (generated/quadrotor_nonlinear/). Each pair is solved cold (the NLP's own
straight-line guess) and warm (the closed form of the linearization, when its generated model
loads; generated/double_integrator_2d and generated/quadrotor_10d). The first solve of each
kind, which builds the solver, is not timed. Medians of wall and process CPU time per solve,
ipopt iterations, failures (success False) and successful edges that fail `verify_edge`.

``--plan SEEDS``: the bundled ``quadrotor_nonlinear`` problem (or ``--problem
cartpole_nonlinear``: the nonlinear cart-pole, whose linearization about upright is unstable)
planned by Kino-RRT* over seeds 0..SEEDS-1 in three modes -- ``off`` (closed form of the linearization only, for reference:
its edges are not trajectories of f), ``accepted`` and ``every`` (`kinorrt.planners.nlp`) --
with a node budget (``--nodes``) or a time budget (``--time``). Per mode: success rate,
median cost and wall time, median NLP solves per run, total failures and rejected edges, ms
per NLP solve, and the worst end-state miss of the returned path edges integrated under f by
scipy (closed-form controls for ``off``, the NLP's for the others): over each whole edge from
its start ("miss on f"; an unstable model amplifies the integrator's and the NLP's own
rounding there by up to e^{mu tf}) and interval by interval from the NLP's node states
("node miss", the discretisation error; NLP edges only). ``--repair`` also
re-solves the ``off`` paths edge by edge on f (`repair_path`, the earlier report).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from kinorrt.flags import nonnegative_int, positive_float, positive_int
from kinorrt.nlp.solver import (NlpSettings, NlpSteer, accept_edge, closed_form_guess,
                         end_state_error, load_nlp)
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering.artifacts import locate
from kinorrt.steering.model import load_model
from kinorrt.steering.protocol import SteerKind
from kinorrt.world.geometry import EdgeChecker

ROOT = Path(__file__).resolve().parents[2]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = __doc__.splitlines()[0]
    parser.add_argument("--pairs", type=positive_int, default=20, help="random pairs per kind (20)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the pairs (0)")
    parser.add_argument("--models", nargs="+", default=["di", "quadrotor"],
                        choices=["di", "quadrotor"], help="models to run (both)")
    parser.add_argument("--quad", default=str(ROOT / "generated" / "quadrotor_nonlinear"),
                        help="folder with the nonlinear quadrotor's nlp.json / nlp_f.casadi")
    parser.add_argument("--intervals", type=positive_int, default=None,
                        help="override the shooting intervals N")
    parser.add_argument("--plan", type=nonnegative_int, default=0, metavar="SEEDS",
                        help="also plan the 'quadrotor_nonlinear' problem (Kino-RRT*) for SEEDS "
                             "seeds with NLP modes off, accepted and every")
    parser.add_argument("--problem", default="quadrotor_nonlinear",
                        choices=["quadrotor_nonlinear", "cartpole_nonlinear"],
                        help="--plan: the bundled nonlinear problem (quadrotor_nonlinear)")
    parser.add_argument("--modes", nargs="+", default=["off", "accepted", "every"],
                        choices=["off", "accepted", "every"], help="--plan: NLP modes (all)")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--nodes", type=positive_int, default=None,
                        help="--plan: node budget per run (default 300 unless --time)")
    budget.add_argument("--time", type=positive_float, default=None, metavar="S",
                        help="--plan: wall-clock budget per run")
    parser.add_argument("--repair", action="store_true",
                        help="--plan: also re-solve the closed-form paths edge by edge on f")
    parser.add_argument("--chain", action="store_true",
                        help="--repair: re-solve path edges with their own kind, chained from "
                             "the NLP end states (default: fixed to the path's states)")


def _linear_model(name: str):
    """The closed form of a bundled linear model, or None when it does not load or run."""
    try:
        model = load_model(name)
        model.steer(SteerKind.PFF, np.zeros(model.n), np.ones(len(model.sampled)))
        return model
    except Exception as exc:   # noqa: BLE001 - the bench just runs cold without it
        print(f"  (no closed-form warm start: {name}: {exc})")
        return None


def _di_pairs(rng, count):
    for _ in range(count):
        x0 = np.concatenate([rng.uniform(0, 20, 2), rng.uniform(-2, 2, 2)])
        yield x0, np.concatenate([x0[:2] + rng.uniform(-4, 4, 2), rng.uniform(-2, 2, 2)])


def _quad_pairs(rng, count):
    for _ in range(count):
        x0 = np.zeros(10)
        x0[:3], x0[3:6] = rng.uniform([0, 0, 0], [20, 10, 10]), rng.uniform(-1, 1, 3)
        x1 = np.zeros(10)
        x1[:3] = x0[:3] + rng.uniform(-3, 3, 3)
        yield x0, x1


def _measure(nlp: NlpSteer, model, kind: str, pairs) -> dict:
    rows = {"cold": [], "warm": []}
    targets = [x1 if kind == SteerKind.FIXED else x1[nlp.sampled] for _, x1 in pairs]
    nlp.solve(kind, pairs[0][0], targets[0])        # builds the solver: not timed
    worst = 0.0
    for (x0, _), target in zip(pairs, targets):
        guesses = {"cold": None}
        if model is not None:
            guesses["warm"] = closed_form_guess(model, nlp, kind, x0, target)
        for mode, guess in guesses.items():
            cpu = time.process_time()
            e = nlp.solve(kind, x0, target, warm=guess)
            cpu = time.process_time() - cpu
            check = nlp.verify(e)
            worst = max(worst, check.error) if e.success else worst
            rows[mode].append((e.seconds * 1e3, cpu * 1e3, e.iterations, e.success, check.ok))
    out = {}
    for mode, r in rows.items():
        if r:
            ms, cpu, its, ok, ver = map(np.array, zip(*r))
            out[mode] = (float(np.median(ms)), float(np.median(cpu)), float(np.median(its)),
                         int((~ok).sum()), int((ok & ~ver).sum()), len(r))
    return {"modes": out, "worst": worst}


def repair_path(nlp: NlpSteer, model, path, checker, position, keep_states=True):
    """Re-solve a closed-form path edge by edge on f with `accept_edge` (warm-started from the
    closed form). keep_states: every edge "fixed" to the path's full states; else each edge
    keeps its kind and starts from the previous NLP end state (PFF end states drift).
    Returns (all edges accepted, running cost of the NLP path, NLP seconds)."""
    x, cost, seconds = np.asarray(path[0].x0, dtype=float), 0.0, 0.0
    for edge in path:
        kind = SteerKind.FIXED if keep_states else edge.kind
        target = edge.x1 if kind == SteerKind.FIXED else edge.x1[nlp.sampled]
        e = accept_edge(nlp, model, kind, x, target, checker, position)
        seconds = nlp.stats.seconds
        if e is None:
            return False, float("nan"), seconds
        x, cost = e.X[-1], cost + e.running
    return True, cost, seconds


def path_miss(nlp: NlpSteer, model, path) -> float:
    """Worst |x(tf) - x1| over the path's edges integrated from x0 under f (`end_state_error`):
    the edge's NLP control when it has one (``edge.dense``), else its closed-form control."""
    worst = 0.0
    for e in path:
        if e.dense is not None:
            def control(t, d=e.dense):
                return d.inputs([t])[0]
        else:
            def control(t, e=e):
                return model.trajectory(e.x0, e.lam, e.tf, np.array([t]), x1=e.x1)[1][0]
        worst = max(worst, end_state_error(nlp.f, e.x0, e.x1, e.tf, control))
    return worst


def node_miss(nlp: NlpSteer, path) -> float:
    """Worst |x(t_{k+1}) - X_{k+1}|_inf over the NLP path edges, x integrated under f from
    the node state X_k over one interval with the edge's control (nan without NLP edges)."""
    worst = float("nan")
    for e in path:
        d = e.dense
        if d is None:
            continue
        for k in range(len(d.t) - 1):
            def control(t, d=d):
                return d.inputs([t])[0]
            shifted = lambda t, c=control, t0=d.t[k]: c(t + t0)   # noqa: E731
            err = end_state_error(nlp.f, d.X[k], d.X[k + 1], d.t[k + 1] - d.t[k], shifted)
            worst = err if not worst >= err else worst
    return worst


def _plan(args, nlp: NlpSteer) -> None:
    problem = load_problem(args.problem)
    model = load_model(problem.model)          # closed form of the linearization
    if args.problem != "quadrotor_nonlinear":
        nlp = load_nlp(locate(problem.model))
    budget = Budget(time=args.time) if args.time else Budget(nodes=args.nodes or 300)
    what = f"{args.time:g} s" if args.time else f"{budget.nodes} nodes"
    print(f"\n{args.problem} problem, kino, {what} per run, seeds 0..{args.plan - 1}")
    print(f"{'mode':9s} {'seed':>4s} {'status':7s} {'cost':>8s} {'time s':>7s} {'nodes':>5s} "
          f"{'iters':>5s} {'solves':>6s} {'fail':>4s} {'rej':>4s} {'ms/solve':>8s} "
          f"{'miss on f':>9s} {'node miss':>9s}")
    rows = {m: [] for m in args.modes}
    for mode in args.modes:
        for seed in range(args.plan):
            planner = make_planner("kino", model, problem, np.random.default_rng(seed),
                                   nlp=None if mode == "off" else nlp,
                                   nlp_mode="accepted" if mode == "off" else mode)
            t0 = time.perf_counter()
            res = planner.solve(budget)
            wall = time.perf_counter() - t0
            c = res.counts
            solves, secs = c.get("nlp_solves", 0), c.get("nlp_seconds", 0.0)
            miss = path_miss(nlp, model, res.path) if res.solved else float("nan")
            nmiss = node_miss(nlp, res.path) if res.solved else float("nan")
            row = dict(solved=res.solved, cost=res.cost, wall=wall, nodes=res.nodes,
                       solves=solves, secs=secs, fail=c.get("nlp_failures", 0),
                       rej=c.get("nlp_rejected", 0), miss=miss, nmiss=nmiss)
            rows[mode].append(row)
            ms = f"{1e3 * secs / solves:8.1f}" if solves else f"{'-':>8s}"
            print(f"{mode:9s} {seed:4d} {'EXACT' if res.solved else 'TIMEOUT':7s} "
                  f"{res.cost:8.3f} {wall:7.2f} {res.nodes:5d} {res.iterations:5d} "
                  f"{solves:6d} {row['fail']:4d} {row['rej']:4d} {ms} {miss:9.1e} {nmiss:9.1e}",
                  flush=True)
            if args.repair and mode == "off" and res.solved:
                _repair(args, nlp, model, problem, res)
    print(f"\n{'mode':9s} {'success':>7s} {'med cost':>8s} {'med time s':>10s} "
          f"{'med solves':>10s} {'failures':>8s} {'rejected':>8s} {'ms/solve':>8s} "
          f"{'max miss on f':>13s} {'max node miss':>13s}")
    for mode, r in rows.items():
        ok = [x for x in r if x["solved"]]
        solves = sum(x["solves"] for x in r)
        med = (lambda k: float(np.median([x[k] for x in ok])) if ok else float("nan"))  # noqa: E731
        ms = f"{1e3 * sum(x['secs'] for x in r) / solves:8.1f}" if solves else f"{'-':>8s}"
        print(f"{mode:9s} {len(ok):3d}/{len(r):<3d} {med('cost'):8.3f} "
              f"{float(np.median([x['wall'] for x in r])):10.2f} "
              f"{float(np.median([x['solves'] for x in r])):10.0f} "
              f"{sum(x['fail'] for x in r):8d} {sum(x['rej'] for x in r):8d} {ms} "
              f"{max((x['miss'] for x in ok), default=float('nan')):13.1e} "
              f"{max((x['nmiss'] for x in ok), default=float('nan')):13.1e}")


def _repair(args, nlp, model, problem, res) -> None:
    checker = EdgeChecker.for_problem(problem)
    before = (nlp.stats.solves, nlp.stats.seconds)
    ok, cost, _ = repair_path(nlp, model, res.path, checker, problem.position,
                              keep_states=not args.chain)
    print(f"{'':9s} repair on f ({'chained' if args.chain else 'fixed to the path states'}): "
          f"{'ok' if ok else 'REJECTED'} cost {cost:7.3f} ({nlp.stats.solves - before[0]} "
          f"solves, {1e3 * (nlp.stats.seconds - before[1]):.1f} ms)")


def _report(name: str, kind: str, res: dict) -> None:
    for mode, (ms, cpu, its, fail, unver, count) in res["modes"].items():
        print(f"{name:12s} {kind:6s} {mode:5s} {ms:8.2f} ms {cpu:8.2f} ms {its:4.0f} it  "
              f"failed {fail}/{count}  unverified {unver}")
    print(f"{'':12s} {kind:6s} max |x(t_k) - X_k| of successful edges: {res['worst']:.2e}")


def run(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    print("model        kind   start   median wall / CPU  ipopt it  failures")
    if "di" in args.models:
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        B = np.vstack([np.zeros((2, 2)), np.eye(2)])
        nlp = NlpSteer.linear(A, B, R=np.eye(2), sampled=[0, 1], free=[2, 3],
                              settings=NlpSettings(intervals=args.intervals or 12))
        model = _linear_model("double_integrator_2d")
        pairs = list(_di_pairs(rng, args.pairs))
        for kind in nlp.kinds:
            _report("di2d", kind, _measure(nlp, model, kind, pairs))
    if "quadrotor" in args.models:
        nlp = load_nlp(args.quad)
        if args.intervals:
            nlp = load_nlp(args.quad, NlpSettings(intervals=args.intervals,
                                                  substeps=nlp.settings.substeps))
        model = _linear_model("quadrotor_10d")
        pairs = list(_quad_pairs(rng, args.pairs))
        for kind in nlp.kinds:
            _report("quadrotor_nl", kind, _measure(nlp, model, kind, pairs))
        if args.plan and args.problem == "quadrotor_nonlinear":
            _plan(args, nlp)
    if args.plan and args.problem != "quadrotor_nonlinear":
        _plan(args, None)
    return 0
