"""TEST-ONLY K(t) tables (the format of generated/<m>/ktable_<kind>.npz, see
kinorrt/steering/ktable.py) built from tests/reference_long.py's LongReference.

NOT a certified table: the error bound (delta, weight) is the fit error MEASURED against the
reference on a 6x denser grid than the fit's nodes, times SAFETY, plus a floor of FLOOR times
each row's entry scale for the reference's own error (LongReference agrees with mpmath to
~1e-10 relative in the cost; FLOOR_MP in the cells below MP_BELOW, whose K is mpmath's). Good enough to develop and test the runtime search (the tests
compare its answers with the walk and with mpmath); the certified tables are the generator's
(codegen/ktable*.py). Never committed into generated/.
"""
from __future__ import annotations

import hashlib
import json
import math
import shutil
from pathlib import Path

import numpy as np

from reference_long import LongReference, _mp_K, default_t0

SAFETY = 10.0
FLOOR = 1e-12
FLOOR_MP = 1e-14     # the cells whose K is exact (mpmath): the fit's rounding only
MP_BELOW = 1.0      # cells below: K from mpmath at every node and check point


def difference_map(model, kind) -> np.ndarray:
    """zmap of the difference coordinates z = [x0; target - C x0; 1] (C: the target's rows)."""
    n = np.asarray(model.A).shape[0]
    rows = list(range(n)) if str(kind) == "fixed" else [int(i) for i in model.sampled]
    m = len(rows)
    Z = np.eye(n + m + 1)
    for k, i in enumerate(rows):
        Z[n + k, i] = -1.0
    return Z


def build(model, kind, t_lo=0.01, t_hi=1e4, ratio=2.0 ** 0.5, degree=12, zmap=True,
          max_len=None):
    """The table's arrays (dict) on cells of constant ratio from t_lo to >= t_hi (at most
    max_len long: oscillating K needs cells shorter than a period). K(t) from
    LongReference restarted (from the exact mpmath K) every 6 cells from t_lo below
    reference_long.default_t0 and once at default_t0 (a short start loses digits there, a
    start below ~1e-2 s stalls the stiff solver)."""
    kind = str(kind)
    t0d = default_t0(model.A)
    edges = [t_lo]
    while edges[-1] < t_hi * (1 - 1e-12):      # geometric, then at most max_len long
        edges.append(edges[-1] + min(edges[-1] * (ratio - 1.0), max_len or math.inf))
    edges = np.array(edges)
    # restarts (from the exact K) every 6 cells below t0d, and everywhere with max_len (an
    # undamped oscillator's Riccati solution stalls the stiff solver after a few periods)
    starts = sorted({float(t) for t in edges[::6] if t < t0d or max_len} | {t0d})
    refs = {}

    def ref_for(t):
        s0 = max(s for s in starts if s <= t * (1 + 1e-12))
        if s0 not in refs:
            refs[s0] = LongReference(model, kind, t0=s0)
        return refs[s0]

    ref = ref_for(t_lo)
    N = ref.N
    Z = difference_map(model, kind) if zmap else np.eye(N)
    Zi = np.linalg.inv(Z)                       # raw = Zi @ z (exact: +-1 entries)
    nc, d = len(edges) - 1, degree
    xk = np.cos(np.pi * (np.arange(d + 1) + 0.5) / (d + 1))
    V = np.polynomial.chebyshev.chebvander(xk, d)
    xs = np.linspace(-1, 1, 6 * (d + 1) + 1)
    xm = np.concatenate([[-1.0, 1.0], 0.5 * (xk[1:] + xk[:-1])])     # the mpmath cells' checks
    scale = np.empty((nc, N))
    coef = np.empty((nc, d + 1, N, N))
    weight = np.empty((nc, N))

    def Kz(t, r):
        if t.max() < MP_BELOW:         # the exact K in mpmath (LongReference drifts there)
            K = np.array([_mp_K(model, kind, float(v)) for v in t])
        elif max_len:                  # oscillating: the float reference, by polarization
            K = _polarized(model, kind, N, t)
        else:
            K = r.K(np.maximum(t, r.t0)).reshape(-1, N, N)
        return np.einsum("ai,tab,bj->tij", Zi, K, Zi)

    for c in range(nc):
        la, lb = np.log(edges[c]), np.log(edges[c + 1])
        tn = np.exp(0.5 * (la + lb) + 0.5 * (lb - la) * xk)
        tn = np.clip(tn, edges[c], edges[c + 1])
        r = ref_for(edges[c])
        Kn = Kz(tn, r)
        s = np.sqrt(np.abs(np.diagonal(Kn, axis1=1, axis2=2)).max(0))
        # a floor: translation-invariant coordinates have K_ii = 0 up to rounding, which the
        # scaling must not amplify
        s = np.maximum(s, 0.1 * s.max()) if s.max() > 0 else np.ones(N)
        scale[c] = s
        Pn = Kn / np.outer(s, s)[None]
        cf = np.linalg.solve(V, Pn.reshape(d + 1, -1)).reshape(d + 1, N, N)
        coef[c] = 0.5 * (cf + cf.transpose(0, 2, 1))
        xc = xm if edges[c + 1] < MP_BELOW else xs
        ts = np.clip(np.exp(0.5 * (la + lb) + 0.5 * (lb - la) * xc), edges[c], edges[c + 1])
        Ps = Kz(ts, r) / np.outer(s, s)[None]
        Vc = np.polynomial.chebyshev.chebvander(xc, d)
        err = np.abs(np.einsum("sj,jik->sik", Vc, coef[c]) - Ps).max(0)
        big = np.abs(Ps).max(0)
        # |z~^T E z~| <= sum_i z~_i^2 sum_k |E_ik| (E symmetric)
        floor = FLOOR_MP if edges[c + 1] < MP_BELOW else FLOOR
        weight[c] = SAFETY * err.sum(1) + floor * big.sum(1)
    meta = {"kind": kind, "degree": d, "n": ref.n, "target_dim": ref.m, "t_lo": float(edges[0]),
            "t_hi": float(edges[-1]), "method": "TEST-ONLY measured error (tests/ktable_ref.py)",
            "version": 1}
    return {"edges": edges, "scale": scale, "coef": coef, "delta": np.ones(nc),
            "weight": weight, "zmap": Z, "meta": np.array(json.dumps(meta))}


