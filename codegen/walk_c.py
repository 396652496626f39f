"""C of the certified tf search (`kinorrt.codegen.walk`): ``kr_batch_<kind>_opt`` around the
CasADi-generated ``<kind>_probe`` and ``<kind>_cost``, the table probe and the grid lookup."""
from __future__ import annotations

import math

from kinorrt.codegen import walk_small
from kinorrt.codegen.walk_cells_c import has_cells as _has_cells

FALSI_REACH = 12         # Illinois steps of a reach (the lower end, f > 0, is returned)
REACH_TOL = 1e-1         # ... until the bracket is this narrow (relative)
REACH_FTOL = 0.1         # ... or the bound at the lower end within this fraction of a0
PRESCAN = 8              # the prescan's stride over the grid (see the module docstring)
POLISH = 4               # secant steps on J' from the best point at the end


def _c_double(v: float) -> str:
    if math.isinf(v):
        return "HUGE_VAL" if v > 0 else "-HUGE_VAL"
    if v != v:
        return "NAN"       # a table row that is not evaluable (`walk_tables.probe_tables`)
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


def level_c(k: str, kmin, top) -> str:
    """C of ``kr_<k>_level``: the growth-table level of a span h (clamped to [0, top])."""
    return f"""static int kr_{k}_level(casadi_real h) {{
  int e, k; casadi_real m;
  if (!(h > 0)) return 0;
  m = frexp(h, &e);
  k = (m == 0.5 ? e - 1 : e) - ({kmin});
  if (k < 0) k = 0;
  if (k > {top}) k = {top};
  return k;
}}
"""


def cubic_c(k: str) -> str:
    """C of the cubic reach (the same steps as `kinorrt.steering.reach`): ``kr_<k>_cubic``
    (its value), ``kr_<k>_cubic_reach`` (its first root) and ``kr_<k>_over`` (the reach only
    where it can exceed one found already); the certified searches' and the scaled frame's."""
    return f"""static casadi_real kr_{k}_cubic(casadi_real a0, casadi_real a1, casadi_real a2, casadi_real a3,
                                casadi_real x) {{
  return a0 + x * (a1 + x * (a2 - x * a3));
}}

/* largest s in [0, h] with a0 + a1 x + a2 x^2 - a3 x^3 > 0 on [0, s] (a0 > 0, a3 >= 0) */
static casadi_real kr_{k}_cubic_reach(casadi_real a0, casadi_real a1, casadi_real a2,
                                      casadi_real a3, casadi_real h) {{
  casadi_real ends[3], lo = 0, hi, mid, x, y, disc, r, fl, fh, fm;
  int ne = 0, i, j, side = 0;
  if (a3 > 0) {{
    disc = a2 * a2 + 3.0 * a3 * a1;
    if (disc > 0) {{
      /* the critical points (a2 -+ r) / (3 a3) without cancellation: the one of a2's sign
         directly, the other from their product -a1 / (3 a3) */
      r = sqrt(disc);
      if (a2 >= 0) {{ x = -a1 / (a2 + r); y = (a2 + r) / (3.0 * a3); }}
      else {{ x = (a2 - r) / (3.0 * a3); y = -a1 / (a2 - r); }}
      if (y < x) {{ r = x; x = y; y = r; }}
      if (0 < x && x < h) ends[ne++] = x;
      if (0 < y && y < h) ends[ne++] = y;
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

/* max(r, kr_{k}_cubic_reach(...)), without the root when it cannot exceed r: when r >= h, or
   when the cubic is not positive at r > 0 (its first root is then at most r) */
static casadi_real kr_{k}_over(casadi_real r, casadi_real a0, casadi_real a1, casadi_real a2,
                               casadi_real a3, casadi_real h) {{
  casadi_real s;
  if (r >= h || (r > 0 && !(kr_{k}_cubic(a0, a1, a2, a3, r) > 0))) return r;
  s = kr_{k}_cubic_reach(a0, a1, a2, a3, h);
  return s > r ? s : r;
}}
"""


def push_c(k: str, stack: int) -> str:
    """C of ``kr_<k>_push``: a cell onto the stack (dropped, and the search not certified,
    when it is full)."""
    return f"""static void kr_{k}_push(kr_{k}_state* s, casadi_real lo, casadi_real hi,
                        const kr_{k}_anchor* L, const kr_{k}_anchor* R) {{
  kr_{k}_cell* c;
  if (s->top >= {stack}) {{ s->dropped = 1; return; }}
  c = &s->stack[s->top++];
  c->lo = lo; c->hi = hi; c->L = *L; c->R = *R;
}}
"""


