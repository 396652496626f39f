"""`kinorrt bench delayed`: does the delayed update pay? Per-node time and cost of each planner
and its delayed variant, with the compiled steering and with the numeric steering route.

The paper (Zheng and Tsiotras) reports its delayed variants 3x faster per node on the double
integrator and 2x on the quadrotor at similar cost, with MATLAB steering where every optimal
arrival time is an expensive numeric solve. The delayed update replaces that solve by one cost
evaluation at a heuristic arrival time (distance / avg_speed) for every near candidate, and
re-solves the optimum only for the edge it keeps. Whether that pays depends on the price of
the solve:

- ``compiled``: the generated closed-form steering and the C kernels (the default planners).
- ``numeric``: the same planners with steering by `kinorrt.steering.numeric` (what one writes
  without the generator, about as expensive as the paper's MATLAB: a Van Loan matrix
  exponential per trial time, a 40-point log scan and Brent for every optimal time, one
  matrix exponential for a cost at a given time). `NumericRoute` wraps the model: `steer`
  finds each row's arrival time numerically, `cost_at` evaluates each row numerically, and
  both return the closed form's costate at that time (so edges and their checks are the
  same); the planner's C kernels for ChooseParent and Rewire are off (they would call the
  compiled steering), edge checks stay compiled. Both routes run with one BLAS thread
  (threadpoolctl), as `kinorrt bench steer` does.

Every run has a node budget and a time cap (process CPU seconds, `Budget.clock`: the same
work whatever the machine's load); a run that hits the cap reports the nodes it
reached (the delayed variants can stall under state bounds: issue 14). Printed per problem,
route and planner: median wall and CPU milliseconds per node (CPU with its IQR: the steadier
figure on a shared machine), median best cost with its IQR, solved runs, runs that hit the
cap; then per pair the speed-up per node (non-delayed CPU time per node / delayed) next to
the paper's figure, and the cost ratio. ``--fallback`` also runs each delayed variant with
``PlannerSettings.fallback`` (ChooseParent at the optimal times when no candidate is valid at
the heuristic times), labelled ``+fallback``.
"""
from __future__ import annotations

import statistics
import time
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

from kinorrt.flags import choice_list, csv_list, positive_float, positive_int
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import SteerBatch, load_model
from kinorrt.steering.numeric import NumericSteer

PAIRS = (("kino", "kino-delayed"), ("kinodynamic", "kinodynamic-delayed"))
PAPER = {"double_integrator_2d": 3.0, "quadrotor_10d": 2.0, "quadrotor_10d_code": 2.0}
NODES = {"compiled": {"quadrotor": 2000, "quadrotor_code": 2000}, "numeric": {}}
DEFAULT_NODES = {"compiled": 4000, "numeric": 300}


class NumericRoute:
    """A model whose steering goes through `kinorrt.steering.numeric` (see the module doc);
    everything else is the wrapped model's."""

    def __init__(self, model):
        self._model = model
        self._numeric = NumericSteer(model)
        self.numeric_calls = 0

    def __getattr__(self, name):
        return getattr(self._model, name)

    def batch_function(self, name: str):
        """Only the compiled edge polynomial (`poly`): without the steering batches the
        planner's ChooseParent / Rewire kernels stay off and steering goes through `steer`
        and `cost_at` below; the edge-check kernel stays on."""
        return self._model.batch_function(name) if name == "poly" else None

    @staticmethod
    def _pairs(x0, target):
        x0, target = np.atleast_2d(np.asarray(x0, float)), np.atleast_2d(np.asarray(target, float))
        K = max(len(x0), len(target))
        return np.broadcast_to(x0, (K, x0.shape[1])), np.broadcast_to(target, (K, target.shape[1]))

    def steer(self, kind: str, x0, target) -> SteerBatch:
        x0, target = self._pairs(x0, target)
        tf = np.array([self._numeric.steer(kind, a, b)[0] for a, b in zip(x0, target)])
        self.numeric_calls += len(tf)
        return self._model.cost_at(kind, x0, target, tf)

    def cost_at(self, kind: str, x0, target, tf) -> SteerBatch:
        x0, target = self._pairs(x0, target)
        tf = np.broadcast_to(np.asarray(tf, float).reshape(-1), len(x0))
        for a, b, t in zip(x0, target, tf):
            self._numeric._safe(kind, a, b, float(t))
        self.numeric_calls += len(tf)
        return self._model.cost_at(kind, x0, target, tf)


