"""`kinorrt bench geometry`: microseconds per call of the planner's geometry hot path.

``World.point_free`` (single points), ``NearestIndex.nearest`` / ``within`` (uniform points
in the di2d domain, 1k to 100k, radius of the shrinking-radius scale test) and
``EdgeChecker.poly_valid`` on real edges: pairs of random states of the bundled di2d
(circles) and quadrotor (boxes) problems, steered with the generated ``steer('fixed')`` and
expanded with ``poly``. Prints median (and mean, for edges) microseconds per call.

Edges of the bundled non-nilpotent problems (spring_mass, cartpole, cw_rendezvous; the same
kind of random pairs) are timed through the planner's check, `ClosedFormEdges.sampled_valid`
(`kinorrt.kernels.CertKernel` where the kernels are enabled, else its numpy twin
`kinorrt.world.linear.CertifiedSampling`: samples, margins, refinement), side by side
with the uniform dense sampling it replaced (every DENSE_DT seconds, one global
`linear_speed_bound`, `EdgeChecker.sampled_valid`); both accept only valid edges, the
counts of differing verdicts say how often one of them rejected a valid edge; then the
numpy twin against the planner's check (the "twin/certified" ratio; the same verdicts).

``--old DIR`` times a copy of older ``geometry.py`` / ``nearest.py`` in DIR side by side on
the same inputs (in the same process, interleaved) and checks that the edge verdicts agree.
The machine may be shared: compare the ratios, not the absolute numbers.
"""
from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

from kinorrt.flags import int_list, nonnegative_int, positive_int
from kinorrt.planners.counts import new_counts
from kinorrt.planners.edges import ClosedFormEdges
from kinorrt.problem.load import load_problem
from kinorrt.steering.model import load_model
from kinorrt.steering.protocol import SteerKind
from kinorrt.world import geometry, nearest
from kinorrt.world.linear import CertifiedSampling, linear_speed_bound

SIZES = (1000, 10000, 100000)
LINEAR = ("spring_mass", "cartpole", "cw_rendezvous")
DENSE_DT = 0.01        # the step of the dense sampling the certified check replaced


def add_arguments(parser) -> None:
    parser.add_argument("--old", default=None, help="folder with older geometry.py and "
                        "nearest.py to time side by side")
    parser.add_argument("--edges", type=positive_int, default=2000, help="edges per problem")
    parser.add_argument("--linear-edges", type=positive_int, default=200,
                        help="edges per non-nilpotent problem (0.2-20 ms each, dense)")
    parser.add_argument("--queries", type=positive_int, default=2000, help="queries per size")
    parser.add_argument("--sizes", type=int_list, default=list(SIZES),
                        help="NearestIndex sizes (default 1000,10000,100000)")
    parser.add_argument("--repeats", type=positive_int, default=3, help="repeats per call (median)")
    parser.add_argument("--seed", type=nonnegative_int, default=0)


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod                   # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def _per_call(fn, items, repeats):
    """Per-item median over ``repeats`` of the wall time of ``fn(item)`` (seconds)."""
    out = np.empty((len(items), repeats))
    clock = time.perf_counter
    for r in range(repeats):
        for i, it in enumerate(items):
            t = clock()
            fn(it)
            out[i, r] = clock() - t
    return np.median(out, axis=1)


def _steered(problem, model, count, rng):
    """Real edges between random states of the problem (positions free, other states in
    the sampling box), targets within the planner's radius: (x0, lam, tf, xf) rows."""
    lo, hi = np.asarray(problem.sample_lower), np.asarray(problem.sample_upper)
    pos = np.asarray(problem.position)
    states = []
    while len(states) < 2 * count:
        x = rng.uniform(lo, hi)
        if problem.world.point_free(x[pos]):
            states.append(x)
    X = np.array(states)
    x0, x1 = X[:count], X[count:].copy()
    step = float(problem.planner.radius)
    delta = x1[:, pos] - x0[:, pos]
    far = np.linalg.norm(delta, axis=1, keepdims=True) / step
    x1[:, pos] = x0[:, pos] + delta / np.maximum(far, 1.0) * rng.uniform(0.2, 1.0, (count, 1))
    b = model.steer(SteerKind.FIXED, x0, x1)
    return [(x0[i], b.lam[i], float(b.tf[i]), b.xf[i]) for i in range(count)
            if np.isfinite(b.tf[i]) and b.tf[i] > 0]


def _edges(problem, model, count, rng):
    """`_steered` edges as (Cx, Cu, tf) triples (nilpotent models)."""
    return [(*model.poly(x0, lam, tf), tf) for x0, lam, tf, _ in
            _steered(problem, model, count, rng)]


def _dense_valid(edges, model, checker):
    """The uniform dense sampling the certified check replaced (module docstring)."""
    BRB = model.B @ np.linalg.solve(model.R, model.B.T)

    def valid(e):
        x0, lam, tf, xf = e
        t = np.linspace(0.0, tf, max(2, int(np.ceil(tf / DENSE_DT)) + 1))
        if model.two_sided:
            x, u, mus = model.trajectory_ends(x0, xf, tf, t)
        else:
            (x, u), mus = model.trajectory(x0, lam, tf, t), None
        if not np.isfinite(x).all():
            return False
        v = linear_speed_bound(model.A, BRB, model.c, t, x, lam, tf, checker.position, mus)
        return checker.sampled_valid(t, x, u, v)
    return valid


