"""C of the cell bound's trim (`kinorrt.codegen.walk_cells`; the same steps as
`kinorrt.steering.cells.Cells.trim`): one ``kr_trim`` per generated file over a table struct
``kr_ctab`` (one per kind: its grid, probe table, cell factors, growth tables and grid
constants) and the candidate's ``kr_cin`` (x0, target, v0 = A x0 + c, |A v0| raised by its
rounding). Nothing is emitted for a model whose tables carry no cell data."""
from __future__ import annotations



def has_cells(p: dict) -> bool:
    """Whether the kind's walk parameters carry the cell bound's data."""
    return p.get("tab") is not None and "cells" in p["tab"]


def shared_c(searches: dict) -> str:
    """The shared C (types and ``kr_trim``) once for the kinds of `searches` (kind -> walk
    parameters) that carry cell data; nothing when none does. The kinds share the state
    dimension n, a compile-time constant of the loops."""
    ns = {int(p["n"]) for p in searches.values() if has_cells(p)}
    if not ns:
        return ""
    assert len(ns) == 1, ns
    n = ns.pop()
    return f"""
/* the cell bound's trim (codegen/walk_cells.py, codegen/walk_cells_c.py; the same steps as
   kinorrt.steering.cells.Cells.trim), shared by the kinds over their table struct */
typedef struct {{
  const casadi_real *tg, *tab, *cs, *ntab, *ntab_r;   /* grid, probe table, s1 s2, growth */
  int nr, width, last, run, kmin, nlev, j0, j1, second; /* rows, row width, ng - 1, cell_run;
                                                         second: the second-order remainder */
  casadi_real t0, t_u, lratio, h, keep, t_e, lratio2; /* grid: geometric to t_u, then h to
                                                         t_e (index j1), then geometric;
                                                         keep = 1 - PROBE_REL */
}} kr_ctab;

/* nav0 = |A v0|, na2 = |A^2 v0| raised by their rounding; av0 = A v0, dav0 and du2 the
   allowances of u2 = F_r A v0 for A v0's and its own rounding (the second-order remainder) */
typedef struct {{
  const casadi_real *x0, *xt, *v0;
  casadi_real nav0, av0[{n}], na2, dav0, du2;
}} kr_cin;

/* largest j with grid[j] <= t (strict: grid[j] < t), -1 when none */
static int kr_gidx(const kr_ctab* T, casadi_real t, int strict) {{
  const casadi_real* tg = T->tg;
  const int last = T->last;
  casadi_real u; int j;
  if (strict ? !(t > tg[0]) : !(t >= tg[0])) return -1;
  if (strict ? t > tg[last] : t >= tg[last]) return last;
  if (t <= T->t_u) u = log(t / T->t0) / T->lratio;
  else if (t > T->t_e) u = T->j1 + log(t / T->t_e) / T->lratio2;
  else u = T->j0 + (t - T->t_u) / T->h;
  j = (int)floor(u);
  if (j < 0) j = 0;
  if (j > last) j = last;
  if (strict) {{
    while (j > 0 && tg[j] >= t) --j;
    while (j < last && tg[j + 1] < t) ++j;
  }} else {{
    while (j > 0 && tg[j] > t) --j;
    while (j < last && tg[j + 1] <= t) ++j;
  }}
  return j;
}}

/* the cell bound's data at grid time m: ||r||_W^2, u^T W r, u^T W u (u = F_r v0), and
   ||u2||_W (u2 = F_r A v0) raised by its rounding (kinorrt.steering.cells.Cells._n2) */
static void kr_cdata(const kr_ctab* T, const kr_cin* in, int m, casadi_real* dat) {{
  const int nr = T->nr;
  const casadi_real* F = T->tab + m * T->width;
  const casadi_real* gg = F + nr * {n};
  const casadi_real* W = gg + nr;
  const casadi_real *x0 = in->x0, *xt = in->xt, *v0 = in->v0, *av0 = in->av0;
  casadi_real r[{n}], u[{n}], w[{n}], ar, au, aw, kr, ku, kw, E = 0, be = 0, ga = 0, g2 = 0,
              uu = 0, s1;
  int i, l;
  if (T->second) {{
    for (i = 0; i < nr; ++i) {{
      ar = xt[i] - gg[i]; au = 0; aw = 0;
      for (l = 0; l < {n}; ++l) {{
        ar -= F[i * {n} + l] * x0[l]; au += F[i * {n} + l] * v0[l];
        aw += F[i * {n} + l] * av0[l];
      }}
      r[i] = ar; u[i] = au; w[i] = aw; uu += aw * aw;
    }}
    for (i = 0; i < nr; ++i) {{
      kr = 0; ku = 0; kw = 0;
      for (l = 0; l < nr; ++l) {{
        kr += W[i * nr + l] * r[l]; ku += W[i * nr + l] * u[l]; kw += W[i * nr + l] * w[l];
      }}
      E += r[i] * kr; be += u[i] * kr; ga += u[i] * ku; g2 += w[i] * kw;
    }}
    s1 = T->cs[2 * m];
    if (!(g2 > 0)) g2 = 0;
    dat[5] = sqrt(g2 + 2.0 * (nr + 2) * {repr(2.0 ** -52)} * sqrt((double)nr) * s1 * s1 * uu)
             * (1.0 + 1e-12) + T->cs[2 * m + 1] * in->dav0 + in->du2 * s1;
  }} else {{
    for (i = 0; i < nr; ++i) {{
      ar = xt[i] - gg[i]; au = 0;
      for (l = 0; l < {n}; ++l) {{ ar -= F[i * {n} + l] * x0[l]; au += F[i * {n} + l] * v0[l]; }}
      r[i] = ar; u[i] = au;
    }}
    for (i = 0; i < nr; ++i) {{
      kr = 0; ku = 0;
      for (l = 0; l < nr; ++l) {{ kr += W[i * nr + l] * r[l]; ku += W[i * nr + l] * u[l]; }}
      E += r[i] * kr; be += u[i] * kr; ga += u[i] * ku;
    }}
    dat[5] = HUGE_VAL;
  }}
  dat[0] = E; dat[1] = be; dat[2] = ga;
  /* the unconstrained minimum of E + 2 sigma be + sigma^2 ga: at sigma = dat[3] > 0 */
  dat[3] = ga > 0 && be < 0 ? -be / ga : HUGE_VAL;
  dat[4] = ga > 0 && be < 0 ? E - be * be / ga : E;
}}

/* smallest k with 2^(k + kmin) >= d > 0 (normal), clamped (kr_<k>_level from the bits) */
static int kr_clevel(const kr_ctab* T, casadi_real d) {{
  union {{ double x; unsigned long long u; }} b;
  int e, k;
  b.x = d;
  e = (int)((b.u >> 52) & 0x7ff) - 1023;
  k = ((b.u & 0xfffffffffffffULL) ? e + 1 : e) - T->kmin;
  if (k < 0) k = 0;
  if (k > T->nlev - 1) k = T->nlev - 1;
  return k;
}}

/* the cell bound of the span [grid[j], grid[m]] above thr, from grid time m's data:
   t_j + (1 - PROBE_REL) max(0, sqrt(q) - rem)^2 (kinorrt.steering.cells.Cells.bound) */
static int kr_ccheck(const kr_ctab* T, const kr_cin* in, const casadi_real* dat, int j, int m,
                     casadi_real thr) {{
  casadi_real E = dat[0], be = dat[1], ga = dat[2], d, q, z = 0, w1, w2, sq, z2;
  int k;
  d = T->tg[m] - T->tg[j];
  if (E == E) {{
    if (dat[3] < d) q = dat[4];
    else {{ q = E + 2.0 * d * be + d * d * ga; if (E < q) q = E; }}
    q -= {repr(16.0 * 2.0 ** -52)} * (E + 2.0 * d * fabs(be) + d * d * fabs(ga));
    if (q > 0) {{
      /* z^2 <= q (1 + 1e-15) as rounded (sqrt and a product round by eps/2 each): below the
         threshold without the remainder, the check fails as it would with it */
      if (T->tg[j] + T->keep * (q * (1.0 + 1e-15)) <= thr) return 0;
      k = kr_clevel(T, d);
      w1 = T->cs[2 * m] * T->ntab_r[k]; w2 = T->cs[2 * m + 1] * T->ntab[k];
      sq = sqrt(q);
      z = sq - 0.5 * d * d * (w1 < w2 ? w1 : w2) * in->nav0;
      if (!(z > 0)) z = 0;
      /* the second-order remainder: the exact sigma^2 term, a cubic remainder */
      if (T->second) {{
        z2 = sq - d * d * (0.5 * dat[5] + d / 6.0 * w2 * in->na2);
        if (z2 > z) z = z2;
      }}
    }}
  }}
  return T->tg[j] + T->keep * z * z > thr;
}}

/* the largest D <= dmax with the span [grid[m - D], grid[m]] certified (0: none): doubling
   up from the hint (the side's last span) while it holds, else bisection below it */
static int kr_cback(const kr_ctab* T, const kr_cin* in, const casadi_real* dat, int m,
                    int dmax, int hint, casadi_real thr) {{
  int d = hint < 1 ? 1 : hint, good, bad, mid;
  if (d > dmax) d = dmax;
  if (d < 1) return 0;
  if (kr_ccheck(T, in, dat, m - d, m, thr)) {{
    good = d; bad = dmax + 1;
    while (2 * good <= dmax) {{
      if (!kr_ccheck(T, in, dat, m - 2 * good, m, thr)) {{ bad = 2 * good; break; }}
      good *= 2;
    }}
    if (bad == dmax + 1 && good < dmax) {{
      if (kr_ccheck(T, in, dat, m - dmax, m, thr)) return dmax;
      bad = dmax;
    }}
  }} else {{ good = 0; bad = d; }}
  while (bad - good > 1) {{
    mid = (good + bad) / 2;
    if (kr_ccheck(T, in, dat, m - mid, m, thr)) good = mid; else bad = mid;
  }}
  return good;
}}

/* the interval without the spans of grid cells at its ends that the cell bound proves
   above thr: doubling spans on the geometric part, one cell at a time on the uniform part;
   *mlo, *mhi: that end moved (to a grid time) */
static void kr_trim(const kr_ctab* T, const kr_cin* in, casadi_real* plo, casadi_real* phi,
                    casadi_real thr, int* mlo, int* mhi) {{
  const int last = T->last;
  casadi_real lo = *plo, hi = *phi, dat[6];
  int j, m, top, bot, step, D, jf = last + 1, jh;
  *mlo = 0; *mhi = 0;
  j = kr_gidx(T, lo, 0);
  jh = kr_gidx(T, hi, 1);             /* grid[jh] < hi <= grid[jh + 1] */
  if (j >= 0 && j < last) {{
    top = jh + 1;
    if (top > last) top = last;
    step = 1;
    while (lo < hi && j < top) {{
      m = j + step < top ? j + step : top;
      kr_cdata(T, in, m, dat);
      /* the span [t_j, t_m] (the bound is monotone in j) */
      if (kr_ccheck(T, in, dat, j, m, thr)) {{ lo = T->tg[m]; j = m; step *= 2; *mlo = 1; }}
      else {{ if (step == 1) jf = j; break; }}
    }}
  }}
  m = jh + 1;                         /* hi has not moved */
  if (m > 0 && m <= last) {{
    bot = j;                          /* j tracks lo: the largest j with grid[j] <= lo */
    if (bot < 0) bot = 0;
    if (jf <= last && jf + 1 > bot) bot = jf + 1;
    D = 1;
    while (lo < hi && m > bot) {{
      kr_cdata(T, in, m, dat);
      D = kr_cback(T, in, dat, m, m - bot, D, thr);
      if (D == 0) break;
      hi = T->tg[m - D]; m -= D; *mhi = 1;
      if (D < T->run) break;
    }}
  }}
  *plo = lo; *phi = hi;
}}
"""

