"""Small-tf accuracy of the non-nilpotent closed form (`kinorrt.codegen.graded`): cost, dc/dt,
costate and final state against 60+-digit mpmath (`tests.reference.mp_solve`) from tf = 1e-6
to the modal range, on the bundled non-nilpotent models and on models generated here that
are not in the repository (their coordinates mix the controllability levels: a rotated
upright pendulum, a 2-input unstable model with off-diagonal R, an oscillator with drift,
a damped chain).

Inputs (well conditioned, so the figure is the closed form's): x0 = 0 or x0 and the target
O(1) apart (no cancellation in x1 - e^{At} x0), exactly representable floats. The default run
(a few seconds) alternates the two pairs over the times, checks dc/dt at DC_TIMES and takes
one user model; the slow variants check every pair, dc/dt everywhere and all user models."""
from __future__ import annotations

import numpy as np
import pytest

import kinorrt
from kinorrt.codegen.api import generate_model
from tests.reference import mp_edge, mp_solve

BUNDLED = ["cartpole_upright", "cartpole_nonlinear", "spring_mass_2d", "clohessy_wiltshire",
           "double_integrator_drag_2d"]
TIMES = [1e-6, 1e-4, 3e-3, 0.03, 0.3, 3.0]
DC_TIMES = (1e-6, 3e-3, 0.3)
DEFAULT_USER = "u_unstable2"
TOL = 1e-8
EDGE_MODEL = "cartpole_upright"


def _rot(n, seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((n, n)))
    return q


def _user_models():
    g, l = 9.81, 0.5
    # upright pendulum (theta, omega), rotated: both states carry both levels
    Q = _rot(2, 1)
    A = Q @ np.array([[0, 1], [g / l, 0]]) @ Q.T
    B = Q @ np.array([[0], [4.0]])
    yield "u_pendulum", dict(A=A, B=B, R=[[1.0]], sampled=[0])
    # two unstable, coupled axes with two inputs and an off-diagonal R
    Q = _rot(4, 2)
    A0 = np.array([[0, 1, 0, 0], [6.0, 0, 1.0, 0], [0, 0, 0, 1], [0.5, 0, 3.0, 0]])
    B0 = np.array([[0, 0], [1.0, 0.3], [0, 0], [-0.2, 2.0]])
    yield "u_unstable2", dict(A=Q @ A0 @ Q.T, B=Q @ B0, R=[[2.0, 0.5], [0.5, 1.0]],
                              sampled=[0, 1])
    # an oscillator with drift beside a free axis
    Q = _rot(3, 3)
    A0 = np.array([[0, 1, 0], [-4.0, 0, 0.5], [0, 0, 0]])
    B0 = np.array([[0], [1.0], [0.7]])
    yield "u_osc_drift", dict(A=Q @ A0 @ Q.T, B=Q @ B0, R=[[0.5]], sampled=[0, 1],
                              c=list(Q @ np.array([0.3, -0.5, 0.2])))
    # a damped chain of three
    Q = _rot(3, 4)
    A0 = np.array([[-0.1, 1, 0], [0, -0.2, 1], [0, 0, -0.5]])
    B0 = np.array([[0], [0], [2.0]])
    yield "u_damped_chain", dict(A=Q @ A0 @ Q.T, B=Q @ B0, R=[[1.0]], sampled=[0])


@pytest.fixture(scope="module")
def user_model(tmp_path_factory):
    """The user model of that name, generated on first use (module scope)."""
    root, cache = tmp_path_factory.mktemp("small_tf"), {}
    specs = dict(_user_models())

    def get(name):
        if name not in cache:
            kw = dict(specs[name])
            A, B, R, sampled = kw.pop("A"), kw.pop("B"), kw.pop("R"), kw.pop("sampled")
            cache[name] = kinorrt.load_model(generate_model(name, A, B, R, sampled=sampled,
                                                            out=root / name, **kw))
        return cache[name]
    return get


def _errors(model, kind, x0, tg, t, dcost):
    out = model._call(model._cost[kind], 1, [x0[None], tg[None], np.array([[t]])])
    cost, lam, xf, dc = (np.asarray(out[i], float).ravel() for i in (0, 3, 4, 5))
    ref = mp_solve(model, kind, x0, tg, t, dcost=dcost)
    rel = lambda a, w: float(np.max(np.abs(a - w)) / np.max(np.abs(w)))   # noqa: E731
    err = {"cost": rel(cost, ref[0]), "lam": rel(lam, ref[1]), "xf": rel(xf, ref[2])}
    if dcost:
        err["dcost"] = rel(dc, ref[3])
    # cost_at (the public route) is the same function
    got = model.cost_at(kind, x0[None], tg[None], np.array([t]))
    err["cost_at"] = rel(np.asarray(got.cost, float), ref[0])
    return err


