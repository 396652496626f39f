"""Non-nilpotent steering (codegen/modal.py, codegen/walk.py) against 250-digit arithmetic,
the serialized fallback's walk against the compiled one, and the sound reference itself."""
import mpmath as mp
import numpy as np
import pytest

import kinorrt
from reference import NumericModel
from regimes import pairs

NEW = ["cartpole_upright", "spring_mass_2d", "clohessy_wiltshire", "double_integrator_drag_2d"]


def _mp_cost(model, kind, x0, tg, t):
    """Cost by a 250-digit Van Loan exponential (no cancellation survives 250 digits for
    |A| t < 300)."""
    n = model.n
    with mp.workdps(250):
        BRB = model.B @ np.linalg.solve(model.R, model.B.T)
        M = mp.zeros(2 * n + 1, 2 * n + 1)
        for i in range(n):
            for j in range(n):
                M[i, j], M[i, n + j], M[n + i, n + j] = model.A[i, j], BRB[i, j], -model.A[j, i]
            M[i, 2 * n] = model.c[i]
        E = mp.expm(M * t)
        phi = E[:n, :n]
        W = mp.inverse(E[:n, n:2 * n] * phi.T)
        xbar = phi * mp.matrix(list(x0)) + E[:n, 2 * n]
        if kind == "fixed":
            d = mp.matrix(list(tg)) - xbar
            return float(t + (d.T * W * d)[0])
        i1, i2 = [int(v) for v in model.sampled], [int(v) for v in model.free]
        S = model.S if kind == "pffs" else np.zeros((len(i2),) * 2)
        W22 = mp.matrix([[W[a, b] for b in i2] for a in i2])
        W21 = mp.matrix([[W[a, b] for b in i1] for a in i2])
        e1 = mp.matrix([tg[k] - xbar[a] for k, a in enumerate(i1)])
        Sm = mp.matrix(S.tolist())
        x2 = mp.lu_solve(2 * W22 + Sm, 2 * W22 * mp.matrix([xbar[a] for a in i2]) - 2 * W21 * e1)
        e = mp.zeros(n, 1)
        for k, a in enumerate(i1):
            e[a] = e1[k]
        for k, a in enumerate(i2):
            e[a] = x2[k] - xbar[a]
        return float(t + (e.T * W * e)[0] + 0.5 * (x2.T * Sm * x2)[0])


@pytest.mark.parametrize("name", NEW)
def test_cost_at_matches_250_digits(name):
    """The compiled cost at t up to 40 (e^{4.65 t} ~ 1e80 for the cart-pole) agrees with
    250-digit arithmetic; the issue's closed form gave -4836 where the cost is 184."""
    model = kinorrt.load_model(name)
    rng = np.random.default_rng(11)
    for kind in model.kinds:
        x0, tg = pairs(model, kind, "nominal", 3, rng)
        for t in (0.5, 3.0, 12.0, 40.0):
            got = model.cost_at(kind, x0, tg, np.full(3, t)).cost
            want = np.array([_mp_cost(model, kind, x0[i], tg[i], t) for i in range(3)])
            assert np.all(np.abs(got - want) <= 1e-10 * want), (kind, t, got, want)


@pytest.mark.parametrize("name", ["cartpole_upright", "spring_mass_2d"])
def test_reference_matches_250_digits(name):
    model = kinorrt.load_model(name)
    ref = NumericModel.of(model)
    rng = np.random.default_rng(12)
    for kind in model.kinds:
        x0, tg = pairs(model, kind, "nominal", 3, rng)
        for t in (0.3, 5.0, 30.0):
            got = ref.costs(kind, x0, tg, np.array([t]))[:, 0]
            want = np.array([_mp_cost(model, kind, x0[i], tg[i], t) for i in range(3)])
            assert np.all(np.abs(got - want) <= 1e-10 * want)


def test_serialized_walk_matches_compiled():
    comp = kinorrt.load_model("cartpole_upright")
    ser = kinorrt.load_model("cartpole_upright", backend="serialized")
    rng = np.random.default_rng(4)
    x0, tg = pairs(comp, "pff", "nearby", 2, rng)
    a, b = comp.steer("pff", x0, tg), ser.steer("pff", x0, tg)
    # the cost is flat at its minimum: tf agrees to the stopping tolerance, the cost tightly
    assert np.allclose(a.tf, b.tf, rtol=1e-7) and np.allclose(a.cost, b.cost, rtol=1e-12)


