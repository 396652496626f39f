"""The adaptive walk of models with unstable modes (`kinorrt.codegen.walk`; NOT certified: its
step control is not a proof): parameters and C."""
from __future__ import annotations

import numpy as np

from kinorrt.codegen.walk_c import _batch_c, _c_double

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