def _check(model, label, full=False):
    """Both kinds at every TIMES: x0 = 0 and x0, target O(1) apart (full: both pairs at every
    time and dc/dt everywhere; else the pairs alternate and dc/dt is checked at DC_TIMES)."""
    rng = np.random.default_rng(7)
    mu = max(0.0, float(np.linalg.eigvals(np.asarray(model.A, float)).real.max()))
    worst = {}
    for kind in ("fixed", "pff"):
        nt = model.n if kind == "fixed" else len(model.sampled)
        for i, t in enumerate(TIMES):
            pairs = [(np.zeros(model.n), rng.standard_normal(nt)),
                     (rng.standard_normal(model.n), 3 + rng.standard_normal(nt))]
            if not full:
                pairs = [pairs[i % 2]]
            for x0, tg in pairs:
                for what, e in _errors(model, kind, x0, tg, t, full or t in DC_TIMES).items():
                    if what == "lam" and kind != "fixed" and mu * t > 2:
                        # the PFF costate of an unstable model decays like e^{-2 mu t} (1e-38
                        # at mu t = 44): the modal path has it to eps absolute, not relative
                        continue
                    worst[(kind, what)] = max(worst.get((kind, what), 0.0), e)
                    assert e <= TOL, f"{label} {kind} {what} at t = {t:g}: {e:.3g}"
    return worst


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_small_tf(name):
    """cost_at within 1e-8 of mpmath from tf = 1e-6 (issue 10 item 6), a few seconds."""
    _check(kinorrt.load_model(name), name)


@pytest.mark.slow
@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_small_tf_full(name):
    _check(kinorrt.load_model(name), name, full=True)


@pytest.mark.parametrize("name", [n if n == DEFAULT_USER else pytest.param(
    n, marks=pytest.mark.slow) for n, _ in _user_models()])
def test_user_model_small_tf(user_model, name):
    """Models generated here whose coordinates mix the controllability levels (the default
    run takes one: its generation is most of the cost)."""
    _check(user_model(name), name, full=name != DEFAULT_USER)


def test_traj_ends_small_tf():
    """The cart-pole's edge from both ends at small tf: it starts at x0 and ends at x1 (the
    costate recomputed from the graded blocks; before, the edge was NaN below tf ~ 5e-3)."""
    model = kinorrt.load_model(EDGE_MODEL)
    rng = np.random.default_rng(11)
    for tf in (1e-5, 1e-3, 0.05):
        x0, x1 = rng.standard_normal(4), rng.standard_normal(4)
        ts = np.linspace(0.0, tf, 9)
        x, u, _ = model.trajectory_ends(x0, x1, tf, ts)
        scale = np.abs(x).max()
        assert np.isfinite(x).all() and np.isfinite(u).all()
        assert np.abs(x[0] - x0).max() <= 1e-9 * scale
        assert np.abs(x[-1] - x1).max() <= 1e-9 * scale
        for j in (3, 6):
            assert np.abs(x[j] - mp_edge(model, x0, x1, tf, ts[j])).max() <= 1e-9 * scale


def test_table_rows_not_evaluable_are_nan():
    """The walk's table rows (codegen/walk_tables.py) of a model whose coordinates mix the
    levels: where G_rr is numerically singular (the smallest grid times) the row is NaN, a
    table probe that is not evaluable, and carries no cell bound (was: a LinAlgError during
    generation); the other rows hold W_r = G_rr^-1, positive definite."""
    from kinorrt.codegen import modal, walk_cells, walk_tables
    spec = dict(_user_models())["u_osc_drift"]
    A, B, R = (np.asarray(spec[k], float) for k in ("A", "B", "R"))
    c = np.asarray(spec["c"], float).reshape(-1, 1)
    sp = modal.build(A, B @ np.linalg.solve(R, B.T), c)
    tab = walk_tables.time_grid(A, sp.t_max * 0.999)
    rows = [0, 1, 2]
    tab["rows"], tab["table"] = rows, walk_tables.probe_tables(sp, "fixed", rows, tab["grid"])
    T = np.asarray(tab["table"])
    bad = ~np.isfinite(T).all(1)
    assert 0 < bad.sum() < 20 and np.isnan(T[bad]).all()
    assert np.asarray(tab["grid"])[bad].max() < 1e-3     # only at the smallest times
    for j in np.flatnonzero(~bad)[::50]:
        assert np.linalg.eigvalsh(T[j, -9:].reshape(3, 3)).min() > 0
    _, ntab_r = walk_tables.growth_sides(A, sp.t_max * 0.999)
    cells = walk_cells.cell_table(tab, 3, ntab_r)
    assert all(np.isinf(cells[j]).all() for j in np.flatnonzero(bad))
    assert all(np.isfinite(cells[j]).all() for j in np.flatnonzero(~bad)[::50])


def test_c_literals_keep_the_sign_of_infinity():
    """The generated C's table literals: +-inf and NaN stay what they are (a -inf written as
    HUGE_VAL would flip a lower bound into an upper one)."""
    from kinorrt.codegen.walk_c import _c_double
    assert (_c_double(np.inf), _c_double(-np.inf), _c_double(np.nan)) == \
        ("HUGE_VAL", "-HUGE_VAL", "NAN")
    assert float(_c_double(-1.5e-300)) == -1.5e-300