@pytest.mark.parametrize("name", NEW)
def test_trajectory_reaches_the_target(name):
    """traj(x0, lam, tf, s) integrates to the edge's final state and its control is the one
    of the cost: the edge found by steer is an actual solution."""
    from scipy.integrate import solve_ivp
    model = kinorrt.load_model(name)
    rng = np.random.default_rng(5)
    for kind in model.kinds:
        x0, tg = pairs(model, kind, "nearby", 3, rng)
        x0, tg = x0 * 0.2, tg * 0.2                   # short edges (cart-pole: tf < 1.7)
        b = model.steer(kind, x0, tg)
        for i in range(3):
            tf = float(b.tf[i])
            x, _ = model.trajectory(x0[i], b.lam[i], tf, [tf])
            if 2 * model.unstable_rate * tf > 16:
                assert np.all(np.isnan(x))       # refused: rounding would grow past 1e-9
                continue
            assert np.allclose(x[0], b.xf[i], rtol=1e-7, atol=1e-7)
            u = lambda s: model.trajectory(x0[i], b.lam[i], tf, [s])[1][0]
            f = lambda s, y: np.append(model.A @ y[:-1] + model.B @ u(s) + model.c,
                                       1 + u(s) @ model.R @ u(s))
            sol = solve_ivp(f, (0, tf), np.append(x0[i], 0.0), rtol=1e-10, atol=1e-10)
            assert np.allclose(sol.y[:-1, -1], b.xf[i], rtol=1e-6, atol=1e-6)
            assert abs(sol.y[-1, -1] - b.running[i]) <= 1e-6 * b.running[i]


CERTIFIED = ["spring_mass_2d", "clohessy_wiltshire", "double_integrator_drag_2d"]


@pytest.mark.parametrize("name", CERTIFIED)
def test_certified_reach_is_above_threshold_by_the_reference(name):
    """What the certified search proves, checked against the independent reference: around
    an anchor b, every t within the reach the walk computes (kinorrt.steering.walk._reach)
    has reference cost >= the threshold it was computed for, on a dense grid."""
    from kinorrt.steering import walk as walk_mod
    model = kinorrt.load_model(name, backend="serialized")
    ref = NumericModel.of(model)
    rng = np.random.default_rng(21)
    for kind in model.kinds:
        p = model.manifest["model"]["walk"][kind]
        assert p["method"] == "certified"
        probe = model._call.fns[f"{kind}_probe"]
        x0, tg = pairs(model, kind, "nominal", 2, rng)
        A, BRB, c = (np.asarray(p[k]) for k in ("A", "BRB", "c"))
        for i in range(2):
            v0 = A @ x0[i] + c
            for b in (0.05, 3.0, 11.0):
                J, g, p0, p1, gam = (np.asarray(v, float).reshape(-1)
                                     for v in probe(x0[i], tg[i], b))
                Ap = A.T @ p0
                anc = (b, float(J[0]), float(g[0]), float(-2 * Ap @ (v0 + BRB @ p0)),
                       np.linalg.norm(p0), np.linalg.norm(Ap), np.linalg.norm(A.T @ Ap),
                       float(gam[0]), np.linalg.norm(p1), np.linalg.norm(A.T @ p1))
                for frac in (0.999, 0.9):       # thresholds below J(b)
                    thr = anc[1] * frac
                    rl = walk_mod._reach(anc, -1, b, thr, p, np.linalg.norm(v0))
                    rr = walk_mod._reach(anc, 1, 4 * b, thr, p, np.linalg.norm(v0))
                    assert rl > 0 and rr > 0
                    ts = np.linspace(b - rl, b + rr, 151)
                    ts = ts[ts > 1e-3 * b]
                    want = ref.costs(kind, x0[i:i + 1], tg[i:i + 1], ts)[0]
                    ok = np.isfinite(want)
                    assert np.all(want[ok] >= thr * (1 - 1e-9)), (kind, b, frac)


@pytest.mark.parametrize("name", ["spring_mass_2d", "double_integrator_drag_2d"])
def test_serialized_certified_search_matches_compiled(name):
    """The Python twin of the certified search (kinorrt.steering.walk) returns the compiled
    search's arrival time (same algorithm, same probes up to rounding)."""
    comp = kinorrt.load_model(name)
    ser = kinorrt.load_model(name, backend="serialized")
    rng = np.random.default_rng(8)
    for kind in comp.kinds:
        x0, tg = pairs(comp, kind, "nearby", 1, rng)
        a, b = comp.steer(kind, x0, tg), ser.steer(kind, x0, tg)
        assert np.allclose(a.cost, b.cost, rtol=1e-9)
        assert np.allclose(a.tf, b.tf, rtol=1e-6)
