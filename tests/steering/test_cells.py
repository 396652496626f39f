"""The cell bound of the certified tf search (codegen/walk_cells.py, kinorrt/steering/cells.py,
``kr_trim`` in C, codegen/walk_cells_c.py): below the independent reference's cost on every
span it bounds, and the compiled search against the Python twin and the reference on models
generated here."""
import numpy as np
import pytest

import kinorrt
from kinorrt.bench.steer import _pairs
from kinorrt.steering import walk
from kinorrt.steering.cells import Cells
from reference import NumericModel
from regimes import pairs
from test_reference import check_global


@pytest.fixture(autouse=True)
def _walk_only(monkeypatch):
    """The walk is this module's subject: the cart-pole's K(t) tables (which `steer` tries
    first) are turned off, so every pair takes the walk."""
    monkeypatch.setenv("KINORRT_KTABLE", "0")


TABLED = ["spring_mass_2d", "clohessy_wiltshire", "double_integrator_drag_2d"]
SPANS = (1, 2, 5, 20, 80)


def _check_bound(model, kind, x0, tg, rng, count=4, points=21):
    """For random grid times m and spans D: the bound on [t_m-D, t_m] is at most the
    reference's cost at `points` times of the span; returns how many spans the bound
    certifies above half the reference's minimum there (the bound is not vacuous)."""
    p = model.manifest["model"]["walk"][kind]
    tab = walk._Table(p["tab"], p["n"])
    ref = NumericModel.of(model)
    A, c = np.asarray(p["A"]), np.asarray(p["c"])
    tight = 0
    for i in range(len(x0)):
        cells = Cells(tab, p, x0[i], tg[i], A @ x0[i] + c, {})
        spans = [(int(m) - D, int(m)) for m in rng.integers(max(SPANS) + 1, tab.ng, count)
                 for D in SPANS]
        ts = np.concatenate([np.linspace(tab.grid[j], tab.grid[m], points) for j, m in spans])
        want = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], ts)[0].reshape(len(spans), points)
        for (j, m), w in zip(spans, want):
            lb = cells.bound(cells.data(m), j, m)
            ok = np.isfinite(w)
            assert ok.any()
            assert np.all(w[ok] >= lb * (1 - 1e-9)), (kind, i, m, m - j, lb, w[ok].min())
            tight += lb > 0.5 * w[ok].min() and lb > tab.grid[j] * 1.01
    return tight


@pytest.mark.parametrize("name", TABLED)
def test_cell_bound_is_below_the_reference(name):
    """Spans of 1 to 80 grid cells at random grid times, pairs of three regimes and of the
    benchmark: the bound never exceeds the reference's cost, and it is tight often."""
    model = kinorrt.load_model(name, backend="serialized")
    rng = np.random.default_rng(21)
    kinds = [k for k in model.kinds if "cells" in model.manifest["model"]["walk"][k]["tab"]]
    assert kinds
    for kind in kinds:
        tight = 0
        for regime in ("nominal", "nearby", "fast"):
            x0, tg = pairs(model, kind, regime, 1, rng)
            tight += _check_bound(model, kind, x0, tg, rng)
        x0, tg = _pairs(model, kind, 2, rng)
        tight += _check_bound(model, kind, x0, tg, rng)
        assert tight >= 5, (kind, tight)


def test_cell_trim_removes_anchors():
    """The trim certifies most of the range: the twin takes far fewer anchors with it than
    without it, on the benchmark's pairs, and returns the same minima."""
    model = kinorrt.load_model("spring_mass_2d", backend="serialized")
    probe = model._call.fns["fixed_probe"]
    p = model.manifest["model"]["walk"]["fixed"]
    q = dict(p, tab={k: v for k, v in p["tab"].items() if k not in ("cells", "cell_run")})
    x0, tg = _pairs(model, "fixed", 6, np.random.default_rng(2))
    n_with = n_without = 0
    for i in range(len(x0)):
        def f(t):
            J, g, *rest = probe(x0[i], tg[i], t)
            return (float(J), float(g), *(np.asarray(v, float).reshape(-1) for v in rest))
        s1, s2 = {}, {}
        a, b = walk.walk(f, x0[i], p, tg[i], stats=s1), walk.walk(f, x0[i], q, tg[i], stats=s2)
        assert a[1] and b[1]
        assert abs(f(a[0])[0] - f(b[0])[0]) <= 1e-9 * f(b[0])[0]
        assert s1["cells"] > 0 and s2["cells"] == 0
        n_with, n_without = n_with + s1["tab"], n_without + s2["tab"]
    assert n_with < 0.5 * n_without, (n_with, n_without)


def test_one_trim_per_file():
    """The emitted C carries one cell trim over a table struct per kind (not one per kind),
    and no trim where no kind has cell data."""
    for name in TABLED:
        model = kinorrt.load_model(name, backend="serialized")
        text = (model.folder / f"{name}.c").read_text()
        kinds = [k for k in model.kinds if "cells" in model.manifest["model"]["walk"][k]["tab"]]
        assert text.count("static void kr_trim(") == 1, name
        assert "_trim(" not in text.replace("kr_trim(", ""), name
        for k in kinds:
            assert f"static const kr_ctab kr_{k}_ctab = " in text
            assert f"kr_trim(&kr_{k}_ctab, &s->ci," in text
    text = (kinorrt.load_model("cartpole_upright", backend="serialized").folder
            / "cartpole_upright.c").read_text()
    assert "kr_trim" not in text and "kr_ctab" not in text


