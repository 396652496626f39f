"""C of the certified tf search in the scaled frame (models with unstable modes,
`kinorrt.codegen.walk_frame`): ``kr_batch_<kind>_opt`` around the CasADi-generated
``<kind>_probe`` (the model-only row at t), ``<kind>_fanchor`` (an anchor's NA values from a
row, `kinorrt.codegen.walk_frame_anchor`) and ``<kind>_fcost`` (the prescan's J, J'); the same
algorithm, step for step, as `kinorrt.steering.walk.walk` with p["frame"] (its reaches:
`kinorrt.steering.walk_frame._frame_reach`, `walk_second.reach_second`, `walk._reach_at`).
The table holds the rows (`walk_frame.row_width` values each) on the grid with its far part."""
from __future__ import annotations

import math

from kinorrt.codegen import walk_small
from kinorrt.codegen.walk_c import (POLISH, _batch_c, _c_double, args_c, cubic_c, deferred_c,
                                    key_c, level_c, newton_anchor_c, polish_c, push_c, run_c,
                                    snap_c, v0_c, walk_start_c)
from kinorrt.codegen.walk_frame import row_width
from kinorrt.codegen.walk_frame_anchor import NA, NSO, anchor_function, cost_function
from kinorrt.codegen.walk_frame_ramp import ramp_c
from kinorrt.codegen.walk_frame_tail import tail_c

# anchor value indices (kinorrt.steering.walk's anchor tuple)
B, J, G, R1, N0, N1, N2, GAM, M0, M1 = range(10)
FIELD = {"b": B, "J": J, "g": G, "r1": R1, "gam": GAM}     # the shared templates' fields
KEY_PRE = "  const casadi_real *L = c->L.v, *R = c->R.v;\n"
E0 = NA - 1


def _cv(v: float) -> str:
    """A C double literal (NAN for the rows of a numerically singular Gramian)."""
    return "NAN" if v != v else _c_double(v)


def frame_functions(p: dict, kind: str) -> dict:
    """The CasADi functions the frame's C calls (built from the search parameters only)."""
    return {f"{kind}_fanchor": anchor_function(p, kind), f"{kind}_fcost": cost_function(p, kind)}


def _sizes(fn) -> list:
    return [int(fn.sz_arg()), int(fn.sz_res()), int(fn.sz_iw()), int(fn.sz_w())]


def _arr(name: str, vals) -> str:
    return f"static const casadi_real {name}[{len(vals)}] = {{{', '.join(_cv(v) for v in vals)}}};"


