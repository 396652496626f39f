"""The certified tf search below the graded switch time t_s and its safety net
(`kinorrt.steering.walk_small`, C: codegen/walk_small.py).

- Below t_s an exact probe's J is the graded closed form's: it agrees with `mp_cost`
  (60-digit mpmath) to 1e-8 where the scaled frame's row is off (pair 5165 of the cart-pole's
  nearby pff sweep: the row gives 1.6e13 at t = 1.3e-3, the cost is 6.8e12).
- The safety net: a perturbed probe (an incumbent 1e-4 too low, the false incumbent a dense W
  can give) is flagged (NaN cost), in the twin and in the C; unperturbed, the same pairs are
  certified.
- Pairs whose global minimum lies below t_s (the fast regime's, pair 5165), on the cart-pole
  and on a 2-input unstable user model generated here: each returned minimum confirmed in
  mpmath (`sweep.confirm`: mp_cost minimised around the float grid's lowest minima)."""
from __future__ import annotations

import numpy as np
import pytest

import kinorrt
from kinorrt.steering import artifacts, walk, walk_small
from kinorrt.steering.model import _Compiled, load_model
from kinorrt.steering.walk_frame import _FTable
import sweep
from reference import NumericModel, mp_cost
from regimes import pairs


@pytest.fixture(autouse=True)
def _walk_only(monkeypatch):
    """The walk is this module's subject: the cart-pole's K(t) tables (which `steer` tries
    first) are turned off, so every pair takes the walk."""
    monkeypatch.setenv("KINORRT_KTABLE", "0")


CP = "cartpole_upright"
TOL = 1e-8


def _pair_5165():
    m = kinorrt.load_model(CP)
    x0, tg = pairs(m, "pff", "nearby", 10000, np.random.default_rng(2026))
    return x0[5165], tg[5165]


def _pair_5165_target(m, kind):
    """Pair 5165 with the target of ``kind``: for `fixed`, the sampled target completed by the
    start's free components."""
    x0, tg = _pair_5165()
    if kind == "fixed":
        x1 = np.zeros(m.n)
        x1[m.sampled] = tg
        x1[m.free] = x0[m.free]
        tg = x1
    return x0, tg


def _tiny_pairs(m, kind, regime, count, seed, t_s):
    """The pairs of a regime whose returned minimum lies below t_s (steered by m), the
    smallest tf first."""
    x0, tg = pairs(m, kind, regime, count, np.random.default_rng(seed))
    got = m.steer(kind, x0, tg)
    assert np.isfinite(got.cost).all(), np.isnan(got.cost).sum()
    sel = np.flatnonzero(got.tf < t_s)
    sel = sel[np.argsort(got.tf[sel])]
    return x0[sel], tg[sel], got.tf[sel], got.cost[sel]


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_probe_below_ts_is_the_graded_cost(kind):
    """The search's probe J below t_s (walk_small.graded_data on the frame's data) against
    mp_cost: 1e-8; the row's own J is far off at pair 5165 (why the row is not used)."""
    m = load_model(CP, backend="serialized")
    p = m.manifest["model"]["walk"][kind]
    t_s = walk_small.t_graded(p)
    assert 0.1 < t_s < 1.0, t_s
    fns, ft = m._call.fns, _FTable(p)
    A, BRB, c = np.array(p["A"]), np.array(p["BRB"]), np.array(p["c"])
    x0, tg = _pair_5165_target(m, kind)
    rng = np.random.default_rng(3)
    cases = [(x0, tg)] + [(rng.uniform(-1, 1, m.n) * [0.1, 0.1, 20, 20],
                           rng.uniform(-1, 1, len(tg)) * (0.1 if kind == "pff" else 1.0)
                           * ([1, 1] if kind == "pff" else [0.1, 0.1, 20, 20]))
                          for _ in range(2)]
    cost = lambda x0, xt: (lambda t: (lambda o: (float(o[0]), float(o[5])))(  # noqa: E731
        fns[f"{kind}_cost"](x0, xt, t)))
    for x0, xt in cases:
        v0 = A @ x0 + c
        for t in (1e-4, 1.3e-3, 1e-2, 0.1, 0.9 * t_s):
            row = np.asarray(fns[f"{kind}_probe"](x0, xt, t), float).reshape(-1)
            d = ft.probe(row, t, x0, xt, v0, ft.Vi @ v0, BRB)
            J = walk_small.graded_data(d, t, t_s, cost(x0, xt))[0]
            ref = float(mp_cost(m, kind, x0, xt, t))
            assert abs(J - ref) <= TOL * abs(ref), (t, J, ref)
    # the row at pair 5165, t = 1.3e-3 (pff): off by more than 100%
    if kind == "pff":
        x0, tg = _pair_5165()
        v0 = A @ x0 + c
        row = np.asarray(fns["pff_probe"](x0, tg, 1.3e-3), float).reshape(-1)
        Jr = ft.probe(row, 1.3e-3, x0, tg, v0, ft.Vi @ v0, BRB)[0]
        ref = float(mp_cost(m, "pff", x0, tg, 1.3e-3))
        assert abs(Jr - ref) > ref, (Jr, ref)


