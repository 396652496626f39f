"""Polynomial tools for exact edge checking (used by `kinorrt.world.geometry`).

Polynomials are ascending coefficient arrays in the normalised time tau = s / tf in [0, 1];
``(m, k+1)`` arrays hold m of them. Bernstein coefficients bound a polynomial on an interval
(the convex hull property) and their first and last entries are its values at the interval's
ends, so the piecewise Bernstein coefficients computed by `edge_mats` give, from one matrix
product, both a tight enclosure of the curve and samples of it. Only what these leave
undecided reaches `real_roots` (companion eigenvalues, batched into one call).
"""
from __future__ import annotations

from functools import lru_cache
from math import inf, sqrt

import numpy as np

from kinorrt.world.bernstein import bernstein, pieces
from kinorrt.errors import GeometryError

PIECES = (8, 64)          # subdivision levels: coarse pieces, then fine pieces if needed
PY_OBSTACLES = 32         # hull tests loop in plain Python up to this many obstacles


@lru_cache(maxsize=None)
def edge_mats(k: int):
    """Constant matrices for degree k: ``T`` power->Bernstein on [0, 1]; ``S[L]`` power ->
    Bernstein on L pieces for L in PIECES; ``sq[L]``, ``lin[L]`` taking P^T P flattened and
    c^T P (P: (d, k+1) power rows) to the piecewise degree-2k Bernstein coefficients of
    |p|^2 and -2 c.p; ``V8`` the power basis (k+1, 9) at tau = j / 8 (0..8)."""
    T = bernstein(k)
    S = {L: pieces(k, L) for L in PIECES}
    sq_map = np.zeros(((k + 1) ** 2, 2 * k + 1))
    sq_map[np.arange((k + 1) ** 2), (np.arange(k + 1)[:, None] + np.arange(k + 1)).ravel()] = 1
    sq, lin = {}, {}
    for L in PIECES:
        S2 = pieces(2 * k, L)
        sq[L], lin[L] = sq_map @ S2, -2.0 * S2[: k + 1]
    V8 = np.linspace(0.0, 1.0, 9)[None, :] ** np.arange(k + 1)[:, None]
    out = dict(T=T, S=S, sq=sq, lin=lin, V8=V8)
    for m in [T, V8, *S.values(), *sq.values(), *lin.values()]:
        m.setflags(write=False)
    return out


