"""`kinorrt bench fingerprint`: hashes of the trees the planners grow, to show that a change
leaves them identical bit for bit (a refactor, a kernel, a faster path).

For each planner, bundled problem, node budget and seed it grows a tree with
``make_planner(name, load_model(problem.model), problem, default_rng(seed))`` and
``solve(Budget(nodes=N))`` and hashes (SHA-256, first 16 hex digits) the tree's arrays (states,
costates, costs, edge costs, arrival times, penalties, parents, steering kinds, optimal flags),
the planner's nonzero counters (a counter added later that stays zero changes nothing) and the
result's status and cost. ``--out FILE`` writes the hashes as
JSON; ``--compare FILE`` reads such a file and reports every case that differs (exit code 1).
Hashes are exact: the same code on another machine (another libm or BLAS) may differ, so
compare runs of one machine. The default cases are the ones issue 12's redesign was checked on
(44 runs); run it once with ``KINORRT_KERNELS=0`` too for the numpy paths.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.flags import csv_list
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model

PLANNERS = ("kino", "kinodynamic", "kino-delayed", "kinodynamic-delayed")
CASES = ([("di2d", n, s) for n in (300, 1200) for s in (0, 1, 2)]
         + [("di2d_region", 800, s) for s in (0, 1)] + [("di3d", 500, 0)]
         + [("quadrotor_code", 300, s) for s in (0, 1)])
_ARRAYS = ("states", "lam", "cost", "edge_cost", "tf", "penalty", "parent", "kind", "optimal")


def add_arguments(parser) -> None:
    parser.add_argument("--planners", type=csv_list, default=list(PLANNERS),
                        help="comma-separated planners (default the paper's four)")
    parser.add_argument("--out", default=None, help="write the hashes to this JSON file")
    parser.add_argument("--compare", default=None,
                        help="a JSON file of an earlier run: report the cases that differ")


def fingerprint(planner, result) -> str:
    """The hash of a solved planner's tree, counters and ``result`` (its `solve`'s; see the
    module docstring)."""
    t = planner.tree
    h = hashlib.sha256()
    for k in _ARRAYS:
        h.update(np.ascontiguousarray(getattr(t, k)[:t.n]).tobytes())
    counts = {k: v for k, v in sorted(planner.counts.items()) if v}   # a new, idle counter
    h.update(json.dumps(counts, default=str).encode())                # is no change
    h.update(repr((result.status, result.cost)).encode())
    return h.hexdigest()[:16]


def fingerprints(planners=PLANNERS, cases=CASES, echo=print) -> dict[str, str]:
    """{"problem/planner/nN/sS": hash} for every planner and case."""
    out = {}
    for prob, n, seed in cases:
        problem = load_problem(prob)
        model = load_model(problem.model)
        for name in planners:
            pl = make_planner(name, model, problem, np.random.default_rng(seed))
            res = pl.solve(Budget(nodes=n))
            key = f"{prob}/{name}/n{n}/s{seed}"
            out[key] = fingerprint(pl, res)
            echo(f"{key:40s} {out[key]}")
    return out


def _read(path: str) -> dict:
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, ValueError) as e:
        raise UsageError("--compare", f"expected a JSON file written by --out; {path}: {e}")
    if not isinstance(data, dict):
        raise UsageError("--compare", f"expected a JSON object of hashes in {path}")
    return data


def run(args) -> int:
    before = _read(args.compare) if args.compare else None
    got = fingerprints(args.planners)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(got, f, indent=1, sort_keys=True)
    if before is None:
        return 0
    common = [k for k in got if k in before]
    differ = [k for k in common if got[k] != before[k]]
    for k in differ:
        print(f"DIFFERS {k}: {before[k]} -> {got[k]}")
    print(f"{len(common) - len(differ)}/{len(common)} identical to {args.compare}"
          + (f" ({len(got) - len(common)} cases not in it)" if len(common) < len(got) else ""))
    return 1 if differ else 0