def snap_c(k: str, tab: dict, far: str, hook: str = "") -> str:
    """C of ``kr_<k>_snap``: the grid point nearest b (clamped to the grid) strictly inside
    (lo, hi), or -1; far: the C lines of the grid index u of b above the log part's end t_u
    (each ending in a newline), hook: C before a grid point is returned."""
    ng = len(tab["grid"])
    return f"""/* the grid point nearest b (clamped to the grid) strictly inside (lo, hi), or -1 */
static int kr_{k}_snap(casadi_real lo, casadi_real hi, casadi_real b) {{
  casadi_real u; int j;
  if (b > kr_{k}_tg[{ng - 1}]) b = kr_{k}_tg[{ng - 1}];
  if (!(b >= kr_{k}_tg[0])) b = kr_{k}_tg[0];
  if (b <= {_c_double(tab["t_u"])}) u = log(b / {_c_double(tab["t0"])}) / log({_c_double(tab["ratio"])});
{far}  j = (int)floor(u + 0.5);
  if (j < 0) j = 0;
  if (j > {ng - 1}) j = {ng - 1};
  if (kr_{k}_tg[j] <= lo) ++j; else if (kr_{k}_tg[j] >= hi) --j;
  if (j < 0 || j > {ng - 1} || !(lo < kr_{k}_tg[j] && kr_{k}_tg[j] < hi)) return -1;
{hook}  return j;
}}
"""


def args_c(na: int, nres: int) -> str:
    """C declaring a CasADi call's argument and result pointers (and i), zeroed."""
    return f"""  const casadi_real* arg[{na}]; casadi_real* res[{nres}]; int i;
  for (i = 0; i < {na}; ++i) arg[i] = 0;
  for (i = 0; i < {nres}; ++i) res[i] = 0;
"""


def v0_c(A, c, n: int) -> str:
    """C lines v0 = A x0 + c (A's constant entries, its zeros skipped)."""
    return "\n".join(f"  v0[{i}] = " + " + ".join(
        [f"{_c_double(A[i][j])} * x0[{j}]" for j in range(n) if A[i][j] != 0]
        + [_c_double(c[i])]) + ";" for i in range(n))


def key_c(k: str, f, pre: str = "") -> str:
    """C of ``kr_<k>_key``, the order of the deferred cells: the parabola's minimum from the
    anchors' J and J' when J' changes sign (a minimum inside), else the smaller J (only an
    order: no bound); f(side, name): the C of field name (b, J, g) of side L's or R's
    anchor, pre: C declarations before."""
    return f"""static casadi_real kr_{k}_key(const kr_{k}_cell* c) {{
{pre}  casadi_real cv, k1, k2;
  if ({f("L", "g")} < 0 && 0 < {f("R", "g")} && isfinite({f("L", "J")}) && isfinite({f("R", "J")})) {{
    cv = ({f("R", "g")} - {f("L", "g")}) / ({f("R", "b")} - {f("L", "b")});
    k1 = {f("L", "J")} - {f("L", "g")} * {f("L", "g")} / (2.0 * cv);
    k2 = {f("R", "J")} - {f("R", "g")} * {f("R", "g")} / (2.0 * cv);
    return k1 < k2 ? k1 : k2;
  }}
  return fmin({f("L", "J")}, {f("R", "J")});
}}
"""


def deferred_c(k: str, p: dict, ref, b, cut: str = "") -> str:
    """C of the search's phase 2: the deferred cells, the most promising first, each narrowed
    by its two anchors' reaches at the current best (cut: C that may lower hi first), then
    searched with exact probes; ref(side), b(side): the C of side L's or R's anchor as
    kr_<k>_reach takes it, and of its time."""
    return f"""  while (s->ndef > 0 && s->top == 0 && s->probes < {int(p["max_probes"])}LL) {{
    ib = 0; kbest = HUGE_VAL;
    for (i = 0; i < s->ndef; ++i) {{
      key = kr_{k}_key(&s->def[i]);
      if (key < kbest) {{ kbest = key; ib = i; }}
    }}
    c = s->def[ib]; s->def[ib] = s->def[--s->ndef];
    thr = s->best * (1.0 - {_c_double(p["eps_rel"])});
    lo = c.lo; hi = c.hi;
    if (hi > s->best) hi = s->best;{cut}
    if (kr_{k}_ok(&c.L)) {{
      r = kr_{k}_reach({ref("L")}, 1, hi - {b("L")}, thr, s->nv0);
      if ({b("L")} + r > lo) lo = {b("L")} + r;
    }}
    if (kr_{k}_ok(&c.R)) {{
      r = kr_{k}_reach({ref("R")}, -1, {b("R")} - lo, thr, s->nv0);
      if ({b("R")} - r < hi) hi = {b("R")} - r;
    }}
    if (hi > lo) {{
      kr_{k}_push(s, lo, hi, &c.L, &c.R);
      kr_{k}_run(s, 2);
    }}
  }}
"""


