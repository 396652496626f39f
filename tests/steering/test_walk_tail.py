"""The scaled frame's long-tf tail bound (codegen/walk_frame_tail.py,
kinorrt/steering/walk_tail.py): J(t) >= t + LB_k on each part [t_k, t_k+1] below the
independent reference's cost (tests/reference.py: the float doubling route, and mpmath at a
few points), tight enough that a bound raised by 3% is caught, and the search's minima with
it unchanged (and the reference's) with fewer exact probes."""
import numpy as np
import pytest

import kinorrt
from frame_models import SPECS, flag_search_check, frame_search, random_pairs
from kinorrt.steering.walk_tail import Tail
from reference import mp_cost
from regimes import pairs

T_CHECK = 64.0    # parts checked up to here (the float reference's doubling is sound there)


def _pairs(name, kind, ref, regime, count, seed):
    rng = np.random.default_rng(seed)
    if name in SPECS:
        return random_pairs(ref, kind, count, rng)
    return pairs(kinorrt.load_model(name), kind, regime, count, rng)


def _bench_pairs(ref, kind, count, seed):
    """kinorrt bench steer's pairs (positions in a 20-unit box, targets within 4)."""
    rng = np.random.default_rng(seed)
    n, samp = ref.n, ref.sampled
    x0 = rng.uniform(-1, 1, (count, n))
    x1 = rng.uniform(-1, 1, (count, n))
    x0[:, samp] = rng.uniform(0, 20, (count, len(samp)))
    x1[:, samp] = x0[:, samp] + rng.uniform(-4, 4, (count, len(samp)))
    return x0, (x1 if kind == "fixed" else x1[:, samp])


def _check(name, kind, x0s, tgs, inflate=1.0):
    """Max over the pairs and points of (t + inflate LB_k - J(t)) / J(t), J the float
    reference's cost, at both ends and the middle of every part up to T_CHECK; and the
    tightness LB_k / (J(t_k) - t_k) where the bound is positive."""
    ref, p, _ = frame_search(name, kind)
    ts = p["frame"]["tail"]["t"]
    nk = int(np.searchsorted(ts, T_CHECK))
    worst, tight = -np.inf, []
    for x0, xt in zip(x0s, tgs):
        tl = Tail(p, x0, xt)
        pts = np.array([ts[k] + u * (ts[k + 1] - ts[k]) for k in range(nk)
                        for u in (0.0, 0.5, 1.0)])
        J = ref.costs_at(kind, np.repeat(x0[None], len(pts), 0),
                         np.repeat(xt[None], len(pts), 0), pts)
        lb = np.repeat(np.asarray(tl.lb[:nk]), 3)
        ok = np.isfinite(J)
        assert ok[-3 * 8:].all()         # the reference is finite on the long parts
        worst = max(worst, float(np.max((pts + inflate * lb - J)[ok] / J[ok])))
        pos = (lb > 0) & ok
        tight += list(lb[pos] / (J[pos] - pts[pos]))
    return worst, tight


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_tail_bound_is_below_the_reference_on_the_cartpole(kind):
    """Nominal, fast and bench-like pairs: every part's bound below the reference's cost."""
    ref = frame_search("cartpole_upright", kind)[0]
    sets = [_pairs("cartpole_upright", kind, ref, r, 6, s)
            for r, s in (("nominal", 3), ("fast", 4), ("scaled_1e-3", 5))]
    sets.append(_bench_pairs(ref, kind, 6, 6))
    for x0s, tgs in sets:
        worst, tight = _check("cartpole_upright", kind, x0s, tgs)
        assert worst <= 1e-9, worst
    assert len(tight) > 0


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_tail_bound_is_below_mpmath_on_the_cartpole(kind):
    """At a few points, against mpmath's cost (not the float reference)."""
    ref, p, _ = frame_search("cartpole_upright", kind)
    x0s, tgs = _bench_pairs(ref, kind, 2, 9)
    ts = p["frame"]["tail"]["t"]
    for x0, xt in zip(x0s, tgs):
        tl = Tail(p, x0, xt)
        for k in (8, 13, 19, 25):
            for t in (ts[k], ts[k + 1]):
                J = float(mp_cost(ref, kind, x0, xt, t))
                assert t + tl.lb[k] <= J * (1.0 + 1e-12), (k, t, tl.lb[k], J)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_tail_bound_raised_by_3_percent_is_caught(kind):
    """Targets at rest at the origin, where E(t) tends to the unstable start's energy the
    bound holds: the bound times 1.03 exceeds the reference's cost at some long t (the
    check above is not vacuous), and is still below it untouched."""
    ref = frame_search("cartpole_upright", kind)[0]
    x0s, tgs = _bench_pairs(ref, kind, 4, 12)
    tgs = np.zeros_like(tgs)
    worst, tight = _check("cartpole_upright", kind, x0s, tgs)
    assert worst <= 1e-9, worst
    assert max(tight) > 0.95, max(tight)
    worst, _ = _check("cartpole_upright", kind, x0s, tgs, inflate=1.03)
    assert worst > 0, worst


