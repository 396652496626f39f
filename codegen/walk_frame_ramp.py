"""The tiny-tf ramp bound of the scaled frame's certified tf search (models with unstable
modes; evaluated in `kinorrt.steering.walk_ramp`, in C by `walk_frame_c`): a lower bound of
J over a whole span [t_j, t_m] of small t from one constraint costate, that uses neither the
modal tables nor the closed form's accuracy at small t (where the cart-pole's float closed
form is off by 1.8e-4 at t = 0.01 and NaN below 5e-3).

The bound
---------
For the constraint rows C (all states for the fixed final state, the sampled ones for PFF)
the energy is E(t) = min over u of int u^T R u with C x(t) = x1_r, and by duality, for ANY
row costate lam_r (lam = C^T lam_r) and any scale s,

    E(t) >= 2 s L(t) - s^2 lam^T G(t) lam,   so   E(t) >= L(t)^2 / (lam^T G(t) lam),
    L(t) = lam_r^T x1_r - lam^T x0 - int_0^t lam^T e^{A r} v0 dr   (v0 = A x0 + c),

G(t) = int_0^t e^{A r} BRB e^{A^T r} dr (PFF: the minimum over the free final state is this
same dual restricted to the sampled rows). G is monotone (G(t) <= G(t_m) for t <= t_m: its
integrand is positive semi-definite) and |L(t) - L(b)| <= |t - b| M1(t_m) with
M1(t) >= sup_{r <= t} |lam^T e^{A r} v0|, so for every t in [t_j, t_m] and b in [t_j, t_m]

    J(t) >= t_j + max(0, |L(b)| - eL(b) - (t_m - t_j) M1(t_m))^2 / q(t_m),

q(t) >= lam^T G(t) lam, eL(b) >= the error of the computed L(b). Left of an anchor at b the
span is [b - s, b] (t_m = b), right of it [b, b + s] (t_j = b); every tested s is a proven
span on its own (no monotonicity of the bound is assumed).

q and M1 come from the Taylor series of e^{A^T r} lam with K terms, computed at run time:
w_k = (A^T)^k lam / k! (w_k = A^T w_{k-1} / k in floats), p(r) = sum_{k<K} r^k w_k, and

    |e^{A^T r} lam - p(r)| <= rho(r) = |lam| ((a r)^K / K! e^{a r} + 4 (n + 2) eps (1 + a' r) e^{a' r})

(a >= ||A||_2: the series' tail; a' >= || |A| ||_2 (Frobenius): the floats' recursion, whose
error is at most (n + 2) eps sum_k k (a' r)^k / k! |lam| <= ... (1 + a' r) e^{a' r}, margin 4).
With Minkowski's inequality in L2(0, t) and sqrt(BRB) of norm at most sqrt(beta),

    lam^T G(t) lam <= q(t) = (sqrt(Q(t)) + sqrt(beta t) rho(t))^2,
    Q(t) = sum_{k,l<K} w_k^T BRB w_l t^(k+l+1) / (k+l+1)  (exact for the float w_k;
           raised by g sum |w_k|^T |BRB| |w_l| t^(k+l+1) / (k+l+1), g = (4n + 8K + 16) eps),
    M1(t) = sum_k (|w_k^T v0| + g |w_k|^T |v0|) t^k + |v0| rho(t) + |lam| e^{a t} dv,

dv >= |fl(v0) - v0| (4 (n + 1) eps (a' |x0| + |c|)), and L(b) = lam_r^T x1_r - lam^T x0 -
sum_k b^(k+1) / (k+1) w_k^T v0 with eL(b) = g (|lam_r|^T |x1_r| + |lam|^T |x0| +
sum_k b^(k+1) / (k+1) (|w_k^T v0| + |w_k|^T |v0|)) + b (|v0| rho(b) + |lam| e^{a b} dv).
The bound is lowered by 16 eps relative (its last operations).

Which lam: the anchor's own, lam_r = Dr^T m (m = W a, the scaled costate of the probe's row),
so that at t = b the dual is E(b) (the bound is tight there up to q's remainder); its
accuracy only affects how tight the bound is, never its validity. On the tiny-t ramp J falls
like t^-3 and more, so one anchor with J(b) well above the best proves the whole span below
it, down to the interval's lower end (often 0), and a factor (J(b) / best)^(1/3) above it.

The search (`kinorrt.steering.walk_ramp.reach`) tries s = need, then s = need / 4^i (i =
1..RAMP_HALVE) until a span is proven, then RAMP_BISECT bisections between the proven and the
failed span. Only anchors at b <= t_max (t_max: (a t)^K / K! e^{a t} <= RAMP_TAIL with K =
RAMP_K; beyond it the tail makes the bound loose and the frame's other bounds take over) with
J(b) > RAMP_GATE thr (`kinorrt.steering.walk`; near a minimum the data cost more than the
little they prove) use it; an anchor's spans end at T = min(t_max, RAMP_SPAN b) and its
series has the fewest terms K <= RAMP_K with (a T)^K / K! e^{a T} <= RAMP_TAIL (the same
recursion in C: the same K), so tiny anchors cost a few terms.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.codegen.walk_c import _c_double, _c_matvec

RAMP_K = 48          # Taylor terms of e^{A^T r} lam
RAMP_TAIL = 1e-4     # the series' relative tail at t_max
RAMP_HALVE = 12      # quarterings of the span tried
RAMP_BISECT = 4      # bisections after the first proven span
RAMP_SPAN = 8.0      # an anchor's spans end at T = min(t_max, RAMP_SPAN b)
RAMP_GATE = 2.0      # used where J(b) > RAMP_GATE thr
MARGIN = 1.0 + 1e-6


def ramp_constants(A, rows) -> dict:
    """The ramp bound's model constants (manifest and C): K, t_max, a >= ||A||_2,
    a' >= ||A||_F and the constraint rows."""
    A = np.asarray(A, float)
    a = float(np.linalg.norm(A, 2)) * MARGIN
    a1 = float(np.sqrt((A * A).sum())) * MARGIN
    K = RAMP_K
    # the largest t (on a log grid) with the series' tail below RAMP_TAIL
    t_max = 0.0
    if a > 0:
        for e in range(-40, 40):
            t = 2.0 ** (0.25 * e) / a
            tail = math.exp(K * math.log(a * t) - math.lgamma(K + 1) + a * t)
            if tail > RAMP_TAIL:
                break
            t_max = t
    else:
        t_max = 1e300
    return {"K": K, "t_max": t_max, "a": a, "a1": a1, "rows": [int(r) for r in rows],
            "halve": RAMP_HALVE, "bisect": RAMP_BISECT, "span": RAMP_SPAN, "tail": RAMP_TAIL,
            "gate": RAMP_GATE}