def _reach_c(k: str, p: dict) -> str:
    """The reaches: the frame's right side, the second-order bound (both sides), the
    fixed-costate bound at one level, and their combination (kinorrt.steering.walk._reach)."""
    fr = p["frame"]
    fl = fr["left"]
    d = _c_double
    ext = ("gq, puf0, puf1, ly, npu, nf0, nf1, nw0, aw0, ys, d1a, d1b, d2a, d2b, kap, z0, x1, "
           "xs, x2, kauk").split(", ")
    so = ("phi0, H0, H1, k1, k2, k3, k4, ek1, ek2, ek3, ek4, nom2, nwp, nce, nauce, nkap, nPs1, "
          "nAPs0, nAPs1, nAAPs0, nAAPs1, ny0, xt, xta, xtaa, axt, aaxt, axta, x1, x2, z0, pq0, "
          "pq0a, pq0aa, nC1, nge1, ncu, ng0, ng1").split(", ")
    assert len(so) == NSO
    ext_c = "\n".join(f"  const casadi_real {v} = a[{10 + i}];" for i, v in enumerate(ext))
    so_c = "\n".join(f"  const casadi_real {v} = a[{30 + i}];" for i, v in enumerate(so)
                     if v != "phi0")
    return f"""/* the largest reach (at most need) over the growth levels, fn(ctx, k, h, r) the
   reach at level k over h (or a value <= r when it cannot exceed the reach found r, or a
   negative value when no level from k down reaches further than r): the levels from need's
   down while a level's h exceeds r (kinorrt.steering.reach.scan_levels) */
typedef casadi_real (*kr_{k}_lvl)(const void* ctx, int k, casadi_real h, casadi_real r);
static casadi_real kr_{k}_scan(casadi_real need, casadi_real r, kr_{k}_lvl fn, const void* ctx) {{
  int k = kr_{k}_level(need);
  casadi_real h, r2;
  while (k >= 0) {{
    h = kr_{k}_htab[k] < need ? kr_{k}_htab[k] : need;
    if (h <= r) break;
    r2 = fn(ctx, k, h, r);
    if (r2 < 0) break;
    if (r2 > r) r = r2;
    --k;
  }}
  return r;
}}

/* the scaled frame's right reach at growth level k (kinorrt.steering.walk_frame) */
typedef struct {{ const casadi_real* a; casadi_real a0; }} kr_{k}_fctx;
static casadi_real kr_{k}_reach_frame(const void* ctx, int k, casadi_real h, casadi_real r0) {{
  const casadi_real* a = ((const kr_{k}_fctx*)ctx)->a;
  const casadi_real a0 = ((const kr_{k}_fctx*)ctx)->a0;
  const casadi_real bz = {d(fr["beta_z"])}, a_u = {d(fr["a_u"])}, cu = {d(fr["cu"])};
{ext_c}
  casadi_real Ns = kr_{k}_ntab_s[k], Nu = kr_{k}_ntab_u[k];
  casadi_real Nm, D1, D2, q, cf2, b3, a1, a2, r, c0;
  if (!(isfinite(Ns) && isfinite(Nu))) return 0;
  Nm = Ns * Nu;
  D1 = Ns * (d1a + (1.0 + Nu) * d1b);
  D2 = Ns * d2a + Nm * d2b;
  q = 2.0 * bz * Nm * x1 * (1.0 + Nm * xs);
  cf2 = Nu * Nu * (z0 + h * q) * (a_u * kap + kauk) + q * kap
    + Nm * x2 * (ys + bz * h * D1) + 2.0 * Nm * x1 * bz * D1 + Nm * xs * bz * D2 + bz * D2;
  b3 = (D2 * ys + bz * D1 * D1) / 3.0 + npu * cf2 / 3.0;
  a1 = gq - 2.0 * puf0;
  a2 = -puf1 - ly;
  r = kr_{k}_over(r0, a0, a1 - 2.0 * npu * Nu * (aw0 + nf0), a2 - 2.0 * npu * Nu * nf1,
                  b3 + npu * Nu * cf2, h);
  c0 = a0 - 2.0 * npu * ((1.0 + Nu) * nw0 + cu * nf0);
  if (c0 > 0) r = kr_{k}_over(r, c0, a1 - 2.0 * npu * cu * nf1, a2 - npu * cu * cf2, b3, h);
  return r;
}}

static casadi_real kr_{k}_frame_reach(const casadi_real* a, casadi_real need, casadi_real a0) {{
  kr_{k}_fctx c;
  c.a = a; c.a0 = a0;
  return kr_{k}_scan(need, 0, kr_{k}_reach_frame, &c);
}}

/* (c1, c2, c3) of the second-order bound on [0, h] on one side (kinorrt.steering.
   walk_second._coeffs); 0 where the growth is not bounded */
static int kr_{k}_coeffs(const casadi_real* a, int side, casadi_real h, casadi_real* c) {{
  const casadi_real bz = {d(fr["beta_z"])}, a_u = {d(fr["a_u"])};
{so_c}
  int k = kr_{k}_level(h);
  casadi_real Ns, Nu, du, cl, G1, G2, AG0, AAG0, AG1, Q1, Q2, Y0, M, YP, KAP, ZT, ZS, GU2, PE,
    PE1, HE1, GE2, F2, Mo, DD1, CS1, CS2, Mp, c4, t4;
  if (side > 0) {{ Ns = kr_{k}_ntab_s[k]; Nu = kr_{k}_ntab_u[k]; }}
  else {{ Ns = kr_{k}_ntab_sb[k]; Nu = kr_{k}_ntab_ub[k]; }}
  if (!(isfinite(Ns) && isfinite(Nu))) return 0;
  du = h * a_u * Nu; if (1.0 + Nu < du) du = 1.0 + Nu;
  cl = ncu + h * nce;
  G1 = nPs1 + axt * Nu * cl + xt * du * nce;
  G2 = aaxt * Nu * cl + 2.0 * axt * Nu * nce;
  AG0 = nAPs0 + h * nAPs1 + xta * du * cl;
  AAG0 = nAAPs0 + h * nAAPs1 + xtaa * du * cl;
  AG1 = nAPs1 + axta * Nu * cl + xta * du * nce;
  Q1 = hypot(Ns * (AG0 + G1), nce);
  Q2 = Ns * (AAG0 + 2.0 * AG1 + G2);
  Y0 = ny0 + bz * h * Q1;
  M = 2.0 * Q2 * Y0 + (side > 0 ? 2.0 * bz * Q1 * Q1 : 0.0);
  YP = Nu * Ns * xt + 1.0;
  KAP = nkap + h * nauce;
  ZT = 2.0 * bz * Nu * Ns * x1 * YP;
  ZS = Nu * Nu * (z0 + h * ZT);
  GU2 = 2.0 * a_u * ZS + ZT;
  PE = Ns * (nPs1 + xt * du * nce) + nce;
  PE1 = Ns * (xt * Nu * nauce + nAPs1 + xta * du * nce);
  HE1 = ZS * nauce + Nu * Ns * x1 * bz * PE + YP * bz * PE1;
  GE2 = a_u * Nu * (nge1 + h * HE1) + HE1;
  F2 = GU2 * KAP + 2.0 * ZS * nauce + (Nu * Ns * (x2 * Y0 + 2.0 * x1 * bz * Q1)
                                       + YP * bz * Q2) + GE2;
  Mo = a_u * Nu * (nom2 + h * F2) + F2;
  DD1 = Ns * bz * (pq0a * YP + pq0 * Nu * Ns * x1);
  CS1 = Nu * (nC1 + h * DD1);
  CS2 = a_u * CS1 + DD1;
  Mp = Ns * (pq0aa * Y0 + 2.0 * pq0a * bz * Q1 + pq0 * bz * Q2) + CS2 * KAP
    + 3.0 * CS1 * nauce + Ns * bz * (pq0a * PE + pq0 * PE1);
  t4 = 0.25 * k4 + ek4;
  c4 = (t4 > 0.0 ? t4 : 0.0) + (nwp * Mp + (nce + KAP) * Mo) / 12.0;
  c[0] = side * H0 + 2.0 * side * k1 - 2.0 * ek1;
  c[1] = 0.5 * H1 + k2 - ek2;
  c[2] = M / 6.0 - side * 2.0 / 3.0 * k3 + 2.0 / 3.0 * ek3 + h * c4;
  return 1;
}}

typedef struct {{ const casadi_real* a; int side; casadi_real c0; }} kr_{k}_sctx;
static casadi_real kr_{k}_second_at(const void* ctx, int k, casadi_real h, casadi_real r) {{
  const kr_{k}_sctx* x = (const kr_{k}_sctx*)ctx;
  casadi_real c[3];
  (void)k;
  if (kr_{k}_coeffs(x->a, x->side, h, c) && isfinite(c[0]) && isfinite(c[1]) && isfinite(c[2]))
    return kr_{k}_over(r, x->c0, c[0], c[1], c[2], h);
  return 0;
}}

static casadi_real kr_{k}_reach_second(const casadi_real* a, int side, casadi_real need,
                                       casadi_real thr, casadi_real r0) {{
  kr_{k}_sctx x;
  x.a = a; x.side = side; x.c0 = a[30] - thr;
  if (!(need > 0 && x.c0 > 0)) return 0;
  return kr_{k}_scan(need, r0, kr_{k}_second_at, &x);
}}

/* a decreasing envelope of the left-side bound at t: its value at the largest level t_k <= t
   (v0 below t_0; kinorrt.steering.walk_left._env) */
static casadi_real kr_{k}_env(const casadi_real* tab, casadi_real t, casadi_real v0) {{
  int e, j;
  if (!(t >= kr_{k}_htab[0])) return v0;
  frexp(t, &e);
  j = e - 1 - (KR_{k.upper()}_KMIN);
  if (j > KR_{k.upper()}_NT - 1) j = KR_{k.upper()}_NT - 1;
  return tab[j];
}}

/* the left-side bound's reach (kinorrt.steering.walk_left.reach_left, codegen/
   walk_frame_left.py): the transients C0(b - h), then the cubic, at the levels from need's
   down while a level's h exceeds the reach found (the transients are the same at every
   h <= hb, where b - h stays in b's envelope bin: a0 <= 0 there stops the scan) */
typedef struct {{ const casadi_real *a, *v; casadi_real b, c0, N0f, hb; }} kr_{k}_lctx;
static casadi_real kr_{k}_left_at(const void* ctx, int k, casadi_real h, casadi_real r) {{
  const casadi_real MU = {d(fl["MU"])}, ML = {d(fl["ML"])}, XT0 = {d(fl["XT0"])};
  const kr_{k}_lctx* x = (const kr_{k}_lctx*)ctx;
  const casadi_real* v = x->v;
  casadi_real t, EU, EL, XE, EU2, EL2, XE2, cx, C0, a0, N0b, a2, a3;
  t = x->b - h; if (t < 0) t = 0;
  EU = kr_{k}_env(kr_{k}_eu, t, MU); EL = kr_{k}_env(kr_{k}_el, t, ML);
  XE = kr_{k}_env(kr_{k}_xe, t, XT0);
  EU2 = kr_{k}_env(kr_{k}_eu, 0.5 * t, MU); EL2 = kr_{k}_env(kr_{k}_el, 0.5 * t, ML);
  XE2 = kr_{k}_env(kr_{k}_xe, 0.5 * t, XT0);
  cx = EU2 * XT0 + XE2;
  C0 = v[4] * EL + v[5] * EU + v[6] * XE + (v[7] + v[8] * x->N0f) * cx
    + v[9] * (EU2 * ML + EL2) + v[10] * (EU2 * (2.0 * XT0 + XT0 * XT0) + 2.0 * XE2 + XE2 * XE2);
  a0 = x->c0 - C0;
  if (!(a0 > 0)) return h <= x->hb ? -1.0 : 0.0;
  N0b = kr_{k}_ntab_0b[k];
  if (isfinite(N0b)) {{
    a2 = -(v[1] + N0b * v[2]);
    a3 = N0b * v[3] / 3.0;
    if (isfinite(a2) && isfinite(a3) && isfinite(v[0]))
      return kr_{k}_over(r, a0, -v[0], a2, a3, h);
  }}
  return 0;
}}

static casadi_real kr_{k}_reach_left(const casadi_real* a, casadi_real need, casadi_real thr) {{
  kr_{k}_lctx x;
  int e;
  x.a = a; x.v = a + {30 + NSO}; x.b = a[0]; x.c0 = a[30] - thr;
  frexp(x.b, &e);
  x.hb = x.b - ldexp(1.0, e - 1);
  if (!(need > 0 && x.c0 > 0)) return 0;
  x.N0f = kr_{k}_ntab_0f[kr_{k}_level(x.b)];
  return kr_{k}_scan(need, 0, kr_{k}_left_at, &x);
}}

/* the fixed-costate bound's reach with N at one growth-table level k (its J'(b) lowered by
   the frame's absolute rounding e0 of p0) */
typedef struct {{ const casadi_real* a; int side; casadi_real a0, nv0; }} kr_{k}_actx;
static casadi_real kr_{k}_reach_at(const void* ctx, int k, casadi_real h, casadi_real r0) {{
  const casadi_real brb = {d(p["brb_norm"])};
  const kr_{k}_actx* x = (const kr_{k}_actx*)ctx;
  const casadi_real* a = x->a;
  const int side = x->side;
  const casadi_real a0 = x->a0, nv0 = x->nv0;
  casadi_real N, M, r, slope, Mz, a1, a2, a3;
  N = kr_{k}_ntab[k];
  if (!isfinite(N)) return 0;
  if (side < 0) slope = 1.0 + 2.0 * N * a[{N0}] * nv0;
  else slope = -(1.0 - 2.0 * N * a[{N0}] * nv0 - N * N * brb * a[{N0}] * a[{N0}]);
  r = slope <= 0 ? h : (a0 / slope < h ? a0 / slope : h);
  if (r0 > r) r = r0;
  M = 2.0 * N * (a[{N2}] * nv0 + N * brb * (a[{N2}] * a[{N0}] + a[{N1}] * a[{N1}]));
  a1 = side * a[{G}] - a[{E0}] * (2.0 * nv0 + 2.0 * brb * a[{N0}]);
  r = kr_{k}_over(r, a0, a1, 0.5 * a[{R1}], M / 6.0, h);
  Mz = N * a[{M1}] * (nv0 + brb * N * a[{N0}]) + N * N * brb * a[{M0}] * a[{N1}];
  a2 = 0.5 * a[{R1}] + a[{GAM}];
  a3 = M / 6.0 + Mz + (side > 0 ? brb * N * N * a[{M0}] * a[{M0}] : 0.0);
  return kr_{k}_over(r, a0, a1, a2, a3, h);
}}

/* the reach of an anchor on one side, at most need: the frame's right bound, the
   second-order bound, then the fixed-costate bound at the levels from need's down while a
   level's h exceeds the reach found */
static casadi_real kr_{k}_reach(const casadi_real* a, int side, casadi_real need,
                                casadi_real thr, casadi_real nv0) {{
  casadi_real a0, rf = 0, r2, r;
  kr_{k}_actx x;
  if (!(need > 0)) return 0;
  a0 = a[{J}] - thr;
  if (!(a0 > 0 && isfinite(a[{J}]) && isfinite(a[{G}]) && isfinite(a[{R1}]))) return 0;
  if (side > 0) rf = kr_{k}_frame_reach(a, need, a0);
  else rf = kr_{k}_reach_left(a, need, thr);
  if (rf >= need) return need;
  r2 = kr_{k}_reach_second(a, side, need, thr, rf);
  if (r2 > rf) rf = r2;
  if (rf >= need) return need;
  x.a = a; x.side = side; x.a0 = a0; x.nv0 = nv0;
  r = kr_{k}_scan(need, rf, kr_{k}_reach_at, &x);
  return r < need ? r : need;
}}
"""