@pytest.mark.parametrize("name,kind", [("pendulum_up", "fixed"), ("pendulum_up", "pff"),
                                       ("twin_pend", "fixed"), ("twin_pend", "pff"),
                                       ("spiral_up", "fixed"), ("mixed6_drift", "fixed")] + [
    pytest.param("mixed6", k, marks=pytest.mark.slow) for k in ("fixed", "pff")])
def test_tail_bound_is_below_the_reference_on_new_models(name, kind):
    """Models not in the repository (a pendulum, two coupled pendulums with off-diagonal R,
    an unstable spiral with drift, a mixed 6-state model)."""
    found = frame_search(name, kind)
    if found is None or not found[1]["frame"].get("tail"):
        pytest.skip("no scaled frame or no tail bound for this kind")
    ref = found[0]
    for seed in (1, 2):
        x0s, tgs = _pairs(name, kind, ref, "nominal", 4, seed)
        worst, tight = _check(name, kind, x0s, tgs)
        assert worst <= 1e-9, worst


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_tail_search_minima_and_fewer_probes(kind, monkeypatch):
    """The twin's search with the tail bound: the same minima as without it (and the
    reference's), with fewer exact probes on bench-like pairs."""
    ref, p, row = frame_search("cartpole_upright", kind)
    N = 8
    x0, tg = _bench_pairs(ref, kind, N, 0)
    flag_search_check(monkeypatch, "TAIL", ref, p, row, kind, x0, tg, 0.9)


@pytest.mark.parametrize("name,kind", [("spiral_up", "fixed"), ("mixed6_drift", "fixed"),
                                       ("mixed6_drift", "pff")])
def test_tail_drift_terms_are_the_models(name, kind):
    """The drift's terms the generator writes into the tables (read by the C and the twin):
    kc = Au^-1 c_u and |c_s| (c_z = V^-1 c) against a solve of the model's own c, kd =
    Pc^-1 Ad^-1 c_d (decaying modes) against the tables' Pc^-1 Ad^-1 Yd; and the twin's
    bound moves when they are perturbed (it reads them)."""
    ref, p, _ = frame_search(name, kind)
    fr, tl = p["frame"], p["frame"]["tail"]
    ns = fr["ns"]
    cz = np.linalg.solve(np.asarray(fr["VT"], float).T, np.asarray(ref.c, float))
    kc = np.linalg.solve(np.asarray(fr["Au"], float), cz[ns:])
    assert np.any(kc != 0)
    np.testing.assert_allclose(tl["kc"], kc, rtol=1e-12, atol=1e-12 * np.abs(kc).max())
    assert abs(tl["ncs"] - np.linalg.norm(cz[:ns])) <= 1e-12 * max(1.0, tl["ncs"])
    if tl["nd"]:
        kd = np.asarray(tl["PAdi"], float) @ cz[:ns]
        assert np.any(kd != 0)
        np.testing.assert_allclose(tl["kd"], kd, rtol=1e-12, atol=1e-12 * np.abs(kd).max())
    else:
        assert tl["kd"] == []
    x0s, tgs = _pairs(name, kind, ref, "nominal", 2, 3)
    base = Tail(p, x0s[0], tgs[0]).lb
    q = dict(p, frame=dict(fr, tail=dict(tl, kc=[2.0 * v + 1.0 for v in tl["kc"]])))
    assert Tail(q, x0s[0], tgs[0]).lb != base
