"""The long-tf tail bound of the scaled frame's certified tf search (models with unstable
modes; evaluated in `kinorrt.steering.walk_tail`, in C by `walk_frame_c`): a lower bound of
J over whole octave parts [t_k, t_k+1] of (T0, 2^31], from the pair alone (no probe), so the
search drops the flat tail J ~ t + E_inf once the incumbent is below it.

The bound
---------
In modal coordinates z = V^-1 x (V^-1 A V = diag(As, Au), Au the unstable block, Re eig > 0),
with the frame's Y (the unstable rows of V^-1 for the fixed final state, (U^T U)^-1 U^T with
U = C V_u for PFF's sampled rows C) and Ws = Y C V_s (0 for the fixed final state), the dual
of the energy E(t) restricted to the costate mu = Y^T nu of the frame's constraint gives, for
every nu (codegen/walk_frame.py: Y Dr(t) = e^{-Au t} Y),

    E(t) >= 2 nu^T delta(t) - nu^T Guu(t) nu,   so   E(t) >= |delta(t)|^2_{M^-1} if Guu <= M,
    delta(t) = Y a(t) = -w0 + e^{-Au t} (w1 - Ws xs(t)),
    w0 = z0_u + Au^-1 c_u,  w1 = Y x1_r + Au^-1 c_u,
    xs(t) = e^{As t} z0_s + int_0^t e^{As r} c_s dr.

Guu(t) = int_0^t |g_u + g_s|^2 with int |g_u|^2 = nu^T H(t) nu, H(t) = int_0^t e^{-Au r} BRB_uu
e^{-Au^T r} dr, which is monotone and at most H = H_inf (Au H + H Au^T = BRB_uu), and int |g_s|^2
= nu^T S(t) nu, S = e^{-Au t} Ws Gss(t) Ws^T e^{-Au^T t}; by Minkowski's inequality in L2(0, t),
Guu <= (1 + sigma)^2 H when S <= sigma^2 H. The H^-1 norm does not grow under e^{-Au r}
(d/dr |e^{-Au r} x|^2_{H^-1} = -|BRB_uu^{1/2} H^-1 e^{-Au r} x|^2 <= 0), so with Lc Lc^T = H
(Li = Lc^-1) and for t in [t_k, t_k+1]:

    theta_k = ||Li e^{-Au t_k} Lc||,  tau_k = ||Li e^{-Au t_k} Ws||,
    sigma_k = tau_k ||Gss(t_k+1)||^1/2  (Gss monotone),
    sqrt(E(t)) (1 + sigma_k) >= |Li w0| - theta_k |Li w1| - tau_k Ns(t_k+1) (|z0_s| + t_k+1 |c_s|),

Ns(h) >= sup_{r <= h} ||e^{As r}|| (`walk_tables.growth_forward`), and J(t) >= t + LB_k on
[t_k, t_k+1] with LB_k the square of the right side's positive part over (1 + sigma_k)^2. The
floats: H is computed (scipy's Lyapunov solver, its residual checked) and raised by H_REL, so
that H <= H~ <= (1 + 2 H_REL) H; the norms of H~ stand for H's with their factor folded into
theta, tau (MARGIN); the run time lowers the pair's norms by TAIL_REL. PFF has part 1 only
(its sampled rows leave the cart-pole's decaying modes at the end free). What is proven: as for
the frame's other bounds (generation-time float bounds of theta, tau, Ns, Gss; the modal
split V is the float one).

The fixed final state's decaying modes (part 2)
-----------------------------------------------
With Yd a left-invariant subspace of As for its eigenvalues of Re < 0 (Yd As = Ad Yd), z_d =
Yd z_s must reach z_d1 at t: delta_d(t) = v1 - e^{Ad t} v0 (v = z_d + Ad^-1 c_d at each end),
Gramian P(t) <= P = P_inf (Ad P + P Ad^T + BRB_dd = 0; its P^-1 norm does not grow under
e^{Ad r}). The costate lam = Yd^T ld + e^{-Au^T t} lu (in z) gives lam^T G lam = int |g_d + g_u|^2,
g_d large at the end of the edge and g_u at its start; splitting the cross term at t / 2,
|int g_d g_u| <= eps |ld|_P |lu|_H with eps_k = ||Li e^{-Au t_k/2} Lc|| + ||Pi e^{Ad t_k/2} Pc||
(Pc Pc^T = P, Pi = Pc^-1; the operator norms do not grow in t), so lam^T G lam <= (1 + eps)
(|ld|^2_P + |lu|^2_H) and

    E(t) >= (a_u^2 + a_d^2) / (1 + eps_k),  a_d = |Pi v1| - theta_d,k |Pi v0|,
    theta_d,k = ||Pi e^{Ad t_k} Pc||,

on [t_k, t_k+1] (a_u: the right side above); LB_k is the larger of this and a_u^2.

The search takes the tail cut T(thr) = the smallest t such that t' + LB(t') >= thr for every
t' >= t (scanned from the last part down), and searches no interval beyond it
(kinorrt.steering.walk; C: the state's tail).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sl

from kinorrt.codegen.walk_tables import growth_forward

TAIL_T0 = 2.0 ** -3     # the first part's start
TAIL_PER_OCTAVE = 4     # parts per octave: t_k = T0 2^(k / 4)
TAIL_END = 2.0 ** 31    # the last part's end (beyond: no bound)
H_REL = 1e-8            # H~ = (1 + H_REL) H_computed >= H
LYAP_TOL = 1e-11        # the accepted relative residual of the Lyapunov solve
MARGIN = 1.0 + 1e-6
TAIL_REL = 1e-12        # run time: the pair's norms' rounding, relative


def _gss_levels(As, Bss, ts):
    """||Gss(t)|| at the increasing times ts (doubling from the first, Van Loan there):
    Gss(t) = int_0^t e^{As r} Bss e^{As^T r} dr, As with Re eig <= 0."""
    ns = As.shape[0]
    out = []
    for t in ts:
        # Van Loan on a short step, then doubling up to t (no growing exponential)
        m = max(0, int(math.ceil(math.log2(max(t, 1e-300) * max(1.0, np.linalg.norm(As, 2))))) + 4)
        h = t / 2.0 ** m
        M = np.zeros((2 * ns, 2 * ns))
        M[:ns, :ns] = -As
        M[:ns, ns:] = Bss
        M[ns:, ns:] = As.T
        E = sl.expm(M * h)
        F = E[ns:, ns:].T
        G = F @ E[:ns, ns:]
        for _ in range(m):
            G = G + F @ G @ F.T
            F = F @ F
        out.append(float(np.linalg.norm(0.5 * (G + G.T), 2)))
    return out


def _gramian_limit(M, Q):
    """(Lc, Lc^-1) with Lc Lc^T = (1 + H_REL) X, X the solution of M X + X M^T = Q (scipy's
    Lyapunov solver, symmetrised, its residual checked against LYAP_TOL); None when the
    residual fails or X is not (numerically) positive definite."""
    X = sl.solve_continuous_lyapunov(M, Q)
    X = 0.5 * (X + X.T)
    res = np.linalg.norm(M @ X + X @ M.T - Q, 2)
    if not res <= LYAP_TOL * (2.0 * np.linalg.norm(M, 2) * np.linalg.norm(X, 2)
                              + np.linalg.norm(Q, 2)):
        return None
    try:
        Lc = np.linalg.cholesky(X * (1.0 + H_REL))
    except np.linalg.LinAlgError:
        return None
    return Lc, sl.solve_triangular(Lc, np.eye(M.shape[0]), lower=True)


def tail_constants(fr, BRB, c) -> dict | None:
    """The tail bound's tables (manifest and C; with the drift's terms, `_drift_terms`), None
    when the unstable block's Gramian H_inf is not (numerically) positive definite."""
    ns, nu = fr["ns"], fr["nu"]
    Vi = np.asarray(fr["Vinv"], float)
    As, Au = np.asarray(fr["As"], float), np.asarray(fr["Au"], float)
    Bz = Vi @ np.asarray(BRB, float) @ Vi.T
    Buu = 0.5 * (Bz[ns:, ns:] + Bz[ns:, ns:].T)
    chol = _gramian_limit(Au, Buu)
    if chol is None:
        return None
    Lc, Li = chol
    Ws = np.zeros((nu, ns)) if fr["full"] else np.asarray(fr["Y"]) @ np.asarray(fr["Us"])
    nws = float(np.linalg.norm(Ws, 2)) if ns else 0.0
    nk = int(round(math.log2(TAIL_END / TAIL_T0) * TAIL_PER_OCTAVE))
    ts = [TAIL_T0 * 2.0 ** (k / TAIL_PER_OCTAVE) for k in range(nk + 1)]
    gss = _gss_levels(As, 0.5 * (Bz[:ns, :ns] + Bz[:ns, :ns].T), ts[1:]) \
        if nws > 0 and ns else [0.0] * nk
    ntab = growth_forward(As, math.inf)
    theta, tau, sig = [], [], []
    for k in range(nk):
        E = sl.expm(-Au * ts[k])
        theta.append(float(np.linalg.norm(Li @ E @ Lc, 2)) * MARGIN + 1e-300)
        if nws > 0:
            tk = float(np.linalg.norm(Li @ E @ Ws, 2)) * MARGIN + 1e-300
            # Ns at the first growth level h = 2^(j - 40) >= t_k+1
            j = max(0, int(math.ceil(math.log2(ts[k + 1]))) + 40)
            N = ntab[j] if j < len(ntab) else math.inf
            sg = tk * math.sqrt(gss[k]) * MARGIN if math.isfinite(gss[k]) else math.inf
        else:
            tk, N, sg = 0.0, 0.0, 0.0
        tau.append(tk * N if math.isfinite(N) else math.inf)
        sig.append(sg)
    # 1 / (1 + sigma)^2 lowered by the run time's rounding allowance
    isg = [(1.0 / ((1.0 + s) * (1.0 + s))) * (1.0 - 1e-9) if math.isfinite(s) else 0.0
           for s in sig]
    fro = lambda M: float(np.sqrt((M * M).sum())) * MARGIN     # noqa: E731
    out = {"t": ts, "theta": theta, "taun": tau, "isg": isg, "Li": Li.tolist(),
           "Aui": np.linalg.inv(Au).tolist(), "rel": TAIL_REL, "nLi": fro(Li),
           "nVu": fro(Vi[ns:]), "nVs": fro(Vi[:ns]), "nd": 0}
    dec = _decaying(fr, Bz, Lc, Li, ts) if fr["full"] else None
    if dec is not None:
        out.update(dec)
        out["nDx"] = fro(np.asarray(dec["Dx"]))
    out.update(_drift_terms(fr, c, out))
    return out


