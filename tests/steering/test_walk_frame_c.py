"""The scaled frame's certified search in C (codegen/walk_frame_c.py) against its Python twin
(kinorrt/steering/walk.py with p["frame"], the serialized route): the same arrival times,
costs and certified flags on the cart-pole and on unstable models not in the repository
(tests/steering/frame_models.py), generated at test time; the C anchor's values against the
twin's; the minima against the independent reference."""
import numpy as np
import pytest

from frame_models import SPECS, frame_search, random_pairs
from kinorrt.codegen import walk as cwalk
from kinorrt.codegen.api import generate_model
from kinorrt.codegen.pipeline import generate
from kinorrt.codegen.walk_frame_anchor import NA, anchor_function
from kinorrt.steering.model import load_model
from kinorrt.steering.reach import _norm
from kinorrt.steering.walk_frame import _FTable


@pytest.fixture(autouse=True)
def _walk_only(monkeypatch):
    """The walk is this module's subject: the cart-pole's K(t) tables (which `steer` tries
    first) are turned off, so every pair takes the walk."""
    monkeypatch.setenv("KINORRT_KTABLE", "0")


ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """name -> generated folder (SCALED_FRAME on), generated on first use."""
    made = {}

    def get(name):
        if name not in made:
            out = tmp_path_factory.mktemp(name) / name
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(cwalk, "SCALED_FRAME", True)
                if name in SPECS:
                    s = SPECS[name]
                    generate_model(name, s["A"], s["B"], s["R"], sampled=s["sampled"],
                                   free=s["free"], c=s.get("c"), state=s["state"],
                                   input=s["input"], out=out)
                else:
                    generate(ROOT / "models" / f"{name}.toml", out)
            made[name] = out
        return made[name]
    return get


def _twin_anchor(p, ft, row, t, x0, xt):
    """The twin's anchor tuple (kinorrt.steering.walk.walk's from_data on _FTable.probe)."""
    A, BRB, c = (np.asarray(p[k], float) for k in ("A", "BRB", "c"))
    v0 = A @ x0 + c
    nv0, na, brb = _norm(v0), p["a_norm"], p["brb_norm"]
    J, g, p0, p1, gam, ext, e0, e1 = ft.probe(row, t, x0, xt, v0, ft.Vi @ v0, BRB)
    Ap = A.T @ p0
    n0, m0 = _norm(p0), _norm(p1)
    r1 = -2.0 * float(Ap @ (v0 + BRB @ p0)) - 2.0 * na * e0 * (nv0 + brb * (n0 + e0))
    return np.array((t, J, g, r1, n0 + e0, _norm(Ap) + na * e0, _norm(A.T @ Ap) + na * na * e0,
                     gam, m0 + e1, _norm(A.T @ p1) + na * e1) + tuple(ext) + (e0,), float)


@pytest.mark.parametrize("name,kind", [("cartpole_upright", "fixed"), ("cartpole_upright", "pff"),
                                       ("pendulum_up", "pff"), ("spiral_up", "fixed")] + [
    pytest.param("mixed6", k, marks=pytest.mark.slow) for k in ("fixed", "pff")])
def test_c_anchor_has_the_twin_s_values(name, kind):
    """The generated anchor function (the C's ``<kind>_fanchor``) gives the twin's NA values
    (to rounding: the twin's numpy and the generated code sum in other orders)."""
    ref, p, row = frame_search(name, kind)
    ft, fa = _FTable(p), anchor_function(p, kind)
    x0, tg = random_pairs(ref, kind, 2, np.random.default_rng(3))
    for i in range(2):
        for t in (0.7, 3.0, 17.0, 90.0):
            r = row(t)[0]
            tw = _twin_anchor(p, ft, r, t, x0[i], tg[i])
            cc = np.asarray(fa(r, x0[i], tg[i], t), float).reshape(-1)
            assert tw.shape == cc.shape == (NA,)
            assert np.array_equal(np.isfinite(tw), np.isfinite(cc))
            # many values are differences of nearly equal terms (the bound carries their
            # rounding allowance): each is compared against the anchor's magnitudes
            ok = np.isfinite(tw)
            scale = np.abs(tw) + 1e-8 * np.abs(tw[ok]).max()
            # the residual's Taylor coefficients k1..k4 (rounding level: r(b) = r'(b) = 0)
            # within their rounding allowances ek1..ek4, |Y r''| the same order
            d = np.abs(tw - cc)
            assert np.all(d[33:37] <= 2.0 * (tw[37:41] + cc[37:41])), (t, d[33:37], tw[37:41])
            assert d[41] <= 0.5 * max(tw[41], cc[41]), (t, tw[41], cc[41])
            ok[33:37] = ok[41] = False
            assert np.all(np.abs(tw - cc)[ok] <= 1e-6 * scale[ok]), \
                (t, np.where(np.abs(tw - cc)[ok] > 1e-6 * scale[ok]))


def _compare(folder, kind, x0, tg):
    mc, ms = load_model(folder, "compiled"), load_model(folder, "serialized")
    assert mc.backend == "compiled"
    bc, bs = mc.steer(kind, x0, tg), ms.steer(kind, x0, tg)
    # the same certified flags (a NaN cost: not certified), the same minimum
    assert np.array_equal(np.isnan(bc.cost), np.isnan(bs.cost))
    assert not np.isnan(bc.cost).any()
    np.testing.assert_allclose(bc.cost, bs.cost, rtol=1e-9)
    # flat minima: the stationary point is fixed only to dc/dt's rounding over J''
    np.testing.assert_allclose(bc.tf, bs.tf, rtol=1e-4)
    return bc


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_c_frame_search_is_the_twin_s_on_the_cartpole(folders, kind):
    """Compiled and serialized routes of the cart-pole (SCALED_FRAME): same tf, cost and
    certified flags; the minimum is the independent reference's."""
    ref, p, _ = frame_search("cartpole_upright", kind)
    x0, tg = random_pairs(ref, kind, 4, np.random.default_rng(17))
    bc = _compare(folders("cartpole_upright"), kind, x0, tg)
    for i in range(4):
        c = ref.costs_at(kind, x0[i:i + 1], tg[i:i + 1], bc.tf[i:i + 1])[0]
        np.testing.assert_allclose(bc.cost[i], c, rtol=1e-8)
        grid = ref.search_grid(float(c) * 1.01)
        best = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], grid).min(1)[0]
        assert c <= best * (1 + 1e-6) + 1e-12, (i, bc.tf[i], c, best)


@pytest.mark.parametrize("name,kind", [("pendulum_up", "fixed"), ("pendulum_up", "pff"),
                                       ("spiral_up", "fixed"), ("spiral_up", "pff"),
                                       ("twin_pend", "fixed"), ("twin_pend", "pff")] + [
    pytest.param("mixed6", k, marks=pytest.mark.slow) for k in ("fixed", "pff")])
def test_c_frame_search_is_the_twin_s_on_new_models(folders, name, kind):
    """The same on unstable models not in the repository (the spiral's pff has no frame:
    its adaptive walk in both routes)."""
    ref = frame_search(name, "fixed")[0]
    x0, tg = random_pairs(ref, kind, 3, np.random.default_rng(23))
    _compare(folders(name), kind, x0, tg)