def _table_c(k: str, p: dict) -> str:
    """The rows, the grid lookup (with its far part) and the prescan."""
    tab = p["tab"]
    fr = p["frame"]
    w = row_width({"n": p["n"], "nr": fr["nr"], "ns": fr["ns"], "nu": fr["nu"]})
    ng = len(tab["grid"])
    assert all(len(r) == w for r in tab["table"])
    grid = ", ".join(_c_double(t) for t in tab["grid"])
    data = ",\n".join(", ".join(_cv(v) for v in row) for row in tab["table"])
    if "t_e" in tab:
        far = (f"  else if (b <= {_c_double(tab['t_e'])}) u = {tab['j0']} + (b - "
               f"{_c_double(tab['t_u'])}) / {_c_double(tab['h'])};\n"
               f"  else u = {tab['j1']} + log(b / {_c_double(tab['t_e'])}) / "
               f"log({_c_double(tab['ratio2'])});\n")
    else:
        far = f"  else u = {tab['j0']} + (b - {_c_double(tab['t_u'])}) / {_c_double(tab['h'])};\n"
    return f"""static const casadi_real kr_{k}_tg[{ng}] = {{{grid}}};
/* per grid time: the model-only row (codegen/walk_frame.py), {w} values */
static const casadi_real kr_{k}_tab[{ng * w}] = {{
{data}}};

{snap_c(k, tab, far, walk_small.snap_c(k, p))}
/* the prescan: the cost (and dc/dt) at every PRESCAN-th grid time from t_u up to the best
   so far, an early incumbent (no bound from it) */
static void kr_{k}_prescan(kr_{k}_state* s) {{
  casadi_real Jv, gv; int j;
  for (j = {tab["j0"]}; j < {ng} && kr_{k}_tg[j] < s->best; j += {int(tab["prescan"])}) {{
{walk_small.prescan_c(k, p)}    kr_{k}_fcost(s, kr_{k}_tab + j * {w}, kr_{k}_tg[j], &Jv, &gv);
    ++s->probes;
    if (Jv < s->best) {{ s->best = Jv; s->bt = kr_{k}_tg[j]; s->bg = gv; s->bc = NAN; }}
  }}
}}
"""


