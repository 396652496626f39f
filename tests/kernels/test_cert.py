"""kr_cert (`kinorrt.kernels.CertKernel`) against its numpy twin
(`kinorrt.world.linear.CertifiedSampling.valid`): the same decisions and counts on random
and near-tangent edges of the non-nilpotent models in worlds of spheres, boxes, polytopes and
bounds; every accepted edge valid on a dense independent evaluation (scipy's integrator of
the state-costate system, or for a model with unstable modes its two-sided closed form)."""
from collections import defaultdict

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import kinorrt
from kinorrt import kernels
from kinorrt.kernels import CertKernel
from kinorrt.planners.edges import ClosedFormEdges
from kinorrt.steering import artifacts
from kinorrt.world.geometry import Box, EdgeChecker, Sphere, World
from kinorrt.world.linear import CertifiedSampling
from kinorrt.world.polytope import Polytope

pytestmark = pytest.mark.skipif(artifacts.compiler() is None or not kernels.enabled(),
                                reason="no C compiler, or KINORRT_KERNELS=0")

MODELS = ("spring_mass_2d", "cartpole_upright", "clohessy_wiltshire",
          "double_integrator_drag_2d")
DENSE = 4001
HI = {"cartpole_upright": (4.0, 1.0)}     # the domain's half sizes (cart, pole angle)


def _hi(model):
    return np.array(HI.get(model.name, (10.0,) * len(model.sampled)))


def _world(rng, d, hi, robot):
    """The domain [-hi, hi] (the models' springs and orbits pull towards the origin) with
    spheres, boxes and in 2-D a polytope."""
    obs = [Sphere(rng.uniform(-0.6 * hi, 0.6 * hi), rng.uniform(0.03, 0.08) * hi[0])
           for _ in range(3)]
    for _ in range(2):
        lo = rng.uniform(-0.6 * hi, 0.5 * hi)
        obs.append(Box(lo, lo + rng.uniform(0.03, 0.1, d) * hi))
    if d == 2:
        c = rng.uniform(-0.5 * hi, 0.5 * hi)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 5))
        obs.append(Polytope.from_vertices(c + 0.08 * hi[0] * np.c_[np.cos(ang), np.sin(ang)]))
    return World(-hi, hi, obs, robot_radius=robot)


def _checker(world, model, bounds, scale=1.0):
    """A checker with no, state (non-position rows) or input bounds."""
    n, m, d = model.n, model.m, world.dim
    kw = {}
    if bounds == "state":
        v = np.full(n, np.inf)
        v[d:] = 1.5 * scale
        kw = dict(state_lower=-v, state_upper=v)
    elif bounds == "input":
        kw = dict(input_lower=np.full(m, -2.0 * scale), input_upper=np.full(m, 2.0 * scale))
    return EdgeChecker(world, np.arange(d), **kw)


def _edges(model, K, rng, hi):
    """Fixed-steered edges between random states (positions in [-hi, hi] / 2, the rest
    small), about 10% of the domain apart: (x0, lam, tf, x1) rows."""
    d = len(hi)
    x0, x1 = rng.uniform(-0.5, 0.5, (K, model.n)), rng.uniform(-0.5, 0.5, (K, model.n))
    x0[:, :d] = rng.uniform(-0.5 * hi, 0.5 * hi, (K, d))
    x1[:, :d] = x0[:, :d] + rng.normal(0, 0.1, (K, d)) * hi
    b = model.steer("fixed", x0, x1)
    return [(x0[i], b.lam[i], float(b.tf[i]), b.xf[i]) for i in range(K)
            if np.isfinite(b.tf[i]) and b.tf[i] > 0]


