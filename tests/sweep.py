"""The global-optimum sweep: N random pairs per regime (tests/regimes.py) steered by a generated
model and checked against the independent reference (tests/reference.py).

For each pair: the generated cost at the returned tf against the reference's cost there
(relative error; a pair above 1e-9 is re-checked by `mp_cost`, in mpmath, at its tf: the float
reference itself is off by up to 1e-7 at the cart-pole's tiny PFF tf, where the generated cost
agrees with mpmath to 5e-14), and the
generated cost against the reference's best over its search grid (a dense log grid, plus a
uniform one for oscillating A, then Brent around the best grid minima where the grid beats the
generated cost; with unstable modes the Riccati ODE of tests/reference_long.py from 50 / mu on,
where the float doubling drifts). A wrong minimum is a generated cost above the reference's best by more than
1e-6 relative, confirmed in mpmath (`confirm`: the float reference is off by a few 1e-6 near
tiny tf on some models, so a flagged pair is wrong unless the mpmath minimum around each of
the float's lowest minima is not below the returned cost; pairs cleared that way are counted
as refuted); the cost error allows 1e-12 absolute. `tests/steering/test_reference.py` asserts
zero of them (`check_global`); run as a script it prints the counts and times:

    python tests/sweep.py --pairs 10000 double_integrator_drag_2d spring_mass_2d
    python tests/sweep.py --pairs 1000 --regimes nominal,nearby --kinds fixed clohessy_wiltshire

one row per model, kind and regime: pairs, wrong minima, refuted flags, max relative cost error, the
steering's time (us per pair, batched) and the reference's (s). Exit status 1 when a wrong
minimum or a cost error above 1e-8 (issue 10's cost_at agreement) was found.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import optimize
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kinorrt  # noqa: E402
from reference import local_minima, mp_cost, mp_digits  # noqa: E402
from reference_long import reference_for  # noqa: E402
from regimes import REGIMES, pairs  # noqa: E402

WRONG_REL = 1e-6          # a generated cost this far above the reference's best is wrong
COST_REL = 1e-8           # ... and this far from the reference's cost at its own tf
RECHECK_REL = 1e-9        # a float reference's error above this is re-checked in mpmath
CHUNK = 500
MP_DIGITS = 400           # beyond this working precision a flagged pair stays wrong
MP_MINIMA = 5             # the float's lowest local minima re-checked in mpmath per pair


@dataclass
class Sweep:
    name: str
    kind: str
    regime: str
    pairs: int
    wrong: np.ndarray            # indices of wrong minima
    cost_err: float              # max relative error of the cost at the returned tf
    cost_checked: int            # pairs whose cost at tf was checked
    steer_s: float               # the generated steering's wall time (batched)
    ref_s: float                 # the reference's
    got: object = None           # SteerBatch
    best: np.ndarray = None      # the reference's best costs
    refuted: int = 0             # flagged pairs cleared by mpmath (`confirm`)

    def row(self) -> str:
        return (f"{self.name:28s} {self.kind:5s} {self.regime:12s} {self.pairs:6d} "
                f"{self.wrong.size:6d} {self.refuted:7d} {self.cost_err:10.2e} "
                f"{self.steer_s / self.pairs * 1e6:9.2f} {self.ref_s:8.1f}")


HEADER = (f"{'model':28s} {'kind':5s} {'regime':12s} {'pairs':>6s} {'wrong':>6s} {'refuted':>7s} "
          f"{'max cost err':>10s} {'us/pair':>9s} {'ref s':>8s}")


def run(name, kind, regime, count, seed, cost_pairs=None) -> Sweep:
    """The sweep of one model, kind and regime (module docstring); the cost at the returned
    tf is checked on the first ``cost_pairs`` pairs (all when None). BLAS runs on one thread
    meanwhile: the reference's stacked small expms took 25x the CPU time with OpenBLAS's
    threads spinning on this 2-core machine."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(name, kind, regime, count, seed, cost_pairs)


