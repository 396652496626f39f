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
block), times 2 (a model-based bound, not a sampled one).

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
uniform points of step h = TAB_STEP / |A|_2; a table probe costs a few small matvecs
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
anchor of smaller |J'| (curvature J'' = rho'(b) + 2 gamma) or else the secant root of J',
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
below 1e-12 t) make tf the stationary point, not only EPS_REL-close in cost.

Where the time goes (``kinorrt bench steer``, 4-state oscillating model, ~15 us per
candidate): ~50 table anchors (each a table probe, ~10% of the time, its anchor data and two
reaches, ~35%: the cubics' roots), ~5 exact probes (~20%: the cells around the best minima
and the polish, ~0.7 us each) and the final exact cost. A grid twice as fine saves ~8% for
twice the table. The Taylor-remainder cubics are the
limit: the exact dual bound, L_b(b + sigma) = J(b) + sigma - gamma sigma^2 - 2 P^T Psi(sigma)
v0 - P^T Gamma(sigma) P (P = p0 + sigma p1, Psi and Gamma the integrals of e^{A tau} and of
the Gramian's integrand over (0, sigma), model-only), reaches 2-3 times further on the
oscillating model; bounding it between tabulated offsets is the next step.

Models with unstable modes (real Re eig > 0: the cart-pole) keep the adaptive walk of the
previous version (`adaptive_parameters`, `adaptive_c_text`; NOT certified): the dual bound
with the final costate fixed falls off like e^{2 mu sigma} there (the Gramian grows at that
rate), so its reach is about 1 / mu and the search does not finish (CERTIFY_UNSTABLE = True
generates the certified search for them all the same: its second-order data carry over in
the scaled frame, e^{A^T b} G^-1 w1 = Fx^T Gx^-1 (Dx w1), first order for PFF; the
cart-pole then takes ~0.3 s per candidate and half the candidates reach MAX_PROBES; the
tests use it on small unstable models). The certified search for
them needs the bound in the scaled frame of `kinorrt.codegen.modal` (lam(s) = D(s)^T k, the
unstable part of the costate held at the start of the edge); not done. The adaptive walk:
start at S_MIN T (T from a factor-10 grid), step min(RATIO t, H_MAX, SAFE |c'| / K) with the
curvature estimate K = 1/2 (A^T k)^T Gx (A^T k) (raised to the slope seen on the last step),
refine each sign change of c' by Illinois false position; between probes K is assumed to hold
with margin SAFE, which is not a proof.

The walk runs in C (``kr_batch_<kind>_opt``, emitted here around the CasADi-generated
``<kind>_probe`` and ``<kind>_cost``) and, for the serialized fallback, as the same algorithm
in Python (`kinorrt.steering.walk`), with the parameters recorded in the manifest.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import scipy.linalg as sl

from kinorrt.codegen import modal

EPS_REL = 1e-8           # certified: no cost below best (1 - EPS_REL)
WIDTH_REL = 1e-13        # intervals narrower than this (relative) are rounding level
GEO_FLOOR = 1e-6         # geometric anchor of (0, hi]: hi sqrt(GEO_FLOOR)
CLAMP = 0.02             # secant anchors at least this fraction of the width inside
T_SEED = 1.0
MAX_PROBES = 400_000
STACK = 512
FALSI_REACH = 12         # Illinois steps of a reach (the lower end, f > 0, is returned)
REACH_TOL = 1e-1         # ... until the bracket is this narrow (relative)
REACH_FTOL = 0.1         # ... or the bound at the lower end within this fraction of a0
CERTIFY_UNSTABLE = False  # models with unstable modes: the adaptive walk (see above)
PROBE_REL = 1e-10        # the probes' relative rounding in p0, p1 the bound allows for
PRESCAN = 8              # the prescan's stride over the grid (see the module docstring)
DEFER = 128              # cells deferred to the exact phase (more: searched at once)
KMIN, NT = -40, 72       # growth table levels h = 2^(k + KMIN), k < NT
H_DENSE_NORM = 512.0     # sampled growth up to H_DENSE = this / |A|_2
SAMPLES_PER_UNIT = 16.0  # sampling step D = 1 / (this |A|_2)
MARGIN = 1.0 + 1e-6
POLISH = 4               # secant steps on J' from the best point at the end
TAB_STEP = 0.25         # table probes: uniform step h = this / |A|_2
TAB_RATIO = 1.1         # geometric part of the grid: ratio
TAB_GEO = 90             # geometric points below t_u = h / (TAB_RATIO - 1)
TAB_UNIFORM = 640        # uniform points above t_u


def _jordan_size(A: np.ndarray) -> int:
    """Largest Jordan block (numerically: the index of each eigenvalue cluster)."""
    n = A.shape[0]
    ev = np.linalg.eigvals(A)
    scale = max(1.0, float(np.abs(A).max()))
    tol = 1e-7 * scale
    best, seen = 1, []
    for lam in ev:
        if any(abs(lam - s) <= 1e-6 * scale for s in seen):
            continue
        seen.append(lam)
        M = A - lam * np.eye(n)
        P = np.eye(n, dtype=complex)
        ranks = []
        for _ in range(n + 1):
            s = np.linalg.svd(P, compute_uv=False)
            ranks.append(int(np.sum(s > tol * max(1.0, s[0]))))
            if len(ranks) >= 2 and ranks[-1] == ranks[-2]:
                break
            P = P @ M
        best = max(best, len(ranks) - 2)
    return max(best, 1)


def growth_table(A: np.ndarray, t_cap: float) -> list:
    """N(h_k) >= sup_{|tau| <= h_k} ||e^{A tau}||_2 at h_k = 2^(k + KMIN) (see the module
    docstring); inf where no bound is given."""
    n = A.shape[0]
    na = max(float(np.linalg.norm(A, 2)), 1e-12)
    step = 1.0 / (SAMPLES_PER_UNIT * na)
    h_dense = min(H_DENSE_NORM / na, t_cap)
    m = int(math.ceil(h_dense / step))
    grow = math.exp(na * step) * MARGIN
    fwd, bwd = sl.expm(A * step), sl.expm(-A * step)
    P, Q = np.eye(n), np.eye(n)
    run = np.empty(m + 1)       # run[j] = max over |tau| <= j step of the sampled norms
    run[0] = 1.0
    for j in range(1, m + 1):
        P, Q = P @ fwd, Q @ bwd
        run[j] = max(run[j - 1], np.linalg.norm(P, 2), np.linalg.norm(Q, 2))
    ev = np.linalg.eigvals(A)
    alpha = float(np.max(np.abs(ev.real)))
    msize = _jordan_size(A)
    out = []
    for k in range(NT):
        h = math.ldexp(1.0, k + KMIN)
        if h <= h_dense:
            j = min(m, int(math.ceil(h / step)))
            out.append(float(run[j] * grow))
        else:
            e = alpha * (h - h_dense) + (msize - 1) * math.log((1 + h) / (1 + h_dense))
            v = 2.0 * run[m] * grow * math.exp(e) if e < 700 else math.inf
            out.append(float(v) if v < 1e300 else math.inf)
    return out


def time_grid(A: np.ndarray, t_cap: float) -> dict:
    """The table's time grid (see the module docstring): J0 + 1 geometric points t0 r^j up to
    t_u = TAB_RATIO_SPAN h, then NU uniform points of step h = TAB_STEP / |A|_2."""
    na = max(float(np.linalg.norm(A, 2)), 1e-12)
    h = TAB_STEP / na
    t_u = h / (TAB_RATIO - 1.0)
    t0 = t_u * TAB_RATIO ** (-TAB_GEO)
    geo = [t_u * TAB_RATIO ** (j - TAB_GEO) for j in range(TAB_GEO)] + [t_u]
    uni = [t_u + j * h for j in range(1, TAB_UNIFORM + 1)]
    grid = [t for t in geo + uni if t < t_cap]
    return {"t0": t0, "t_u": t_u, "h": h, "ratio": TAB_RATIO, "j0": TAB_GEO, "grid": grid}


def probe_tables(split, kind: str, rows: list, grid: list) -> list:
    """Per grid time, the model-only data of a table probe (see the module docstring), packed
    [F_r (nr x n, row-major), g_r (nr), W_r (nr x nr, row-major)]: the rows r of e^{At} and of
    the drift integral (all rows for the fixed final state, the sampled ones for PFF) and
    W_r = (G_rr)^-1, from the modal blocks (`kinorrt.codegen.modal`, extended-precision tables)
    inverted by the Jacobi-scaled Cholesky factor."""
    tt = ca.MX.sym("t")
    fn = ca.Function("walk_blocks", [tt],
                     modal.blocks_mx(split, tt, modal.assemble_function(split))).map(len(grid))
    Fx, _, Gx, gx = (np.asarray(v, dtype=float) for v in fn(ca.DM(grid).T))
    n = split.n
    rows = list(rows)
    out = []
    for j in range(len(grid)):
        F = Fx[:, j * n:(j + 1) * n]
        G = Gx[:, j * n:(j + 1) * n]
        G = 0.5 * (G + G.T)
        Gr = G[np.ix_(rows, rows)]
        s = 1.0 / np.sqrt(np.diag(Gr))
        L = np.linalg.cholesky(Gr * s[:, None] * s[None, :])
        Li = sl.solve_triangular(L, np.eye(len(rows)), lower=True)
        W = (Li.T @ Li) * s[:, None] * s[None, :]
        W = 0.5 * (W + W.T)
        out.append([float(v) for v in np.concatenate([F[rows, :].reshape(-1),
                                                      gx[rows, j], W.reshape(-1)])])
    return out


def parameters(split, A: np.ndarray, BRB: np.ndarray, c: np.ndarray, kind: str = "fixed",
               rows=None) -> dict:
    """The walk parameters of one kind; rows: the rows of the table probe (the sampled
    components for PFF, all for the fixed final state; no table for a kind with a terminal
    penalty, whose probe carries first-order data only)."""
    if split.nu > 0 and not CERTIFY_UNSTABLE:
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
    if rows is not None:
        tg = time_grid(A, t_cap)
        tg["rows"] = [int(r) for r in rows]
        tg["prescan"] = PRESCAN
        tg["table"] = probe_tables(split, kind, rows, tg["grid"])
        out["tab"] = tg
    return out


def _c_double(v: float) -> str:
    if math.isinf(v):
        return "HUGE_VAL"
    return repr(float(v))


def _c_matvec(name: str, M, vec: str, out: str, n: int, transpose: bool = False) -> str:
    """Unrolled out = M vec (or M^T vec) with the constant entries of M (zeros skipped)."""
    lines = []
    for i in range(n):
        terms = []
        for j in range(n):
            v = M[j][i] if transpose else M[i][j]
            if v != 0:
                terms.append(f"{_c_double(v)} * {vec}[{j}]")
        lines.append(f"  {out}[{i}] = {' + '.join(terms) if terms else '0'};")
    return "\n".join(lines)


def _table_c(k: str, p: dict, n: int) -> str:
    """C of the table probe ``kr_<k>_tprobe`` and the grid lookup ``kr_<k>_snap`` (a snap that
    never finds a grid point when the kind has no table)."""
    tab = p.get("tab")
    if tab is None:
        return f"""static const casadi_real kr_{k}_tg[1] = {{0}};
static int kr_{k}_snap(casadi_real lo, casadi_real hi, casadi_real b) {{ return -1; }}
static void kr_{k}_tprobe(kr_{k}_state* s, int j, casadi_real* J, casadi_real* g,
                          casadi_real* p0, casadi_real* p1, casadi_real* gam) {{}}
static void kr_{k}_prescan(kr_{k}_state* s) {{}}
"""
    nr, ng = len(tab["rows"]), len(tab["grid"])
    width = nr * n + nr + nr * nr
    grid = ", ".join(_c_double(t) for t in tab["grid"])
    data = ",\n".join(", ".join(_c_double(v) for v in row) for row in tab["table"])
    BRB = p["BRB"]
    return f"""static const casadi_real kr_{k}_tg[{ng}] = {{{grid}}};
/* per grid time: F_r ({nr} x {n}), g_r ({nr}), W_r ({nr} x {nr}), row-major */
static const casadi_real kr_{k}_tab[{ng * width}] = {{
{data}}};

/* the grid point nearest b (clamped to the grid) strictly inside (lo, hi), or -1 */
static int kr_{k}_snap(casadi_real lo, casadi_real hi, casadi_real b) {{
  casadi_real u; int j;
  if (b > kr_{k}_tg[{ng - 1}]) b = kr_{k}_tg[{ng - 1}];
  if (!(b >= kr_{k}_tg[0])) b = kr_{k}_tg[0];
  if (b <= {_c_double(tab["t_u"])}) u = log(b / {_c_double(tab["t0"])}) / log({_c_double(tab["ratio"])});
  else u = {tab["j0"]} + (b - {_c_double(tab["t_u"])}) / {_c_double(tab["h"])};
  j = (int)floor(u + 0.5);
  if (j < 0) j = 0;
  if (j > {ng - 1}) j = {ng - 1};
  if (kr_{k}_tg[j] <= lo) ++j; else if (kr_{k}_tg[j] >= hi) --j;
  if (j < 0 || j > {ng - 1} || !(lo < kr_{k}_tg[j] && kr_{k}_tg[j] < hi)) return -1;
  return j;
}}

/* the prescan: the cost (and dc/dt) at every PRESCAN-th grid time from t_u up to the best
   so far, an early incumbent for the branch and bound (no bound from it) */
static void kr_{k}_prescan(kr_{k}_state* s) {{
  const casadi_real *x0 = s->x0, *xt = s->xt, *v0 = s->v0;
  casadi_real a[{nr}], p0[{n}], Bp[{n}], acc, Jv, gv;
  int i, l, j;
  for (j = {tab["j0"]}; j < {ng} && kr_{k}_tg[j] < s->best; j += {PRESCAN}) {{
    const casadi_real* F = kr_{k}_tab + j * {width};
    const casadi_real* gg = F + {nr * n};
    const casadi_real* W = gg + {nr};
    for (i = 0; i < {nr}; ++i) {{
      acc = xt[i] - gg[i];
      for (l = 0; l < {n}; ++l) acc -= F[i * {n} + l] * x0[l];
      a[i] = acc;
    }}
    Jv = kr_{k}_tg[j];
    for (i = 0; i < {nr}; ++i) {{
      acc = 0;
      for (l = 0; l < {nr}; ++l) acc += W[i * {nr} + l] * a[l];
      Jv += a[i] * acc; p0[i] = acc;
    }}
    ++s->probes;
    if (!(Jv < s->best)) continue;
    for (l = 0; l < {nr}; ++l) a[l] = p0[l];
    for (l = 0; l < {n}; ++l) {{
      acc = 0;
      for (i = 0; i < {nr}; ++i) acc += F[i * {n} + l] * a[i];
      p0[l] = acc;
    }}
{_c_matvec("BRB", BRB, "p0", "Bp", n)}
    gv = 1.0;
    for (l = 0; l < {n}; ++l) gv -= p0[l] * (2.0 * v0[l] + Bp[l]);
    s->best = Jv; s->bt = kr_{k}_tg[j]; s->bg = gv; s->bc = NAN;
  }}
}}

/* the probe at grid time j from the table (see the module docstring) */
static void kr_{k}_tprobe(kr_{k}_state* s, int j, casadi_real* J, casadi_real* g,
                          casadi_real* p0, casadi_real* p1, casadi_real* gam) {{
  const casadi_real* F = kr_{k}_tab + j * {width};
  const casadi_real* gg = F + {nr * n};
  const casadi_real* W = gg + {nr};
  const casadi_real *x0 = s->x0, *xt = s->xt, *v0 = s->v0;
  casadi_real a[{nr}], kk[{nr}], w1[{nr}], e[{nr}], Bp[{n}], q[{n}], acc, Jv, gv, gm;
  int i, l;
  for (i = 0; i < {nr}; ++i) {{
    acc = xt[i] - gg[i];
    for (l = 0; l < {n}; ++l) acc -= F[i * {n} + l] * x0[l];
    a[i] = acc;
  }}
  Jv = 0;
  for (i = 0; i < {nr}; ++i) {{
    acc = 0;
    for (l = 0; l < {nr}; ++l) acc += W[i * {nr} + l] * a[l];
    kk[i] = acc; Jv += a[i] * acc;
  }}
  for (l = 0; l < {n}; ++l) {{
    acc = 0;
    for (i = 0; i < {nr}; ++i) acc += F[i * {n} + l] * kk[i];
    p0[l] = acc;
  }}
{_c_matvec("BRB", BRB, "p0", "Bp", n)}
  gv = 1.0;
  for (l = 0; l < {n}; ++l) {{ gv -= p0[l] * (2.0 * v0[l] + Bp[l]); q[l] = v0[l] + Bp[l]; }}
  for (i = 0; i < {nr}; ++i) {{
    acc = 0;
    for (l = 0; l < {n}; ++l) acc -= F[i * {n} + l] * q[l];
    w1[i] = acc;
  }}
  gm = 0;
  for (i = 0; i < {nr}; ++i) {{
    acc = 0;
    for (l = 0; l < {nr}; ++l) acc += W[i * {nr} + l] * w1[l];
    e[i] = acc; gm += w1[i] * acc;
  }}
  for (l = 0; l < {n}; ++l) {{
    acc = 0;
    for (i = 0; i < {nr}; ++i) acc += F[i * {n} + l] * e[i];
    p1[l] = acc;
  }}
  Jv += kr_{k}_tg[j];
  *J = Jv == Jv ? Jv : HUGE_VAL; *g = gv; *gam = gm;
}}
"""


def _batch_c(k: str, cs: list, n: int, n_target: int, widths: list) -> str:
    """C of ``kr_batch_<k>_opt``: for each of K candidates the search ``kr_<k>_walk`` (either
    method), then ``<k>_cost`` at the time it found."""
    return f"""CASADI_SYMBOL_EXPORT int kr_batch_{k}_opt(casadi_int K, const casadi_real** in, casadi_real** out) {{
  const casadi_real* arg[{cs[0] + 1}]; casadi_real* res[{cs[1] + 2}];
  casadi_int k; int i;
  casadi_real t;
  for (i = 0; i < {cs[0] + 1}; ++i) arg[i] = 0;
  for (i = 0; i < {cs[1] + 2}; ++i) res[i] = 0;
  for (k = 0; k < K; ++k) {{
    arg[0] = in[0] + k * {n};
    arg[1] = in[1] + k * {n_target};
    res[0] = out[0] + k * 1;
{chr(10).join(f"    res[{j + 1}] = out[{j + 1}] + k * {w};" for j, w in enumerate(widths))}
    t = kr_{k}_walk(arg[0], arg[1]);
    *res[0] = t;
    arg[2] = &t;
    if ({k}_cost(arg, res + 1, kr_{k}_iw, kr_{k}_w, 0)) return 1;
    if (kr_{k}_uncertified) {{ *res[1] = NAN; *res[2] = NAN; }}
  }}
  return 0;
}}
"""


def c_text(kind: str, probe, cost, params: dict, n: int, n_target: int) -> str:
    """C of ``kr_batch_<kind>_opt`` (K candidates) around the generated probe and cost: the
    same algorithm as `kinorrt.steering.walk.walk`."""
    if params.get("method") == "adaptive":
        return adaptive_c_text(kind, probe, cost, params, n, n_target)
    p = params
    ps = [int(probe.sz_arg()), int(probe.sz_res()), int(probe.sz_iw()), int(probe.sz_w())]
    cs = [int(cost.sz_arg()), int(cost.sz_res()), int(cost.sz_iw()), int(cost.sz_w())]
    widths = [int(cost.nnz_out(j)) for j in range(cost.n_out())]
    ntab = ", ".join(_c_double(v) for v in p["ntab"])
    htab = ", ".join(_c_double(math.ldexp(1.0, j + p["kmin"])) for j in range(len(p["ntab"])))
    A, BRB, cvec = p["A"], p["BRB"], p["c"]
    k = kind
    v0 = "\n".join(f"  v0[{i}] = " + " + ".join(
        [f"{_c_double(A[i][j])} * x0[{j}]" for j in range(n) if A[i][j] != 0]
        + [_c_double(cvec[i])]) + ";" for i in range(n))
    return f"""
/* kinorrt certified walk of {k}: see codegen/walk.py (same algorithm as
   kinorrt/steering/walk.py). */
static casadi_int kr_{k}_iw[{max(ps[2], cs[2]) + 1}];
static casadi_real kr_{k}_w[{max(ps[3], cs[3]) + 1}];
static const casadi_real kr_{k}_ntab[{len(p["ntab"])}] = {{{ntab}}};
static const casadi_real kr_{k}_htab[{len(p["ntab"])}] = {{{htab}}};   /* 2^(k + kmin) */

typedef struct {{ casadi_real b, J, g, r1, n0, n1, n2, gam, m0, m1; }} kr_{k}_anchor;

static void kr_{k}_probe(const casadi_real* x0, const casadi_real* xt, casadi_real t,
                         casadi_real* J, casadi_real* g, casadi_real* p0, casadi_real* p1,
                         casadi_real* gam) {{
  const casadi_real* arg[{ps[0] + 1}]; casadi_real* res[{ps[1] + 1}]; int i;
  for (i = 0; i < {ps[0] + 1}; ++i) arg[i] = 0;
  for (i = 0; i < {ps[1] + 1}; ++i) res[i] = 0;
  arg[0] = x0; arg[1] = xt; arg[2] = &t; res[0] = J; res[1] = g; res[2] = p0; res[3] = p1;
  res[4] = gam;
  if ({k}_probe(arg, res, kr_{k}_iw, kr_{k}_w, 0)) {{ *J = HUGE_VAL; *g = 0; }}
  if (!(*J == *J)) *J = HUGE_VAL;
}}

static casadi_real kr_{k}_norm(const casadi_real* v) {{
  casadi_real s = 0; int i;
  for (i = 0; i < {n}; ++i) s += v[i] * v[i];
  return sqrt(s);
}}

static int kr_{k}_level(casadi_real h) {{
  int e, k; casadi_real m;
  if (!(h > 0)) return 0;
  m = frexp(h, &e);
  k = (m == 0.5 ? e - 1 : e) - ({p["kmin"]});
  if (k < 0) k = 0;
  if (k > {len(p["ntab"]) - 1}) k = {len(p["ntab"]) - 1};
  return k;
}}

static casadi_real kr_{k}_cubic(casadi_real a0, casadi_real a1, casadi_real a2, casadi_real a3,
                                casadi_real x) {{
  return a0 + x * (a1 + x * (a2 - x * a3));
}}

/* largest s in [0, h] with a0 + a1 x + a2 x^2 - a3 x^3 > 0 on [0, s] (a0 > 0, a3 >= 0) */
static casadi_real kr_{k}_cubic_reach(casadi_real a0, casadi_real a1, casadi_real a2,
                                      casadi_real a3, casadi_real h) {{
  casadi_real ends[3], lo = 0, hi, mid, x, disc, r, fl, fh, fm;
  int ne = 0, i, j, side = 0;
  if (a3 > 0) {{
    disc = a2 * a2 + 3.0 * a3 * a1;
    if (disc > 0) {{
      r = sqrt(disc);
      x = (a2 - r) / (3.0 * a3); if (0 < x && x < h) ends[ne++] = x;
      x = (a2 + r) / (3.0 * a3); if (0 < x && x < h) ends[ne++] = x;
    }}
  }} else if (a2 != 0) {{
    x = -a1 / (2.0 * a2); if (0 < x && x < h) ends[ne++] = x;
  }}
  ends[ne++] = h;
  for (i = 0; i < ne; ++i) {{
    fh = kr_{k}_cubic(a0, a1, a2, a3, ends[i]);
    if (!(fh > 0)) {{
      /* Illinois false position on the monotone piece [lo, hi]: lo keeps f > 0 */
      hi = ends[i];
      fl = kr_{k}_cubic(a0, a1, a2, a3, lo);
      if (!(fh == fh)) fh = -1.0;
      /* a first point from the balance of a0 with each term (false position alone moves
         slowly from a bracket whose ends differ by orders of magnitude) */
      /* the quadratic part's first root (above the cubic's: the cubic term is negative),
         then a Newton step of the cubic from the upper end */
      disc = a1 * a1 - 4.0 * a0 * a2;
      r = disc >= 0 ? -a1 + sqrt(disc) : 0.0;
      x = r > 0 ? 2.0 * a0 / r : hi;
      for (j = 0; j < 2; ++j) {{
        if (lo < x && x < hi) {{
          fm = kr_{k}_cubic(a0, a1, a2, a3, x);
          if (fm > 0) {{ lo = x; fl = fm; }} else {{ hi = x; fh = fm == fm ? fm : -1.0; }}
        }}
        r = a1 + hi * (2.0 * a2 - 3.0 * a3 * hi);
        x = r < 0 ? hi - fh / r : 0.5 * (lo + hi);
      }}
      for (j = 0; j < {FALSI_REACH}; ++j) {{
        if (hi - lo <= {_c_double(REACH_TOL)} * hi || fl <= {_c_double(REACH_FTOL)} * a0) break;
        mid = (lo * fh - hi * fl) / (fh - fl);
        if (!(mid > lo && mid < hi)) mid = 0.5 * (lo + hi);
        fm = kr_{k}_cubic(a0, a1, a2, a3, mid);
        if (fm > 0) {{ lo = mid; fl = fm; if (side == 1) fh *= 0.5; side = 1; }}
        else {{ hi = mid; fh = fm == fm ? fm : -1.0; if (side == -1) fl *= 0.5; side = -1; }}
      }}
      return lo;
    }}
    lo = ends[i];
  }}
  return h;
}}

/* the reach with N at one growth-table level k (at most min(2^k, need)) */
static casadi_real kr_{k}_reach_at(const kr_{k}_anchor* a, int side, casadi_real need,
                                   casadi_real a0, casadi_real nv0, int k) {{
  const casadi_real brb = {_c_double(p["brb_norm"])};
  casadi_real h, N, M, r, slope, Mz, a1, a3, r2;
  h = kr_{k}_htab[k];
  if (h > need) h = need;
  N = kr_{k}_ntab[k];
  if (!isfinite(N)) return 0;
  /* the largest of the three reaches: the linear one, the first-order cubic, the
     second-order cubic (skipped when its cubic is already non-positive at the reach
     found: its first root is then below it) */
  if (side < 0) slope = 1.0 + 2.0 * N * a->n0 * nv0;
  else slope = -(1.0 - 2.0 * N * a->n0 * nv0 - N * N * brb * a->n0 * a->n0);
  r = slope <= 0 ? h : (a0 / slope < h ? a0 / slope : h);
  M = 2.0 * N * (a->n2 * nv0 + N * brb * (a->n2 * a->n0 + a->n1 * a->n1));
  /* J'(b) lowered by its rounding (PROBE_REL in p0) */
  a1 = side * a->g - {_c_double(p["probe_rel"])} * a->n0 * (2.0 * nv0 + brb * a->n0);
  if (r < h) {{
    r2 = kr_{k}_cubic_reach(a0, a1, 0.5 * a->r1, M / 6.0, h);
    if (r2 > r) r = r2;
  }}
  Mz = N * a->m1 * (nv0 + brb * N * a->n0) + N * N * brb * a->m0 * a->n1;
  a3 = M / 6.0 + Mz + (side > 0 ? brb * N * N * a->m0 * a->m0 : 0.0);
  if (r < h && kr_{k}_cubic(a0, a1, 0.5 * a->r1 + a->gam, a3, r) > 0) {{
    r2 = kr_{k}_cubic_reach(a0, a1, 0.5 * a->r1 + a->gam, a3, h);
    if (r2 > r) r = r2;
  }}
  return r;
}}

/* the reach of an anchor on one side, at most need: N at the level of the second-order
   quadratic's first root (both cubics' roots are below it), and at the level of need
   when that saturates (the linear bound may reach further) */
static casadi_real kr_{k}_reach(const kr_{k}_anchor* a, int side, casadi_real need,
                                casadi_real thr, casadi_real nv0) {{
  casadi_real a0, a1, a2, disc, d, rq, r, r2;
  int kn, k1;
  if (!(need > 0)) return 0;
  a0 = a->J - thr;
  if (!(a0 > 0 && isfinite(a->J) && isfinite(a->g) && isfinite(a->r1))) return 0;
  a1 = side * a->g; a2 = 0.5 * a->r1 + a->gam;
  disc = a1 * a1 - 4.0 * a0 * a2;
  d = disc >= 0 ? -a1 + sqrt(disc) : 0.0;
  rq = d > 0 ? 2.0 * a0 / d : HUGE_VAL;
  kn = kr_{k}_level(need);
  k1 = rq < need ? kr_{k}_level(rq) : kn;
  r = kr_{k}_reach_at(a, side, need, a0, nv0, k1);
  if (r >= need) return need;
  if (k1 < kn && r >= kr_{k}_htab[k1]) {{
    r2 = kr_{k}_reach_at(a, side, need, a0, nv0, kn);
    if (r2 > r) r = r2;
  }}
  return r < need ? r : need;
}}

typedef struct {{ casadi_real lo, hi; kr_{k}_anchor L, R; }} kr_{k}_cell;

typedef struct {{
  const casadi_real *x0, *xt; casadi_real v0[{n}], nv0, best, bt, bg, bc; long long probes;
  kr_{k}_cell stack[{int(p["stack"])}], def[{int(p['defer'])}]; int top, dropped, ndef;
}} kr_{k}_state;
{_table_c(k, p, n)}
static void kr_{k}_anchor_from(kr_{k}_state* s, casadi_real t, const casadi_real* p0,
                               const casadi_real* p1, kr_{k}_anchor* a) {{
  casadi_real Ap[{n}], A2p[{n}], Bp[{n}], Ap1[{n}], dot = 0; int i, nb = a->J < s->best;
  ++s->probes;
  if (nb) {{ s->best = a->J; s->bt = t; s->bg = a->g; }}
{_c_matvec("A", A, "p0", "Ap", n, transpose=True)}
{_c_matvec("A", A, "Ap", "A2p", n, transpose=True)}
{_c_matvec("BRB", BRB, "p0", "Bp", n)}
{_c_matvec("A", A, "p1", "Ap1", n, transpose=True)}
  for (i = 0; i < {n}; ++i) dot += Ap[i] * (s->v0[i] + Bp[i]);
  a->b = t;
  a->n0 = kr_{k}_norm(p0); a->m0 = kr_{k}_norm(p1);
  /* the probe's rounding (relative PROBE_REL in p0, p1): the norms of A^T p0, A^T^2 p0,
     A^T p1 raised and rho'(b) lowered by what that error can make of them (a vanishing
     A^T p0 times the growth N of a long reach is otherwise taken at face value) */
  a->n1 = kr_{k}_norm(Ap) + {_c_double(p["probe_rel"] * p["a_norm"])} * a->n0;
  a->n2 = kr_{k}_norm(A2p) + {_c_double(p["probe_rel"] * p["a_norm"] ** 2)} * a->n0;
  a->m1 = kr_{k}_norm(Ap1) + {_c_double(p["probe_rel"] * p["a_norm"])} * a->m0;
  a->r1 = -2.0 * dot - {_c_double(2.0 * p["probe_rel"] * p["a_norm"])} * a->n0
    * (s->nv0 + {_c_double(p["brb_norm"])} * a->n0);
  if (nb) s->bc = a->r1 + 2.0 * a->gam;
}}

static void kr_{k}_anchor_at(kr_{k}_state* s, casadi_real t, kr_{k}_anchor* a) {{
  casadi_real p0[{n}], p1[{n}];
  kr_{k}_probe(s->x0, s->xt, t, &a->J, &a->g, p0, p1, &a->gam);
  kr_{k}_anchor_from(s, t, p0, p1, a);
}}

/* an anchor at b: at the nearest table time inside (lo, hi) when there is one (a table
   probe), else the exact probe at b */
static void kr_{k}_anchor_near(kr_{k}_state* s, casadi_real lo, casadi_real hi, casadi_real b,
                               kr_{k}_anchor* a) {{
  casadi_real p0[{n}], p1[{n}];
  int j = kr_{k}_snap(lo, hi, b);
  if (j < 0) {{ kr_{k}_anchor_at(s, b, a); return; }}
  kr_{k}_tprobe(s, j, &a->J, &a->g, p0, p1, &a->gam);
  kr_{k}_anchor_from(s, kr_{k}_tg[j], p0, p1, a);
}}

static int kr_{k}_ok(const kr_{k}_anchor* a) {{
  return isfinite(a->J) && isfinite(a->g) && isfinite(a->r1) && isfinite(a->n0)
    && isfinite(a->n1) && isfinite(a->n2) && isfinite(a->gam) && isfinite(a->m0)
    && isfinite(a->m1);
}}

static void kr_{k}_push(kr_{k}_state* s, casadi_real lo, casadi_real hi,
                        const kr_{k}_anchor* L, const kr_{k}_anchor* R) {{
  kr_{k}_cell* c;
  if (s->top >= {int(p["stack"])}) {{ s->dropped = 1; return; }}
  c = &s->stack[s->top++];
  c->lo = lo; c->hi = hi; c->L = *L; c->R = *R;
}}

static void kr_{k}_split(kr_{k}_state* s, const kr_{k}_anchor* a, casadi_real lo,
                         casadi_real hi, const kr_{k}_anchor* L, const kr_{k}_anchor* R) {{
  casadi_real thr = s->best * (1.0 - {_c_double(p["eps_rel"])});
  casadi_real rl, rr;
  if (kr_{k}_ok(a)) {{
    rl = kr_{k}_reach(a, -1, a->b - lo, thr, s->nv0);
    rr = kr_{k}_reach(a, 1, hi - a->b, thr, s->nv0);
  }} else {{                 /* not evaluable here: nor below (see the module docstring) */
    rl = a->b - lo; rr = 0;
  }}
  /* the left part is searched first (pushed last): J(t) >= t favours early minima */
  if (a->b + rr < hi) kr_{k}_push(s, a->b + rr, hi, a, R);
  if (a->b - rl > lo) kr_{k}_push(s, lo, a->b - rl, L, a);
}}

static int kr_{k}_uncertified;

/* the order of the deferred cells: the parabola's minimum from the anchors' J and J' when
   J' changes sign (a minimum inside), else the smaller J (only an order: no bound) */
static casadi_real kr_{k}_key(const kr_{k}_cell* c) {{
  casadi_real cv, k1, k2;
  if (c->L.g < 0 && 0 < c->R.g && isfinite(c->L.J) && isfinite(c->R.J)) {{
    cv = (c->R.g - c->L.g) / (c->R.b - c->L.b);
    k1 = c->L.J - c->L.g * c->L.g / (2.0 * cv);
    k2 = c->R.J - c->R.g * c->R.g / (2.0 * cv);
    return k1 < k2 ? k1 : k2;
  }}
  return fmin(c->L.J, c->R.J);
}}

/* the branch and bound over the stack; phase 1 defers the cells without a table time
   inside (see the module docstring) */
static void kr_{k}_run(kr_{k}_state* s, int phase) {{
  const casadi_real cap = {_c_double(p["t_cap"])};
  kr_{k}_anchor a; kr_{k}_cell c;
  casadi_real b, w, tl, gl, tr, gr;
  int j;
  while (s->top > 0 && s->probes < {int(p["max_probes"])}LL) {{
    c = s->stack[--s->top];
    if (c.hi > s->best) c.hi = s->best;
    if (c.hi > cap) c.hi = cap;
    if (!(c.hi - c.lo > {_c_double(p["width_rel"])} * c.hi)) continue;
    tl = c.L.b; gl = c.L.g; tr = c.R.b; gr = c.R.g;
    if (c.lo <= 0 || c.hi > 4.0 * c.lo) {{
      b = c.lo > c.hi * {_c_double(p["geo_floor"])} ? c.lo : c.hi * {_c_double(p["geo_floor"])};
      b = sqrt(b * c.hi);
    }} else if (gl < 0 && 0 < gr) {{
      /* a minimum inside: Newton from the anchor of smaller |J'| (curvature J'' = r1 +
         2 gamma, the fixed final state's), else the secant */
      const kr_{k}_anchor* an = -gl < gr ? &c.L : &c.R;
      casadi_real cv = an->r1 + 2.0 * an->gam;
      if (cv > 0 && isfinite(cv)) b = an->b - an->g / cv;
      else b = tl - gl * (tr - tl) / (gr - gl);
      w = c.hi - c.lo;
      if (b < c.lo + {_c_double(p["clamp"])} * w) b = c.lo + {_c_double(p["clamp"])} * w;
      if (b > c.hi - {_c_double(p["clamp"])} * w) b = c.hi - {_c_double(p["clamp"])} * w;
    }} else {{
      b = 0.5 * (c.lo + c.hi);
    }}
    j = kr_{k}_snap(c.lo, c.hi, b);
    if (j >= 0) {{
      casadi_real p0[{n}], p1[{n}];
      kr_{k}_tprobe(s, j, &a.J, &a.g, p0, p1, &a.gam);
      kr_{k}_anchor_from(s, kr_{k}_tg[j], p0, p1, &a);
    }} else if (phase == 1 && s->ndef < {int(p['defer'])}) {{
      s->def[s->ndef++] = c;
      continue;
    }} else {{
      kr_{k}_anchor_at(s, b, &a);
    }}
    kr_{k}_split(s, &a, c.lo, c.hi, &c.L, &c.R);
  }}
}}

static casadi_real kr_{k}_walk(const casadi_real* x0, const casadi_real* xt) {{
  static kr_{k}_state st;
  kr_{k}_state* s = &st;
  const casadi_real cap = {_c_double(p["t_cap"])};
  kr_{k}_anchor a, none, noner;
  kr_{k}_cell c;
  casadi_real t0 = {_c_double(p["t_seed"])}, thr, lo, hi, r, key, kbest;
  int i, ib;
  s->x0 = x0; s->xt = xt; s->best = HUGE_VAL; s->bt = t0; s->bg = 0; s->bc = NAN;
  s->probes = 0; s->top = 0; s->dropped = 0; s->ndef = 0;
  {{
    casadi_real* v0 = s->v0;
{v0}
  }}
  s->nv0 = kr_{k}_norm(s->v0);
  /* no neighbour: at 0 on the left, at infinity on the right */
  none.b = 0; none.J = NAN; none.g = NAN; none.r1 = NAN; none.n0 = NAN; none.n1 = NAN;
  none.n2 = NAN; none.gam = NAN; none.m0 = NAN; none.m1 = NAN;
  noner = none; noner.b = HUGE_VAL;
  kr_{k}_anchor_near(s, 0.0, cap, t0 < cap ? t0 : cap, &a);
  kr_{k}_prescan(s);
  kr_{k}_split(s, &a, 0.0, s->best < cap ? s->best : cap, &none, &noner);
  kr_{k}_run(s, 1);
  /* phase 2: the deferred cells, the most promising first, each narrowed by its two anchors
     at the current best, then searched with exact probes */
  while (s->ndef > 0 && s->top == 0 && s->probes < {int(p["max_probes"])}LL) {{
    ib = 0; kbest = HUGE_VAL;
    for (i = 0; i < s->ndef; ++i) {{
      key = kr_{k}_key(&s->def[i]);
      if (key < kbest) {{ kbest = key; ib = i; }}
    }}
    c = s->def[ib]; s->def[ib] = s->def[--s->ndef];
    thr = s->best * (1.0 - {_c_double(p["eps_rel"])});
    lo = c.lo; hi = c.hi;
    if (hi > s->best) hi = s->best;
    if (kr_{k}_ok(&c.L)) {{
      r = kr_{k}_reach(&c.L, 1, hi - c.L.b, thr, s->nv0);
      if (c.L.b + r > lo) lo = c.L.b + r;
    }}
    if (kr_{k}_ok(&c.R)) {{
      r = kr_{k}_reach(&c.R, -1, c.R.b - lo, thr, s->nv0);
      if (c.R.b - r < hi) hi = c.R.b - r;
    }}
    if (hi > lo) {{
      kr_{k}_push(s, lo, hi, &c.L, &c.R);
      kr_{k}_run(s, 2);
    }}
  }}
  /* not certified: an interval left unsearched (the probe limit) or dropped (the stack) */
  kr_{k}_uncertified = s->top > 0 || s->ndef > 0 || s->dropped;
  /* polish: Newton (the best anchor's curvature), then secant steps on J' from the best
     point (each probe is a candidate, so the cost only decreases), until the step is below
     1e-12 t: tf is the stationary point, not only within EPS_REL in cost */
  {{
    casadi_real t = s->bt, g = s->bg, t2, g2, tn, cv = s->bc; int i;
    if (isfinite(s->best) && isfinite(g) && g != 0 && cv > 0 && isfinite(cv)) {{
      t2 = t - g / cv;
      for (i = 0; i < {POLISH}; ++i) {{
        if (!(0 < t2 && t2 < cap && fabs(t2 - t) <= 1e-3 * t)) break;
        if (fabs(t2 - t) <= 1e-12 * t) break;
        kr_{k}_anchor_at(s, t2, &a); g2 = a.g;
        if (!(isfinite(g2) && g2 != g)) break;
        tn = t2 - g2 * (t2 - t) / (g2 - g);
        t = t2; g = g2; t2 = tn;
      }}
    }}
  }}
  return s->bt;
}}

{_batch_c(k, cs, n, n_target, widths)}"""


# ------------------------------------------------------------------ models with unstable modes

S_MIN = 1e-9
RATIO = 0.25
SAFE = 0.5
MIN_REL = 0.02
H_FRACTION = 0.4          # H_MAX = H_FRACTION / max |Im eig(A)| (none without oscillation)
FLOOR_FRACTION = 0.25     # the curvature step is never below min(MIN_REL t, this H_MAX)
FALSI = 60
TOL = 1e-11
MAX_STEPS = 300_000
BOUND_GRID = tuple(10.0 ** k for k in range(-4, 7))


def adaptive_parameters(split, A: np.ndarray) -> dict:
    freq = float(np.max(np.abs(np.linalg.eigvals(A).imag)))
    h_max = H_FRACTION / freq if freq > 0 else split.t_max
    return {"method": "adaptive", "s_min": S_MIN, "ratio": RATIO, "safe": SAFE, "min_rel": MIN_REL,
            "h_floor": FLOOR_FRACTION * h_max, "h_max": h_max, "falsi": FALSI, "tol": TOL, "max_steps": MAX_STEPS,
            "t_cap": split.t_max * 0.999, "bound_grid": list(BOUND_GRID)}


def adaptive_c_text(kind: str, probe, cost, params: dict, n: int, n_target: int) -> str:
    """C of the adaptive walk (models with unstable modes; see the module docstring)."""
    p = params
    ps = [int(probe.sz_arg()), int(probe.sz_res()), int(probe.sz_iw()), int(probe.sz_w())]
    cs = [int(cost.sz_arg()), int(cost.sz_res()), int(cost.sz_iw()), int(cost.sz_w())]
    widths = [int(cost.nnz_out(j)) for j in range(cost.n_out())]
    grid = ", ".join(_c_double(g) for g in p["bound_grid"])
    k = kind
    return f"""
/* kinorrt walk of {k}: see codegen/walk.py (same loop as kinorrt/steering/walk.py). */
static casadi_int kr_{k}_iw[{max(ps[2], cs[2]) + 1}];
static casadi_real kr_{k}_w[{max(ps[3], cs[3]) + 1}];

static void kr_{k}_probe(const casadi_real* x0, const casadi_real* xt, casadi_real t,
                         casadi_real* c, casadi_real* g, casadi_real* K) {{
  const casadi_real* arg[{ps[0] + 1}]; casadi_real* res[{ps[1] + 1}]; int i;
  for (i = 0; i < {ps[0] + 1}; ++i) arg[i] = 0;
  for (i = 0; i < {ps[1] + 1}; ++i) res[i] = 0;
  arg[0] = x0; arg[1] = xt; arg[2] = &t; res[0] = c; res[1] = g; res[2] = K;
  if ({k}_probe(arg, res, kr_{k}_iw, kr_{k}_w, 0)) {{ *c = HUGE_VAL; *g = 0; *K = 0; }}
  if (!(*c == *c)) *c = HUGE_VAL;
}}

static casadi_real kr_{k}_cost_at(const casadi_real* x0, const casadi_real* xt, casadi_real t) {{
  casadi_real c, g, K;
  kr_{k}_probe(x0, xt, t, &c, &g, &K);
  return c;
}}

static const int kr_{k}_uncertified = 0;   /* (the adaptive walk never knows: see walk.py) */

static casadi_real kr_{k}_walk(const casadi_real* x0, const casadi_real* xt) {{
  static const casadi_real grid[] = {{{grid}}};
  const casadi_real cap = {_c_double(p["t_cap"])}, hmax = {_c_double(p["h_max"])};
  casadi_real best = HUGE_VAL, bt = 1, t, c, g, K, tn, cn, gn, Kn, tend, d, f, ts[2];
  long long steps = 0; int i, j;
  for (i = 0; i < (int)(sizeof(grid) / sizeof(grid[0])); ++i) {{
    t = grid[i] < cap ? grid[i] : cap;
    c = kr_{k}_cost_at(x0, xt, t);
    if (c < best) {{ best = c; bt = t; }}
  }}
  for (j = 0; j < 2; ++j) {{
    f = j == 0 ? {_c_double(10 ** 0.5)} : {_c_double(10 ** 0.25)};
    ts[0] = bt / f; ts[1] = bt * f < cap ? bt * f : cap;
    for (i = 0; i < 2; ++i) {{
      c = kr_{k}_cost_at(x0, xt, ts[i]);
      if (c < best) {{ best = c; bt = ts[i]; }}
    }}
  }}
  tend = best < cap ? best : cap;
  t = {_c_double(p["s_min"])} * tend;
  kr_{k}_probe(x0, xt, t, &c, &g, &K);
  if (c < best) {{ best = c; bt = t; }}
  while (t < tend && steps < {int(p["max_steps"])}LL) {{
    d = {_c_double(p["ratio"])} * t;
    if (d > hmax) d = hmax;
    if (K > 0) {{
      casadi_real dk = {_c_double(p["safe"])} * fabs(g) / K;
      casadi_real lo = {_c_double(p["min_rel"])} * t;
      if (lo > {_c_double(p["h_floor"])}) lo = {_c_double(p["h_floor"])};
      if (dk < lo) dk = lo;
      if (dk < d) d = dk;
    }}
    tn = t + d < tend ? t + d : tend;
    kr_{k}_probe(x0, xt, tn, &cn, &gn, &Kn);
    if (cn < best) {{ best = cn; bt = tn; }}
    if (g < 0 && gn >= 0) {{
      {{
        /* Illinois false position on [t, tn] */
        casadi_real a = t, b = tn, fa = g, fb = gn, x, cx, gx, Kx;
        int side = 0;
        for (i = 0; i < {int(p["falsi"])}; ++i) {{
          x = (a * fb - b * fa) / (fb - fa);
          if (!(x > a && x < b)) x = 0.5 * (a + b);
          kr_{k}_probe(x0, xt, x, &cx, &gx, &Kx);
          if (cx < best) {{ best = cx; bt = x; }}
          if (gx < 0) {{ a = x; fa = gx; if (side == -1) fb *= 0.5; side = -1; }}
          else {{ b = x; fb = gx; if (side == 1) fa *= 0.5; side = 1; }}
          if (b - a <= {_c_double(p["tol"])} * b) break;
        }}
      }}
    }}
    /* K: the curvature bound at tn, or the observed |dg/dt| of the step if larger */
    f = fabs(gn - g) / (tn - t);
    t = tn; c = cn; g = gn; K = Kn > f ? Kn : f;
    if (best < tend) tend = best;
    ++steps;
  }}
  return bt;
}}

{_batch_c(k, cs, n, n_target, widths)}"""


def signature(kind: str, cost) -> dict:
    """Manifest signature of ``<kind>_opt`` (x0, target) -> [tf] + <kind>_cost outputs."""
    return {"inputs": [[cost.name_in(i), cost.size1_in(i), cost.size2_in(i)] for i in range(2)],
            "outputs": [["tf", 1, 1]] + [[cost.name_out(j), cost.size1_out(j),
                                          cost.size2_out(j)] for j in range(cost.n_out())],
            "work": [0, 0, 0, 0], "walk": True}
