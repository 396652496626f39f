"""The table probes and the certificate of the non-nilpotent tf search (codegen/walk.py,
kinorrt/steering/walk.py), against the exact probes and the independent dense reference."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import kinorrt
from kinorrt.steering import walk
from reference import NumericModel
from regimes import pairs
from test_reference import check_global

TABLED = ["spring_mass_2d", "clohessy_wiltshire", "double_integrator_drag_2d"]


@pytest.mark.parametrize("name", TABLED)
def test_table_probe_is_the_exact_probe_at_grid_times(name):
    """At the grid times the table probe (model-only data tabulated at generation) returns
    the exact probe's cost, dc/dt, p0, p1 and gamma."""
    model = kinorrt.load_model(name, backend="serialized")
    rng = np.random.default_rng(3)
    for kind in model.kinds:
        p = model.manifest["model"]["walk"][kind]
        tab = walk._Table(p["tab"], p["n"])
        A, BRB, c = (np.asarray(p[k]) for k in ("A", "BRB", "c"))
        probe = model._call.fns[f"{kind}_probe"]
        x0, tg = pairs(model, kind, "nominal", 3, rng)
        js = sorted(set(rng.integers(0, tab.ng, 12).tolist()) | {0, tab.ng - 1, p["tab"]["j0"]})
        for i in range(3):
            v0 = A @ x0[i] + c
            for j in js:
                got = tab.probe(j, x0[i], tg[i], v0, BRB)
                want = [np.asarray(v, float).reshape(-1) for v in probe(x0[i], tg[i],
                                                                          tab.grid[j])]
                J = float(want[0][0])
                # the cost's rounding: eps times the Gramian's condition (huge at tiny t)
                assert abs(got[0] - J) <= 1e-9 * J, (kind, j, got[0], J)
                scale = max(1.0, abs(float(want[1][0])))
                assert abs(got[1] - float(want[1][0])) <= 1e-6 * scale * J / tab.grid[j]
                for a, b in ((got[2], want[2]), (got[3], want[3])):
                    assert np.allclose(a, b, rtol=1e-6, atol=1e-9 * (1 + np.abs(b).max()))


def test_a_search_stopped_by_its_limit_is_flagged():
    """A search that reaches MAX_PROBES returns certified=False (the twin) and the model
    a NaN cost for it (a rejected candidate, counted by the planner), never a silent
    minimum."""
    model = kinorrt.load_model("spring_mass_2d", backend="serialized")
    rng = np.random.default_rng(5)
    x0, tg = pairs(model, "fixed", "nominal", 2, rng)
    p = dict(model.manifest["model"]["walk"]["fixed"])
    probe = model._call.fns["fixed_probe"]

    def f(t, k=0):
        J, g, *rest = probe(x0[k], tg[k], t)
        return (float(J), float(g), *(np.asarray(v, float).reshape(-1) for v in rest))
    assert walk.walk(f, x0[0], p, tg[0])[1] is True
    p["max_probes"] = 5
    assert walk.walk(f, x0[0], p, tg[0])[1] is False
    model._call.walks = {"fixed": p, "pff": model._call.walks["pff"]}
    try:
        got = model.steer("fixed", x0, tg)
    finally:
        model._call.walks = dict(model.manifest["model"]["walk"])
    assert np.isnan(got.cost).all() and np.isfinite(got.tf).all()


# random small models of every class: stable, oscillating, mixed (integrator with
# oscillation or damping), with drift; unstable ones with the certified search forced
CLASSES = {
    "oscillating": lambda w, z: [[0, 1], [-w * w, 0]],
    "stable": lambda w, z: [[0, 1], [-w * w, -z]],
    "mixed": lambda w, z: [[0, 1, 0], [0, 0, 1], [0, -w * w, -z]],
    "unstable": lambda w, z: [[0, 1], [w * w, -z]],
}


def _random_model(tmp_path, cls, w, z, drift, monkeypatch):
    from kinorrt.codegen import walk as cwalk
    from kinorrt.codegen.api import generate_model
    A = CLASSES[cls](w, z)
    n = len(A)
    B = [[0]] * (n - 1) + [[1]]
    c = [0] * (n - 1) + [drift]
    if cls == "unstable":
        monkeypatch.setattr(cwalk, "CERTIFY_UNSTABLE", True)
    name = f"rnd_{cls}_{str(w).replace('.', 'p')}_{str(z).replace('.', 'p')}"
    folder = generate_model(name, A, B, [[1]], sampled=[0], c=c, out=tmp_path / name)
    return str(folder)


def _check_class(tmp_path, monkeypatch, cls, w, z, drift, count=6):
    folder = _random_model(tmp_path, cls, w, z, drift, monkeypatch)
    model = kinorrt.load_model(folder)
    for kind in model.kinds:
        assert model.manifest["model"]["walk"][kind]["method"] == "certified"
        check_global(folder, kind, "nominal", count, seed=11)
        check_global(folder, kind, "nearby", count, seed=12)


def test_certificate_on_a_mixed_model_with_drift(tmp_path, monkeypatch):
    """A 3-state model (integrator, damped oscillation, drift) the generator never saw: the
    certified search finds the dense reference's global minimum."""
    _check_class(tmp_path, monkeypatch, "mixed", 1.5, 0.25, 0.5)