def polyval(a: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Values of the polynomial ``a`` (k+1,) at ``t`` (Horner)."""
    v = np.full_like(t, a[-1])
    for c in a[-2::-1]:
        v = v * t + c
    return v


def rows_at(a: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Values (m, T) of the rows of ``a`` (m, k+1) at the points ``t`` (T,)."""
    return a @ (t[None, :] ** np.arange(a.shape[1])[:, None])


def real_roots(a: np.ndarray) -> np.ndarray:
    """Real parts of all roots of the rows of ``a`` (m, k+1) or of one polynomial (k+1,),
    as one flat array (companion eigenvalues, one batched call per degree; near-zero
    leading coefficients are trimmed). Complex roots are kept as their real parts: callers
    only use them as extra cut or evaluation points, which is harmless, so near-double real
    roots that come out slightly complex are never lost."""
    a = np.atleast_2d(a)
    if a.shape[1] < 2 or a.shape[0] == 0:
        return np.empty(0)
    scale = np.abs(a).max(1)
    full = np.abs(a[:, -1]) > 1e-14 * scale
    out = []
    if not full.all():                                   # lower the degree of these rows
        low: dict = {}
        for row, sc in zip(a[~full], scale[~full]):
            nz = np.flatnonzero(np.abs(row) > 1e-14 * sc)
            if nz.size and nz[-1] > 0:
                low.setdefault(nz[-1], []).append(row[: nz[-1] + 1])
        out += [real_roots(np.array(rows)) for rows in low.values()]
        a = a[full]
    n = a.shape[1] - 1
    if a.shape[0] and n == 1:
        out.append(-a[:, 0] / a[:, 1])
    elif a.shape[0] and n == 2:              # stable formula; -b/2q for complex pairs
        c, b, q = a.T
        h = -0.5 * (b + np.copysign(np.sqrt(np.maximum(b * b - 4 * q * c, 0.0)), b))
        safe = np.where(h != 0, h, 1.0)
        out.append(np.concatenate([h / q, np.where(h != 0, c / safe, 0.0)]))
    elif a.shape[0] and n >= 3:
        comp = np.zeros((a.shape[0], n, n))
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
        comp[:, :, -1] = -a[:, :-1] / a[:, -1:]
        out.append(np.linalg.eigvals(comp).real.reshape(-1))
    return np.concatenate(out) if out else np.empty(0)


def derivative(a: np.ndarray) -> np.ndarray:
    """Derivatives of the rows of ``a`` (m, k+1) (or of one polynomial)."""
    return a[..., 1:] * np.arange(1, a.shape[-1])


def critical_points(a: np.ndarray) -> np.ndarray:
    """Endpoints 0, 1 and the derivative's roots clipped to [0, 1] for every row of ``a``
    (one flat array): the extrema of each row on [0, 1] are attained among these points
    (and evaluating a row at another row's points is harmless: they lie in [0, 1])."""
    return np.concatenate([[0.0, 1.0], np.clip(real_roots(derivative(a)), 0.0, 1.0)])


def range01(a: np.ndarray) -> tuple[float, float]:
    """Exact (min, max) of the polynomial ``a`` (k+1,) on [0, 1]."""
    v = polyval(a, critical_points(a))
    return float(v.min()), float(v.max())


def box_hit(A: np.ndarray, lo: np.ndarray, hi: np.ndarray, r: float) -> bool:
    """Exact test whether the curve with power rows ``A`` (d, k+1), tau in [0, 1], comes
    closer than r to the box [lo, hi] (or enters its interior when r == 0).

    Cut [0, 1] where a coordinate crosses a face; on each piece every axis is below, inside
    or above its slab, so the squared distance to the box is one polynomial g; compare its
    minimum over the piece (endpoints and critical points) with r^2."""
    d, k1 = A.shape
    F = np.concatenate([A, A])
    F[:, 0] -= np.concatenate([lo, hi])
    Bf = F @ edge_mats(k1 - 1)["T"]
    cross = ~((Bf > 0).all(1) | (Bf < 0).all(1))         # rows that may change sign
    t = np.unique(np.concatenate([[0.0, 1.0], real_roots(F[cross]).clip(0, 1)]))
    mid = 0.5 * (t[:-1] + t[1:])
    V = rows_at(A, mid)
    below, above = V <= lo[:, None], V >= hi[:, None]
    if (~(below | above)).all(0).any():
        return True
    if r <= 0:
        return False
    keys = below.astype(int) - above.astype(int)           # (d, pieces): +1 below, -1 above
    groups: dict = {}
    for j, key in enumerate(map(tuple, keys.T)):
        groups.setdefault(key, []).append(j)
    for key, members in groups.items():
        g = np.zeros(2 * k1 - 1)
        g[0] = -r * r
        for i, side in enumerate(key):
            if side:
                q = F[i] if side > 0 else F[d + i]
                g += np.convolve(q, q)
        crit = critical_points(g)
        for j in members:
            c = crit[(crit >= t[j]) & (crit <= t[j + 1])]
            if polyval(g, np.concatenate([c, t[j:j + 2]])).min() < 0:
                return True
    return False


def boxes_entered(A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Exact test whether the curve ``A`` (d, k+1) enters the interior of any of the boxes
    ``[lo[b], hi[b]]`` (B, d): the roots of every face polynomial that may change sign, of
    all boxes at once (one batched root call), cut [0, 1]; on each piece every coordinate
    stays on one side of every face, so the piece's midpoint decides it (extra cuts from
    other boxes only split pieces further, which is harmless)."""
    d, k1 = A.shape
    F = np.tile(A, (lo.shape[0], 2, 1))                      # (B, 2d, k+1): lo, hi faces
    F[:, :d, 0] -= lo
    F[:, d:, 0] -= hi
    F = F.reshape(-1, k1)
    Bf = F @ edge_mats(k1 - 1)["T"]
    cross = ~((Bf > 0).all(1) | (Bf < 0).all(1))
    t = np.unique(np.concatenate([[0.0, 1.0], real_roots(F[cross]).clip(0, 1)]))
    V = rows_at(A, 0.5 * (t[:-1] + t[1:]))                  # (d, pieces)
    inside = (V[None] > lo[:, :, None]) & (V[None] < hi[:, :, None])
    return bool(inside.all(1).any())


# ---------------------------------------------------------------- certified decisions
# Each takes the curve's power rows in tau and returns (verdict, number of polynomials or
# obstacles that needed root finding).

def sample_rows(W: np.ndarray, k1: int) -> list:
    """Values (lists, one per row) at tau = j / 8, j = 0..8, from 8-piece coefficients."""
    return [v + [e] for v, e in zip(W[:, ::k1].tolist(), W[:, -1].tolist())]


def leaving_row(A: np.ndarray, W: np.ndarray, lo, hi, hmin, hmax) -> tuple[int, int]:
    """Index of a row of ``A`` (R, k+1) (8-piece Bernstein coefficients ``W`` (R, 8 (k+1)),
    hull [hmin, hmax] per row) that leaves its [lo, hi] (lists) on [0, 1], or -1: samples
    (the pieces' end values) first, then 64-piece hulls and samples, then exact extrema of
    what is still open."""
    k1 = A.shape[1]
    rows = []
    for i, (v, l, h, a, b) in enumerate(zip(sample_rows(W, k1), lo, hi, hmin, hmax)):
        t = sum(v)                  # not finite if a coefficient is not (inf * 0 = NaN)
        if t - t != 0.0:
            raise GeometryError("edge", f"expected finite coefficients, got {A}")
        if min(v) < l or max(v) > h:
            return i, 0
        if not (l <= a and b <= h):
            rows.append(i)
    if not rows:
        return -1, 0
    lo_, hi_ = np.array(lo)[rows, None], np.array(hi)[rows, None]
    rows = np.array(rows)
    W = (A[rows] @ edge_mats(k1 - 1)["S"][64]).reshape(len(rows), 64, k1)
    out = ((W[:, :, 0] < lo_) | (W[:, :, 0] > hi_)).any(1)
    if out.any():
        return int(rows[out.argmax()]), 0
    open_ = ~((W.min(2) >= lo_).all(1) & (W.max(2) <= hi_).all(1))
    rows, lo_, hi_ = rows[open_], lo_[open_], hi_[open_]
    if not rows.size:
        return -1, 0
    V = rows_at(A[rows], critical_points(A[rows]))
    out = ((V < lo_) | (V > hi_)).any(1)
    return (int(rows[out.argmax()]) if out.any() else -1), rows.size


def spheres_hit(P: np.ndarray, cP: np.ndarray, scc: np.ndarray) -> tuple[bool, int]:
    """Whether f_j = |p|^2 - 2 cP[j] + scc[j] (= |p - c_j|^2 - r_j^2 when cP = c_j^T P and
    scc = |c_j|^2 - r_j^2) is < 0 somewhere on [0, 1] for some j. Piecewise Bernstein
    coefficients (8, then 64 pieces) accept (all >= 0) or reject (a value < 0, at a piece
    end); exact minima (one batched root call) decide what is left."""
    k1 = P.shape[1]
    k2 = 2 * k1 - 1
    M = edge_mats(k1 - 1)
    G = (P.T @ P).reshape(-1)
    for L in PIECES:
        Bf = G @ M["sq"][L] + cP @ M["lin"][L] + scc       # (S, L (2k+1)) piecewise
        if Bf.min() >= 0:
            return False, 0
        if Bf[:, ::k2].min() < 0 or Bf[:, -1].min() < 0:   # values at the piece ends
            return True, 0
        keep = (Bf.reshape(len(cP), L, k2).min(2) < 0).any(1)
        cP, scc = cP[keep], scc[keep]
    sq = np.convolve(P[0], P[0])
    for i in range(1, P.shape[0]):
        sq += np.convolve(P[i], P[i])
    F = np.tile(sq, (len(cP), 1))
    F[:, :k1] -= 2.0 * cP
    F[:, :1] += scc
    return bool((rows_at(F, critical_points(F)) < 0).any()), len(cP)


def boxes_hit(P, W, glo, ghi, blo, bhi, br) -> tuple[bool, int]:
    """Whether the curve ``P`` (d, k+1) (8-piece Bernstein ``W`` (d, 8 (k+1))) comes closer
    than ``br[b]`` to box ``[blo[b], bhi[b]]`` (enters it if br[b] == 0) for some b; ``glo``,
    ``ghi`` (B, 1, d) are the boxes grown by br. Piece hulls (8, then 64 pieces) missing a
    grown box clear it, a 64-piece end value in collision rejects; exact tests decide the
    rest (one batched root call for all the boxes with br == 0)."""
    k1 = P.shape[1]
    d = P.shape[0]
    for L in PIECES:
        if L != PIECES[0]:
            W = P @ edge_mats(k1 - 1)["S"][L]
        W = W.reshape(d, L, k1)
        ov = ((W.max(2).T > glo) & (W.min(2).T < ghi)).all(2).any(1)   # (B,)
        if not ov.any():
            return False, 0
        glo, ghi, blo, bhi, br = glo[ov], ghi[ov], blo[ov], bhi[ov], br[ov]
        if L != PIECES[0] and _points_hit(np.concatenate([W[:, :, 0], W[:, -1:, -1]], 1).T,
                                          blo, bhi, br):
            return True, 0
    flat = br == 0
    if flat.any() and boxes_entered(P, blo[flat], bhi[flat]):
        return True, len(br)
    return any(box_hit(P, lo, hi, r) for lo, hi, r in zip(blo[~flat], bhi[~flat],
                                                           br[~flat])), len(br)


def _points_hit(V, blo, bhi, br) -> bool:
    """True if a point of ``V`` (T, d) is closer than br[b] to box b (inside if br == 0)."""
    g = np.maximum(blo[:, None] - V, V - bhi[:, None])              # (B, T, d)
    out = np.maximum(g, 0.0)
    d2 = np.einsum("btd,btd->bt", out, out)
    sd = np.where(d2 > 0, np.sqrt(d2), g.max(2))
    return bool((sd < br[:, None]).any())


def box_point_hit(v, lo, hi, r: float) -> bool:
    """Whether the point ``v`` is closer than r to the box [lo, hi] (strictly inside it if
    r == 0), on plain floats: the test of `kinorrt.world.geometry.World.points_free`."""
    d2, gmax = 0.0, -inf
    for x, lx, hx in zip(v, lo, hi):
        g = lx - x if lx - x > x - hx else x - hx
        if g > 0.0:
            d2 += g * g
        if g > gmax:
            gmax = g
    return (sqrt(d2) if d2 > 0.0 else gmax) < r