def test_incumbent_below_ts_agrees_with_mp_cost():
    """The search's incumbent (stats["incumbent"], the probe's J at the returned tf) of pair
    5165, whose minimum lies below t_s: mp_cost to 1e-8."""
    m = load_model(CP, backend="serialized")
    p = m.manifest["model"]["walk"]["pff"]
    x0, tg = _pair_5165()
    probe, fns = m._call.fns["pff_probe"], m._call.fns

    def f(t):
        return (np.asarray(probe(x0, tg, t), float).reshape(-1),)

    def cost(t):
        o = fns["pff_cost"](x0, tg, t)
        return float(o[0]), float(o[5])
    st = {}
    tf, certified = walk.walk(f, x0, p, tg, st, cost=cost)
    assert certified and tf < walk_small.t_graded(p), tf
    ref = float(mp_cost(m, "pff", x0, tg, tf))
    assert abs(st["incumbent"] - ref) <= TOL * ref, (st["incumbent"], ref)


def test_safety_net_twin(monkeypatch):
    """A probe J 1e-4 too low below t_s (the cart-pole) or everywhere (spring_mass_2d, a
    model without the frame) becomes the incumbent, the final cost disagrees: NaN."""
    x0, tg = _pair_5165()
    ms = load_model(CP, backend="serialized")
    ok = ms.steer("pff", x0[None], tg[None])
    assert np.isfinite(ok.cost).all() and ok.tf[0] < 0.3
    real = walk.graded_data
    monkeypatch.setattr(walk, "graded_data", lambda d, t, tg_, cost: (lambda e: (
        e[0] * (1 - 1e-4),) + tuple(e[1:]) if t < tg_ else e)(real(d, t, tg_, cost)))
    bad = ms.steer("pff", x0[None], tg[None])
    assert np.isnan(bad.cost).all(), bad.cost
    monkeypatch.undo()
    sm = load_model("spring_mass_2d", backend="serialized")
    xs, ts = pairs(sm, "fixed", "nominal", 3, np.random.default_rng(1))
    ok = sm.steer("fixed", xs, ts)
    assert np.isfinite(ok.cost).all()
    fn = sm._call.fns["fixed_probe"]

    class Low:
        def __call__(self, *a):
            out = fn(*a)
            return (out[0] * (1 - 1e-4),) + tuple(out[1:])
    # (load_model caches the model: the patch is undone at teardown)
    monkeypatch.setitem(sm._call.fns, "fixed_probe", Low())
    bad = sm.steer("fixed", xs, ts)
    assert np.isnan(bad.cost).all(), bad.cost


