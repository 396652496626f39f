"""Certified arrival-time search for models whose A is not nilpotent: branch and bound over
(0, T] on a rigorous lower bound of the cost.

No polynomial exists, so the global minimum of J(t) over t > 0 is found by covering (0, T]
with cells, each proven to hold no cost below the best found times (1 - EPS_REL).

The bound (one probe certifies a neighbourhood of its point, on both sides)
--------------------------------------------------------------------------
Write the energy of the fixed-final-state cost in its dual form,
E(t) = delta^T G(t)^-1 delta = max_lam [2 lam^T delta(t) - lam^T G(t) lam], delta(t) = x1 -
xbar(t). Fix lam = d = G(b)^-1 delta(b), the costate of the probe at b. Then for EVERY s > 0

    J(s) >= L_b(s) = J(b) + int_b^s rho(r) dr,
    rho(r) = 1 - 2 q(r)^T v0 - q(r)^T B R^-1 B^T q(r),  q(r) = e^{A^T (r - b)} p0,

with p0 = e^{A^T b} d (the costate at the start of the edge), v0 = A x0 + c: expand
2 d^T delta(s) and d^T G(s) d about b (G(s) = G(b) + int_b^s e^{Ar} BRB e^{A^T r} dr and
xbar'(r) = e^{Ar} v0, exactly). L_b is tight at b with L_b'(b) = rho(b) = J'(b) (the
Hamiltonian, constant along the edge), so it is second-order accurate. For PFF the same holds
for the minimum over the free final state: the PFF costate has d_2 = 0, so 2 d^T delta(s)
does not depend on x2 (with a terminal penalty S the x2-part of the dual, 2 d_2^T x2 +
1/2 x2^T S x2, is a constant minimised at b): J_pff(s) >= L_b(s) with the PFF costate.

On s = b + sigma, |sigma| <= h, Taylor's theorem with the remainder bounded by
N(h) = sup_{|tau| <= h} ||e^{A tau}||_2 gives, with P = |A^T^2 p0|, Q = |A^T p0|, |p0|, |v0|,
beta = ||B R^-1 B^T||_2:

    L_b(b + sigma) >= J(b) + J'(b) sigma + rho'(b) sigma^2 / 2 - M |sigma|^3 / 6,
    rho'(b) = -2 (A^T p0)^T (v0 + BRB p0),
    M = 2 N (P |v0| + N beta (P |p0| + Q^2)) >= sup |rho''|,

Second order: the dual holds for any lam per s, so take lam(s) = d + (s - b) e (e_2 = 0 for
PFF, e = 0 with a terminal penalty). With z(r) = e^{A^T (r - b)} p1, p1 = e^{A^T b} e,
gamma = e^T G(b) e,

    J(b + sigma) >= L_b(b + sigma) - 2 sigma int_b^{b+sigma} z^T (v0 + BRB q) dr
                    - sigma^2 gamma - sigma^2 int_b^{b+sigma} z^T BRB z dr,

exactly (delta(s) - G(s) d = -int_b^s e^{Ar} (v0 + BRB e^{A^T r} d) dr vanishes at b). The
probe returns the e that maximises the sigma^2 term, e = G^-1 w1 with w1 = delta' - G' d =
-e^{Ab} (v0 + BRB p0) (for PFF: e_1 = G_11^-1 w1_1), where z(0)^T (v0 + BRB p0) = -gamma,
so the quadratic coefficient becomes rho'(b) / 2 + gamma (= J''(b) / 2 for the fixed final
state): an anchor at a minimum then certifies a neighbourhood of the minimum's own scale
instead of sqrt(EPS_REL). Its cubic remainder adds Mz = N |A^T p1| (|v0| + beta N |p0|) +
N^2 beta |p1| |A^T p0| (>= sup |d/dr z^T (v0 + BRB q)|) and, right of b, beta N^2 |p1|^2
(the last integral is >= 0 left of b). The reach takes the larger of the two cubics.

And two first-order bounds from rho <= 1 - 2 q^T v0 (left of b) and
rho >= 1 - 2 |q| |v0| - beta |q|^2 (right of b):
L_b(b - sigma) >= J(b) - sigma (1 + 2 N |p0| |v0|), L_b(b + sigma) >= J(b) + sigma
(1 - 2 N |p0| |v0| - N^2 beta |p0|^2). The first one makes the tiny-t ramp (J huge) one cell.
A probe whose values are not finite (the Gramian numerically singular at tiny t: its scaled
condition number only grows as t decreases) ends the search below it; the tests' reference
skips such t the same way.
The reach of an anchor on each side is the largest sigma with max(cubic, linear) above
thr = best (1 - EPS_REL): the cubics' first root on their monotone pieces (16 bisection
steps, keeping the lower end), tried for N at the table level of the needed reach, then at
the level just above the reach found and downwards while a level can still give more.

N(h) is tabulated at generation time (`growth_table`) on h = 2^k: the norms of e^{A tau}
sampled at step D <= 1 / (16 |A|_2) for |tau| <= H_DENSE, times e^{|A|_2 D} (the norm grows
by at most that factor between samples) and a margin; beyond H_DENSE by the modal growth
e^{alpha (h - H)} ((1 + h) / (1 + H))^(m - 1) (alpha the largest |Re eig|, m the largest Jordan
block), times 2 (a model-based bound, not a sampled one). Left of an anchor the costate runs
backwards (q(r) = e^{A^T (r - b)} p0, r < b) and right of it forwards, so stable and oscillating
models carry one table per side (`growth_sides`: ntab = sup ||e^{-A tau}||, ntab_r =
sup ||e^{A tau}||, 0 <= tau <= h): for a stable model the right side's stays bounded where the
two-sided table grows like e^{|Re eig| h} (the lag chain's reaches collapsed at tf ~ 1e3 and
its search stopped at MAX_PROBES); models with unstable modes keep the two-sided table.

Table probes
------------
Every t-dependence of a probe is through model-only data: with r = x1_r - F_r(t) x0 - g_r(t)
(the rows r of e^{At} and of the drift integral: all rows for the fixed final state, the
sampled ones for PFF, whose minimum over the free final state is t + r^T (G_rr)^-1 r by the
Schur complement), the probe is

    J = t + r^T W_r r,  W_r = (G_rr(t))^-1,  k = W_r r,  p0 = F_r^T k,
    J' = 1 - p0^T (2 v0 + BRB p0)   (the Hamiltonian at the start of the edge),
    w1 = -F_r (v0 + BRB p0),  e = W_r w1,  p1 = F_r^T e,  gamma = w1^T e,

the same numbers as the exact CasADi probe (up to rounding). F_r, g_r and W_r are tabulated
at generation (`time_grid`, `probe_tables`: from the modal blocks of `kinorrt.codegen.modal`,
extended-precision tables, W_r by the Jacobi-scaled Cholesky factor) on a grid of TAB_GEO
geometric points (ratio TAB_RATIO) up to t_u = h / (TAB_RATIO - 1), then TAB_UNIFORM
uniform points of step h = TAB_STEP / |A|_2 up to t_e, then geometric points of ratio
TAB_FAR_RATIO up to TAB_PLAIN_FAR t_e (the search runs up to the incumbent's cost: on
clohessy_wiltshire's fixed final state beyond t_e for half the benchmark's pairs, where each
anchor was an exact probe, 3 per candidate); a table probe costs a few small matvecs
(~0.1 us) against ~0.7 us for the exact one. An anchor of the search is the table probe at
the grid time nearest the anchor it would take (clamped to the grid) when one lies strictly
inside the interval: the bound above holds at any anchor, so the certificate is unchanged.
Not for models with unstable modes (the table probe is written for D = I) nor for a kind
with a terminal penalty (its probe carries first-order data only).

The search
----------
A stack of uncovered intervals, initially (0, min(J(t_seed), t_cap)] around the seed probe;
before it, a prescan of the cost at every PRESCAN-th uniform grid time below the best
gives an early incumbent (no bound from it: only the threshold, J(t) >= t clips the range
and a low threshold lengthens every reach). An interval is clipped to t < best (J(t) >= t,
so nothing beyond can be cheaper), dropped when narrower than WIDTH_REL of its end
(rounding level), else probed at an anchor: the geometric mean when it spans more than a
factor 4 (the floor GEO_FLOOR of its top for intervals from 0), when J' goes from negative
to positive between its neighbouring anchors (a minimum inside) the Newton step from the
anchor of smaller |J'| (curvature J'' = rho'(b) + 2 gamma; for stable and oscillating models
refined to the root of J''s cubic Hermite interpolant from both anchors' J' and J'', and
clamped CLAMP_NEWTON of the width inside instead of CLAMP) or else the secant root of J',
(the anchor lands on the minimum and its quadratic term then certifies both sides), else the
midpoint. The anchor's reach removes a cell around it; what is left of the interval is
pushed, the left part searched first (J(t) >= t favours the early minima, and a low best
found early prunes the rest). The reach: the largest of the linear, the first-order cubic
and the second-order cubic reaches, each cubic's first root by Illinois false position on
its monotone piece from the quadratic part's root and a Newton step (the lower end, where
the cubic is positive, is returned: a shorter reach is always sound), for N at the growth
table's level of the second-order quadratic's first root (both cubics' roots lie below it),
and at the level of the distance to the interval's end when that saturates (the linear
bound may reach further); more levels lengthen few reaches and cost more than they save.

The cell trim (stable and oscillating models, CELLS; `walk_cells` has the bound and its
proof): before its anchor is chosen, each interval taken from the stack loses the spans of
grid cells at its ends that one table energy per span proves above the threshold (J(t) >=
t_j + (sqrt(q) - rem)^2 on [t_j, t_m], from G(t) <= G(t_m) and the free response's second-order
expansion); a trimmed end is a grid time, where a table anchor may then be taken.

Two phases: while the table has a grid time inside an interval its anchor is a table probe;
an interval without one is deferred (up to DEFER of them). When the stack is empty, the
deferred intervals are taken the most promising first (the parabola's minimum from their two
anchors' J and J'), each narrowed by its two anchors' reaches at the now lower best, and
searched with exact probes: most of them are then empty, only the cells around the minima
near the best need exact probes.

What is proven: every t in (0, t_cap) not within WIDTH_REL of a probed point has
J(t) >= best (1 - EPS_REL) in exact arithmetic on the probe's values, up to a relative
error PROBE_REL in p0 and p1 that the bound allows for (|A^T p0|, |A^T^2 p0|, |A^T p1| are
raised by PROBE_REL |A| |p0| ..., rho'(b) and J'(b) lowered by what that error can change
in them: a costate whose A^T p0 vanishes by rounding at a long time would otherwise make M
zero, and a reach over e^{|Re eig| sigma} growth of 1e30 unbounded; J itself carries eps times
the Gramian's scaled condition number, and N is a generation-time float bound). A search that stops at MAX_PROBES, or drops an interval at
STACK, is not certified: ``kr_batch_<kind>_opt`` returns its best point with a NaN cost (and
running cost), which the planners never accept and count (Count.NAN_COSTS), instead of an
unproven minimum; no regime of the tests reaches the limits (the oscillating model with
states scaled by 1e3, ~1e4 local minima below T, takes ~1e5 probes). The returned tf is the
cheapest probed point: its cost is within EPS_REL of the global minimum over (0, t_cap).
At the end, a Newton step from the cheapest point (its curvature) and up to POLISH secant
steps on J' (each probe a candidate, so the cost only decreases; stopped when the step is
below 1e-12 t) make tf the stationary point, not only EPS_REL-close in cost. Stable and
oscillating models (polish_last) probe POLISH_PROBES = 0 of these points: the Newton point
from the cheapest probe is the batch's candidate, kept when the final ``<kind>_cost`` there is
within POLISH_ACCEPT (1e-12, relative) of the best probed cost, else the best point is (so
the cost returned is at most 1e-12 above the cheapest probe's; tf is stationary to the Newton
step's accuracy, ~1e-10 t after the Hermite anchor): the final cost call is that point's
probe (one to two exact probes fewer per candidate).

Where the time goes (session 11, with the cell trim, perf on the same search): the trim's
table energies and span checks ~45% of the C time (~80 energies per candidate), the anchors'
reaches and table probes ~15% (~11 anchors, from ~50), the exact probes and the final cost
~10%. Before it (perf on ``kr_batch_fixed_opt`` of the 4-state oscillating model, K =
1024, session 10, ~34 us per candidate on a loaded machine before the Hermite anchors and the
unprobed polish point): ~53 table anchors and ~120 reach evaluations (the cubics' roots ~27%
of the time, the table probes ~13%, the anchors' data and the stack ~12%), ~4 exact probes
(~18%, ~1.5 us each: the cells around the best minima and the polish) and the final exact
cost (~2%); the rest is Python and BLAS threads. Over (0, 1] (J from 1e11 down) ~11 anchors,
the rest at ~0.1-0.5 time units each where J is 10-50 times the threshold: the count, not
the cost per anchor, is what to cut. A grid twice as fine saves ~8% for twice the table. A
better incumbent does not help (the prescan's stride 1 instead of 8: the same anchors). The
Taylor-remainder cubics are the limit: the exact dual bound, L_b(b + sigma) = J(b) + sigma - gamma sigma^2 - 2 P^T Psi(sigma)
v0 - P^T Gamma(sigma) P (P = p0 + sigma p1, Psi and Gamma the integrals of e^{A tau} and of
the Gramian's integrand over (0, sigma), model-only), reaches 2-3 times further on the
oscillating model; bounding it between tabulated offsets is the next step.

Models with unstable modes (real Re eig > 0: the cart-pole) are searched in the scaled
constraint frame (SCALED_FRAME, `kinorrt.codegen.walk_frame`): the dual bound with the final
costate fixed falls off like e^{2 mu sigma} there (the Gramian grows at that rate), so its
reach is about 1 / mu and the plain search does not finish (CERTIFY_UNSTABLE = True with
SCALED_FRAME = False generates it all the same: the cart-pole then takes ~0.3 s per candidate
and half the candidates reach MAX_PROBES). The frame adds the right-side bound with the
unstable part of the costate held at the start of the edge (proven there), its second-order
bound on both sides (the curvature J''(b) with a rigorous remainder) and its table probes for
D != I on a grid that reaches the minima; it is sound (tests/steering/test_walk_frame.py,
test_walk_second.py); its C (`kinorrt.codegen.walk_frame_c`, the anchor's values from a row
by the generated ``<kind>_fanchor`` of `walk_frame_anchor`) makes the same decisions as the
Python twin (tests/steering/test_walk_frame_c.py): see walk_frame.py. A kind without a frame
(the constraint rows do not see every unstable mode: C V_u rank deficient, or a terminal
penalty) keeps the adaptive walk of the previous version (`kinorrt.codegen.walk_adaptive`;
NOT certified). The
adaptive walk: start at S_MIN T (T from a factor-10 grid), step min(RATIO t, H_MAX,
SAFE |c'| / K) with the curvature estimate K = 1/2 (A^T k)^T Gx (A^T k) (raised to the slope
seen on the last step), refine each sign change of c' by Illinois false position; between
probes K is assumed to hold with margin SAFE, which is not a proof.

Modules: this one (parameters, dispatch), `walk_tables` (growth bounds, grid, table data),
`walk_c` (the certified search's C), `walk_adaptive`, `walk_frame` (the scaled frame; its C in
`walk_frame_c`, its anchor in `walk_frame_anchor`).

The walk runs in C (``kr_batch_<kind>_opt``, emitted here around the CasADi-generated
``<kind>_probe`` and ``<kind>_cost``) and, for the serialized fallback, as the same algorithm
in Python (`kinorrt.steering.walk`), with the parameters recorded in the manifest.
"""
from __future__ import annotations

