"""Stage 1b of the generator: refuse specs that cannot be evaluated in double precision.

`kinorrt.codegen.spec` checks that a spec is well formed (exactly); this module checks that its
numbers leave the compiled closed forms something to work with in IEEE doubles, and raises
a `SpecError` naming the field otherwise (so no NaN or singular solve reaches a planner):

  * every entry of A, B, c, R, S is zero or of magnitude in [TINY, HUGE] (products of two of
    them must neither underflow nor overflow: a B entry of 1e-300 makes B R^-1 B^T zero);
  * R's condition number is at most R_COND (R^-1 is formed);
  * the nonzero entries of B R^-1 B^T lie in [TINY, HUGE] (R = 1e300 gives NaN costs);
  * the Gramian at the model's own time scale t_ref = 1 / max(1, |A|_1), Jacobi-scaled,
    has a condition number at most GRAM_COND (otherwise the controllability is numerically
    lost and every cost is rounding), and so has the Gramian at SMALL_MOVE t_unit (below),
    where small moves have their optimal times: a nearly uncontrollable pair (two lags
    -d, -1.001 d driven alike, R = 1e-23: well conditioned at t_ref = 0.5, singular in
    doubles at the 1e-4 its moves take) is refused there, naming "A, B";
  * for A not nilpotent (kinorrt.codegen.modal): the modal split's eigenvector condition is at most
    SPLIT_COND, and the tables' range t_max = BASE^LEVELS STEP / |A_z|_1 is at least T_RANGE
    (a stiff |A| leaves too short a search range);
  * the time scale of the model's units, t_unit: the shortest t at which moving any one state
    component by one unit costs at most t in control energy (max_i [G(t)^-1]_ii <= t), lies
    in [T_UNIT_LO, T_UNIT_HI]. The arrival-time searches resolve t from about 1e-16
    (codegen/roots.py: S_MIN times the smallest bound) to T_RANGE and beyond; t_unit in
    range leaves eight decades of move sizes on each side. Outside it the optimal times of
    moves in the spec's units fall outside what the search resolves (B = R = 1e30 with
    A = 1e30: t_unit ~ 1e-37, steering returned 5e-14) or the costs are astronomically large
    (A = 1e-90: t_unit ~ 1e45, costs ~1e155): refused, naming "B, R" (rescale the state,
    input or time units).
"""
from __future__ import annotations

import numpy as np
import sympy as sp
from scipy import linalg

from kinorrt.codegen import modal
from kinorrt.codegen.spec import LinearModel
from kinorrt.errors import SpecError

TINY, HUGE = 1e-100, 1e100
R_COND = 1e10
GRAM_COND = 1e12
SMALL_MOVE = 1e-2      # below t_unit: the time scale of small moves, checked like t_ref
SPLIT_COND = 1e8
T_RANGE = 1e3
T_UNIT_LO, T_UNIT_HI = 1e-8, 1e4
UNIT_GRID = np.geomspace(1e-12, 1e8, 81)     # where t_unit is looked for (4 per decade)


def _floats(M: sp.Matrix, field: str) -> np.ndarray:
    out = np.zeros(M.shape)
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            v = M[i, j]
            f = float(v)
            where = f"{field}[{i}][{j}]" if M.shape[1] > 1 or field != "c" else f"{field}[{i}]"
            if v != 0 and not (TINY <= abs(f) <= HUGE):
                raise SpecError(where, f"{f:.3g} cannot be evaluated in double precision: "
                                       f"expected 0 or a magnitude in [{TINY:g}, {HUGE:g}] "
                                       "(rescale the model's units)")
            out[i, j] = f
    return out


def gramians(A: np.ndarray, BRB: np.ndarray, t: np.ndarray) -> np.ndarray:
    """G(t) (len(t), n, n) in doubles: Van Loan at a short step h = t / 2^k (|A| h <= 1/4,
    B R^-1 B^T normalised: G is linear in it), then k doublings G(2h) = G(h) + e^{Ah} G(h)
    e^{A^T h} (only PSD terms; may overflow to inf with unstable modes at large t)."""
    n = A.shape[0]
    q = float(np.abs(BRB).max())
    k = np.maximum(0, np.ceil(np.log2(t * max(1.0, float(np.abs(A).max())) / 0.25))).astype(int)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = A, BRB / q, -A.T
    out = np.empty((len(t), n, n))
    with np.errstate(over="ignore", invalid="ignore"):
        for j, (tj, kj) in enumerate(zip(t, k)):
            E = linalg.expm(M * (tj / 2.0 ** kj))
            P, G = E[:n, :n], E[:n, n:] @ E[:n, :n].T * q
            for _ in range(kj):
                G, P = G + P @ G @ P.T, P @ P
            out[j] = (G + G.T) / 2
    return out


def _scaled_cond(G: np.ndarray) -> float:
    """The Jacobi-scaled condition number of a Gramian; inf when it is singular or not finite."""
    d = np.sqrt(np.abs(np.diag(G)))
    if (d == 0).any() or not np.isfinite(G).all():
        return float("inf")
    try:
        return float(np.linalg.cond(G / d[:, None] / d[None, :]))
    except np.linalg.LinAlgError:
        return float("inf")