def _linear_rows(args, rng) -> None:
    for pname in LINEAR:
        problem = load_problem(pname)
        model = load_model(problem.model)
        edges = _steered(problem, model, args.linear_edges, rng)
        checker = geometry.EdgeChecker.for_problem(problem)
        solver = ClosedFormEdges(model, checker, problem.position, new_counts(), None)
        twin = CertifiedSampling(model.A, model.B, model.R, model.c, model.unstable_rate)
        tw_checker = geometry.EdgeChecker.for_problem(problem)

        def twin_valid(e):
            ev = None if not model.two_sided else \
                (lambda t: model.trajectory_ends(e[0], e[3], e[2], t))
            return twin.valid(tw_checker, e[0], e[1], e[2], ev)
        fns = {"dense": _dense_valid(edges, model, checker),
               "certified": lambda e: solver.sampled_valid(e[0], e[1], e[2], e[3]),
               "twin": twin_valid}
        verdicts = {k: np.array([f(e) for e in edges]) for k, f in fns.items()}
        times = {k: _per_call(f, edges, args.repeats) for k, f in fns.items()}
        d, c = verdicts["dense"], verdicts["certified"]
        pair = {k: times[k] for k in ("dense", "certified")}
        _row(f"{pname} linear ({len(edges)} edges)", pair,
             f"  valid {c.mean():.0%}; only dense {int((d & ~c).sum())}, only certified "
             f"{int((c & ~d).sum())}; median tf {np.median([e[2] for e in edges]):.3g}")
        _row("  mean over edges", {k: np.array([t.mean()]) for k, t in pair.items()})
        _row("  numpy twin / certified", {k: times[k] for k in ("twin", "certified")},
             f"  verdicts differ on {int((verdicts['twin'] != c).sum())}")


def _checker(geometry, problem):
    w = problem.world
    obs = [geometry.Sphere(o.center, o.radius) if hasattr(o, "radius")
           else geometry.Box(o.lo, o.hi) if hasattr(o, "lo") else o for o in w.obstacles]
    world = geometry.World(w.lower, w.upper, obs, w.robot_radius)
    return world, geometry.EdgeChecker(world, problem.position, problem.state_lower,
                                       problem.state_upper, problem.input_lower,
                                       problem.input_upper)


def _row(label, times, extra=""):
    cells = "  ".join(f"{name} {np.median(t) * 1e6:7.2f}" for name, t in times.items())
    ratio = ""
    if len(times) == 2:
        old, new = times.values()
        ratio = f"  old/new {np.median(old) / np.median(new):5.1f}x"
    print(f"{label:34s} {cells}{ratio}{extra}")


def run(args) -> int:
    impls = {"new": (geometry, nearest)}
    if args.old:
        d = Path(args.old)
        impls = {"old": (_load(d / "geometry.py", "_old_geometry"),
                         _load(d / "nearest.py", "_old_nearest")), **impls}
    rng = np.random.default_rng(args.seed)
    print(f"median us per call (median of {args.repeats} repeats per input)")
    for pname in ("di2d", "quadrotor"):
        problem = load_problem(pname)
        model = load_model(problem.model)
        worlds = {k: _checker(g, problem) for k, (g, _) in impls.items()}
        lo, hi = problem.world.lower, problem.world.upper
        pts = list(rng.uniform(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo),
                               (args.queries, len(lo))))
        _row(f"{pname} point_free",
             {k: _per_call(w.point_free, pts, args.repeats) for k, (w, _) in worlds.items()})
        edges = _edges(problem, model, args.edges, rng)
        verdicts = {k: [c.poly_valid(*e) for e in edges] for k, (_, c) in worlds.items()}
        times = {k: _per_call(lambda e, c=c: c.poly_valid(*e), edges, args.repeats)
                 for k, (_, c) in worlds.items()}
        new_v = np.array(verdicts["new"])
        agree = "" if len(impls) == 1 else \
            f"  verdicts differ on {int((np.array(verdicts['old']) != new_v).sum())}"
        _row(f"{pname} poly_valid ({len(edges)} edges)", times,
             f"  valid {new_v.mean():.0%}{agree}")
        for label, sel in (("valid", new_v), ("rejected", ~new_v)):
            if sel.any():
                _row(f"  {label} edges", {k: t[sel] for k, t in times.items()})
        _row("  mean over edges", {k: np.array([t.mean()]) for k, t in times.items()})
    _linear_rows(args, rng)
    for n in args.sizes:
        P = rng.uniform(0.0, 20.0, (n, 2))
        Q = list(rng.uniform(0.0, 20.0, (args.queries, 2)))
        r = min(3.0, 20.0 * (np.log(n) / n) ** 0.5)
        idx = {}
        for k, (_, nmod) in impls.items():
            idx[k] = nmod.NearestIndex(2)
            idx[k].extend(P)
        _row(f"nearest N={n}",
             {k: _per_call(ix.nearest, Q, args.repeats) for k, ix in idx.items()})
        _row(f"within N={n} r={r:.3f}",
             {k: _per_call(lambda q, ix=ix: ix.within(q, r), Q, args.repeats)
              for k, ix in idx.items()})
    return 0


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(prog="python -m kinorrt.bench.geometry")
    add_arguments(parser)
    raise SystemExit(run(parser.parse_args()))
