"""`kinorrt bench nlp`: milliseconds per NLP steering solve (median over seeded random pairs).

Two models: the 2-D double integrator (f = A x + B u, where the NLP is exact) and the
nonlinear quadrotor (generated/quadrotor_nonlinear/). Each pair is solved cold (the NLP's own
straight-line guess) and warm (the closed form of the linearization, when its generated model
loads; generated/double_integrator_2d and generated/quadrotor_10d). The first solve of each
kind, which builds the solver, is not timed. Medians of wall and process CPU time per solve,
ipopt iterations, failures (success False) and successful edges that fail `verify_edge`.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from kinorrt.nlp import NlpSettings, NlpSteer, accept_edge, closed_form_guess, load_nlp

ROOT = Path(__file__).resolve().parents[1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = __doc__.splitlines()[0]
    parser.add_argument("--pairs", type=int, default=20, help="random pairs per kind (20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pairs (0)")
    parser.add_argument("--models", nargs="+", default=["di", "quadrotor"],
                        choices=["di", "quadrotor"], help="models to run (both)")
    parser.add_argument("--quad", default=str(ROOT / "generated" / "quadrotor_nonlinear"),
                        help="folder with the nonlinear quadrotor's nlp.json / nlp_f.casadi")
    parser.add_argument("--intervals", type=int, default=None,
                        help="override the shooting intervals N")
    parser.add_argument("--plan", type=int, default=0, metavar="SEEDS",
                        help="also plan the 'quadrotor' problem with the closed form (Kino-RRT*) "
                             "for SEEDS seeds and re-solve each path edge on the nonlinear f")
    parser.add_argument("--nodes", type=int, default=300, help="planner node budget (300)")
    parser.add_argument("--chain", action="store_true",
                        help="re-solve path edges with their own kind, chained from the NLP end "
                             "states (default: fixed to the path's states)")


def _linear_model(name: str):
    """The closed form of a bundled linear model, or None when it does not load or run."""
    try:
        from kinorrt.steering import load_model
        model = load_model(name)
        model.steer("pff", np.zeros(model.n), np.ones(len(model.sampled)))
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
    targets = [x1 if kind == "fixed" else x1[nlp.sampled] for _, x1 in pairs]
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
        kind = "fixed" if keep_states else edge.kind
        target = edge.x1 if kind == "fixed" else edge.x1[nlp.sampled]
        e = accept_edge(nlp, model, kind, x, target, checker, position)
        seconds = nlp.stats.seconds
        if e is None:
            return False, float("nan"), seconds
        x, cost = e.X[-1], cost + e.running
    return True, cost, seconds


def _plan(args, nlp: NlpSteer) -> None:
    from kinorrt.geometry import EdgeChecker
    from kinorrt.planner import make_planner
    from kinorrt.problem import load_problem
    from kinorrt.settings import Budget
    model = _linear_model("quadrotor_10d")
    problem = load_problem("quadrotor")
    print(f"\nquadrotor problem, kino, {args.nodes} nodes: closed-form plan, then NLP per edge "
          f"({'chained, own kinds' if args.chain else 'fixed to the path states'})")
    rows = []
    for seed in range(args.plan):
        t0 = time.perf_counter()
        res = make_planner("kino", model, problem, np.random.default_rng(seed)).solve(
            Budget(nodes=args.nodes))
        t_plan = time.perf_counter() - t0
        if not res.solved:
            rows.append((seed, False, res.cost, t_plan, False, float("nan"), 0.0, 0))
            continue
        checker = EdgeChecker(problem.world, problem.position, problem.state_lower,
                              problem.state_upper, problem.input_lower, problem.input_upper)
        before = (nlp.stats.solves, nlp.stats.seconds)
        ok, cost, _ = repair_path(nlp, model, res.path, checker, problem.position,
                                  keep_states=not args.chain)
        rows.append((seed, True, res.cost, t_plan, ok, cost, nlp.stats.seconds - before[1],
                     nlp.stats.solves - before[0]))
    for seed, solved, c_lin, t_plan, ok, c_nl, t_nl, solves in rows:
        print(f"seed {seed}: plan {'ok' if solved else 'FAIL'} cost {c_lin:7.3f} in "
              f"{t_plan:6.2f} s | NLP path {'ok' if ok else 'REJECTED'} cost {c_nl:7.3f} "
              f"({solves} solves, {t_nl * 1e3:7.1f} ms)")
    good = [r for r in rows if r[4]]
    print(f"plans solved {sum(r[1] for r in rows)}/{len(rows)}, NLP paths accepted "
          f"{len(good)}/{len(rows)}" + (f", median cost closed form {np.median([r[2] for r in good]):.3f}"
                                        f" vs nonlinear {np.median([r[5] for r in good]):.3f}"
                                        if good else ""))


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
        if args.plan:
            _plan(args, nlp)
    return 0