def add_arguments(parser):
    parser.add_argument("--problems", type=csv_list,
                        default=["di2d", "quadrotor", "di2d_rect_bounded"],
                        help="bundled problems (default di2d,quadrotor,di2d_rect_bounded)")
    parser.add_argument("--routes", type=choice_list(("compiled", "numeric")),
                        default=["compiled", "numeric"],
                        help="steering routes: compiled, numeric (default both)")
    parser.add_argument("--seeds", type=positive_int, default=10,
                        help="seeds of the compiled route (default 10)")
    parser.add_argument("--numeric-seeds", type=positive_int, default=3,
                        help="seeds of the numeric route (default 3)")
    parser.add_argument("--nodes", type=positive_int, default=None,
                        help="node budget of the compiled route (default 4000, quadrotor 2000)")
    parser.add_argument("--numeric-nodes", type=positive_int, default=None,
                        help="node budget of the numeric route (default 300)")
    parser.add_argument("--cap", type=positive_float, default=60.0,
                        help="time cap per run in CPU seconds (default 60)")
    parser.add_argument("--fallback", action="store_true",
                        help="also run the delayed variants with the optimal-time fallback")


FALLBACK = "+fallback"


def _run(name, model, problem, seed, nodes, cap):
    settings = None
    if name.endswith(FALLBACK):
        name = name[:-len(FALLBACK)]
        settings = replace(problem.planner, fallback=True)
    planner = make_planner(name, model, problem, np.random.default_rng(seed),
                           settings=settings)
    t, c = time.perf_counter(), time.process_time()
    res = planner.solve(Budget(nodes=nodes, time=cap, clock="cpu"))   # cap: CPU seconds
    return time.perf_counter() - t, time.process_time() - c, res


def measure(problems, routes, seeds, numeric_seeds, nodes=None, numeric_nodes=None,
            cap=60.0, out=print, fallback=False) -> list[dict]:
    """Run every problem x route x planner and print the table and the pair ratios."""
    pairs = PAIRS + (tuple((a, b + FALLBACK) for a, b in PAIRS) if fallback else ())
    with threadpool_limits(limits=1, user_api="blas"):    # idle BLAS threads add CPU time
        return _measure(problems, routes, seeds, numeric_seeds, nodes, numeric_nodes, cap,
                        out, pairs)


def _measure(problems, routes, seeds, numeric_seeds, nodes, numeric_nodes, cap, out,
             pairs=PAIRS):
    rows = []
    out(f"{'problem':<18} {'route':<9} {'planner':<28} {'nodes':>6} {'wall ms/node':>12} "
        f"{'cpu ms/node [IQR]':>24} {'best cost [IQR]':>26} {'solved':>7} {'capped':>6}")
    for pname in problems:
        problem = load_problem(pname)
        base = load_model(problem.model)
        for route in routes:
            n = (numeric_nodes if route == "numeric" else nodes) or \
                NODES[route].get(pname, DEFAULT_NODES[route])
            k = numeric_seeds if route == "numeric" else seeds
            model = NumericRoute(base) if route == "numeric" else base
            _run("kino", model, problem, 999, 20, cap)                  # warm-up
            stats = {}
            for a, b in pairs:
                for name in (a, b):
                    if name in stats:
                        continue
                    walls, cpus, costs, reached, solved, capped = [], [], [], [], 0, 0
                    for seed in range(k):
                        wall, cpu, res = _run(name, model, problem, seed, n, cap)
                        walls.append(wall / max(res.nodes, 1))
                        cpus.append(cpu / max(res.nodes, 1))
                        costs.append(res.cost)
                        reached.append(res.nodes)
                        solved += bool(res.solved)
                        capped += res.nodes < n
                    row = dict(problem=pname, route=route, planner=name, nodes=n,
                               reached=statistics.median(reached),
                               wall=statistics.median(walls), cpu=statistics.median(cpus),
                               cost=statistics.median(costs), solved=solved, seeds=k,
                               capped=capped, cpu_iqr=_iqr(cpus), cost_iqr=_iqr(costs))
                    rows.append(row)
                    stats[name] = row
                    out(f"{pname:<18} {route:<9} {name:<28} {row['reached']:>6g} "
                        f"{1e3 * row['wall']:>12.3f} {1e3 * row['cpu']:>8.3f} "
                        f"[{1e3 * row['cpu_iqr'][0]:.3f}, {1e3 * row['cpu_iqr'][1]:.3f}]"
                        f"{'':>2} {row['cost']:>8.3f} [{row['cost_iqr'][0]:.3f}, "
                        f"{row['cost_iqr'][1]:.3f}] {solved:>4}/{k:<2} {capped:>6}")
            paper = PAPER.get(base.name)
            for a, b in pairs:
                ra, rb = stats[a], stats[b]
                out(f"  {pname} {route}: {b} per node {ra['cpu'] / rb['cpu']:.2f}x as fast as "
                    f"{a} (CPU; wall {ra['wall'] / rb['wall']:.2f}x), cost {rb['cost']:.3f} vs "
                    f"{ra['cost']:.3f} ({rb['cost'] / ra['cost']:.2f}x)"
                    + (f"; paper: {paper:g}x at similar cost" if paper else ""))
    return rows


def _iqr(values):
    q = np.quantile(np.asarray(values, float), [0.25, 0.75], method="inverted_cdf")
    return float(q[0]), float(q[1])


def run(args) -> int:
    measure(args.problems, args.routes, args.seeds, args.numeric_seeds, args.nodes,
            args.numeric_nodes, args.cap, fallback=args.fallback)
    return 0