def _run(name, kind, regime, count, seed, cost_pairs):
    model = kinorrt.load_model(name)
    ref = reference_for(model)
    rng = np.random.default_rng(seed)
    x0, tg = pairs(model, kind, regime, count, rng)
    t = time.perf_counter()
    got = model.steer(kind, x0, tg)
    steer_s = time.perf_counter() - t
    t = time.perf_counter()
    k = count if cost_pairs is None else min(count, cost_pairs)
    err = np.empty(k)
    for lo in range(0, k, CHUNK):
        hi = min(k, lo + CHUNK)
        c = ref.costs_at(kind, x0[lo:hi], tg[lo:hi], got.tf[lo:hi])
        err[lo:hi] = _rel_err(c, got.cost[lo:hi])
    for j in np.flatnonzero(~(err <= RECHECK_REL)):  # the float reference's verdict re-checked
        t_j = got.tf[j]
        if np.isfinite(t_j) and t_j > 0 and mp_digits(model, t_j) <= MP_DIGITS:
            err[j] = _rel_err(np.array([mp_cost(model, kind, x0[j], tg[j], t_j)]),
                              got.cost[j:j + 1])[0]
    err = float(err.max()) if k else 0.0
    grid = ref.search_grid(float(np.nanmax(got.cost)) * 1.01 if np.isfinite(
        np.nanmax(got.cost)) else 1e3)
    best = np.empty(count)
    for lo in range(0, count, CHUNK):
        best[lo:lo + CHUNK] = ref.costs(kind, x0[lo:lo + CHUNK], tg[lo:lo + CHUNK], grid).min(1)
    suspect = np.flatnonzero(~(got.cost <= best))
    if suspect.size:
        _, refined = ref.brute_force(kind, x0[suspect], tg[suspect], grid=grid)
        best[suspect] = np.minimum(best[suspect], refined)
    # times the reference skipped (cost >= t there) must lie above every best cost
    assert not (best[np.isfinite(best)] >= getattr(ref, "unresolved_t", np.inf)).any(), \
        f"the reference skipped t >= {ref.unresolved_t} below a best cost"
    flagged = np.flatnonzero(~(got.cost <= best * (1 + WRONG_REL) + 1e-12))
    wrong = np.array([j for j in flagged
                      if confirm(model, ref, kind, x0[j], tg[j], got.tf[j], got.cost[j], grid)],
                     dtype=int)
    return Sweep(name, kind, regime, count, wrong, err, k, steer_s, time.perf_counter() - t,
                 got, best, flagged.size - wrong.size)


def _rel_err(ref_cost, cost):
    """Relative errors of ``cost`` against ``ref_cost`` beyond 1e-12 absolute (inf where
    either is not finite)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.maximum(np.abs(ref_cost - cost) - 1e-12, 0.0) / np.abs(ref_cost)
    return np.where(np.isfinite(ref_cost) & np.isfinite(e), e, np.inf)


def confirm(model, ref, kind, x0, target, tf, cost, grid) -> bool:
    """Whether a pair the float reference flags is wrong in mpmath: the returned cost is
    recomputed by `mp_cost` at tf, and the float grid's lowest point and lowest local minima
    (MP_MINIMA, a superset of those `brute_force` refines) are each minimised by `mp_cost` between its grid neighbours; True when
    one of those lies more than WRONG_REL below, when tf is not finite, or when a point
    needs more than MP_DIGITS digits (then it cannot be cleared)."""
    if not (np.isfinite(tf) and tf > 0):
        return True
    c = ref.costs(kind, x0[None], target[None], grid)[0]
    loc = local_minima(c)
    loc = np.union1d(loc[np.argsort(c[loc])][:MP_MINIMA], [int(np.nanargmin(c))])
    lo_t, hi_t = grid[np.maximum(loc - 1, 0)], grid[np.minimum(loc + 1, len(grid) - 1)]
    if max(mp_digits(model, tf), mp_digits(model, float(hi_t.max())),
           mp_digits(model, float(lo_t.min()))) > MP_DIGITS:
        return True
    mine = mp_cost(model, kind, x0, target, tf)
    for lo, hi in zip(lo_t, hi_t):
        r = optimize.minimize_scalar(lambda t: mp_cost(model, kind, x0, target, t),
                                     bounds=(lo, hi), method="bounded",
                                     options={"xatol": 1e-12 * hi})
        if r.fun * (1 + WRONG_REL) + 1e-12 < mine:
            return True
    return False


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python tests/sweep.py", description=__doc__.split("\n")[0])
    p.add_argument("models", nargs="+", help="generated model names (or folders)")
    p.add_argument("--pairs", type=int, default=10000)
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--kinds", default=None, help="comma-separated (default: the model's)")
    p.add_argument("--regimes", default=",".join(REGIMES), help="comma-separated")
    p.add_argument("--cost-pairs", type=int, default=None,
                   help="pairs whose cost at tf is checked (default all)")
    a = p.parse_args(argv)
    regimes = a.regimes.split(",")
    for r in regimes:
        if r not in REGIMES:
            p.error(f"--regimes: expected some of {','.join(REGIMES)}, got {r!r}")
    bad = 0
    print(HEADER, flush=True)
    for name in a.models:
        model = kinorrt.load_model(name)
        kinds = a.kinds.split(",") if a.kinds else [str(k) for k in model.kinds]
        for kind in kinds:
            for regime in regimes:
                s = run(name, kind, regime, a.pairs, a.seed, a.cost_pairs)
                print(s.row(), flush=True)
                bad += s.wrong.size > 0 or not s.cost_err <= COST_REL
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
