"""`kinorrt bench planner`: wall time and best cost of the four planners on the bundled
problems, and a scale test (time and memory per node up to 100k nodes).

Quality table: for each problem (default di2d to 4000 nodes, quadrotor to 2000 nodes) and
planner, ``--seeds`` runs with node budgets; prints median wall and CPU time (the machine
may be shared: CPU time is the steadier figure), median best cost,
solved runs, median steer calls and collision checks per node. The paper's figures
(MATLAB, i5-8250U) are printed beside them. ``--problems issue10`` runs the non-nilpotent
problems of issue 10 (cartpole: unstable; spring_mass: oscillating; cw_rendezvous: mixed
modes with secular drift); ``--nlp accepted`` plans with NLP edges on the nonlinear model
where the problem has one (cartpole_nonlinear).

Anytime cost against CPU time (``--cpu-marks 1,3,10``): each planner grown in chunks of
CHUNK iterations (iteration budgets: no time gating, deterministic for a seed) until its
process CPU time passes each mark; prints the median [IQR] best cost at every mark, the
nodes, and the wall / CPU ratio the runs got (on a shared machine a wall-clock budget is
worth a fraction of a core; CPU time is the steadier figure).

Scale test (``--scale``): Kino-RRT* on di2d (``--scale-problem``) with the shrinking radius
(``--scale-planner kino-informed``: its Karaman-Frazzoli radius); one run grown to the
largest size, timing windows [0.9 n, 1.1 n] around each size n, so "time per node" is the
marginal cost of a node when the tree has about n nodes; the CPU time from the start to n
nodes. Memory per node: growth of the
process's resident set (VmRSS) over the run divided by the node count, and the tree's own
array bytes per node.
"""
from __future__ import annotations

import contextlib
import os
import statistics
import time
from dataclasses import replace

import numpy as np

from kinorrt.flags import (choice_list, csv_list, float_list, int_list, positive_float,
                           positive_int)
from kinorrt.planners import make_planner
from kinorrt.planners.counts import Count
from kinorrt.problem.load import load_problem
from kinorrt.settings import PAPER_PLANNERS, PLANNERS, Budget
from kinorrt.nlp.solver import load_nlp
from kinorrt.steering.artifacts import locate
from kinorrt.steering.model import load_model

PAPER = {("di2d", "kinodynamic"): (4000, 8.17, 25.72), ("di2d", "kino"): (4000, 7.64, 16.42),
         ("di2d_region", "kinodynamic"): (4000, 8.17, 25.72),
         ("di2d_region", "kino"): (4000, 7.64, 16.42),
         ("quadrotor", "kinodynamic"): (2000, 6.18, 24.61),
         ("quadrotor", "kino"): (2000, 11.35, 15.52),
         ("quadrotor_code", "kinodynamic"): (2000, 6.18, 24.61),
         ("quadrotor_code", "kino"): (2000, 11.35, 15.52)}
DEFAULT_NODES = {"di2d": 4000, "di2d_region": 4000, "di3d": 4000, "quadrotor": 2000,
                 "quadrotor_code": 2000,
                 # issue 10's non-nilpotent problems (unstable, oscillating, mixed modes)
                 "cartpole": 1000, "spring_mass": 1000, "cw_rendezvous": 1000,
                 "cartpole_nonlinear": 300}
ISSUE10 = ("cartpole", "spring_mass", "cw_rendezvous")   # --problems issue10
SCALE_GAMMA = 20.0


def add_arguments(parser):
    parser.add_argument("--problems", type=csv_list, default=["di2d", "quadrotor"],
                        help="comma-separated bundled problems (default di2d,quadrotor; "
                             "'issue10': cartpole,spring_mass,cw_rendezvous)")
    parser.add_argument("--nlp", choices=("off", "accepted", "every"), default="off",
                        help="NLP edges on the nonlinear model (problems whose model has "
                             "one, e.g. cartpole_nonlinear), as kinorrt plan --nlp")
    parser.add_argument("--planners", type=choice_list(PLANNERS), default=list(PAPER_PLANNERS),
                        help="comma-separated planners (default the paper's four)")
    parser.add_argument("--nodes", type=positive_int, default=None,
                        help="node budget (default 4000 for di2d/di3d, 2000 for quadrotor)")
    parser.add_argument("--seeds", type=positive_int, default=10, help="seeds 0..N-1 (default 10)")
    parser.add_argument("--numpy", action="store_true",
                        help="also run every seed on the numpy paths (KINORRT_KERNELS=0): "
                             "their time, the speed-up of the compiled kernels, and whether "
                             "the results are identical")
    parser.add_argument("--cpu-marks", type=float_list, default=None,
                        help="instead of the quality table: best cost at these process CPU "
                             "times in seconds (e.g. 1,3,10), planners grown in chunks of "
                             f"{CHUNK} iterations")
    parser.add_argument("--scale", action="store_true", help="also run the scale test")
    parser.add_argument("--scale-only", action="store_true", help="only the scale test")
    parser.add_argument("--scale-sizes", type=int_list, default=[1000, 10000, 100000],
                        help="tree sizes of the scale test (default 1000,10000,100000)")
    parser.add_argument("--scale-problem", default="di2d",
                        help="bundled problem of the scale test (default di2d)")
    parser.add_argument("--scale-planner", choices=("kino", "kino-informed"), default="kino",
                        help="planner of the scale test (default kino; kino-informed uses "
                             "its Karaman-Frazzoli radius, not --gamma)")
    parser.add_argument("--gamma", type=positive_float, default=SCALE_GAMMA,
                        help="gamma of the shrinking radius in the scale test (default "
                             f"{SCALE_GAMMA}: below the constant radius 3 from 1,000 nodes "
                             "on, so the whole range is in the log n / n regime; the "
                             "problem's 60 keeps the radius at 3 up to ~3,000 nodes)")