def polish_c(k: str, count: int, g_of_a: str, after: str = "") -> str:
    """C of the polish: Newton from the best point (its curvature s->bc), then secant steps
    on J' (each probe a candidate, so the cost only decreases) until the step is below
    1e-12 t; g_of_a: the C of the probed anchor a's J', after: C after the steps."""
    return f"""  {{
    casadi_real t = s->bt, g = s->bg, t2, g2, tn, cv = s->bc; int i;
    if (isfinite(s->best) && isfinite(g) && g != 0 && cv > 0 && isfinite(cv)) {{
      t2 = t - g / cv;
      for (i = 0; i < {count}; ++i) {{
        if (!(0 < t2 && t2 < cap && fabs(t2 - t) <= 1e-3 * t)) break;
        if (fabs(t2 - t) <= 1e-12 * t) break;
        kr_{k}_anchor_at(s, t2, &a); g2 = {g_of_a};
        if (!(isfinite(g2) && g2 != g)) break;
        tn = t2 - g2 * (t2 - t) / (g2 - g);
        t = t2; g = g2; t2 = tn;
      }}
{after}    }}
  }}
"""


def run_c(k: str, p: dict, f, newton: str, tanchor: str, *, reals: str = "", ints: str = "",
          cut: str = "", trim: str = "", span: str = "c.lo, c.hi") -> str:
    """C of ``kr_<k>_run``, the branch and bound over the stack (phase 1 defers the cells
    without a table time inside); f(side, name): the C of field name (b, g) of side L's or
    R's anchor; newton: the C of b from the anchor an of smaller |J'| in a cell where J'
    changes sign (an declared); tanchor: the C of the table anchor a at grid point j;
    reals, ints: more declarations; cut: C that may lower c.hi before the width check, trim:
    C after it; span: the interval the snap looks in."""
    geo = _c_double(p["geo_floor"])
    return f"""static void kr_{k}_run(kr_{k}_state* s, int phase) {{
  const casadi_real cap = {_c_double(p["t_cap"])};
  kr_{k}_anchor a; kr_{k}_cell c;
  casadi_real b, w, tl, gl, tr, gr{reals};
  int j{ints};
  while (s->top > 0 && s->probes < {int(p["max_probes"])}LL) {{
    c = s->stack[--s->top];
    if (c.hi > s->best) c.hi = s->best;
    if (c.hi > cap) c.hi = cap;{cut}
    if (!(c.hi - c.lo > {_c_double(p["width_rel"])} * c.hi)) continue;
{trim}    tl = {f("L", "b")}; gl = {f("L", "g")}; tr = {f("R", "b")}; gr = {f("R", "g")};
    if (c.lo <= 0 || c.hi > 4.0 * c.lo) {{
      b = c.lo > c.hi * {geo} ? c.lo : c.hi * {geo};
      b = sqrt(b * c.hi);
    }} else if (gl < 0 && 0 < gr) {{
{newton}
    }} else {{
      b = 0.5 * (c.lo + c.hi);
    }}
    j = kr_{k}_snap({span}, b);
    if (j >= 0) {{
{tanchor}
    }} else if (phase == 1 && s->ndef < {int(p['defer'])}) {{
      s->def[s->ndef++] = c;
      continue;
    }} else {{
      kr_{k}_anchor_at(s, b, &a);
    }}
    kr_{k}_split(s, &a, c.lo, c.hi, &c.L, &c.R);
  }}
}}
"""


def walk_start_c(k: str, p: dict, v0: str, anchors: str = "") -> str:
    """C of ``kr_<k>_walk``'s opening: its state (static: one search at a time), variables
    and the candidate's v0 = A x0 + c (the lines v0, `v0_c`); anchors: the anchors' storage
    class."""
    return f"""static casadi_real kr_{k}_walk(const casadi_real* x0, const casadi_real* xt) {{
  static kr_{k}_state st;
  kr_{k}_state* s = &st;
  const casadi_real cap = {_c_double(p["t_cap"])};
  {anchors}kr_{k}_anchor a, none, noner;
  kr_{k}_cell c;
  casadi_real t0 = {_c_double(p["t_seed"])}, thr, lo, hi, r, key, kbest;
  int i, ib;
  s->x0 = x0; s->xt = xt; s->best = HUGE_VAL; s->bt = t0; s->bg = 0; s->bc = NAN;
  s->probes = 0; s->top = 0; s->dropped = 0; s->ndef = 0;
  {{
    casadi_real* v0 = s->v0;
{v0}
  }}
"""


