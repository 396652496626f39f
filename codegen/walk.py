"""Arrival-time search for models whose A is not nilpotent: an adaptive walk over (0, T].

No polynomial exists, so the minima of c(t) are found by walking t upwards with a step that
c'(t) cannot change sign within, as far as the local curvature bound says:

  * bound: T = c(t0) for the best t0 of a factor-10 grid (refined by 10^(+-1/2), 10^(+-1/4));
    every minimum lies in (0, T] since c(t) >= t, and T shrinks to the best cost found so
    far as the walk goes (the walk stops at min(best cost, t_max));
  * start at t = S_MIN T; step d = min(RATIO t, H_MAX, max(SAFE |c'| / K, floor)),
    floor = min(MIN_REL t, FLOOR_FRACTION H_MAX),
    where K = 1/2 (A^T d)^T G (A^T d) >= -c''(t) for the fixed-final-state cost
    (c'' = 2 v^T G^-1 v + 2 d^T A v with v = A x1 + c + BRB d, and Cauchy-Schwarz; for PFF the
    same expression at the PFF optimum is used), and H_MAX = H_FRACTION / max|eig(A)| resolves
    the model's fastest frequency (16 steps per period of an oscillating mode; real rates
    are resolved by the geometric RATIO, their transients decaying on the scale of t);
  * K is also raised to the slope |c'(b) - c'(a)| / d observed on the last step (for PFF the
    fixed-state bound does not bound -J'': J'' = c_tt minus a PSD correction);
  * a cell where c' goes from negative to non-negative holds a local minimum: it is refined
    (Illinois false position, at most FALSI steps, to a bracket of relative width TOL);
  * every probed point is a candidate, the cheapest wins.

What is proven and what is not: K bounds -c'' at the probed points exactly; between them the
bound is assumed to hold with the factor SAFE of margin (not a proof: K is not bounded over
the cell). The step therefore adapts to narrow (coasting) minima and to oscillation, and the
10,000-pair sweeps of tests/steering check the result against an independent reference.
The number of steps grows with T / H_MAX (all minima of an oscillating model are visited):
MAX_STEPS caps it (the best point so far is returned).

The walk runs in C (``kr_batch_<kind>_opt``, emitted here around the CasADi-generated
``<kind>_probe`` and ``<kind>_cost``) and, for the serialized fallback, as the same loop in
Python (`kinorrt.steering.walk`), with the parameters recorded in the manifest.
"""
from __future__ import annotations

import numpy as np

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


def parameters(split, A: np.ndarray) -> dict:
    freq = float(np.max(np.abs(np.linalg.eigvals(A).imag)))
    h_max = H_FRACTION / freq if freq > 0 else split.t_max
    return {"s_min": S_MIN, "ratio": RATIO, "safe": SAFE, "min_rel": MIN_REL,
            "h_floor": FLOOR_FRACTION * h_max, "h_max": h_max, "falsi": FALSI, "tol": TOL, "max_steps": MAX_STEPS,
            "t_cap": split.t_max * 0.999, "bound_grid": list(BOUND_GRID)}


def _c_double(v: float) -> str:
    return repr(float(v))


def c_text(kind: str, probe, cost, params: dict, n: int, n_target: int) -> str:
    """C of ``kr_batch_<kind>_opt`` (K candidates) around the generated probe and cost."""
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

CASADI_SYMBOL_EXPORT int kr_batch_{k}_opt(casadi_int K, const casadi_real** in, casadi_real** out) {{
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
  }}
  return 0;
}}
"""


def signature(kind: str, cost) -> dict:
    """Manifest signature of ``<kind>_opt`` (x0, target) -> [tf] + <kind>_cost outputs."""
    return {"inputs": [[cost.name_in(i), cost.size1_in(i), cost.size2_in(i)] for i in range(2)],
            "outputs": [["tf", 1, 1]] + [[cost.name_out(j), cost.size1_out(j),
                                          cost.size2_out(j)] for j in range(cost.n_out())],
            "work": [0, 0, 0, 0], "walk": True}
