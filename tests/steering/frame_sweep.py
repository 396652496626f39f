"""The scaled frame's certified search (Python twin, SCALED_FRAME; the C:
codegen/walk_frame_c.py) against the independent reference: wrong minima, certified searches
and exact probes per candidate per regime (the same check as tests/sweep.py's global one).
Run as a script:

    python tests/steering/frame_sweep.py --pairs 25 cartpole_upright
    python tests/steering/frame_sweep.py --pairs 5 --first-order pendulum_up
    python tests/steering/frame_sweep.py --pairs 25 --no-left cartpole_upright

(models: a bundled one with unstable modes, or one of frame_models.SPECS)."""
import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from frame_models import frame_search, random_pairs  # noqa: E402
from kinorrt.steering import walk  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--regimes", default="nominal,nearby,fast,scaled_1e-3")
    ap.add_argument("--kinds", default="fixed,pff")
    ap.add_argument("--first-order", action="store_true",
                    help="without the second-order bound (walk.SECOND = False)")
    ap.add_argument("--no-left", action="store_true",
                    help="without the left-side bound (walk_frame.LEFT = False)")
    a = ap.parse_args(argv)
    walk.SECOND = not a.first_order
    from kinorrt.steering import walk_frame
    walk_frame.LEFT = not a.no_left
    from regimes import pairs
    import kinorrt
    for kind in a.kinds.split(","):
        found = frame_search(a.model, kind)
        if found is None:
            print(f"{kind}: no scaled frame (rank-deficient C V_u)")
            continue
        ref, p, row = found
        for regime in a.regimes.split(","):
            rng = np.random.default_rng(77)
            if a.model in __import__("frame_models").SPECS:
                x0, tg = random_pairs(ref, kind, a.pairs, rng)
            else:
                x0, tg = pairs(kinorrt.load_model(a.model), kind, regime, a.pairs, rng)
            wrong, worst, exact, cert = 0, -np.inf, [], 0
            t0 = time.process_time()
            for i in range(a.pairs):
                n = [0]

                def probe(t, n=n):
                    n[0] += 1
                    return row(t)
                tf, ok = walk.walk(probe, x0[i], p, tg[i])
                exact.append(n[0])
                cert += ok
                c = ref.costs_at(kind, x0[i:i + 1], tg[i:i + 1], np.array([tf]))[0]
                grid = ref.search_grid(float(c) * 1.01)
                best = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], grid).min(1)[0]
                if not c <= best * (1 + 1e-6):
                    best = min(best, ref.brute_force(kind, x0[i:i + 1], tg[i:i + 1],
                                                     grid=grid)[1][0])
                worst = max(worst, (c - best) / best)
                wrong += not (c <= best * (1 + 1e-6) + 1e-12)
            print(f"{kind:5s} {regime:11s} pairs={a.pairs} wrong={wrong} "
                  f"max (cost - reference best) / best={worst:.1e} certified={cert} "
                  f"exact probes median={np.median(exact):.0f} max={max(exact)} "
                  f"cpu={time.process_time() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