def _snap_far_c(tab: dict) -> str:
    """The snap's branch for the grid's geometric part beyond t_e (walk_tables.time_grid;
    nothing for a grid without one)."""
    if "t_e" not in tab:
        return ""
    return (f'  else if (b > {_c_double(tab["t_e"])}) u = {tab["j1"]} + log(b / '
            f'{_c_double(tab["t_e"])}) / log({_c_double(tab["ratio2"])});\n')


def _ntab_r_c(k: str, p: dict) -> str:
    """The right side's growth table ``kr_<k>_ntab_r`` (forwards; ``kr_<k>_ntab`` is then the
    left side's, backwards) when the parameters have one, else nothing."""
    if "ntab_r" not in p:
        return ""
    vals = ", ".join(_c_double(v) for v in p["ntab_r"])
    return f"static const casadi_real kr_{k}_ntab_r[{len(p['ntab_r'])}] = {{{vals}}};\n"


def newton_anchor_c(k: str, p: dict, an=lambda name: f"an->{name}") -> str:
    """C of the anchor inside a cell where J' changes sign: Newton from the neighbour an of
    smaller |J'| (else the secant), at least ``clamp`` of the width inside (``clamp_newton``
    for a Newton anchor, when the parameters have it); an(name): the C of its field name
    (b, g, r1, gam)."""
    cl = _c_double(p["clamp"])
    if "clamp_newton" not in p:
        return f"""      casadi_real cv = {an("r1")} + 2.0 * {an("gam")};
      if (cv > 0 && isfinite(cv)) b = {an("b")} - {an("g")} / cv;
      else b = tl - gl * (tr - tl) / (gr - gl);
      w = c.hi - c.lo;
      if (b < c.lo + {cl} * w) b = c.lo + {cl} * w;
      if (b > c.hi - {cl} * w) b = c.hi - {cl} * w;"""
    herm = f" b = kr_{k}_hermite(&c.L, &c.R, b);" if p.get("hermite") else ""
    return f"""      casadi_real cv = an->r1 + 2.0 * an->gam, cl = {cl};
      if (cv > 0 && isfinite(cv)) {{
        b = an->b - an->g / cv; cl = {_c_double(p["clamp_newton"])};{herm}
      }}
      else b = tl - gl * (tr - tl) / (gr - gl);
      w = c.hi - c.lo;
      if (b < c.lo + cl * w) b = c.lo + cl * w;
      if (b > c.hi - cl * w) b = c.hi - cl * w;"""


def _newton_c(k: str, p: dict) -> str:
    """C of the run loop's Newton anchor (the anchor struct's fields)."""
    return f"""      /* a minimum inside: Newton from the anchor of smaller |J'| (curvature J'' = r1 +
         2 gamma, the fixed final state's), else the secant */
      const kr_{k}_anchor* an = -gl < gr ? &c.L : &c.R;
{newton_anchor_c(k, p)}"""


def _hermite_c(k: str, p: dict) -> str:
    """C of ``kr_<k>_hermite`` (as `kinorrt.steering.walk._hermite_root`): the root of the cubic
    Hermite interpolant of J' between a cell's two anchors, by Newton from b (b when it leaves
    the cell); only an anchor's placement, no bound depends on it."""
    if not p.get("hermite"):
        return ""
    return f"""
static casadi_real kr_{k}_hermite(const kr_{k}_anchor* L, const kr_{k}_anchor* R,
                                  casadi_real b) {{
  casadi_real tl = L->b, tr = R->b, cl = L->r1 + 2.0 * L->gam, cr = R->r1 + 2.0 * R->gam;
  casadi_real h = tr - tl, x = b, u, H, dH;
  int i;
  if (!(isfinite(cl) && isfinite(cr) && isfinite(tr))) return b;
  for (i = 0; i < 3; ++i) {{
    u = (x - tl) / h;
    H = (2*u*u*u - 3*u*u + 1) * L->g + (u*u*u - 2*u*u + u) * h * cl
      + (-2*u*u*u + 3*u*u) * R->g + (u*u*u - u*u) * h * cr;
    dH = ((6*u*u - 6*u) * L->g + (-6*u*u + 6*u) * R->g) / h + (3*u*u - 4*u + 1) * cl
      + (3*u*u - 2*u) * cr;
    if (!(dH > 0)) return b;
    x -= H / dH;
    if (!(tl < x && x < tr)) return b;
  }}
  return x;
}}
"""


