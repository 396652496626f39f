"""`kinorrt bench steer`: microseconds per candidate of the generated steering, single call
and batched (K = 32 and 1000), against the numeric scipy route on the same pairs.

Times are process CPU time (time.process_time), medians over repeats: on a shared machine
they are far steadier than wall time. The numeric route runs with one BLAS thread
(threadpoolctl): idle OpenBLAS threads spinning on a small machine otherwise add process time
at random; its figure is the median over passes of the per-pair mean."""
from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

import kinorrt.kernels  # noqa: F401  (registers the C passes of the K(t) table search)
from kinorrt.flags import nonnegative_int, positive_int
from kinorrt.steering.model import load_model
from kinorrt.steering.numeric import NumericSteer
from kinorrt.steering.protocol import SteerKind

DEFAULT_MODELS = ("double_integrator_2d", "double_integrator_3d", "quadrotor_10d",
                  "double_integrator_drag_2d", "cartpole_upright", "spring_mass_2d",
                  "clohessy_wiltshire")


def add_arguments(parser) -> None:
    parser.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS))
    parser.add_argument("--repeats", type=positive_int, default=7,
                        help="timing repeats (median)")
    parser.add_argument("--numeric-pairs", type=positive_int, default=10)
    parser.add_argument("--seed", type=nonnegative_int, default=0)


def _pairs(model, kind, K, rng):
    """RRT*-like neighbour pairs: positions (the sampled part) in a 20-unit box with targets
    within 4 units, every other component uniform in [-1, 1] at both ends."""
    samp = model.sampled
    x0 = rng.uniform(-1, 1, (K, model.n))
    x1 = rng.uniform(-1, 1, (K, model.n))
    x0[:, samp] = rng.uniform(0, 20, (K, len(samp)))
    x1[:, samp] = x0[:, samp] + rng.uniform(-4, 4, (K, len(samp)))
    return x0, (x1 if kind == SteerKind.FIXED else x1[:, samp])


def _median_time(fn, repeats):
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return float(np.median(times))


NUMERIC_PASSES = 3


def _numeric_time(num, kind, x0, xt, passes):
    """Median over passes of the CPU time per pair of the numeric route (one BLAS thread),
    and its results of the last pass."""
    times = []
    with threadpool_limits(limits=1, user_api="blas"):
        for _ in range(passes):
            t0 = time.process_time()
            ref = [num.steer(kind, x0[i], xt[i]) for i in range(len(x0))]
            times.append((time.process_time() - t0) / len(x0))
    return float(np.median(times)), ref


def _margin(model, kind) -> float:
    """How far (relative) a generated cost may lie above the numeric route's before the bench
    flags it: 1e-9 for the exact nilpotent path, the certified search's EPS_REL for the
    non-nilpotent ones (codegen/walk.py: within EPS_REL of the global minimum)."""
    walk = model.manifest["model"].get("walk") or {}
    return max(1e-9, float(walk.get(str(kind), {}).get("eps_rel", 0.0)))


def run(args) -> int:
    head = f"{'model':28s} {'kind':5s} {'single':>9s} {'K=32':>8s} {'K=1024':>8s} " \
           f"{'numeric':>10s} {'ratio':>8s}  (us per candidate, median of {args.repeats})"
    print(head)
    for name in args.models:
        model = load_model(name)
        num = NumericSteer(model)
        # the same pairs for every folder of a model (an A/B of two artifacts of one model)
        rng = np.random.default_rng(args.seed)
        for kind in model.kinds:
            x0, xt = _pairs(model, kind, 1024, rng)
            # every figure over the same 1024 pairs: the cost per pair depends on the pair
            single = _median_time(lambda: [model.steer(kind, x0[i], xt[i])
                                           for i in range(1024)], args.repeats) / 1024
            k32 = _median_time(lambda: [model.steer(kind, x0[i:i + 32], xt[i:i + 32])
                                        for i in range(0, 1024, 32)], args.repeats) / 1024
            k1000 = _median_time(lambda: model.steer(kind, x0, xt), args.repeats) / 1024
            P = args.numeric_pairs
            numeric, ref = _numeric_time(num, kind, x0[:P], xt[:P], NUMERIC_PASSES)
            gen = model.steer(kind, x0[:P], xt[:P]).cost
            margin = _margin(model, kind)
            worse = sum(g > r[1] * (1 + margin) for g, r in zip(gen, ref))
            # searches that could not certify their minimum (NaN cost: codegen/walk.py)
            flagged = int(np.isnan(model.steer(kind, x0, xt).cost).sum())
            print(f"{name:28s} {kind:5s} {single * 1e6:9.2f} {k32 * 1e6:8.2f} "
                  f"{k1000 * 1e6:8.2f} {numeric * 1e6:10.0f} {numeric / k1000:7.0f}x"
                  + (f"  (generated worse than numeric by more than {margin:g} on {worse}/{P})"
                     if worse else "")
                  + (f"  ({flagged}/1024 uncertified)" if flagged else ""))
    return 0
