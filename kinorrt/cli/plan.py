"""`kinorrt plan PROBLEM`: plan a problem file (or bundled name, or Dynobench YAML), print a
summary, optionally write the trajectory JSON and a plot.

Exit codes: 0 a solution was found, 1 no solution within the budget, 2 bad input (output
paths are checked before planning), 3 internal error (see kinorrt.cli.main).

Progress: if the planner's ``solve`` accepts a ``progress`` parameter, it is passed a
callable, which the planner calls now and then as ``progress(iterations, nodes, best_cost)``
(as kinorrt.planners.core does; keywords of those names, or one dict/object having them, work too).
"""
from __future__ import annotations

import argparse
import inspect
import logging
import math
import time

import numpy as np
from tqdm import tqdm

from kinorrt.flags import nonnegative_float, nonnegative_int, positive_float, positive_int
from kinorrt.errors import ProblemError, UsageError
from kinorrt.io.dynobench import write_dynobench
from kinorrt.io.paths import check_output_file
from kinorrt.io.trajectory import write_trajectory
from kinorrt.planners import make_planner
from kinorrt.problem.dynobench import read_instance, robot_of
from kinorrt.problem.load import bundled_problems, load_problem, model_info_for
from kinorrt.settings import DEFAULT_STALL, DEFAULT_TIME_CAP, PLANNERS, Budget
from kinorrt.steering.artifacts import locate

DEFAULT_NODES = 2000
LOG = logging.getLogger("kinorrt.plan")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The `plan` subcommand's arguments."""
    names = [n for n in bundled_problems() if not n.startswith("dynobench/")]
    parser.add_argument("problem", help="problem file (.toml / .yaml, Dynobench YAML) or a "
                                        f"bundled name: {', '.join(names)}, dynobench/<stem>")
    parser.add_argument("--planner", choices=PLANNERS, default="kino",
                        help="planner (default kino = Kino-RRT*)")
    budget = parser.add_argument_group("budget (combined: planning stops at whichever comes "
                                       f"first; default --nodes {DEFAULT_NODES})")
    budget.add_argument("--nodes", type=positive_int, metavar="N",
                        help="stop at this tree size")
    budget.add_argument("--iterations", type=positive_int, metavar="N",
                        help="stop after N iterations")
    budget.add_argument("--time", type=positive_float, metavar="S",
                        help="stop after S seconds (of --clock)")
    parser.add_argument("--target-cost", type=positive_float, metavar="C",
                        help="stop as soon as a solution costs at most C")
    parser.add_argument("--stall", type=nonnegative_int, default=DEFAULT_STALL, metavar="N",
                        help=f"stop after N iterations without a new node, naming the "
                             f"dominant rejection cause (default {DEFAULT_STALL}; 0: never)")
    parser.add_argument("--time-cap", type=nonnegative_float, default=DEFAULT_TIME_CAP,
                        metavar="S", help=f"wall-clock cap in seconds when no --time is given "
                                          f"(default {DEFAULT_TIME_CAP:g}; 0: none)")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="what --time and the reported times count: wall-clock or this "
                             "process's CPU seconds (fair on a loaded machine; default wall)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    parser.add_argument("--robot", type=nonnegative_int, metavar="K",
                        help="plan robots[K] of a multi-robot Dynobench / db-CBS file (default 0)")
    parser.add_argument("--out", metavar="TRAJ", help="write the trajectory here: .json, .csv "
                                                      "or .npz by the extension")
    parser.add_argument("--dynobench-out", metavar="RESULT.yaml",
                        help="write Dynobench's result format here (states and actions at its "
                             "dt, Euler-consistent; cost = time); Dynobench problems only")
    parser.add_argument("--plot", metavar="OUT.png", help="write a plot here (2-D, 3-D problems)")
    parser.add_argument("--plot-time", metavar="OUT.png",
                        help="write the states and inputs against time here")
    parser.add_argument("--plot-3d", metavar="OUT.png",
                        help="write a 3-D view of the path here (3-D problems)")
    parser.add_argument("--nlp", choices=("off", "accepted", "every"), default="off",
                        help="solve tree edges on the model's nonlinear dynamics (its generated "
                             "nlp.json): 'accepted' only the edges about to be accepted, "
                             "'every' every candidate edge (default off: closed form only)")
    parser.add_argument("--refine", action="store_true",
                        help="optimise the solution within its route afterwards (kinorrt.nlp.refine; "
                             "nilpotent models, closed-form edges); the JSON gets a 'refined' key")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