def _polarized(model, kind, N, t):
    """K(t) (len(t), N, N) from tests/reference.py's float costs (sound for stable and
    oscillating A) at w = 0, +-e_i, e_i + e_j: V(w) = [w; 1]^T K [w; 1]."""
    from reference import NumericModel
    num = NumericModel.of(model)
    n, W = np.asarray(model.A).shape[0], N - 1
    pts = [np.zeros(W)]
    for i in range(W):
        for sgn in (1.0, -1.0):
            v = np.zeros(W)
            v[i] = sgn
            pts.append(v)
    for i in range(W):
        for j in range(i + 1, W):
            v = np.zeros(W)
            v[i] = v[j] = 1.0
            pts.append(v)
    P = np.array(pts)
    V = num.costs(kind, P[:, :n], P[:, n:], t) - t[None]          # (points, len(t))
    r = V[0]
    Vp, Vm = V[1:1 + 2 * W:2], V[2:2 + 2 * W:2]
    k = (Vp - Vm) / 4.0
    d = (Vp + Vm - 2.0 * r) / 2.0
    K = np.zeros((len(t), N, N))
    K[:, -1, -1] = r
    K[:, :W, -1] = K[:, -1, :W] = k.T
    idx = 1 + 2 * W
    for i in range(W):
        K[:, i, i] = d[i]
        for j in range(i + 1, W):
            K[:, i, j] = K[:, j, i] = (V[idx] - d[i] - d[j] - 2 * k[i] - 2 * k[j] - r) / 2.0
            idx += 1
    return K


def write(arrays, path) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def folder_with(src: Path, dst: Path, tables: dict) -> Path:
    """A copy of model folder src at dst with ktable_<kind>.npz files (kind -> arrays) listed
    and hashed in its manifest."""
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    doc = json.loads((dst / "manifest.json").read_text())
    for kind, arrays in tables.items():
        name = f"ktable_{kind}.npz"
        write(arrays, dst / name)
        doc["files"][name] = hashlib.sha256((dst / name).read_bytes()).hexdigest()
    (dst / "manifest.json").write_text(json.dumps(doc, indent=1, sort_keys=True))
    return dst


def cached(model, kind, **params):
    """`build` once per machine: kept in the artifact cache under a key of this file, the
    reference's files, the model's manifest and the parameters."""
    from kinorrt.steering import artifacts
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in (here / "ktable_ref.py", here / "reference_long.py", here / "reference.py",
              Path(model.folder) / "manifest.json"):
        h.update(f.read_bytes())
    h.update(json.dumps([str(kind), sorted(params.items())]).encode())
    path = artifacts.cache_dir() / "test_ktables" / f"{h.hexdigest()[:24]}.npz"
    if not path.is_file():
        arrays = build(model, kind, **params)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        write(arrays, tmp)
        tmp.replace(path)
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def dense(arrays, seed=0, spread=0.3):
    """The same TEST-ONLY table in dense coordinates z' = Q z (Q = I + spread * a random
    dense matrix): zmap' = Q zmap, coef' = Q^-T coef Q^-1 in scale 1, and the error bound
    carried over by Cauchy-Schwarz: (Q^-1 z')_i^2 <= (sum_k |Qi_ik|) sum_k |Qi_ik| z'_k^2, so
    weight'_k = sum_i weight_i scale_i^2 (sum_l |Qi_il|) |Qi_ik| (a valid bound, looser)."""
    rng = np.random.default_rng(seed)
    Z, coef = arrays["zmap"], arrays["coef"]
    N = Z.shape[0]
    Q = np.eye(N) + spread * rng.standard_normal((N, N)) / math.sqrt(N)
    Qi = np.linalg.inv(Q)
    s = arrays["scale"]
    # the polynomial in z: S P S; in z': Qi^T S P S Qi
    P = coef * s[:, None, :, None] * s[:, None, None, :]
    P2 = np.einsum("ai,cjab,bk->cjik", Qi, P, Qi)
    P2 = 0.5 * (P2 + P2.transpose(0, 1, 3, 2))
    A = np.abs(Qi)
    w = (arrays["weight"] * s * s * A.sum(1)[None]) @ A * (1 + 1e-9)
    out = dict(arrays)
    out.update(zmap=Q @ Z, coef=P2, scale=np.ones_like(s), weight=w)
    return out