def unit_time(A: np.ndarray, BRB: np.ndarray, grams=None) -> float:
    """t_unit (module docstring) on UNIT_GRID: inf when no grid time qualifies, the grid's
    first time when every one does. ``grams``: `gramians` on UNIT_GRID, when computed."""
    for t, G in zip(UNIT_GRID, gramians(A, BRB, UNIT_GRID) if grams is None else grams):
        if not np.isfinite(G).all():
            return float(t)                  # grown past doubles: every move is cheap
        d = np.sqrt(np.abs(np.diag(G)))
        if (d == 0).any():
            continue
        Gs = G / d[:, None] / d[None, :]
        if not _scaled_cond(G) <= GRAM_COND:
            continue
        energy = np.diag(np.linalg.inv(Gs)) / d ** 2
        if energy.max() <= t:
            return float(t)
    return float("inf")


def small_move_condition(grams, t_unit: float) -> tuple[float, float]:
    """(t_small, cond): the grid time SMALL_MOVE below t_unit, where small moves (SMALL_MOVE
    units: a 1e-3 move of a chain of integrators takes about 1e-2 of t_unit) have their
    optimal times, and the Gramian's scaled condition there (inf: singular)."""
    t_small = t_unit * SMALL_MOVE
    j = int(np.searchsorted(UNIT_GRID, t_small * (1 - 1e-12)))
    j = min(j, UNIT_GRID.size - 1)
    G = grams[j]
    return float(UNIT_GRID[j]), (_scaled_cond(G) if np.isfinite(G).all() else 0.0)


def check(model: LinearModel) -> None:
    """Raise SpecError (naming the field) when the model cannot be evaluated in doubles."""
    A = _floats(model.A, "A")
    B = _floats(model.B, "B")
    _floats(model.c, "c")
    R = _floats(model.R, "R")
    if model.S is not None:
        _floats(model.S, "S")
    cond = np.linalg.cond(R)
    if not cond <= R_COND:
        raise SpecError("R", f"condition number {cond:.3g} exceeds {R_COND:g}: R^-1 is formed "
                             "in double precision (rescale the inputs)")
    BRB = B @ np.linalg.solve(R, B.T)
    nz = np.abs(BRB[np.abs(BRB) > 0])
    if nz.size == 0 or nz.min() < TINY or nz.max() > HUGE:
        lo, hi = (nz.min(), nz.max()) if nz.size else (0.0, 0.0)
        raise SpecError("B, R", f"B R^-1 B^T has entries of magnitude {lo:.3g} to {hi:.3g}: "
                                f"expected [{TINY:g}, {HUGE:g}] (rescale R or the inputs)")
    t_ref = 1.0 / max(1.0, float(np.abs(A).sum(0).max()))
    gc = _scaled_cond(gramians(A, BRB, np.array([t_ref]))[0])
    if not gc <= GRAM_COND:
        raise SpecError("A, B", f"the Gramian at t = {t_ref:.3g} has (scaled) condition number "
                                f"{gc:.3g} > {GRAM_COND:g}: the model is controllable exactly "
                                "but not in double precision (tiny couplings?)")
    if not model.nilpotent:
        if not model.free:
            raise SpecError("free", "expected at least one free state component: the PFF "
                                    "steering of a model whose A is not nilpotent needs a free "
                                    "part x2 (with every state sampled, PFF is the fixed-final-"
                                    "state steering: list the states the planner need not "
                                    "sample, e.g. the velocities, under free)")
        V, _, _ = modal.modal_split(A)
        kv = np.linalg.cond(V)
        if not kv <= SPLIT_COND:
            raise SpecError("A", f"the stable/unstable eigenvectors are nearly dependent "
                                 f"(condition {kv:.3g} > {SPLIT_COND:g}): the modal split of "
                                 "kinorrt.codegen.modal would lose the unstable part")
        t_max = modal.BASE ** modal.LEVELS * modal.STEP / max(1.0, float(np.abs(A).sum(0).max()))
        if t_max < T_RANGE:
            raise SpecError("A", f"|A|_1 = {np.abs(A).sum(0).max():.3g} is too stiff: the "
                                 f"arrival-time search would cover only t < {t_max:.3g} "
                                 f"(expected >= {T_RANGE:g}; rescale time)")
    grams = gramians(A, BRB, UNIT_GRID)
    tu = unit_time(A, BRB, grams)
    if np.isfinite(tu):
        ts, sc = small_move_condition(grams, tu)
        if not sc <= GRAM_COND:
            raise SpecError("A, B", f"the Gramian at t = {ts:.3g} (where moves {SMALL_MOVE:g} "
                                    f"of a state unit have their optimal times; one unit: t ~ "
                                    f"{tu:.3g}) has scaled condition number {sc:.3g} > "
                                    f"{GRAM_COND:g}: the model is controllable exactly but "
                                    "nearly uncontrollable at the time scale R sets (inputs "
                                    "acting alike on coupled states?); rescale R, the inputs "
                                    "or time so that moves take longer, or separate the "
                                    "inputs' directions")
    if not T_UNIT_LO <= tu <= T_UNIT_HI:
        raise SpecError("B, R", f"a one-unit move of the state takes its cost in control energy "
                                f"only at t ~ {tu:.3g}, outside [{T_UNIT_LO:g}, {T_UNIT_HI:g}]: "
                                "the optimal arrival times of moves in these units fall outside "
                                "what the search resolves (rescale the state, input or time "
                                "units)")