def _load(problem_name):
    problem = load_problem(problem_name)
    return problem, load_model(problem.model)


def _nlp(problem, mode: str) -> dict:
    """make_planner's NLP arguments for ``--nlp mode`` (none for 'off')."""
    if mode == "off":
        return {}
    return {"nlp": load_nlp(locate(problem.model)), "nlp_mode": mode}


def _one(name, model, problem, seed, nodes, settings=None, nlp=None):
    planner = make_planner(name, model, problem, np.random.default_rng(seed),
                           settings=settings, **(nlp or {}))
    t, c = time.perf_counter(), time.process_time()
    res = planner.solve(Budget(nodes=nodes))
    return time.perf_counter() - t, time.process_time() - c, res


@contextlib.contextmanager
def _numpy_paths():
    """Planners made inside use the numpy paths (`kinorrt.kernels`: KINORRT_KERNELS=0)."""
    old = os.environ.get("KINORRT_KERNELS")
    os.environ["KINORRT_KERNELS"] = "0"
    try:
        yield
    finally:
        if old is None:
            del os.environ["KINORRT_KERNELS"]
        else:
            os.environ["KINORRT_KERNELS"] = old


def _same(a, b) -> bool:
    """The same tree (parents, states, costs), best cost and counts."""
    return a.cost == b.cost and a.counts == b.counts and a.nodes == b.nodes and \
        np.array_equal(a.tree_parents, b.tree_parents) and \
        np.array_equal(a.tree_states, b.tree_states)


def quality(problems, planners, seeds, nodes=None, out=print, numpy_too=False, nlp="off"):
    """The quality table; with ``numpy_too`` each run is repeated on the numpy paths, and
    their median wall time, the speed-up and whether every run gave the same result are
    printed under each row; ``nlp``: NLP edges ('accepted', 'every') on the problems whose
    model has a nonlinear f."""
    rows = []
    for pname in problems:
        problem, model = _load(pname)
        n = nodes or DEFAULT_NODES.get(pname, 2000)
        edges = _nlp(problem, nlp)
        _one(planners[0], model, problem, 999, 50, nlp=edges)   # warm-up (compiled functions)
        out(f"# {pname}: model {model.name}, R = {np.diag(model.R).tolist()}"
            + (f", S = {np.diag(model.S).tolist()}" if model.S is not None else ""))
        for name in planners:
            walls, cpus, costs, solved, steer, checks = [], [], [], 0, [], []
            slow, same = [], 0
            for seed in range(seeds):
                wall, cpu, res = _one(name, model, problem, seed, n, nlp=edges)
                if numpy_too:
                    with _numpy_paths():
                        w0, _, res0 = _one(name, model, problem, seed, n)
                    slow.append(w0)
                    same += _same(res, res0)
                walls.append(wall)
                cpus.append(cpu)
                costs.append(res.cost)
                solved += res.solved
                steer.append(res.counts[Count.STEER_CALLS] / res.nodes)
                checks.append(res.counts[Count.COLLISION_CHECKS] / res.nodes)
            paper = PAPER.get((pname, name))
            rows.append((pname, name + (f" nlp-{nlp}" if edges else ""), n, statistics.median(walls), statistics.median(cpus),
                         statistics.median(costs),
                         f"{solved}/{seeds}", statistics.median(steer),
                         statistics.median(checks),
                         f"{paper[1]:.2f} s / {paper[2]:.2f}" if paper and paper[0] == n
                         else "-"))
            out(_fmt_row(rows[-1]))
            if numpy_too:
                w0 = statistics.median(slow)
                out(f"{'':<10} {'  numpy paths':<20} {'':>6} {w0:>9.3f}   "
                    f"{w0 / rows[-1][3]:.2f}x slower; same tree, cost and counts in "
                    f"{same}/{seeds} runs")
    return rows


CHUNK = 100