@pytest.mark.skipif(artifacts.compiler() is None, reason="no C compiler")
def test_safety_net_c():
    """The generated C with its probe J 1e-4 too low below t_s (the same perturbation as the
    twin's): pair 5165 flagged (NaN cost) by both kinds' net; the unmodified C certifies it,
    with the twin's tf and mp_cost's cost."""
    mc = load_model(CP, backend="compiled")
    x0, tg = _pair_5165()
    ok = mc.steer("pff", x0[None], tg[None])
    ref = float(mp_cost(mc, "pff", x0, tg, float(ok.tf[0])))
    assert abs(ok.cost[0] - ref) <= TOL * ref
    src = (mc.folder / f"{CP}.c").read_text()
    hook = "if (jp) { a->v[1] = jp[0];"
    assert src.count(hook) == 2
    text = src.replace(hook, "if (jp) { a->v[1] = (1 - 1e-4) * jp[0];")
    lib = artifacts.build_text(f"{CP}_low", text.encode(), artifacts.compiler())
    call = _Compiled(lib, mc.manifest["functions"])
    out = call("pff_opt", 1, [x0[None], tg[None]])
    assert np.isnan(out[1]).all(), out[1]


def _confirm_all(m, kind, x0, tg, tf, cost):
    ref = NumericModel.of(m)
    grid = ref.search_grid(float(np.max(cost)) * 1.01)
    wrong = [j for j in range(len(tf))
             if sweep.confirm(m, ref, kind, x0[j], tg[j], tf[j], cost[j], grid)]
    return wrong


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_minima_below_ts_confirmed_in_mpmath(kind):
    """The cart-pole's pairs whose returned minimum lies below t_s, the smallest of 400
    (fixed: scaled_1e-3, where its minima below t_s are; pff: fast, and pair 5165):
    certified, each confirmed the global minimum in mpmath."""
    m = kinorrt.load_model(CP)
    t_s = walk_small.t_graded(m.manifest["model"]["walk"][kind])
    x0, tg, tf, cost = _tiny_pairs(m, kind, "scaled_1e-3" if kind == "fixed" else "fast",
                                   400, 11, t_s)
    assert len(tf) >= 4, len(tf)
    if kind == "pff":
        a, b = _pair_5165()
        got = m.steer("pff", a[None], b[None])
        x0, tg = np.vstack([x0, a]), np.vstack([tg, b])
        tf, cost = np.append(tf, got.tf), np.append(cost, got.cost)
    sel = [0, len(tf) - 1]                     # the smallest tf (and pair 5165 for pff)
    assert _confirm_all(m, kind, x0[sel], tg[sel], tf[sel], cost[sel]) == []


def test_user_model_minima_below_ts_confirmed_in_mpmath(user_models):
    """A 2-input unstable user model (saddle4, generated here): its scaled_1e-3 pairs with
    minima below t_s (the smallest), both kinds, confirmed in mpmath."""
    um = user_models("saddle4")
    m = kinorrt.load_model(um.folder)
    for kind in ("fixed", "pff"):
        t_s = walk_small.t_graded(m.manifest["model"]["walk"][kind])
        assert t_s > 0, "saddle4 has unstable modes: its search switches at t_s"
        x0, tg, tf, cost = _tiny_pairs(m, kind, "scaled_1e-3", 100, 5, t_s)
        assert len(tf) >= 50, (kind, len(tf))
        assert _confirm_all(m, kind, x0[:1], tg[:1], tf[:1], cost[:1]) == [], kind


@pytest.mark.slow
@pytest.mark.parametrize("name", [CP, "saddle4", "spiral4"])
@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_minima_below_ts_sweep(name, kind, user_models):
    """2000 pairs of each regime: the minima returned below t_s confirmed in mpmath (the
    smallest 10 of each: about 15 s of mpmath per pair on the cart-pole)."""
    m = kinorrt.load_model(name if name == CP else user_models(name).folder)
    t_s = walk_small.t_graded(m.manifest["model"]["walk"][kind])
    checked = 0
    for regime in ("fast", "nearby", "scaled_1e-3", "nominal"):
        x0, tg, tf, cost = _tiny_pairs(m, kind, regime, 2000, 17, t_s)
        if not len(tf):        # none below t_s in this regime (the cart-pole's fixed nearby)
            continue
        assert _confirm_all(m, kind, x0[:10], tg[:10], tf[:10], cost[:10]) == [], \
            (regime, kind)
        checked += len(tf[:10])
    if not checked:            # spiral4's pff: no minimum below t_s in 4 x 2000 pairs
        pytest.skip(f"{name} {kind}: no minimum below t_s in any regime's 2000 pairs")