def _decaying(fr, Bz, Lc, Li, ts):
    """The fixed final state's decaying modes (Re eig of As < 0): Yd (orthonormal rows, a
    left-invariant subspace of As: Yd As = Ad Yd, from the real Schur form of As^T), their
    Gramian's limit P (Ad P + P Ad^T + BRB_dd = 0, raised by H_REL), Dx = Pc^-1 Yd V^-1_s,
    Ad^-1 Yd and the tables theta_d(t_k) and eps_k (codegen's module docstring, part 2);
    None without decaying modes or when P is not (numerically) positive definite."""
    ns = fr["ns"]
    As = np.asarray(fr["As"], float)
    if ns == 0:
        return None
    scale = max(1.0, float(np.linalg.norm(As, 2)))
    T, Z, nd = sl.schur(As.T, output="real", sort=lambda x, y=0.0: x < -1e-6 * scale)
    if nd == 0:
        return None
    Zd = Z[:, :nd]
    Yd = Zd.T
    Ad = T[:nd, :nd].T
    if not np.linalg.norm(Yd @ As - Ad @ Yd, 2) <= 1e-12 * scale:
        return None
    Bs = Bz[:ns, :ns]
    Bdd = Yd @ Bs @ Yd.T
    Bdd = 0.5 * (Bdd + Bdd.T)
    chol = _gramian_limit(Ad, -Bdd)
    if chol is None:
        return None
    Pc, Pi = chol
    Vi = np.asarray(fr["Vinv"], float)
    Au = np.asarray(fr["Au"], float)
    thd, eps = [], []
    for k in range(len(ts) - 1):
        thd.append(float(np.linalg.norm(Pi @ sl.expm(Ad * ts[k]) @ Pc, 2)) * MARGIN + 1e-300)
        h = 0.5 * ts[k]
        e = float(np.linalg.norm(Li @ sl.expm(-Au * h) @ Lc, 2)) \
            + float(np.linalg.norm(Pi @ sl.expm(Ad * h) @ Pc, 2))
        eps.append((1.0 / (1.0 + e * MARGIN + 1e-300)) * (1.0 - 1e-9))
    return {"nd": nd, "Dx": (Pi @ Yd @ Vi[:ns]).tolist(),
            "PAdi": (Pi @ np.linalg.solve(Ad, Yd)).tolist(), "thd": thd, "ieps": eps}