def budget_from_args(args) -> Budget:
    """The Budget of the flags; --nodes DEFAULT_NODES unless a budget flag is given."""
    nodes = args.nodes
    if nodes is None and args.iterations is None and args.time is None:
        nodes = DEFAULT_NODES
    stall = getattr(args, "stall", DEFAULT_STALL)
    cap = getattr(args, "time_cap", DEFAULT_TIME_CAP)
    return Budget(iterations=args.iterations, nodes=nodes, time=args.time,
                  target_cost=args.target_cost, stall=stall or None, time_cap=cap or None,
                  clock=getattr(args, "clock", "wall"))


class ProgressBar:
    """A tqdm bar driven by the planner's progress callback (iterations, nodes, best_cost)."""

    def __init__(self, budget: Budget, enabled: bool = True):
        if budget.nodes is not None:
            self.key, total, unit = "nodes", budget.nodes, "node"
        elif budget.iterations is not None:
            self.key, total, unit = "iterations", budget.iterations, "it"
        elif budget.time is not None:
            self.key, total, unit = "time", budget.time, "s"
        else:
            self.key, total, unit = "nodes", None, "node"
        self.t0 = time.monotonic()
        self.bar = tqdm(total=total, unit=unit, disable=None if enabled else True,
                        leave=False, dynamic_ncols=True)

    def __call__(self, *args, **kwargs):
        keys = ("iterations", "nodes", "best_cost")
        if len(args) == 1 and isinstance(args[0], dict):
            info = dict(args[0])
        elif len(args) == 1 and hasattr(args[0], "nodes"):
            info = {k: getattr(args[0], k, None) for k in keys}
        else:
            info = dict(zip(keys, args))
        info.update(kwargs)
        cost = info.get("best_cost", info.get("cost"))
        if self.key == "time":
            value = time.monotonic() - self.t0
        else:
            value = info.get(self.key)
        if value is not None:
            self.bar.n = min(value, self.bar.total) if self.bar.total else value
        if cost is not None:
            self.bar.set_postfix_str(f"cost {cost:.3g}" if math.isfinite(cost) else "no path",
                                     refresh=False)
        self.bar.refresh()

    def close(self):
        self.bar.close()


def accepts_progress(solve) -> bool:
    """Whether solve() takes a `progress` keyword."""
    try:
        params = inspect.signature(solve).parameters
    except (TypeError, ValueError):
        return False
    return "progress" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def _make_planner(name, model, problem, rng, **nlp):
    return make_planner(name, model, problem, rng, **nlp)


def summary(problem, result) -> str:
    """The few lines printed after planning."""
    cost = f"{result.cost:.4g}" if math.isfinite(result.cost) else "none"
    dur = f"{result.duration:.4g} s" if result.path else "-"
    return (f"{problem.name} [{problem.model}] planner {result.planner}, seed {result.seed}\n"
            f"status {result.status.name}  cost {cost}  duration {dur}  nodes {result.nodes}"
            f"  iterations {result.iterations}  time {result.elapsed:.3g} s" + _nlp_line(result)
            + (f"\nended by {result.stopped_by}: {result.stop_detail}"
               if result.stopped_by else "")
            + failure_summary(result))


CAUSES = (("checker_rejected_input_bound", "input bounds"),
          ("checker_rejected_state_bound", "state bounds"),
          ("checker_rejected_obstacle", "obstacles"),
          ("checker_rejected_domain", "leaving the domain"),
          ("checker_rejected_unresolved", "undecided near an obstacle or bound"),
          ("checker_rejected_unevaluable", "edges the model cannot evaluate"))


def failure_summary(result) -> str:
    """Why no solution was found: the edge-check rejections by cause, largest first (empty
    when solved or when nothing was counted)."""
    if result.solved:
        return ""
    c = result.counts
    causes = sorted(((int(c.get(k, 0)), name) for k, name in CAUSES if c.get(k, 0)),
                    reverse=True)
    if not causes:
        return ""
    total = sum(n for n, _ in causes)
    parts = ", ".join(f"{name} {n} ({100 * n / total:.0f}%)" for n, name in causes)
    line = f"\nno solution: {total} edge checks rejected, by {parts}"
    if causes[0][0] == total and causes[0][1].endswith("bounds"):
        line += (f"; every rejected edge broke the {causes[0][1]}: the bounds may be "
                 "unreachable at this model's optimal speed (its R)")
    return line


def _nlp_line(result) -> str:
    c = result.counts
    if "nlp_solves" not in c:
        return ""
    per = 1e3 * c["nlp_seconds"] / c["nlp_solves"] if c["nlp_solves"] else 0.0
    return (f"\nnlp: {c['nlp_solves']} solves ({per:.1f} ms each), {c['nlp_failures']} failed, "
            f"{c['nlp_rejected']} edges rejected ({c['nlp_invalid']} invalid, "
            f"{c['nlp_unverified']} unverified)")