import numpy as np

from kinorrt.codegen import walk_frame
from kinorrt.codegen.walk_frame_c import frame_c_text, frame_functions  # noqa: F401
from kinorrt.codegen.walk_adaptive import adaptive_c_text, adaptive_parameters  # noqa: F401
from kinorrt.codegen.walk_cells import cell_table, second_pays
from kinorrt.codegen.walk_c import (FALSI_REACH, POLISH, PRESCAN, REACH_FTOL,  # noqa: F401
                                    REACH_TOL, certified_c_text)
from kinorrt.codegen.walk_tables import (KMIN, MARGIN, NT, _jordan_size,  # noqa: F401
                                         decay_integral, growth_forward, growth_sides,
                                         growth_table,
                                         probe_tables, time_grid)

EPS_REL = 1e-8           # certified: no cost below best (1 - EPS_REL)
WIDTH_REL = 1e-13        # intervals narrower than this (relative) are rounding level
GEO_FLOOR = 1e-6         # geometric anchor of (0, hi]: hi sqrt(GEO_FLOOR)
CLAMP = 0.02             # secant anchors at least this fraction of the width inside
POLISH_PROBES = 0        # stable and oscillating models: the polish's probes, then its last
POLISH_ACCEPT = 1e-12    # point unprobed, taken when its final cost is within this of the best
CLAMP_NEWTON = 1e-3      # ... Newton anchors (the curvature known: they land on the minimum)
T_SEED = 1.0
MAX_PROBES = 400_000
STACK = 512
CERTIFY_UNSTABLE = False  # models with unstable modes and no frame: the adaptive walk
SCALED_FRAME = True       # ... the certified search in the scaled frame (codegen/walk_frame.py,
#                           its C: walk_frame_c.py; False: the adaptive walk)
PROBE_REL = 1e-10        # the probes' relative rounding in p0, p1 the bound allows for
DEFER = 128              # cells deferred to the exact phase (more: searched at once)
CELLS = True             # the cell bound's trim (walk_cells.py; False: measurements)
CELL_RUN = 2             # ... its upper end stops after a span shorter than this (cells)
CELL_ROWS = 6            # ... for tables of at most this many rows: a table energy costs
#                          ~2 nr (n + nr) flops; at 6 (clohessy_wiltshire's fixed final state)
#                          the first-order trim cost more than the anchors it saved (session
#                          11: 0.75-0.94x), with the second-order remainder it pays