@pytest.mark.slow
@settings(max_examples=8, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cls=st.sampled_from(sorted(CLASSES)), w=st.sampled_from([0.5, 1.0, 2.0, 3.0]),
       z=st.sampled_from([0.1, 0.5, 2.0]), drift=st.sampled_from([0.0, 0.25, -1.0]))
def test_certificate_property_on_random_models(tmp_path_factory, monkeypatch, cls, w, z,
                                               drift):
    """Property: on random stable / oscillating / mixed / unstable small models the
    certified search returns the dense reference's global minimum (no wrong minima)."""
    _check_class(tmp_path_factory.mktemp(cls), monkeypatch, cls, w, z, drift)


def test_reference_is_independent_of_the_table():
    """(sanity) the reference shares no code with the walk: its cost at a grid time agrees
    with the table probe's."""
    model = kinorrt.load_model("spring_mass_2d", backend="serialized")
    ref = NumericModel.of(model)
    p = model.manifest["model"]["walk"]["pff"]
    tab = walk._Table(p["tab"], p["n"])
    rng = np.random.default_rng(9)
    x0, tg = pairs(model, "pff", "nominal", 2, rng)
    A, BRB, c = (np.asarray(p[k]) for k in ("A", "BRB", "c"))
    j = tab.ng // 2
    for i in range(2):
        got = tab.probe(j, x0[i], tg[i], A @ x0[i] + c, BRB)[0]
        want = ref.costs("pff", x0[i:i + 1], tg[i:i + 1], np.array([tab.grid[j]]))[0, 0]
        assert abs(got - want) <= 1e-9 * want


def test_rounding_of_a_vanishing_costate_does_not_certify_a_long_reach():
    """Regression: at the table's last time the drag model's costate p0 lies (to rounding) in
    the null space of A^T, so the remainder M computed from it was 0 and that anchor
    'certified' 140 time units to its left, over e^{0.5 s} growth; the bound now allows for
    the probe's rounding (codegen/walk.py PROBE_REL) and the three pairs of the 1000-pair
    sweep it broke get the reference's minimum."""
    model = kinorrt.load_model("double_integrator_drag_2d")
    ref = NumericModel.of(model)
    x0, tg = pairs(model, "fixed", "scaled_1e3", 1000, np.random.default_rng(2026))
    sel = [14, 174, 329]
    got = model.steer("fixed", x0[sel], tg[sel])
    _, best = ref.brute_force("fixed", x0[sel], tg[sel])
    assert np.all(got.cost <= best * (1 + 1e-6)), (got.cost, best)


def test_jordan_size_counts_a_block_as_large_as_the_model():
    """Regression: the index of an eigenvalue whose Jordan block fills the whole model (a
    critically damped pair) was counted one short, so the growth bound beyond the sampled
    range (codegen/walk_tables.py) lacked its polynomial factor and fell below
    ||e^{A tau}|| there (1090 against 1170 at tau = 1170 for a 2x2 block)."""
    import scipy.linalg as sl
    from kinorrt.codegen.walk_tables import KMIN, _jordan_size, growth_table
    assert _jordan_size(np.array([[0, 1], [0, 0.0]])) == 2
    assert _jordan_size(np.array([[-1, 1], [0, -1.0]])) == 2
    assert _jordan_size(np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0.0]])) == 3
    assert _jordan_size(np.array([[0, 1], [-4, 0.0]])) == 1
    A = np.array([[0, 1], [0, 0.0]])
    N = growth_table(A, 1e4)
    for k in range(49, 53):                        # h = 512 ... 4096, past the sampled range
        h = 2.0 ** (k + KMIN)
        assert np.linalg.norm(sl.expm(A * h), 2) <= N[k]


@pytest.mark.parametrize("A", [np.array([[0, 1, 0], [0, -1, 0], [0, 1, -2.0]]),      # lag3
                               np.array([[0, 1], [-4, 0.0]]),                       # oscillator
                               np.array([[0, 1], [0, 0.0]])])                       # Jordan
def test_growth_table_per_side_bounds_each_direction(A):
    """growth_sides (codegen/walk_tables.py): N_l bounds ||e^{-A tau}||, N_r ||e^{A tau}||
    for 0 <= tau <= h (sampled off the tables' own sampling grid), neither exceeds the
    two-sided growth_table by more than its sampling margin, and for the stable lag chain
    N_r stays bounded at long h while N_l grows like e^{2 h} (no bound past h ~ 350)."""
    import scipy.linalg as sl
    from kinorrt.codegen.walk_tables import KMIN, growth_sides, growth_table
    t_cap = 1e4
    left, right, both = growth_sides(A, t_cap) + (growth_table(A, t_cap),)
    rng = np.random.default_rng(3)
    for k in range(30, 52):                        # h = 2^-10 ... 2^11
        h = 2.0 ** (k + KMIN)
        for tau in rng.uniform(0, h, 6):
            assert np.linalg.norm(sl.expm(A * tau), 2) <= right[k]
            if left[k] < 1e300:
                assert np.linalg.norm(sl.expm(-A * tau), 2) <= left[k]
        assert max(left[k], right[k]) <= both[k] * (1 + 1e-9)
    if A.shape[0] == 3:
        assert right[51] < 50 and not np.isfinite(left[51])