# models no file of the repository has, generated here: damped and oscillating axes with
# coupling, drift and two inputs (R with off-diagonal terms); an integrator with a damped
# oscillation and drift
USER = {
    "cells_damped2": dict(
        A=[[0, 0, 1, 0], [0, 0, 0, 1], [-2.25, 0.3, -0.4, 0], [0.2, -0.64, 0, -0.1]],
        B=[[0, 0], [0, 0], [1, 0.2], [0, 1]], R=[[1, 0.3], [0.3, 2]], c=[0, 0, 0.5, -0.2],
        sampled=[0, 1]),
    "cells_mixed3": dict(
        A=[[0, 1, 0], [0, 0, 1], [0, -2.25, -0.25]], B=[[0], [0], [1]], R=[[1]],
        c=[0, 0, 0.5], sampled=[0]),
}


@pytest.fixture(scope="module")
def user_models(tmp_path_factory):
    from kinorrt.codegen.api import generate_model
    out = {}
    for name, spec in USER.items():
        out[name] = str(generate_model(name, out=tmp_path_factory.mktemp(name) / name,
                                       **spec))
    return out


@pytest.mark.parametrize("name", sorted(USER))
def test_cells_on_user_models(user_models, name):
    """On models generated here: the cell data are emitted, the bound is below the
    reference, the compiled search (kr_trim) returns the twin's minima and both the
    reference's global minimum."""
    folder = user_models[name]
    comp = kinorrt.load_model(folder)
    ser = kinorrt.load_model(folder, backend="serialized")
    rng = np.random.default_rng(5)
    for kind in comp.kinds:
        p = comp.manifest["model"]["walk"][kind]
        assert p["method"] == "certified" and "cells" in p["tab"]
        x0, tg = pairs(comp, kind, "nominal", 2, rng)
        assert _check_bound(ser, kind, x0, tg, rng, count=3) >= 1
        for regime in ("nominal", "nearby", "fast"):
            x0, tg = pairs(comp, kind, regime, 4, rng)
            a, b = comp.steer(kind, x0, tg), ser.steer(kind, x0, tg)
            assert np.isfinite(a.cost).all()
            assert np.allclose(a.cost, b.cost, rtol=1e-9)
            assert np.allclose(a.tf, b.tf, rtol=1e-6)
        check_global(folder, kind, "nominal", 5, seed=13)
        check_global(folder, kind, "nearby", 5, seed=14)


def _rho(A, F, v0, sigma):
    """F (Phi(sigma) - sigma I) v0, Phi(sigma) = int_0^sigma e^{-A s} ds (scipy's expm of
    the block [[-A, I], [0, 0]] sigma; independent of the generated tables' growth data):
    the residual's motion beyond its linear term over sigma below a grid time."""
    import scipy.linalg as sl
    n = len(v0)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:] = -A, np.eye(n)
    Phi = sl.expm(M * sigma)[:n, n:]
    return F @ ((Phi - sigma * np.eye(n)) @ v0)


@pytest.mark.parametrize("name", ["clohessy_wiltshire", "double_integrator_drag_2d"])
def test_second_order_remainder(name):
    """The second-order remainder (kinorrt.steering.cells, cell_second): for grid times t_m
    and offsets sigma from 1e-4 cells to 4 cells, ||rho(sigma)||_W with
    rho = r(t_m - sigma) - r_m - sigma u (scipy) is at most sigma^2/2 ||u2||_W +
    sigma^3/6 s2 N_l(sigma) |A^2 v0|; that bound lowered by 3% fails (at the smallest
    offsets the sigma^2 term is exact)."""
    from kinorrt.steering.reach import _level
    model = kinorrt.load_model(name, backend="serialized")
    rng = np.random.default_rng(33)
    for kind in model.kinds:
        p = model.manifest["model"]["walk"][kind]
        assert p["tab"]["cell_second"], kind
        tab = walk._Table(p["tab"], p["n"])
        A, c = np.asarray(p["A"]), np.asarray(p["c"])
        x0, tg = _pairs(model, kind, 6, rng)
        worst = 0.0
        for i in range(len(x0)):
            v0 = A @ x0[i] + c
            cells = Cells(tab, p, x0[i], tg[i], v0, {})
            for m in rng.integers(1, tab.ng, 12):
                m = int(m)
                h = tab.grid[m] - tab.grid[m - 1]
                n2 = cells.data(m)[5]
                W = tab.W[m]
                s2 = p["tab"]["cells"][m][1]
                for f in (1e-4, 1e-3, 1e-2, 0.1, 1.0, 4.0):
                    sg = f * h
                    if sg >= tab.grid[m]:
                        continue
                    rho = _rho(A, tab.F[m], v0, sg)
                    got = float(np.sqrt(max(rho @ W @ rho, 0.0)))
                    k = _level(sg, p["kmin"], len(p["ntab"]))
                    rem = sg * sg * (0.5 * n2 + sg / 6.0 * s2 * p["ntab"][k] * cells.na2)
                    assert got <= rem * (1 + 1e-6), (kind, i, m, f, got, rem)
                    worst = max(worst, got / rem)
        assert worst > 0.97, (kind, worst)