def parameters(split, A: np.ndarray, BRB: np.ndarray, c: np.ndarray, kind: str = "fixed",
               rows=None, fr=None) -> dict:
    """The walk parameters of one kind; rows: the rows of the table probe (the sampled
    components for PFF, all for the fixed final state; no table for a kind with a terminal
    penalty, whose probe carries first-order data only); fr: the scaled constraint frame of a
    model with unstable modes (`kinorrt.codegen.walk_frame`, SCALED_FRAME), None otherwise."""
    if split.nu > 0 and not (CERTIFY_UNSTABLE or fr is not None):
        return adaptive_parameters(split, A)
    t_cap = split.t_max * 0.999
    n = int(A.shape[0])
    out = {"method": "certified", "n": n, "A": A.tolist(), "BRB": BRB.tolist(),
           "c": [float(v) for v in np.asarray(c).reshape(-1)],
           "brb_norm": float(np.linalg.norm(BRB, 2)) * MARGIN,
           "ntab": growth_table(A, t_cap), "kmin": KMIN,
           "eps_rel": EPS_REL, "width_rel": WIDTH_REL, "geo_floor": GEO_FLOOR,
           "clamp": CLAMP, "t_seed": T_SEED, "max_probes": MAX_PROBES, "stack": STACK,
           "defer": DEFER, "t_cap": t_cap, "probe_rel": PROBE_REL,
           "a_norm": float(np.linalg.norm(A, 2)) * MARGIN}
    if fr is None:
        # stable and oscillating models: one growth table per side (the two-sided one
        # collapses the right side's reaches at long t, where e^{-A tau} grows)
        out["ntab"], out["ntab_r"] = growth_sides(A, t_cap)
        out["clamp_newton"] = CLAMP_NEWTON
        out["hermite"] = True
        out["polish_last"], out["polish_probes"] = True, POLISH_PROBES
        out["polish_accept"] = POLISH_ACCEPT
    if fr is not None:
        out["frame"] = walk_frame.constants(fr, A, BRB, c)
        out["frame"]["ntab_s"] = growth_forward(fr["As"], t_cap)
        out["frame"]["ntab_u"] = growth_forward(-fr["Au"], t_cap)
        out["frame"]["cu"] = decay_integral(fr["Au"])
        # backward growth (the second-order bound left of an anchor): e^{-As tau}, e^{Au tau}
        out["frame"]["ntab_sb"] = growth_forward(-fr["As"], t_cap)
        out["frame"]["ntab_ub"] = growth_forward(fr["Au"], t_cap)
        tg = time_grid(A, t_cap, far=True)
        tg["rows"] = [int(r) for r in rows]
        tg["prescan"] = PRESCAN
        tg["table"] = walk_frame.rows_table(split, fr, BRB, tg["grid"])
        out["tab"] = tg
    elif rows is not None:
        tg = time_grid(A, t_cap)
        tg["rows"] = [int(r) for r in rows]
        tg["prescan"] = PRESCAN
        tg["table"] = probe_tables(split, kind, rows, tg["grid"])
        if CELLS and len(rows) <= CELL_ROWS:    # the cell bound (walk_cells.py)
            tg["cells"] = cell_table(tg, n, out["ntab_r"])
            tg["cell_run"] = CELL_RUN
            tg["cell_second"] = second_pays(tg, n, np.asarray(A, dtype=float))
        out["tab"] = tg
    return out


def c_text(kind: str, probe, cost, params: dict, n: int, n_target: int) -> str:
    """C of ``kr_batch_<kind>_opt`` (K candidates) around the generated probe and cost: the
    same algorithm as `kinorrt.steering.walk.walk`."""
    if "frame" in params:
        return frame_c_text(kind, probe, cost, params, n, n_target)
    if params.get("method") == "adaptive":
        return adaptive_c_text(kind, probe, cost, params, n, n_target)
    return certified_c_text(kind, probe, cost, params, n, n_target)


def signature(kind: str, cost) -> dict:
    """Manifest signature of ``<kind>_opt`` (x0, target) -> [tf] + <kind>_cost outputs."""
    return {"inputs": [[cost.name_in(i), cost.size1_in(i), cost.size2_in(i)] for i in range(2)],
            "outputs": [["tf", 1, 1]] + [[cost.name_out(j), cost.size1_out(j),
                                          cost.size2_out(j)] for j in range(cost.n_out())],
            "work": [0, 0, 0, 0], "walk": True}