def _polish_last_c(k: str, p: dict, part: int) -> str:
    """With ``polish_last`` (stable and oscillating models): the polish's last point is not
    probed; ``kr_<k>_next`` holds it (NaN: none) and ``kr_<k>_best`` the best probed cost, and
    the batch takes it when ``<kind>_cost`` there is within ``polish_accept`` of that best
    (else the best point): the final cost call is that point's probe. part 0: the reset
    before the polish, 1: the point after it, 2: the declarations."""
    if not p.get("polish_last"):
        return ""
    if part == 2:
        return f"static casadi_real kr_{k}_next, kr_{k}_best;\n"
    if part == 0:
        return f"  kr_{k}_next = NAN; kr_{k}_best = s->best;\n"
    return (f"      if (0 < t2 && t2 < cap && fabs(t2 - t) <= 1e-3 * t && t2 != s->bt) "
            f"kr_{k}_next = t2;\n")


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
    far = (_snap_far_c(tab) + f'  else u = {tab["j0"]} + (b - {_c_double(tab["t_u"])}) / '
           f'{_c_double(tab["h"])};\n')
    return f"""static const casadi_real kr_{k}_tg[{ng}] = {{{grid}}};
/* per grid time: F_r ({nr} x {n}), g_r ({nr}), W_r ({nr} x {nr}), row-major */
static const casadi_real kr_{k}_tab[{ng * width}] = {{
{data}}};

/* out = b0 - b1 - F v (out = -F v without b0), F one table row's F_r */
static void kr_{k}_fmul(const casadi_real* F, const casadi_real* v, const casadi_real* b0,
                        const casadi_real* b1, casadi_real* out) {{
  casadi_real acc; int i, l;
  for (i = 0; i < {nr}; ++i) {{
    acc = b0 ? b0[i] - b1[i] : 0;
    for (l = 0; l < {n}; ++l) acc -= F[i * {n} + l] * v[l];
    out[i] = acc;
  }}
}}

/* kk = W a, p = F^T kk; returns a^T kk (the cost's and the costate correction's block) */
static casadi_real kr_{k}_wft(const casadi_real* F, const casadi_real* W, const casadi_real* a,
                              casadi_real* kk, casadi_real* p) {{
  casadi_real acc, s = 0; int i, l;
  for (i = 0; i < {nr}; ++i) {{
    acc = 0;
    for (l = 0; l < {nr}; ++l) acc += W[i * {nr} + l] * a[l];
    kk[i] = acc; s += a[i] * acc;
  }}
  for (l = 0; l < {n}; ++l) {{
    acc = 0;
    for (i = 0; i < {nr}; ++i) acc += F[i * {n} + l] * kk[i];
    p[l] = acc;
  }}
  return s;
}}

{snap_c(k, tab, far)}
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
    kr_{k}_fmul(F, x0, xt, gg, a);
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
  casadi_real a[{nr}], kk[{nr}], w1[{nr}], e[{nr}], Bp[{n}], q[{n}], Jv, gv, gm;
  int l;
  kr_{k}_fmul(F, x0, xt, gg, a);
  Jv = kr_{k}_wft(F, W, a, kk, p0);
{_c_matvec("BRB", BRB, "p0", "Bp", n)}
  gv = 1.0;
  for (l = 0; l < {n}; ++l) {{ gv -= p0[l] * (2.0 * v0[l] + Bp[l]); q[l] = v0[l] + Bp[l]; }}
  kr_{k}_fmul(F, q, 0, 0, w1);
  gm = kr_{k}_wft(F, W, w1, e, p1);
  Jv += kr_{k}_tg[j];
  *J = Jv == Jv ? Jv : HUGE_VAL; *g = gv; *gam = gm;
}}
"""