def frame_c_text(kind: str, probe, cost, params: dict, n: int, n_target: int) -> str:
    """C of the scaled frame's certified search ``kr_batch_<kind>_opt`` (see the module
    docstring)."""
    p = params
    k = kind
    fr = p["frame"]
    fns = frame_functions(p, kind)
    fa, fc = fns[f"{k}_fanchor"], fns[f"{k}_fcost"]
    w = row_width({"n": n, "nr": fr["nr"], "ns": fr["ns"], "nu": fr["nu"]})
    ps, cs, pa, pc = _sizes(probe), _sizes(cost), _sizes(fa), _sizes(fc)
    widths = [int(cost.nnz_out(j)) for j in range(cost.n_out())]
    nt = len(p["ntab"])
    assert all(len(fr[t]) == nt for t in ("ntab_s", "ntab_u", "ntab_sb", "ntab_ub"))
    A, cvec = p["A"], p["c"]
    v0 = v0_c(A, cvec, n)
    iw = max(ps[2], cs[2], pa[2], pc[2]) + 1
    wk = max(ps[3], cs[3], pa[3], pc[3]) + 1
    na = max(ps[0], pa[0], pc[0]) + 1
    nres = max(ps[1], pa[1], pc[1]) + 1
    K = k.upper()
    rp = fr.get("ramp")
    nl = len(rp["rows"]) if rp is not None else 0
    tmax = _c_double(rp["t_max"]) if rp is not None else "-1.0"
    # the ramp bound: its row costate after the anchor's NA values (codegen/walk_frame_ramp.py)
    lam_c = (f"  if (t <= {tmax}) kr_{k}_lam(row, s->x0, s->xt, a->v + {NA});\n"
             f"  else for (i = 0; i < {nl}; ++i) a->v[{NA} + i] = 0;\n") if rp else ""
    tl = fr.get("tail")
    eps = _c_double(p["eps_rel"])
    # the tail bound (codegen/walk_frame_tail.py): the cut beyond which no t beats thr
    tail_st = f" casadi_real tlb[{len(tl['theta'])}], tthr, tcut;" if tl else ""
    # a table anchor below t_s: the graded J too (codegen/walk_small.py, tab_graded)
    tab_jp = walk_small.anchor_c(k, p, f"kr_{k}_tg[j]") if p.get("tab_graded") else "0"
    tail_init = (f"  kr_{k}_tail_init(x0, xt, s->tlb); s->tthr = NAN; s->tcut = HUGE_VAL;\n"
                 if tl else "")
    tail_run = f"""
    if (kr_{k}_tail(s, s->best * (1.0 - {eps})) < c.hi) c.hi = s->tcut;""" if tl else ""
    tail_def = """
    if (kr_{k}_tail(s, thr) < hi) hi = s->tcut;""".replace("{k}", k) if tl else ""
    tail_fn = f"""{tail_c(k, p, _c_double)}
static casadi_real kr_{k}_tail(kr_{k}_state* s, casadi_real thr) {{
  if (thr != s->tthr) {{ s->tcut = kr_{k}_tail_cut(s->tlb, thr); s->tthr = thr; }}
  return s->tcut;
}}
""" if tl else ""
    ramp_split = f"""
    if (b <= {tmax} && a->v[{J}] > {_c_double(rp["gate"]) if rp else ""} * thr) {{
      kr_{k}_ramp d;
      if (kr_{k}_ramp_data(s->x0, s->xt, s->v0, a->v + {NA}, b, &d)) {{
        rl = kr_{k}_ramp_reach(s->x0, s->v0, &d, b, -1, b - lo, thr);
        rr = kr_{k}_ramp_reach(s->x0, s->v0, &d, b, 1, hi - b, thr);
      }}
    }}""" if rp else ""
    newton = (f"      const casadi_real* an = -gl < gr ? c.L.v : c.R.v;\n"
              + newton_anchor_c(k, p, lambda name: f"an[{FIELD[name]}]"))
    return f"""
/* kinorrt certified walk of {k} in the scaled frame: see codegen/walk.py and
   codegen/walk_frame.py (same algorithm as kinorrt/steering/walk.py with p["frame"]). */
#define KR_{K}_KMIN ({p["kmin"]})
#define KR_{K}_NT {nt}
static casadi_int kr_{k}_iw[{iw}];
static casadi_real kr_{k}_w[{wk}];
{_arr(f"kr_{k}_ntab", p["ntab"])}
{_arr(f"kr_{k}_ntab_s", fr["ntab_s"])}
{_arr(f"kr_{k}_ntab_u", fr["ntab_u"])}
{_arr(f"kr_{k}_ntab_sb", fr["ntab_sb"])}
{_arr(f"kr_{k}_ntab_ub", fr["ntab_ub"])}
{_arr(f"kr_{k}_htab", [math.ldexp(1.0, j + p["kmin"]) for j in range(nt)])}
/* the left-side bound's envelopes (codegen/walk_frame_left.py) */
{_arr(f"kr_{k}_eu", fr["left"]["eu"])}
{_arr(f"kr_{k}_el", fr["left"]["el"])}
{_arr(f"kr_{k}_xe", fr["left"]["xe"])}
{_arr(f"kr_{k}_ntab_0b", fr["left"]["ntab_0b"])}
{_arr(f"kr_{k}_ntab_0f", fr["left"]["ntab_0f"])}

/* an anchor: the {NA} values of kinorrt.steering.walk's anchor tuple (b, J, J', ...) */
typedef struct {{ casadi_real v[{NA + nl}]; }} kr_{k}_anchor;
typedef struct {{ casadi_real lo, hi; kr_{k}_anchor L, R; }} kr_{k}_cell;

typedef struct {{
  const casadi_real *x0, *xt; casadi_real v0[{n}], nv0, best, bt, bg, bc; long long probes;
  kr_{k}_cell stack[{int(p["stack"])}], def[{int(p['defer'])}]; int top, dropped, ndef;{tail_st}
}} kr_{k}_state;
{tail_fn}
{cubic_c(k)}
{level_c(k, f"KR_{K}_KMIN", f"KR_{K}_NT - 1")}
{_reach_c(k, p)}
{ramp_c(k, p, NA) if rp else ""}{walk_small.graded_c(k, p, cs)}
/* the anchor at t from a row: {k}_fanchor, then the incumbent */
static void kr_{k}_from_row(kr_{k}_state* s, const casadi_real* row, casadi_real t,
                            kr_{k}_anchor* a, const casadi_real* jp) {{
{args_c(na, nres)}  arg[0] = row; arg[1] = s->x0; arg[2] = s->xt; arg[3] = &t; res[0] = a->v;
  if ({k}_fanchor(arg, res, kr_{k}_iw, kr_{k}_w, 0))
    for (i = 0; i < {NA}; ++i) a->v[i] = NAN;
  if (jp) {{ a->v[{J}] = jp[0]; a->v[{G}] = jp[1]; }}   /* below t_s (walk_small) */
{lam_c}  a->v[{B}] = t;
  ++s->probes;
  if (!(a->v[{J}] == a->v[{J}])) a->v[{J}] = HUGE_VAL;
  if (a->v[{J}] < s->best) {{
    /* the polish's curvature: J''(b) of either kind (the second-order data's H1; r1 +
       2 gamma is the fixed final state's, for PFF up to 1e7 times larger) */
    s->best = a->v[{J}]; s->bt = t; s->bg = a->v[{G}]; s->bc = a->v[32];
  }}
}}

/* the prescan's probe of a row: J, J' ({k}_fcost) */
static void kr_{k}_fcost(kr_{k}_state* s, const casadi_real* row, casadi_real t,
                         casadi_real* Jv, casadi_real* gv) {{
{args_c(na, nres)}  arg[0] = row; arg[1] = s->x0; arg[2] = s->xt; arg[3] = &t; res[0] = Jv; res[1] = gv;
  if ({k}_fcost(arg, res, kr_{k}_iw, kr_{k}_w, 0)) *Jv = NAN;
  if (!(*Jv == *Jv)) *Jv = HUGE_VAL;
}}

/* the exact probe: the row at t ({k}_probe), then its anchor */
static void kr_{k}_anchor_at(kr_{k}_state* s, casadi_real t, kr_{k}_anchor* a) {{
  casadi_real row[{w}], jg[2];
{args_c(na, nres)}  arg[0] = s->x0; arg[1] = s->xt; arg[2] = &t; res[0] = row;
  if ({k}_probe(arg, res, kr_{k}_iw, kr_{k}_w, 0))
    for (i = 0; i < {w}; ++i) row[i] = NAN;
  kr_{k}_from_row(s, row, t, a, {walk_small.anchor_c(k, p, "t")});
}}
{_table_c(k, p)}
static void kr_{k}_tanchor(kr_{k}_state* s, int j, kr_{k}_anchor* a) {{
  casadi_real jg[2];
  kr_{k}_from_row(s, kr_{k}_tab + j * {w}, kr_{k}_tg[j], a, {tab_jp});
}}

static void kr_{k}_anchor_near(kr_{k}_state* s, casadi_real lo, casadi_real hi, casadi_real b,
                               kr_{k}_anchor* a) {{
  int j = kr_{k}_snap(lo, hi, b);
  if (j < 0) kr_{k}_anchor_at(s, b, a);
  else kr_{k}_tanchor(s, j, a);
}}

static int kr_{k}_ok(const kr_{k}_anchor* a) {{
  int i;
  for (i = 1; i < {NA}; ++i) if (!isfinite(a->v[i])) return 0;
  return 1;
}}

{push_c(k, int(p["stack"]))}
static void kr_{k}_split(kr_{k}_state* s, const kr_{k}_anchor* a, casadi_real lo,
                         casadi_real hi, const kr_{k}_anchor* L, const kr_{k}_anchor* R) {{
  casadi_real thr = s->best * (1.0 - {_c_double(p["eps_rel"])});
  casadi_real rl, rr, r2, b = a->v[{B}];
  if (kr_{k}_ok(a)) {{
    rl = 0; rr = 0;{ramp_split}
    if (rl < b - lo) {{ r2 = kr_{k}_reach(a->v, -1, b - lo, thr, s->nv0); if (r2 > rl) rl = r2; }}
    if (rr < hi - b) {{ r2 = kr_{k}_reach(a->v, 1, hi - b, thr, s->nv0); if (r2 > rr) rr = r2; }}
  }} else {{                 /* not evaluable here: nor below (see codegen/walk.py) */
    rl = b - lo; rr = 0;
  }}
  if (b + rr < hi) kr_{k}_push(s, b + rr, hi, a, R);
  if (b - rl > lo) kr_{k}_push(s, lo, b - rl, L, a);
}}

static int kr_{k}_uncertified;
{walk_small.decl_c(k)}
{key_c(k, lambda side, name: f"{side}[{FIELD[name]}]", KEY_PRE)}
{run_c(k, p, lambda side, name: f"c.{side}.v[{FIELD[name]}]", newton,
        f"      kr_{k}_tanchor(s, j, &a);", cut=tail_run)}
{walk_start_c(k, p, v0, "static ")}  s->nv0 = sqrt({" + ".join(f"s->v0[{i}] * s->v0[{i}]" for i in range(n))});
{tail_init}  /* no neighbour: at 0 on the left, at infinity on the right */
  for (i = 0; i < {NA + nl}; ++i) none.v[i] = NAN;
  none.v[{B}] = 0;
  noner = none; noner.v[{B}] = HUGE_VAL;
  kr_{k}_anchor_near(s, 0.0, cap, t0 < cap ? t0 : cap, &a);
  kr_{k}_prescan(s);
  kr_{k}_split(s, &a, 0.0, s->best < cap ? s->best : cap, &none, &noner);
  kr_{k}_run(s, 1);
{deferred_c(k, p, lambda side: f"c.{side}.v", lambda side: f"c.{side}.v[{B}]", tail_def)}  kr_{k}_uncertified = s->top > 0 || s->ndef > 0 || s->dropped;
  /* polish: Newton (the best anchor's curvature), then secant steps on J' */
{polish_c(k, POLISH, f"a.v[{G}]")}{walk_small.set_c(k)}  return s->bt;
}}

{_batch_c(k, cs, n, n_target, widths, net=walk_small.net_c(k, p))}"""