def ramp_c(k: str, p: dict, na: int) -> str:
    """C of the ramp bound (kinorrt.steering.walk_ramp, the same steps): the row costate of
    a row (``kr_<k>_lam``, stored after the anchor's na values), the anchor's data
    (``kr_<k>_ramp_data``), the span bound and the reach (``kr_<k>_ramp_reach``)."""
    d = _c_double
    rp = p["frame"]["ramp"]
    n, K, rows = p["n"], rp["K"], rp["rows"]
    nr = len(rows)
    A, BRB = p["A"], p["BRB"]
    aB = [[abs(v) for v in r] for r in BRB]
    eps = 2.0 ** -52
    g = (4 * n + 8 * K + 16) * eps
    w = nr * n
    scat = "\n".join(f"  lam[{r}] = lr[{i}];" for i, r in enumerate(rows))
    return f"""
/* the tiny-tf ramp bound (codegen/walk_frame_ramp.py; kinorrt.steering.walk_ramp) */
#define KR_{k.upper()}_RK {K}
typedef struct {{ casadi_real cq[{2 * K - 1}], cm[{K}], nl, X, T; int K; }} kr_{k}_ramp;
/* lgamma(K + 1), K = 0..{K} */
static const casadi_real kr_{k}_lgk[{K + 1}] = {{{", ".join(d(math.lgamma(j + 1)) for j in range(K + 1))}}};

/* lam_r = Dr^T W (Dr xt - Pi x0 - phi) of a row */
static void kr_{k}_lam(const casadi_real* row, const casadi_real* x0, const casadi_real* xt,
                       casadi_real* lr) {{
  const casadi_real *Pi = row, *phi = row + {w}, *W = row + {w + nr},
    *Dr = row + {w + nr + nr * nr};
  casadi_real a[{nr}], m[{nr}], s1, s2; int i, j;
  for (i = 0; i < {nr}; ++i) {{
    s1 = 0; s2 = 0;
    for (j = 0; j < {nr}; ++j) s1 += Dr[i * {nr} + j] * xt[j];
    for (j = 0; j < {n}; ++j) s2 += Pi[i * {n} + j] * x0[j];
    a[i] = s1 - s2 - phi[i];
  }}
  for (i = 0; i < {nr}; ++i) {{
    s1 = 0;
    for (j = 0; j < {nr}; ++j) s1 += W[i * {nr} + j] * a[j];
    m[i] = s1;
  }}
  for (i = 0; i < {nr}; ++i) {{
    s1 = 0;
    for (j = 0; j < {nr}; ++j) s1 += Dr[j * {nr} + i] * m[j];
    lr[i] = s1;
  }}
}}

/* rho(t): the Taylor tail and the floats' recursion error of e^(A^T r) lam */
static casadi_real kr_{k}_rho(casadi_real nl, casadi_real t, int K) {{
  casadi_real at = {d(rp["a"])} * t, a1t = {d(rp["a1"])} * t;
  casadi_real tail = at > 0 ? exp(K * log(at) - kr_{k}_lgk[K] + at) : 0.0;
  return nl * (tail + {d(4.0 * (n + 2) * eps)} * (1.0 + a1t) * exp(a1t));
}}

static casadi_real kr_{k}_vnorm(const casadi_real* v) {{
  return sqrt({" + ".join(f"v[{i}] * v[{i}]" for i in range(n))});
}}

/* the anchor's data at b from its row costate lr; 0 when not finite */
static int kr_{k}_ramp_data(const casadi_real* x0, const casadi_real* xt, const casadi_real* v0,
                            const casadi_real* lr, casadi_real b, kr_{k}_ramp* r) {{
  const casadi_real g = {d(g)};
  casadi_real wk[{K}][{n}], aw[{K}][{n}], lam[{n}], bw[{n}], abw[{n}], s, sa, L, eL, bp, nv0,
    dv, c2, mu, mua, T, aT, e, term;
  int i, j, l, K;
  /* spans up to T = min(t_max, span b) with the fewest terms they need */
  T = {d(rp["span"])} * b;
  if (T > {d(rp["t_max"])}) T = {d(rp["t_max"])};
  aT = {d(rp["a"])} * T; e = exp(aT); term = 1.0; K = {K};
  for (j = 1; j < {K}; ++j) {{
    term *= aT / j;
    if (term * e <= {d(rp["tail"])}) {{ K = j; break; }}
  }}
  r->K = K; r->T = T;
  for (i = 0; i < {n}; ++i) lam[i] = 0;
{scat}
  for (i = 0; i < {n}; ++i) {{ wk[0][i] = lam[i]; aw[0][i] = fabs(lam[i]); }}
  for (j = 1; j < K; ++j) {{
    const casadi_real* u = wk[j - 1]; casadi_real* o = bw;
{_c_matvec("A", A, "u", "o", n, transpose=True)}
    for (i = 0; i < {n}; ++i) {{ wk[j][i] = bw[i] / j; aw[j][i] = fabs(wk[j][i]); }}
  }}
  for (j = 0; j < 2 * K - 1; ++j) r->cq[j] = 0;
  for (l = 0; l < K; ++l) {{
    const casadi_real *u = wk[l], *ua = aw[l]; casadi_real *o = bw, *oa = abw;
{_c_matvec("BRB", BRB, "u", "o", n)}
{_c_matvec("aB", aB, "ua", "oa", n)}
    for (j = 0; j <= l; ++j) {{
      s = 0; sa = 0;
      for (i = 0; i < {n}; ++i) {{ s += wk[j][i] * bw[i]; sa += aw[j][i] * abw[i]; }}
      r->cq[j + l] += (j < l ? 2.0 : 1.0) * (s + g * sa);
    }}
  }}
  for (j = 0; j < 2 * K - 1; ++j) r->cq[j] /= (j + 1);
  nv0 = kr_{k}_vnorm(v0) * {d(1.0 + 4.0 * eps)};
  s = 0; for (i = 0; i < {n}; ++i) s += x0[i] * x0[i];
  c2 = {d(math.sqrt(sum(v * v for v in p["c"])))};
  dv = {d(4.0 * (n + 1) * eps)} * ({d(rp["a1"])} * sqrt(s) + c2);
  r->nl = kr_{k}_vnorm(lam) * {d(1.0 + 4.0 * eps)};
  L = 0; eL = 0;
  for (i = 0; i < {nr}; ++i) {{ L += lr[i] * xt[i]; eL += fabs(lr[i]) * fabs(xt[i]); }}
  s = 0; sa = 0;
  for (i = 0; i < {n}; ++i) {{ s += lam[i] * x0[i]; sa += fabs(lam[i]) * fabs(x0[i]); }}
  L -= s; eL += sa;
  bp = b;
  for (j = 0; j < K; ++j) {{
    mu = 0; mua = 0;
    for (i = 0; i < {n}; ++i) {{ mu += wk[j][i] * v0[i]; mua += aw[j][i] * fabs(v0[i]); }}
    r->cm[j] = fabs(mu) + g * mua;
    L -= bp / (j + 1) * mu;
    eL += bp / (j + 1) * (fabs(mu) + mua);
    bp *= b;
  }}
  r->X = fabs(L) - g * eL - b * (nv0 * kr_{k}_rho(r->nl, b, K) + r->nl * exp({d(rp["a"])} * b) * dv);
  if (!(isfinite(r->X) && isfinite(r->nl))) return 0;
  for (j = 0; j < 2 * K - 1; ++j) if (!isfinite(r->cq[j])) return 0;
  for (j = 0; j < K; ++j) if (!isfinite(r->cm[j])) return 0;
  return 1;
}}

/* the lower bound of J on [tj, tm] (the anchor's b inside it) */
static casadi_real kr_{k}_ramp_bound(const kr_{k}_ramp* r, casadi_real nv0, casadi_real dv,
                                     casadi_real tj, casadi_real tm) {{
  casadi_real Q = 0, M1 = 0, rh, q, z; int j;
  for (j = 2 * r->K - 2; j >= 0; --j) Q = Q * tm + r->cq[j];
  Q *= tm;
  rh = kr_{k}_rho(r->nl, tm, r->K);
  q = sqrt(Q > 0 ? Q : 0.0) + sqrt({d(p["brb_norm"])} * tm) * rh;
  q *= q;
  for (j = r->K - 1; j >= 0; --j) M1 = M1 * tm + r->cm[j];
  M1 += nv0 * rh + r->nl * exp({d(rp["a"])} * tm) * dv;
  z = r->X - (tm - tj) * M1;
  if (!(z > 0 && q > 0)) return tj;
  return tj + (z * z / q) * {d(1.0 - 16.0 * eps)};
}}

/* the largest span s <= need proven above thr: [b - s, b] (side -1) or [b, b + s] */
static casadi_real kr_{k}_ramp_reach(const casadi_real* x0, const casadi_real* v0,
                                     const kr_{k}_ramp* r, casadi_real b, int side,
                                     casadi_real need, casadi_real thr) {{
  casadi_real nv0, dv, x2 = 0, bad, good = 0, sp, mid, f; int i;
  if (side > 0 && need > r->T - b) need = r->T - b;
  if (!(need > 0)) return 0;
  nv0 = kr_{k}_vnorm(v0) * {d(1.0 + 4.0 * eps)};
  for (i = 0; i < {n}; ++i) x2 += x0[i] * x0[i];
  dv = {d(4.0 * (n + 1) * eps)} * ({d(rp["a1"])} * sqrt(x2) + {d(math.sqrt(sum(v * v for v in p["c"])))});
#define KR_RB(s_) (side < 0 ? kr_{k}_ramp_bound(r, nv0, dv, b - (s_), b) : kr_{k}_ramp_bound(r, nv0, dv, b, b + (s_)))
  if (KR_RB(need) > thr) return need;
  bad = need; sp = need;
  for (i = 0; i < {rp["halve"]}; ++i) {{
    sp *= 0.25;
    f = KR_RB(sp);
    if (f > thr) {{ good = sp; break; }}
    bad = sp;
  }}
  if (good == 0) return 0;
  for (i = 0; i < {rp["bisect"]}; ++i) {{
    mid = 0.5 * (good + bad);
    if (KR_RB(mid) > thr) good = mid; else bad = mid;
  }}
#undef KR_RB
  return good;
}}
"""