def _batch_c(k: str, cs: list, n: int, n_target: int, widths: list,
             accept: float | None = None, net: str = "") -> str:
    """C of ``kr_batch_<k>_opt``: for each of K candidates the search ``kr_<k>_walk`` (either
    method), then ``<k>_cost`` at the time it found; accept (``polish_last``): first at the
    polish's unprobed last point ``kr_<k>_next``, kept when its cost is within that fraction
    of the best probed one; net: C after the cost call (`walk_small.net_c`, the safety net)."""
    call = f"""    t = kr_{k}_walk(arg[0], arg[1]);
    *res[0] = t;
    arg[2] = &t;
    if ({k}_cost(arg, res + 1, kr_{k}_iw, kr_{k}_w, 0)) return 1;"""
    if accept is not None:
        call = f"""    t = kr_{k}_walk(arg[0], arg[1]);
    tn = kr_{k}_next;
    if (tn == tn) {{
      *res[0] = tn; arg[2] = &tn;
      if ({k}_cost(arg, res + 1, kr_{k}_iw, kr_{k}_w, 0)) return 1;
      if (!(*res[1] <= kr_{k}_best * (1.0 + {_c_double(accept)}))) tn = NAN;
    }}
    if (!(tn == tn)) {{
      *res[0] = t; arg[2] = &t;
      if ({k}_cost(arg, res + 1, kr_{k}_iw, kr_{k}_w, 0)) return 1;
    }}"""
    return f"""CASADI_SYMBOL_EXPORT int kr_batch_{k}_opt(casadi_int K, const casadi_real** in, casadi_real** out) {{
  const casadi_real* arg[{cs[0] + 1}]; casadi_real* res[{cs[1] + 2}];
  casadi_int k; int i;
  casadi_real t{", tn" if accept is not None else ""};
  for (i = 0; i < {cs[0] + 1}; ++i) arg[i] = 0;
  for (i = 0; i < {cs[1] + 2}; ++i) res[i] = 0;
  for (k = 0; k < K; ++k) {{
    arg[0] = in[0] + k * {n};
    arg[1] = in[1] + k * {n_target};
    res[0] = out[0] + k * 1;
{chr(10).join(f"    res[{j + 1}] = out[{j + 1}] + k * {w};" for j, w in enumerate(widths))}
{call}
{net}    if (kr_{k}_uncertified) {{ *res[1] = NAN; *res[2] = NAN; }}
  }}
  return 0;
}}
"""


