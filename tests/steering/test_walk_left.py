"""The scaled frame's left-side bound (codegen/walk_frame_left.py, kinorrt/steering/walk_left.py):
below the exact dual of the anchor's costate and below the independent reference's cost on
dense grids left of anchors, on the cart-pole and on unstable models not in the repository;
its reach at long tf; the search's minima with it against the reference."""
import math

import numpy as np
import pytest

import kinorrt
from frame_models import SPECS, frame_search, random_pairs
from kinorrt.steering import walk, walk_frame, walk_left, walk_second
from regimes import pairs

OFF = 30 + walk_second.NSO


def _pairs(name, kind, ref, regime, count, seed):
    rng = np.random.default_rng(seed)
    if name in SPECS:
        return random_pairs(ref, kind, count, rng)
    return pairs(kinorrt.load_model(name), kind, regime, count, rng)


def _anchor(p, ft, row, b, x0, xt):
    A, BRB, c = (np.asarray(p[k], float) for k in ("A", "BRB", "c"))
    v0 = A @ x0 + c
    J, g, P, p1, gam, ext, e0, e1 = ft.probe(row(b)[0], b, x0, xt, v0, ft.Vi @ v0, BRB)
    return J, (b, J, g) + (0.0,) * 7 + tuple(ext) + (e0,)


def _bound(p, anc, h, s):
    """The left-side bound at b - s (0 <= s <= h) with the level of h."""
    fl = p["frame"]["left"]
    b, vals = anc[0], anc[OFF:OFF + walk_left.NL]
    lin, quad, nqa2, nva2 = vals[:4]
    N0b = fl["ntab_0b"][walk._level(h, p["kmin"], len(fl["ntab_0b"]))]
    C0 = walk_left.transients(vals, b, h, p)
    return anc[30] - C0 - lin * s - (quad + N0b * nqa2) * s * s - N0b * nva2 / 3.0 * s ** 3


def _dual(ft, row, m, x0, xt, s):
    """The dual of the scaled costate m at s: s + 2 m^T a(s) - m^T Gs_r(s) m (<= J(s))."""
    Pi, phi, W, Dr, Xt, YG, Guu, Z0, Gr = ft.unpack(row(s)[0])
    a = Dr @ xt - Pi @ x0 - phi
    return s + 2.0 * m @ a - m @ Gr @ m


CASES = [("cartpole_upright", "fixed", "nominal"), ("cartpole_upright", "pff", "nominal"),
         ("cartpole_upright", "fixed", "scaled_1e3"), ("cartpole_upright", "pff", "scaled_1e3"),
         ("pendulum_up", "fixed", None), ("pendulum_up", "pff", None),
         ("spiral_up", "fixed", None), ("mixed6", "fixed", None), ("mixed6", "pff", None)]


@pytest.mark.parametrize("name,kind,regime", CASES)
def test_left_bound_is_below_the_dual_and_the_reference(name, kind, regime):
    """Left of anchors from 0.3 s to 300 s, on cells from b / 64 to 0.97 b: the bound is below
    the exact dual of the anchor's costate (its proof's object) and below the reference's J."""
    ref, p, row = frame_search(name, kind)
    ft = walk._FTable(p)
    x0s, tgs = _pairs(name, kind, ref, regime, 3, 3)
    checked = 0
    for i in range(3):
        x0, xt = x0s[i], tgs[i]
        for b in (0.3, 3.0, 30.0, 300.0):
            J, anc = _anchor(p, ft, row, b, x0, xt)
            if not math.isfinite(J):
                continue
            Pi, phi, W, Dr = ft.unpack(row(b)[0])[:4]
            m = W @ (Dr @ xt - Pi @ x0 - phi)
            for h in (b / 64, b / 8, 0.97 * b):
                ss = np.linspace(0.0, h, 13)[1:]
                ref_J = ref.costs(kind, x0[None], xt[None], b - ss)[0]
                for s, rj in zip(ss, ref_J):
                    bd = _bound(p, anc, h, s)
                    L = _dual(ft, row, m, x0, xt, b - s)
                    tol = 1e-9 * abs(J)
                    if math.isfinite(L):    # (a row of NaN at tiny t: not evaluable)
                        assert bd <= L + tol, (i, b, h, s, bd, L)
                    if math.isfinite(rj):
                        assert bd <= rj + tol, (i, b, h, s, bd, rj)
                    checked += 1
    assert checked > 300


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_left_reach_is_long_at_long_tf(kind):
    """On the cart-pole beyond the minima (J rising with slope ~1) an anchor's left reach is
    at least 0.4 of (J(b) - best) / J'(b) (the growth levels are powers of 2); off
    (walk_frame.LEFT = False) the other bounds reach no further, and on some pair less (the fixed-costate bound grows like e^{mu h})."""
    ref, p, row = frame_search("cartpole_upright", kind)
    ft = walk._FTable(p)
    x0s, tgs = _pairs("cartpole_upright", kind, ref, "nominal", 3, 5)
    A, c = np.asarray(p["A"], float), np.asarray(p["c"], float)
    gain = []
    for i in range(3):
        grid = ref.search_grid(1e5)
        best = ref.costs(kind, x0s[i:i + 1], tgs[i:i + 1], grid).min()
        b = 400.0
        J, anc = _anchor(p, ft, row, b, x0s[i], tgs[i])
        nv0 = float(np.linalg.norm(A @ x0s[i] + c))
        thr = best * (1 - p["eps_rel"])
        r = walk._reach(anc, -1, b - 1.0, thr, p, nv0)
        assert r >= 0.4 * (J - thr) / anc[2], (i, r, J - thr, anc[2])
        try:
            walk_frame.LEFT = False
            r0 = walk._reach(anc, -1, b - 1.0, thr, p, nv0)
        finally:
            walk_frame.LEFT = True
        assert r0 <= r, (i, r0, r)
        gain.append(r / max(r0, 1e-300))
    assert max(gain) > 1.5, gain


@pytest.mark.parametrize("name", ["pendulum_up", pytest.param("mixed6", marks=pytest.mark.slow)])
def test_search_with_the_left_bound_finds_the_reference_minima(name):
    """The twin's certified search (the left bound on) on unstable models not in the
    repository: certified, and no minimum above the reference's best over its grid."""
    for kind in ("fixed", "pff"):
        found = frame_search(name, kind)
        if found is None:
            continue
        ref, p, row = found
        x0, tg = random_pairs(ref, kind, 6, np.random.default_rng(41))
        for i in range(6):
            tf, ok = walk.walk(row, x0[i], p, tg[i])
            assert ok, (kind, i)
            c = ref.costs_at(kind, x0[i:i + 1], tg[i:i + 1], np.array([tf]))[0]
            grid = ref.search_grid(float(c) * 1.01)
            best = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], grid).min(1)[0]
            if not c <= best * (1 + 1e-6):
                best = min(best, ref.brute_force(kind, x0[i:i + 1], tg[i:i + 1],
                                                 grid=grid)[1][0])
            assert c <= best * (1 + 1e-6) + 1e-12, (kind, i, tf, c, best)