def _dense(model, edge):
    """States and controls of the edge at DENSE times, independently of kinorrt's
    evaluation: scipy's integrator of [x; mu]' = [A x - BRB mu / 2 + c; -A^T mu] from x0
    and mu(0) = e^{A^T tf} lam (scipy's expm), or, for a model with unstable modes (a
    forward integration would amplify its own error by e^{mu tf}), the model's two-sided
    closed form."""
    x0, lam, tf, x1 = edge
    t = np.linspace(0.0, tf, DENSE)
    if model.two_sided:
        X, U, _ = model.trajectory_ends(x0, x1, tf, t)
        return X, U
    A, B, c = model.A, model.B, model.c
    RB = np.linalg.solve(model.R, B.T)
    n = model.n

    def f(s, y):
        return np.concatenate([A @ y[:n] - 0.5 * B @ (RB @ y[n:]) + c, -A.T @ y[n:]])
    y0 = np.concatenate([x0, expm(A.T * tf) @ lam])
    sol = solve_ivp(f, (0.0, tf), y0, t_eval=t, rtol=1e-12, atol=1e-12, method="DOP853")
    X, mu = sol.y[:n].T, sol.y[n:].T
    return X, -0.5 * mu @ RB.T


def _truly_valid(checker, X, U) -> bool:
    """Validity at the dense samples against the checker's world and bounds (tolerances
    included)."""
    ok = bool(checker.world.points_free(X[:, checker.position]).all())
    if checker.state_lower is not None:
        ok &= bool(((X >= checker._slo) & (X <= checker._shi)).all())
    if checker.input_lower is not None:
        ok &= bool(((U >= checker.input_lower - 1e-9) & (U <= checker.input_upper + 1e-9)).all())
    return ok


def _compare(model, checker_of, edges):
    """Decide ``edges`` by the twin and the kernel on twin checkers; assert the same
    decisions and counts, and that accepted edges are valid densely. Returns the decisions."""
    twin, comp = checker_of(), checker_of()
    cs = CertifiedSampling(model.A, model.B, model.R, model.c, model.unstable_rate)
    kernel = CertKernel.for_model(comp, model, cs)
    assert kernel is not None
    out = []
    for e in edges:
        x0, lam, tf, x1 = e
        ev = (lambda t: model.trajectory_ends(x0, x1, tf, t)) if model.two_sided else None
        a = cs.valid(twin, x0, lam, tf, ev)
        b = kernel.valid(x0, lam, tf, x1)
        assert a == b, (model.name, tf)
        if a:
            X, U = _dense(model, e)
            assert _truly_valid(twin, X, U), (model.name, tf)
        out.append(a)
    assert dict(twin.counts) == dict(comp.counts)
    return np.array(out)


@pytest.mark.parametrize("name", MODELS)
def test_kernel_decides_random_edges_as_the_twin(name):
    model = kinorrt.load_model(name)
    rng = np.random.default_rng(3)
    d = len(model.sampled)
    hi = _hi(model)
    seen = defaultdict(int)
    for robot in (0.0, 0.3):
        world = _world(rng, d, hi, robot)
        for bounds in ("none", "state", "input"):
            edges = _edges(model, 40, rng, hi)
            ok = _compare(model, lambda: _checker(world, model, bounds), edges)
            seen["valid"] += int(ok.sum())
            seen["rejected"] += int((~ok).sum())
    assert seen["valid"] >= 10 and seen["rejected"] >= 10, dict(seen)