def certified_c_text(kind: str, probe, cost, params: dict, n: int, n_target: int) -> str:
    """C of the certified search ``kr_batch_<kind>_opt`` (K candidates) around the generated
    probe and cost: the same algorithm as `kinorrt.steering.walk.walk`."""
    p = params
    ps = [int(probe.sz_arg()), int(probe.sz_res()), int(probe.sz_iw()), int(probe.sz_w())]
    cs = [int(cost.sz_arg()), int(cost.sz_res()), int(cost.sz_iw()), int(cost.sz_w())]
    widths = [int(cost.nnz_out(j)) for j in range(cost.n_out())]
    ntab = ", ".join(_c_double(v) for v in p["ntab"])
    htab = ", ".join(_c_double(math.ldexp(1.0, j + p["kmin"])) for j in range(len(p["ntab"])))
    A, BRB, cvec = p["A"], p["BRB"], p["c"]
    k = kind
    v0 = v0_c(A, cvec, n)
    reals, ints = (", slo, shi", ", mlo, mhi") if _has_cells(p) else ("", "")
    tanchor = f"""      casadi_real p0[{n}], p1[{n}];
      kr_{k}_tprobe(s, j, &a.J, &a.g, p0, p1, &a.gam);
      kr_{k}_anchor_from(s, kr_{k}_tg[j], p0, p1, &a);"""
    return f"""
/* kinorrt certified walk of {k}: see codegen/walk.py (same algorithm as
   kinorrt/steering/walk.py). */
static casadi_int kr_{k}_iw[{max(ps[2], cs[2]) + 1}];
static casadi_real kr_{k}_w[{max(ps[3], cs[3]) + 1}];
static const casadi_real kr_{k}_ntab[{len(p["ntab"])}] = {{{ntab}}};
{_ntab_r_c(k, p)}static const casadi_real kr_{k}_htab[{len(p["ntab"])}] = {{{htab}}};   /* 2^(k + kmin) */

typedef struct {{ casadi_real b, J, g, r1, n0, n1, n2, gam, m0, m1; }} kr_{k}_anchor;

static void kr_{k}_probe(const casadi_real* x0, const casadi_real* xt, casadi_real t,
                         casadi_real* J, casadi_real* g, casadi_real* p0, casadi_real* p1,
                         casadi_real* gam) {{
{args_c(ps[0] + 1, ps[1] + 1)}  arg[0] = x0; arg[1] = xt; arg[2] = &t; res[0] = J; res[1] = g; res[2] = p0; res[3] = p1;
  res[4] = gam;
  if ({k}_probe(arg, res, kr_{k}_iw, kr_{k}_w, 0)) {{ *J = HUGE_VAL; *g = 0; }}
  if (!(*J == *J)) *J = HUGE_VAL;
}}

static casadi_real kr_{k}_norm(const casadi_real* v) {{
  casadi_real s = 0; int i;
  for (i = 0; i < {n}; ++i) s += v[i] * v[i];
  return sqrt(s);
}}

{level_c(k, p["kmin"], len(p["ntab"]) - 1)}
{cubic_c(k)}
/* the reach with N at one growth-table level k (at most min(2^k, need)), or a value <= r0
   when it cannot exceed the reach r0 found already */
static casadi_real kr_{k}_reach_at(const kr_{k}_anchor* a, int side, casadi_real need,
                                   casadi_real a0, casadi_real nv0, int k, casadi_real r0) {{
  const casadi_real brb = {_c_double(p["brb_norm"])};
  casadi_real h, N, M, r, slope, Mz, a1, a3;
  h = kr_{k}_htab[k];
  if (h > need) h = need;
  N = {"side > 0 ? kr_" + k + "_ntab_r[k] : " if "ntab_r" in p else ""}kr_{k}_ntab[k];
  if (!isfinite(N)) return 0;
  /* the largest of the three reaches (and r0): the linear one, the first-order cubic, the
     second-order cubic (a cubic is skipped when it is already non-positive at the reach
     found: its first root is then below it; kr_{k}_over) */
  if (side < 0) slope = 1.0 + 2.0 * N * a->n0 * nv0;
  else slope = -(1.0 - 2.0 * N * a->n0 * nv0 - N * N * brb * a->n0 * a->n0);
  r = slope <= 0 ? h : (a0 / slope < h ? a0 / slope : h);
  if (r0 > r) r = r0;
  M = 2.0 * N * (a->n2 * nv0 + N * brb * (a->n2 * a->n0 + a->n1 * a->n1));
  /* J'(b) lowered by its rounding (PROBE_REL in p0) */
  a1 = side * a->g - {_c_double(p["probe_rel"])} * a->n0 * (2.0 * nv0 + brb * a->n0);
  r = kr_{k}_over(r, a0, a1, 0.5 * a->r1, M / 6.0, h);
  Mz = N * a->m1 * (nv0 + brb * N * a->n0) + N * N * brb * a->m0 * a->n1;
  a3 = M / 6.0 + Mz + (side > 0 ? brb * N * N * a->m0 * a->m0 : 0.0);
  return kr_{k}_over(r, a0, a1, 0.5 * a->r1 + a->gam, a3, h);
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
  r = kr_{k}_reach_at(a, side, need, a0, nv0, k1, 0);
  if (r >= need) return need;
  if (k1 < kn && r >= kr_{k}_htab[k1]) {{
    r2 = kr_{k}_reach_at(a, side, need, a0, nv0, kn, r);
    if (r2 > r) r = r2;
  }}
  return r < need ? r : need;
}}

typedef struct {{ casadi_real lo, hi; kr_{k}_anchor L, R; }} kr_{k}_cell;

typedef struct {{
  const casadi_real *x0, *xt; casadi_real v0[{n}], nv0, best, bt, bg, bc; long long probes;{" kr_cin ci;" if _has_cells(p) else ""}
  kr_{k}_cell stack[{int(p["stack"])}], def[{int(p['defer'])}]; int top, dropped, ndef;
}} kr_{k}_state;
{_table_c(k, p, n)}{_cells_c(k, p)}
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

{push_c(k, int(p["stack"]))}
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
{walk_small.decl_c(k)}{_polish_last_c(k, p, 2)}{_hermite_c(k, p)}
/* the order of the deferred cells: the parabola's minimum from the anchors' J and J' when
   J' changes sign (a minimum inside), else the smaller J (only an order: no bound) */
{key_c(k, lambda side, name: f"c->{side}.{name}")}
/* the branch and bound over the stack; phase 1 defers the cells without a table time
   inside (see the module docstring) */
{run_c(k, p, lambda side, name: f"c.{side}.{name}", _newton_c(k, p), tanchor, reals=reals,
        ints=ints, trim=_trim_call_c(k, p), span="slo, shi" if _has_cells(p) else "c.lo, c.hi")}
{walk_start_c(k, p, v0)}  s->nv0 = kr_{k}_norm(s->v0);
{_cin_c(k, p, n)}  /* no neighbour: at 0 on the left, at infinity on the right */
  none.b = 0; none.J = NAN; none.g = NAN; none.r1 = NAN; none.n0 = NAN; none.n1 = NAN;
  none.n2 = NAN; none.gam = NAN; none.m0 = NAN; none.m1 = NAN;
  noner = none; noner.b = HUGE_VAL;
  kr_{k}_anchor_near(s, 0.0, cap, t0 < cap ? t0 : cap, &a);
  kr_{k}_prescan(s);
  kr_{k}_split(s, &a, 0.0, s->best < cap ? s->best : cap, &none, &noner);
  kr_{k}_run(s, 1);
  /* phase 2: the deferred cells, the most promising first, each narrowed by its two anchors
     at the current best, then searched with exact probes */
{deferred_c(k, p, lambda side: f"&c.{side}", lambda side: f"c.{side}.b")}  /* not certified: an interval left unsearched (the probe limit) or dropped (the stack) */
  kr_{k}_uncertified = s->top > 0 || s->ndef > 0 || s->dropped;
  /* polish: Newton (the best anchor's curvature), then secant steps on J' from the best
     point (each probe is a candidate, so the cost only decreases), until the step is below
     1e-12 t: tf is the stationary point, not only within EPS_REL in cost */
{_polish_last_c(k, p, 0)}{polish_c(k, p.get("polish_probes", POLISH), "a.g", _polish_last_c(k, p, 1))}{walk_small.set_c(k)}  return s->bt;
}}

{_batch_c(k, cs, n, n_target, widths, p.get("polish_accept") if p.get("polish_last") else None,
          walk_small.net_c(k, p))}"""


