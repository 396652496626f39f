"""`kinorrt bench refine`: how far from optimal the planners' solutions are.

Default: for each seed and planner, plan the problem to ``--nodes`` and optimise the solution
within its route (`kinorrt.nlp.refine.refine`); prints the planner cost, the refined cost (only
valid, exactly checked results count) and the ratio. ``--routes FILE``: optimise each
hand-drawn polyline of a routes file (see ``campaigns/di2d_routes.toml``) with
`kinorrt.nlp.refine.optimise_route` and print the optima, cheapest first: the lowest of them is
the best known cost of the problem. ``--certified``: the anytime planner's certified
transcription (`kinorrt.nlp.refine.RouteNlp`: every interval's constraints certify it; box
planes per interval) with ``--polish`` re-solves from its own result, instead of `refine`'s
sampled constraints; ``--scout K``: its guess from a free-plane scout at K intervals.
"""
from __future__ import annotations

import statistics
import time
import tomllib
from pathlib import Path

import numpy as np

from kinorrt.flags import choice_list, positive_int
from kinorrt.errors import ProblemError, UsageError
from kinorrt.nlp.refine import RouteNlp, optimise_route, refine
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.problem.parse import table
from kinorrt.settings import PLANNERS, Budget
from kinorrt.steering.model import load_model


def add_arguments(parser) -> None:
    parser.add_argument("--problem", default="di2d", help="bundled problem or file (di2d)")
    parser.add_argument("--planners", type=choice_list(PLANNERS), default=["kino", "kinodynamic"],
                        help="comma-separated planners (default kino,kinodynamic)")
    parser.add_argument("--nodes", type=positive_int, default=4000, help="node budget (4000)")
    parser.add_argument("--seeds", type=positive_int, default=10, help="seeds 0..N-1 (10)")
    parser.add_argument("--intervals", type=positive_int, default=120,
                        help="zero-order-hold intervals of the transcription (120)")
    parser.add_argument("--routes", default=None,
                        help="a routes file: optimise its polylines instead of planning")
    parser.add_argument("--certified", action="store_true",
                        help="the certified transcription of kino-informed (RouteNlp)")
    parser.add_argument("--polish", type=int, default=10,
                        help="with --certified: re-solves from the result with its own box "
                             "planes, kept while valid and cheaper (10)")
    parser.add_argument("--scout", type=int, default=0, metavar="INTERVALS",
                        help="with --certified, in worlds with boxes: first a free-plane "
                             "scout at INTERVALS intervals (RouteNlp free_planes, up to "
                             "1000 ipopt iterations) whose solution is the guess (0: none)")


def load_routes(path) -> tuple[str, list[tuple[str, list]]]:
    """(problem, [(name, via points)]) of a routes file; ProblemError names a bad field."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ProblemError("routes", f"cannot read {path}: {exc}") from None
    table(raw, "routes", {"problem", "route"}, ("route",), prefix="")
    routes = raw["route"]
    if not isinstance(routes, list) or not routes:
        raise ProblemError("route", "expected one or more [[route]] tables with name and via")
    out = []
    for i, r in enumerate(routes):
        r = table(r, f"route[{i}]", {"name", "via"}, ("name", "via"))
        out.append((str(r["name"]), r["via"]))
    return str(raw.get("problem", "di2d")), out


def _routes(args, out) -> int:
    pname, routes = load_routes(args.routes)
    problem = load_problem(pname)
    model = load_model(problem.model)
    rows = []
    for name, via in routes:
        t = time.perf_counter()
        try:
            r = optimise_route(via, model, problem, args.intervals)
        except UsageError as exc:      # a bad via list: the routes file's field
            raise ProblemError(f"route {name!r}.{exc.field}", exc.detail) from None
        rows.append((r.cost if r.valid else np.inf, name, r, time.perf_counter() - t))
    out(f"# {pname}: {len(rows)} routes, {args.intervals} intervals; valid optima, "
        "cheapest first")
    for cost, name, r, dt in sorted(rows, key=lambda row: row[0]):
        out(f"{cost:10.4f}  T {r.duration:7.3f}  margin {r.margin:g}  {dt:5.1f} s  {name}"
            + ("" if r.valid else f"  (no valid optimum: {r.status})"))
    return 0


def run(args, out=print) -> int:
    if args.routes:
        return _routes(args, out)
    problem = load_problem(args.problem)
    model = load_model(problem.model)
    certified = getattr(args, "certified", False)
    nlp = RouteNlp(model, problem, args.intervals, 1000) if certified else None
    k = getattr(args, "scout", 0)
    scout = RouteNlp(model, problem, k, 1000, free_planes=True) if certified and k and \
        len(problem.world.box_lower) else None
    out(f"# {problem.name}: {args.nodes} nodes, seeds 0..{args.seeds - 1}, "
        f"{args.intervals} intervals" + (f", certified, polish {args.polish}" if certified
                                         else "") +
        (f", scout {k} intervals" if scout is not None else ""))
    out(f"{'planner':<20} {'seed':>4} {'planned':>10} {'refined':>10} {'ratio':>7}")
    for name in args.planners:
        planned, refined = [], []
        for seed in range(args.seeds):
            res = make_planner(name, model, problem,
                               np.random.default_rng(seed)).solve(Budget(nodes=args.nodes))
            if not res.solved:
                out(f"{name:<20} {seed:>4} {'-':>10}")
                continue
            r = nlp.refine(res.path, polish=args.polish, scout=scout) if certified else \
                refine(res.path, model, problem, args.intervals)
            best = min(res.cost, r.cost) if r.valid else res.cost
            planned.append(res.cost)
            refined.append(best)
            out(f"{name:<20} {seed:>4} {res.cost:10.4f} {best:10.4f} "
                f"{best / res.cost:7.3f}" + ("" if r.valid else "  (refinement invalid)"))
        if planned:
            out(f"{name:<20} {'med':>4} {statistics.median(planned):10.4f} "
                f"{statistics.median(refined):10.4f}")
    return 0