@pytest.mark.parametrize("name", MODELS)
def test_kernel_decides_near_tangent_edges_as_the_twin(name):
    """A sphere placed at clearance delta from a densely sampled edge (delta > 0: valid,
    may be rejected; delta < 0: the sample at the closest approach is inside, so the edge
    is invalid and must be rejected), and a state bound at delta above its largest value."""
    model = kinorrt.load_model(name)
    rng = np.random.default_rng(11)
    d = len(model.sampled)
    hi = _hi(model)
    edges = _edges(model, 12, rng, hi)
    deltas = (1e-2, 1e-4, 1e-7, -1e-7, -1e-4, -1e-2)
    for e in edges:
        X, U = _dense(model, e)
        P = X[:, :d]
        if not (np.abs(P) < 0.95 * hi).all():
            continue
        u = rng.normal(0, 1, d)
        c = P[len(P) // 2] + u / np.linalg.norm(u) * 0.1 * hi.min()
        dist = np.linalg.norm(P - c, axis=1).min()
        if dist < 0.02 * hi.min():
            continue
        for delta in deltas:
            world = World(-hi, hi, [Sphere(c, dist - delta)])
            ok = _compare(model, lambda: EdgeChecker(world, np.arange(d)), [e])
            if delta < 0:
                assert not ok[0]
        for delta in deltas:                   # a bound on the first non-position state
            v = np.full(model.n, np.inf)
            top = float(np.abs(X[:, d]).max())
            v[d] = top + delta
            if v[d] <= 0:
                continue
            world = World(-hi, hi, [])
            ok = _compare(model, lambda: EdgeChecker(world, np.arange(d), -v, v), [e])
            if delta < -1e-7:
                assert not ok[0]


def test_kernel_unavailable_when_switched_off(monkeypatch):
    model = kinorrt.load_model("spring_mass_2d")
    world = World(np.zeros(2), np.full(2, 10.0), [])
    checker = EdgeChecker(world, np.arange(2))
    cs = CertifiedSampling(model.A, model.B, model.R, model.c)
    monkeypatch.setenv("KINORRT_KERNELS", "0")
    assert CertKernel.for_model(checker, model, cs) is None
    monkeypatch.setenv("KINORRT_KERNELS", "1")
    assert CertKernel.for_model(checker, model, cs) is not None

    class Sub(EdgeChecker):
        pass
    assert CertKernel.for_model(Sub(world, np.arange(2)), model, cs) is None


@pytest.mark.parametrize("problem", ["spring_mass", "cartpole", "cw_rendezvous"])
def test_planner_grows_the_same_tree_with_and_without_the_kernel(monkeypatch, problem):
    from kinorrt.planners import make_planner
    from kinorrt.problem.load import load_problem
    from kinorrt.settings import Budget
    prob = load_problem(problem)
    model = kinorrt.load_model(prob.model)
    runs = []
    for flag in ("1", "0"):
        monkeypatch.setenv("KINORRT_KERNELS", flag)
        p = make_planner("kinodynamic", model, prob, np.random.default_rng(2))
        edges = p.edges if isinstance(getattr(p, "edges", None), ClosedFormEdges) else None
        runs.append((p, p.solve(Budget(nodes=40)), edges))
    (a, ra, ea), (b, rb, eb) = runs
    n = len(a.tree)
    assert n == len(b.tree)
    np.testing.assert_array_equal(a.tree.parent[:n], b.tree.parent[:n])
    np.testing.assert_array_equal(a.tree.states[:n], b.tree.states[:n])
    assert ra.cost == rb.cost and ra.counts == rb.counts
    assert a.checker.counts == b.checker.counts and a.checker.counts["checks"] > 40
    if ea is not None:
        assert ea._cert is not None and eb._cert is None


def test_kernel_refuses_forward_growth_as_the_twin():
    """Without the final state an edge of a model with unstable modes is evaluated forward:
    beyond TRAJ_GROWTH both reject it as unevaluable, below it both decide it alike."""
    from kinorrt.world.linear import TRAJ_GROWTH
    model = kinorrt.load_model("cartpole_upright")
    hi = _hi(model)
    edges = _edges(model, 40, np.random.default_rng(8), hi)
    world = World(-hi, hi, [])
    twin, comp = EdgeChecker(world, np.arange(2)), EdgeChecker(world, np.arange(2))
    cs = CertifiedSampling(model.A, model.B, model.R, model.c, model.unstable_rate)
    kernel = CertKernel.for_model(comp, model, cs)
    long = 0
    for x0, lam, tf, _ in edges:
        a, b = cs.valid(twin, x0, lam, tf), kernel.valid(x0, lam, tf, None)
        assert a == b
        if 2 * model.unstable_rate * tf > TRAJ_GROWTH:
            long += 1
            assert not a
    assert dict(twin.counts) == dict(comp.counts)
    assert 0 < twin.counts["rejected_unevaluable"] == long < len(edges)