def _cells_c(k: str, p: dict) -> str:
    """C of kind k's cell factors ``kr_<k>_cs`` and its table struct ``kr_<k>_ctab`` (after
    its grid, probe table and growth tables), nothing without cell data."""
    if not _has_cells(p):
        return ""
    tab = p["tab"]
    nr, ng, n = len(tab["rows"]), len(tab["grid"]), int(p["n"])
    cs = ", ".join(_c_double(v) for row in tab["cells"] for v in row)
    ints = ", ".join(str(int(v)) for v in (nr, nr * n + nr + nr * nr, ng - 1, tab["cell_run"],
                                           p["kmin"], len(p["ntab"]), tab["j0"],
                                           tab.get("j1", ng - 1),
                                           int(bool(tab.get("cell_second", False)))))
    far = (tab["t_e"], math.log(tab["ratio2"])) if "t_e" in tab else (math.inf, 1.0)
    reals = ", ".join(_c_double(v) for v in (tab["t0"], tab["t_u"], math.log(tab["ratio"]),
                                             tab["h"], 1.0 - p["probe_rel"], *far))
    return f"""
/* the cell bound (codegen/walk_cells.py): per grid time s1_m, s2_m */
static const casadi_real kr_{k}_cs[{2 * ng}] = {{{cs}}};
static const kr_ctab kr_{k}_ctab = {{kr_{k}_tg, kr_{k}_tab, kr_{k}_cs, kr_{k}_ntab, kr_{k}_ntab_r,
  {ints},
  {reals}}};
"""


def _trim_call_c(k: str, p: dict) -> str:
    """C of the run loop's trim by the cell bound (nothing without cell data): the trimmed
    ends are grid times, whose table anchors the snap may then take (slo, shi)."""
    if not _has_cells(p):
        return ""
    w = _c_double(p["width_rel"])
    thr = f's->best * (1.0 - {_c_double(p["eps_rel"])})'
    return f"""    kr_trim(&kr_{k}_ctab, &s->ci, &c.lo, &c.hi, {thr}, &mlo, &mhi);
    if (!(c.hi - c.lo > {w} * c.hi)) continue;
    slo = mlo ? nextafter(c.lo, -HUGE_VAL) : c.lo;
    shi = mhi ? nextafter(c.hi, HUGE_VAL) : c.hi;
"""


def _cin_c(k: str, p: dict, n: int) -> str:
    """C of the candidate's ``kr_cin`` with |A v0| raised by its rounding (the cell bound's
    remainder; nothing without cell data)."""
    if not _has_cells(p):
        return ""
    return f"""  {{
    casadi_real* Av = s->ci.av0;
    casadi_real A2v[{n}];
{_c_matvec("A", p["A"], "s->v0", "Av", n)}
{_c_matvec("A", p["A"], "Av", "A2v", n)}
    s->ci.x0 = x0; s->ci.xt = xt; s->ci.v0 = s->v0;
    s->ci.nav0 = kr_{k}_norm(Av) + {_c_double(1e-14 * p["a_norm"])} * s->nv0;
    s->ci.na2 = kr_{k}_norm(A2v) + {_c_double(1e-14 * p["a_norm"])} * s->ci.nav0;
    s->ci.dav0 = {_c_double(1e-14 * p["a_norm"])} * s->nv0;
    s->ci.du2 = {_c_double(2.0 * n ** 1.5 * 2.0 ** -52)} * s->ci.nav0;
  }}
"""