def _drift_terms(fr, c, tl) -> dict:
    """The drift's terms of the tables tl: kc = Au^-1 c_u, ncs = |c_s| and kd = Pc^-1 Ad^-1 c_d
    (c_z = V^-1 c), read by the C and the twin (`kinorrt.steering.walk_tail`) alike."""
    ns = fr["ns"]
    Vi = np.ascontiguousarray(fr["Vinv"], dtype=float)
    cz = Vi @ np.asarray(c, float).reshape(-1)
    kc = np.asarray(tl["Aui"], float) @ cz[ns:]
    kd = np.asarray(tl["PAdi"], float) @ cz[:ns] if tl["nd"] else np.zeros(0)
    return {"kc": [float(v) for v in kc], "ncs": float(np.linalg.norm(cz[:ns])),
            "kd": [float(v) for v in kd]}


def tail_c(k: str, p: dict, dbl) -> str:
    """C of the tail bound (kinorrt.steering.walk_tail, the same steps): ``kr_<k>_tail_init``
    (the parts' LB_k of a pair) and ``kr_<k>_tail_cut`` (the cut at a threshold)."""
    fr = p["frame"]
    tl = fr["tail"]
    n, ns, nu, nr = p["n"], fr["ns"], fr["nu"], fr["nr"]
    Vi, Y, Li = fr["Vinv"], fr["Y"], tl["Li"]
    kc, ncs, kd = tl["kc"], tl["ncs"], tl["kd"]
    nd = tl["nd"]
    nk = len(tl["theta"])
    arr = lambda name, v: (f"static const casadi_real kr_{k}_{name}[{len(v)}] = "   # noqa: E731
                           f"{{{', '.join(dbl(x) for x in v)}}};")
    flat = lambda M: [x for r in M for x in r]                                    # noqa: E731
    rel = dbl(tl["rel"])
    dec_arr = dec_init = dec_part = ""
    if nd:
        dec_arr = "\n".join([arr("tl_dx", flat(tl["Dx"])), arr("tl_kd", kd),
                             arr("tl_thd", tl["thd"]),
                             arr("tl_ie", tl["ieps"])]) + "\n"
        dec_init = f"""  {{
    casadi_real nkd = 0;
    for (i = 0; i < {nd}; ++i) {{
      s0 = 0; s1 = 0;
      for (j = 0; j < {n}; ++j) {{
        s0 += kr_{k}_tl_dx[i * {n} + j] * x0[j];
        s1 += kr_{k}_tl_dx[i * {n} + j] * xt[j];
      }}
      s0 += kr_{k}_tl_kd[i];
      s1 += kr_{k}_tl_kd[i];
      r0 += s0 * s0;
      r1 += s1 * s1;
      nkd += kr_{k}_tl_kd[i] * kr_{k}_tl_kd[i];
    }}
    nkd = sqrt(nkd);
    r0 = sqrt(r0) * (1.0 + {rel}) + {rel} * ({dbl(tl["nDx"])} * nx0 + nkd);
    r1 = sqrt(r1) * (1.0 - {rel}) - {rel} * ({dbl(tl["nDx"])} * nxt + nkd);
  }}
"""
        dec_part = f"""    d = r1 - kr_{k}_tl_thd[i] * r0;
    if (d > 0) {{
      w = (s * s + d * d) * kr_{k}_tl_ie[i];
      if (w > lb[i]) lb[i] = w;
    }}
"""
    return f"""
/* the long-tf tail bound (codegen/walk_frame_tail.py): J >= t + lb[k] on [t_k, t_k+1] */
#define KR_{k.upper()}_TNK {nk}
{arr("tl_t", tl["t"])}
{arr("tl_th", tl["theta"])}
{arr("tl_tn", tl["taun"])}
{arr("tl_isg", tl["isg"])}
{arr("tl_vi", flat(Vi))}
{arr("tl_y", flat(Y))}
{arr("tl_li", flat(Li))}
{arr("tl_kc", kc)}
{dec_arr}
static void kr_{k}_tail_init(const casadi_real* x0, const casadi_real* xt, casadi_real* lb) {{
  casadi_real w0[{nu}], w1[{nu}], s, s0, s1, nz = 0, q0 = 0, q1 = 0, nx0 = 0, nxt = 0, nkc = 0;
  casadi_real e0, e1, nw0, nw1{", r0 = 0, r1 = 0, d, w" if nd else ""};
  int i, j;
  for (i = 0; i < {nu}; ++i) {{
    s = 0;
    for (j = 0; j < {n}; ++j) s += kr_{k}_tl_vi[({ns} + i) * {n} + j] * x0[j];
    w0[i] = s + kr_{k}_tl_kc[i];
    s = 0;
    for (j = 0; j < {nr}; ++j) s += kr_{k}_tl_y[i * {nr} + j] * xt[j];
    w1[i] = s + kr_{k}_tl_kc[i];
  }}
  for (i = 0; i < {ns}; ++i) {{
    s = 0;
    for (j = 0; j < {n}; ++j) s += kr_{k}_tl_vi[i * {n} + j] * x0[j];
    nz += s * s;
  }}
  nz = sqrt(nz);
  for (i = 0; i < {nu}; ++i) {{
    s0 = 0; s1 = 0;
    for (j = 0; j < {nu}; ++j) {{
      s0 += kr_{k}_tl_li[i * {nu} + j] * w0[j];
      s1 += kr_{k}_tl_li[i * {nu} + j] * w1[j];
    }}
    q0 += s0 * s0;
    q1 += s1 * s1;
  }}
  for (j = 0; j < {n}; ++j) nx0 += x0[j] * x0[j];
  for (j = 0; j < {nr}; ++j) nxt += xt[j] * xt[j];
  for (i = 0; i < {nu}; ++i) nkc += kr_{k}_tl_kc[i] * kr_{k}_tl_kc[i];
  nx0 = sqrt(nx0); nxt = sqrt(nxt); nkc = sqrt(nkc);
  e0 = {rel} * {dbl(tl["nLi"])} * ({dbl(tl["nVu"])} * nx0 + nkc);
  e1 = {rel} * {dbl(tl["nLi"])} * ({dbl(fr["nY"])} * nxt + nkc);
  nw0 = sqrt(q0) * (1.0 - {rel}) - e0;
  nw1 = sqrt(q1) * (1.0 + {rel}) + e1;
  nz = nz * (1.0 + {rel}) + {rel} * {dbl(tl["nVs"])} * nx0;
{dec_init}  for (i = 0; i < {nk}; ++i) {{
    s = nw0 - kr_{k}_tl_th[i] * nw1 - kr_{k}_tl_tn[i] * (nz + kr_{k}_tl_t[i + 1] * {dbl(ncs)});
    if (s < 0) s = 0.0;
    lb[i] = s * s * kr_{k}_tl_isg[i];
{dec_part}  }}
}}

static casadi_real kr_{k}_tail_cut(const casadi_real* lb, casadi_real thr) {{
  casadi_real T, c;
  int i;
  if (!(kr_{k}_tl_t[{nk}] >= thr)) return HUGE_VAL;   /* beyond the last part only J >= t */
  T = kr_{k}_tl_t[{nk}];
  for (i = {nk - 1}; i >= 0; --i) {{
    if (kr_{k}_tl_t[i] + lb[i] >= thr) {{ T = kr_{k}_tl_t[i]; continue; }}
    c = thr - lb[i];
    if (c < kr_{k}_tl_t[i]) c = kr_{k}_tl_t[i];
    if (c < T) T = c;
    break;
  }}
  return T;
}}
"""
