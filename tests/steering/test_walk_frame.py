"""The scaled frame's certified tf search for models with unstable modes (codegen/walk_frame.py,
kinorrt/steering/walk.py; experimental: Python twin only), on the cart-pole about upright:
its rows against the compiled cost, its reaches against the exact cost, its minima against
the independent reference."""
import casadi as ca
import numpy as np
import pytest

import kinorrt
from kinorrt.codegen import modal, walk_frame
from kinorrt.codegen import walk as cwalk
from kinorrt.codegen.expo import _Modal
from kinorrt.codegen.spec import load_spec
from kinorrt.steering import walk
from reference import NumericModel
from regimes import pairs

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
_CACHE = {}


def _frame_search(name, kind):
    """(model, params, row probe) of the scaled frame's search of a bundled model's kind,
    built from its spec with the generator's pieces (what SCALED_FRAME would emit)."""
    if (name, kind) in _CACHE:
        return _CACHE[name, kind]
    model = kinorrt.load_model(name)
    md = _Modal(load_spec(ROOT / "models" / f"{name}.toml"))
    A, BRB, c = (np.array(v, dtype=float).reshape(md.mdl.n, -1)
                 for v in (md.mdl.A, md.mdl.BRB, md.mdl.c))
    rows = list(range(md.mdl.n)) if kind == "fixed" else list(md.mdl.perm[:md.mdl.n1])
    fr = walk_frame.frame(md.split, rows)
    p = cwalk.parameters(md.split, A, BRB, c, kind, rows, fr)
    assert p["method"] == "certified" and "frame" in p and len(p["tab"]["table"]) > 100
    t = ca.MX.sym("t")
    row = ca.Function("row", [t], [walk_frame.row_function(md.split, fr, md.mdl.BRB)(
        *modal.blocks_mx(md.split, t, md.assemble))])
    out = (model, p, lambda tt: (np.asarray(row(tt), float).reshape(-1),))
    _CACHE[name, kind] = out
    return out


def _anchor(p, ft, row, t, x0, xt):
    A, BRB, c = (np.asarray(p[k]) for k in ("A", "BRB", "c"))
    v0 = A @ x0 + c
    J, g, P, p1, gam, ext, e0, e1 = ft.probe(row(t)[0], t, x0, xt, v0, ft.Vi @ v0, BRB)
    return J, g, (t, J, g, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) + tuple(ext) + (e0,)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_frame_row_gives_the_compiled_cost_and_its_derivative(kind):
    """The probe from the scaled frame's row (J = t + a^T W a, J' the Hamiltonian from
    p0 = Pi^T m) is the compiled cost and dc/dt, at times where e^{4.65 t} reaches 1e80."""
    model, p, row = _frame_search("cartpole_upright", kind)
    ft = walk._FTable(p)
    rng = np.random.default_rng(4)
    x0, tg = pairs(model, kind, "nominal", 3, rng)
    for t in (0.3, 2.0, 12.0, 40.0):
        outs = model._call(f"{kind}_cost", 3, [x0, tg, np.full((3, 1), t)])
        cost, dcost = outs[0], outs[5]
        for i in range(3):
            J, g, _ = _anchor(p, ft, row, t, x0[i], np.asarray(tg[i], float))
            assert abs(J - cost[i]) <= 1e-9 * cost[i], (t, J, cost[i])
            assert abs(g - dcost[i]) <= 1e-7 * (1 + abs(dcost[i])) * cost[i] / t, (t, g, dcost[i])


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_frame_right_reach_is_below_the_exact_cost(kind):
    """Every t within the scaled frame's right reach of an anchor has J(t) > thr (the exact
    compiled cost at 200 points of each reach), for anchors from the start to far right of
    the minima and thresholds from just below J(b) to far below it."""
    model, p, row = _frame_search("cartpole_upright", kind)
    ft = walk._FTable(p)
    rng = np.random.default_rng(8)
    x0, tg = pairs(model, kind, "nominal", 2, rng)
    checked = 0
    for i in range(2):
        xt = np.asarray(tg[i], float)
        for b in (0.05, 0.7, 3.0, 15.0, 60.0, 300.0, 2000.0):
            J, g, anc = _anchor(p, ft, row, b, x0[i], xt)
            for frac in (1e-6, 1e-3, 0.1, 0.5):
                a0 = frac * J
                r = walk._frame_reach(anc, 1e4, a0, p)
                if not r > 0:
                    continue
                s = b + np.linspace(0.0, r, 200)
                got = model.cost_at(kind, np.tile(x0[i], (200, 1)), np.tile(xt, (200, 1)), s)
                assert np.all(got.cost > J - a0), (b, frac, r)
                checked += 1
    assert checked > 20


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_frame_search_finds_the_global_minimum(kind):
    """The certified search with the scaled frame returns the independent reference's global
    minimum of the cart-pole (a few pairs: the Python twin takes seconds per pair)."""
    model, p, row = _frame_search("cartpole_upright", kind)
    ref = NumericModel.of(model)
    rng = np.random.default_rng(12)
    x0, tg = pairs(model, kind, "nearby", 2, rng)
    for i in range(2):
        tf, certified = walk.walk(row, x0[i], p, tg[i])
        assert certified
        c = ref.costs_at(kind, x0[i:i + 1], tg[i:i + 1], np.array([tf]))[0]
        grid = ref.search_grid(float(c) * 1.01)
        best = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], grid).min(1)[0]
        if not c <= best * (1 + 1e-6):
            best = min(best, ref.brute_force(kind, x0[i:i + 1], tg[i:i + 1], grid=grid)[1][0])
        assert c <= best * (1 + 1e-6) + 1e-12, (i, tf, c, best)