def cpu_anytime(problems, planners, seeds, marks, out=print):
    """Best cost at process-CPU-time ``marks`` (seconds), median [IQR] over ``seeds``."""
    marks = sorted(marks)
    out(f"{'problem':<18} {'planner':<14} " + " ".join(f"{f'{m:g} CPU-s':>24}" for m in marks)
        + f" {'nodes':>7} {'wall/CPU':>8}")
    rows = {}
    for pname in problems:
        problem, model = _load(pname)
        for name in planners:
            costs, nodes, ratio = [[] for _ in marks], [], []
            for seed in range(seeds):
                planner = make_planner(name, model, problem, np.random.default_rng(seed))
                c0, w0 = time.process_time(), time.perf_counter()
                for k, mark in enumerate(marks):
                    while time.process_time() - c0 < mark:
                        planner.solve(Budget(iterations=CHUNK))
                    costs[k].append(planner.goal.best_cost)
                nodes.append(planner.tree.n)
                ratio.append((time.perf_counter() - w0) / max(time.process_time() - c0, 1e-9))
            rows[(pname, name)] = costs
            cells = []
            for cs in costs:
                q = np.quantile(np.asarray(cs), [0.25, 0.5, 0.75], method="inverted_cdf")
                cells.append(f"{q[1]:.5g} [{q[0]:.5g}, {q[2]:.5g}]")
            out(f"{pname:<18} {name:<14} " + " ".join(f"{c:>24}" for c in cells) +
                f" {statistics.median(nodes):>7g} {statistics.median(ratio):>8.2f}")
    return rows


def _fmt_row(r):
    return (f"{r[0]:<18} {r[1]:<20} {r[2]:>6} {r[3]:>9.3f} {r[4]:>8.3f} {r[5]:>10.2f} "
            f"{r[6]:>7} {r[7]:>8.2f} {r[8]:>8.2f}   {r[9]}")


def _rss_bytes() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def scale(sizes, gamma=None, seed=0, out=print, planner_name="kino", problem_name="di2d"):
    """The scale test of ``planner_name`` on ``problem_name``: ``kino`` with the shrinking
    radius of ``gamma``; ``kino-informed`` with its own Karaman-Frazzoli radius (``gamma``
    unused). Per size n: marginal wall and CPU time per node over [0.9 n, 1.1 n], the
    radius, steered candidates per node, the best cost, and the CPU time from the start to
    n nodes."""
    problem, model = _load(problem_name)
    settings = problem.planner if planner_name == "kino-informed" else \
        replace(problem.planner, shrinking_radius=True, **({"gamma": gamma} if gamma else {}))
    planner = make_planner(planner_name, model, problem, np.random.default_rng(seed),
                           settings=settings)
    rss0 = _rss_bytes()
    rows = []
    c_start = time.process_time()
    for n in sorted(sizes):
        lo, hi = int(0.9 * n), int(1.1 * n)
        planner.solve(Budget(nodes=lo))
        t, c = time.perf_counter(), time.process_time()
        steer0 = planner.counts[Count.CANDIDATES]
        planner.solve(Budget(nodes=n))
        at_n = time.process_time() - c_start
        res = planner.solve(Budget(nodes=hi))
        dt, dc = time.perf_counter() - t, time.process_time() - c
        per = dt / (hi - lo)
        cand = (planner.counts[Count.CANDIDATES] - steer0) / (hi - lo)
        rows.append((n, per * 1e6, planner.near_radius(), cand, res.cost, dc / (hi - lo) * 1e6,
                     at_n))
        out(f"  n = {n:>7}: {per * 1e6:8.1f} us/node ({dc / (hi - lo) * 1e6:.1f} CPU)   "
            f"radius {planner.near_radius():.3f}   {cand:6.1f} steered candidates/node   "
            f"best cost {res.cost:.4f}   {at_n:.1f} CPU-s from the start to n")
    n = planner.tree.n
    rss = (_rss_bytes() - rss0) / n
    g = planner.goal
    goal_b = sum(getattr(g, k).nbytes for k in ("cost", "tf", "pen", "lam", "xf", "kind",
                                                "status", "opt")) / g.cap
    tree_b = planner.tree.nbytes() / planner.tree.cap + goal_b
    out(f"  memory: {rss:.0f} B/node resident-set growth over {n} nodes; tree arrays "
        f"{tree_b:.0f} B/node (with goal edges)")
    if rows:
        out(f"  time per node {rows[-1][0]} vs {rows[0][0]}: "
            f"{rows[-1][1] / rows[0][1]:.2f}x")
    return rows, rss


def run(args) -> int:
    problems = [q for p in args.problems for q in (ISSUE10 if p == "issue10" else (p,))]
    planners = args.planners
    if getattr(args, "cpu_marks", None):
        cpu_anytime(problems, planners, args.seeds, args.cpu_marks)
    elif not args.scale_only:
        print(f"{'problem':<18} {'planner':<20} {'nodes':>6} {'wall(s)':>9} {'cpu(s)':>8} "
              f"{'best cost':>10} "
              f"{'solved':>7} {'steer/n':>8} {'check/n':>8}   paper (time / cost)")
        quality(problems, planners, args.seeds, args.nodes, numpy_too=args.numpy,
                nlp=getattr(args, "nlp", "off"))
    if args.scale or args.scale_only:
        name = args.scale_planner
        pname = getattr(args, "scale_problem", "di2d")
        print(f"scale test: {name} on {pname}, " + ("Karaman-Frazzoli radius" if
              name == "kino-informed" else f"shrinking radius, gamma {args.gamma}"))
        scale(args.scale_sizes, args.gamma, planner_name=name, problem_name=pname)
    return 0