def check_outputs(args) -> None:
    """OutputError now, before planning, if --out or --plot cannot be written."""
    if getattr(args, "out", None):
        check_output_file(args.out, "--out")
    if getattr(args, "plot", None):
        from kinorrt.io.plot import check_plot_path
        check_plot_path(args.plot, "--plot")


def _dynobench_robot(args, problem, robot):
    """(type name, RobotType) of the Dynobench robot planned, or None for other problems;
    says which robot of a multi-robot file is planned. --dynobench-out needs one."""
    src = problem.source
    try:
        is_instance = src.lower().endswith((".yaml", ".yml")) and bool(read_instance(src))
    except ProblemError:
        is_instance = False
    if not is_instance:
        if getattr(args, "dynobench_out", None):
            raise UsageError("--dynobench-out", "expected a Dynobench problem (YAML with "
                                                "'environment' and 'robots')")
        return None
    name, rt, count = robot_of(src, robot or 0)
    if count > 1 and not args.quiet:
        print(f"{problem.name}: planning robots[{robot or 0}] ({name}) of {count} robots "
              "(--robot K plans another)")
    return name, rt


def run(args) -> int:
    """Plan, report, write outputs; 0 solved, 1 no solution (KinorrtError -> 2 in cli).
    The NLP modules (casadi) and the plot (matplotlib) are imported only when a flag asks."""
    check_outputs(args)
    budget = budget_from_args(args)
    robot = getattr(args, "robot", None)
    problem = load_problem(args.problem, robot=robot)
    dyno = _dynobench_robot(args, problem, robot)
    d = len(problem.position)
    if getattr(args, "plot", None) and d not in (2, 3):
        raise UsageError("--plot", f"expected a 2-D or 3-D problem, got {d}-D (--plot-time "
                                   "draws any)")
    if getattr(args, "plot_3d", None) and d != 3:
        raise UsageError("--plot-3d", f"expected a 3-D problem, got {d}-D")
    LOG.info("problem %s from %s: model %s, %d obstacles, budget %s", problem.name,
             problem.source or "code", problem.model, len(problem.world.obstacles), budget)
    LOG.info("planner %s settings %s", args.planner, problem.planner)
    model = model_info_for(problem.model)      # the steering model (ProblemError if unknown)
    rng = np.random.default_rng(args.seed)
    nlp_mode = getattr(args, "nlp", "off")
    refining = getattr(args, "refine", False)
    if refining and nlp_mode != "off":
        raise UsageError("--refine", "refinement needs closed-form edges; drop --nlp")
    if refining:
        from kinorrt.nlp.refine import nilpotency
        nilpotency(model)                  # UsageError before planning, not after
    if nlp_mode == "off":
        planner = _make_planner(args.planner, model, problem, rng)
    else:
        from kinorrt.nlp.solver import load_nlp
        nlp = load_nlp(locate(problem.model))
        planner = _make_planner(args.planner, model, problem, rng, nlp=nlp, nlp_mode=nlp_mode)
    if not args.quiet and accepts_progress(planner.solve):
        bar = ProgressBar(budget)
        try:
            result = planner.solve(budget, progress=bar)
        finally:
            bar.close()
    else:
        result = planner.solve(budget)
    if not args.quiet:
        print(summary(problem, result))
    refined = None
    if refining and result.solved:
        from kinorrt.nlp.refine import refine
        refined = refine(result.path, model, problem)
        if not args.quiet:
            print(f"refined within its route: cost {refined.cost:.4f} (planner "
                  f"{result.cost:.4f}), duration {refined.duration:.3f} s, "
                  + ("valid" if refined.valid else f"INVALID ({refined.status}), not used"))
    if args.out:
        write_trajectory(args.out, result, model, problem, refined=refined, budget=budget)
        if not args.quiet:
            print(f"wrote {args.out}")
    if getattr(args, "dynobench_out", None) and result.solved:
        data = write_dynobench(args.dynobench_out, result, model, problem, dyno[1])
        if not args.quiet:
            info = data["info"]
            print(f"wrote {args.dynobench_out}: {data['num_actions']} actions at dt "
                  f"{info['dt']:g} s, cost {data['cost']:.4g} s, feasible {data['feasible']} "
                  f"(max deviation from the plan {info['max_position_deviation']:.3g})")
    if args.plot:
        from kinorrt.io.plot import plot_result
        plot_result(args.plot, result, model, problem)
        if not args.quiet:
            print(f"wrote {args.plot}")
    for flag, name in (("plot_time", "plot_time"), ("plot_3d", "plot_path3d")):
        out = getattr(args, flag, None)
        if out and result.solved:
            from kinorrt.io import plot_time
            getattr(plot_time, name)(out, result, model, problem)
            if not args.quiet:
                print(f"wrote {out}")
    return 0 if result.solved else 1