def _twin_search(m, kind, x0, tg, tab_graded):
    """The twin's search (the serialized route's functions) of each pair, with or without
    table anchors below t_s: (tf, exact probes, table anchors)."""
    fns = m._call.fns
    p = dict(m.manifest["model"]["walk"][kind])
    p["tab_graded"] = tab_graded
    tfs, ex, tb = [], 0, 0
    for k in range(len(x0)):
        def f(t, k=k):
            return (np.asarray(fns[f"{kind}_probe"](x0[k], tg[k], t), float).reshape(-1),)

        def cost(t, k=k):
            o = fns[f"{kind}_cost"](x0[k], tg[k], t)
            return float(o[0]), float(o[5])
        st = {}
        tf, certified = walk.walk(f, x0[k], p, tg[k], st, cost=cost)
        assert certified, k
        tfs.append(tf)
        ex, tb = ex + st["exact"], tb + st["tab"]
    return np.array(tfs), ex, tb


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_table_anchor_below_ts_takes_the_graded_cost(kind):
    """A table anchor below t_s (``tab_graded``) carries the graded closed form's J and dJ/dt
    (mp_cost to 1e-8), exactly the exact probe's at that time, where its row's own J is off."""
    m = load_model(CP, backend="serialized")
    p = m.manifest["model"]["walk"][kind]
    assert p.get("tab_graded") is True
    t_s = walk_small.t_graded(p)
    fns, ft = m._call.fns, _FTable(p)
    A, BRB, c = np.array(p["A"]), np.array(p["BRB"]), np.array(p["c"])
    grid = np.array(p["tab"]["grid"])
    x0, tg = _pair_5165_target(m, kind)

    def cost(t):
        o = fns[f"{kind}_cost"](x0, tg, t)
        return float(o[0]), float(o[5])
    v0 = A @ x0 + c
    js = np.flatnonzero(grid < t_s)
    assert len(js) > 50, len(js)
    far = 0
    for j in js[::25]:
        t = float(grid[j])
        tab = walk_small.graded_data(ft.probe(ft.rows[j], t, x0, tg, v0, ft.Vi @ v0, BRB),
                                     t, t_s, cost)
        row = np.asarray(fns[f"{kind}_probe"](x0, tg, t), float).reshape(-1)
        ex = walk_small.graded_data(ft.probe(row, t, x0, tg, v0, ft.Vi @ v0, BRB), t, t_s,
                                    cost)
        assert tab[:2] == ex[:2], (t, tab[:2], ex[:2])
        ref = float(mp_cost(m, kind, x0, tg, t))
        assert abs(tab[0] - ref) <= TOL * ref, (t, tab[0], ref)
        own = ft.probe(ft.rows[j], t, x0, tg, v0, ft.Vi @ v0, BRB)[0]
        far += abs(own - ref) > 1e-6 * ref
    if kind == "pff":
        assert far > 0        # the rows' own J is off there: why the graded one is taken


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_table_anchors_below_ts_same_minima_fewer_exact_probes(kind):
    """The cart-pole's pairs whose minimum lies below t_s (and bench-like pairs, pff): the
    twin's search with table anchors below t_s returns the minima of the search without them
    (which take exact probes there), certified, with fewer exact probes; the C (compiled)
    returns the twin's tf and certifies the same pairs."""
    ms = load_model(CP, backend="serialized")
    mc = load_model(CP, backend="compiled")
    t_s = walk_small.t_graded(ms.manifest["model"]["walk"][kind])
    x0, tg, tf, _ = _tiny_pairs(mc, kind, "scaled_1e-3" if kind == "fixed" else "fast",
                                200, 11, t_s)
    x0, tg = x0[:8], tg[:8]
    assert len(x0) >= 4, len(x0)
    on, ex_on, _ = _twin_search(ms, kind, x0, tg, True)
    off, ex_off, _ = _twin_search(ms, kind, x0, tg, False)
    np.testing.assert_allclose(on, off, rtol=1e-6)
    assert ex_on < 0.7 * ex_off, (ex_on, ex_off)
    got = mc.steer(kind, x0, tg)
    assert np.isfinite(got.cost).all()
    np.testing.assert_allclose(got.tf, on, rtol=1e-6)
