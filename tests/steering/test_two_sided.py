"""Edges of models with unstable modes evaluated from both ends (codegen/expo.py traj_ends,
`Model.trajectory_ends`): exact at the ends at any e^{mu tf}, and equal to an independent
solution of the two-point boundary value problem (scipy solve_bvp on the state-costate
system, which is well posed for an unstable A) and to the closed loop integrated with
scipy (each stretch from the edge's own state under its control)."""
import numpy as np
import pytest
from scipy.integrate import solve_bvp, solve_ivp

import kinorrt
from kinorrt.errors import UsageError

MU = 4.65     # cartpole_upright's unstable rate


@pytest.fixture(scope="module")
def cartpole():
    return kinorrt.load_model("cartpole_upright")


def hamiltonian_bvp(model, x0, x1, tf):
    """x' = A x - 1/2 BRB lam + c, lam' = -A^T lam, x(0) = x0, x(tf) = x1 (scipy only)."""
    A, c, n = model.A, model.c, model.n
    BRB = model.B @ np.linalg.solve(model.R, model.B.T)
    H = np.block([[A, -0.5 * BRB], [np.zeros((n, n)), -A.T]])
    fun = lambda t, y: H @ y + np.concatenate([c, np.zeros(n)])[:, None]  # noqa: E731
    bc = lambda ya, yb: np.concatenate([ya[:n] - x0, yb[:n] - x1])          # noqa: E731
    t = np.linspace(0.0, tf, 200)
    sol = solve_bvp(fun, bc, t, np.zeros((2 * n, t.size)), tol=1e-8, max_nodes=100000)
    assert sol.success, sol.message
    return sol


@pytest.mark.parametrize("kind,tf", [("fixed", 0.7), ("fixed", 3.0), ("fixed", 6.0),
                                     ("pff", 4.0)])
def test_long_unstable_edges_reproduce_both_ends_and_the_bvp(cartpole, kind, tf):
    m = cartpole
    assert m.two_sided and 2 * MU * tf > 6
    rng = np.random.default_rng(int(tf * 10))
    x0 = rng.uniform(-1, 1, 4) * [2, 0.3, 1, 1]
    x1 = rng.uniform(-1, 1, 4) * [2, 0.3, 1, 1]
    target = x1 if kind == "fixed" else x1[m.sampled]
    b = m.cost_at(kind, x0, target, [tf])
    xf = b.xf[0]
    ts = np.linspace(0.0, tf, 61)
    x, u, mu = m.trajectory_ends(x0, xf, tf, ts)
    scale = max(1.0, np.abs(xf).max())
    assert np.abs(x[-1] - xf).max() <= 1e-9 * scale
    assert np.abs(x[0] - x0).max() <= 1e-9 * max(1.0, np.abs(x0).max())
    np.testing.assert_allclose(m.trajectory(x0, b.lam[0], tf, ts, x1=xf)[0], x, rtol=0, atol=0)
    ref = hamiltonian_bvp(m, x0, xf, tf)
    Y = ref.sol(ts)
    np.testing.assert_allclose(x, Y[:4].T, atol=1e-8 * scale)
    lam_scale = max(1.0, np.abs(Y[4:]).max())
    np.testing.assert_allclose(mu, Y[4:].T, atol=1e-8 * lam_scale)
    np.testing.assert_allclose(u[:, 0], -0.5 * (np.linalg.solve(m.R, m.B.T) @ Y[4:])[0],
                               atol=1e-8 * lam_scale)
    # the closed loop: each stretch of |A| h <= 1/2 from the edge's state under its control
    A, B, c = m.A, m.B, m.c
    uf = lambda s: m.trajectory_ends(x0, xf, tf, [s])[1][0]               # noqa: E731
    knots = np.linspace(0.0, tf, int(np.ceil(tf * 2 * MU)) + 1)
    X = m.trajectory_ends(x0, xf, tf, knots)[0]
    for k in range(len(knots) - 1):
        sol = solve_ivp(lambda s, y: A @ y + B @ uf(s) + c, (knots[k], knots[k + 1]), X[k],
                        rtol=1e-12, atol=1e-12)
        assert np.abs(sol.y[:, -1] - X[k + 1]).max() <= 1e-8 * scale


def test_forward_route_loses_what_the_two_sided_keeps(cartpole):
    """The costate route (traj from x0, lam) amplifies rounding by e^{2 mu tf}: at tf = 4
    (e^37) it misses x1 by orders of magnitude; the two-sided route does not."""
    m = cartpole
    x0, x1 = np.array([-1.0, 0.1, 0.0, 0.0]), np.array([1.0, -0.1, 0.2, 0.0])
    tf = 4.0
    b = m.cost_at("fixed", x0, x1, [tf])
    fwd = m._call("traj", 1, [x0[None], b.lam, np.array([[tf]]), np.array([[tf]])])[0][0]
    ends = m.trajectory_ends(x0, x1, tf, [tf])[0][0]
    assert np.abs(ends - x1).max() < 1e-12 and not np.abs(fwd - x1).max() < 1e-3
    assert np.isnan(m.trajectory(x0, b.lam[0], tf, [tf])[0]).all()   # no x1: refused


def test_models_without_unstable_modes_have_one_route():
    m = kinorrt.load_model("spring_mass_2d")
    assert not m.two_sided
    with pytest.raises(UsageError, match="no unstable"):
        m.trajectory_ends(np.zeros(4), np.ones(4), 1.0, [0.5])
    x0, x1 = np.zeros(4), np.array([1.0, 0.5, 0.0, 0.0])
    b = m.steer("fixed", x0, x1)
    np.testing.assert_array_equal(m.trajectory(x0, b.lam[0], b.tf[0], [0.3], x1=x1)[0],
                                  m.trajectory(x0, b.lam[0], b.tf[0], [0.3])[0])


def test_two_sided_is_an_optional_protocol_field(cartpole):
    """`protocol.two_sided`: the model's flag, False for a route without one (not refused);
    a route declaring it without trajectory_ends is a ProblemError naming the field."""
    from kinorrt.errors import ProblemError
    from kinorrt.steering.protocol import CLOSED_FORM_DEFAULTS, check_steering, two_sided
    assert two_sided(cartpole) and not two_sided(kinorrt.load_model("spring_mass_2d"))
    assert CLOSED_FORM_DEFAULTS == {"two_sided": False}

    class Route:                        # a user-written closed form without the flag
        n, m, sampled, free, kinds, R = 2, 1, [0], [1], ("fixed",), [[1.0]]
        A = B = c = nilpotent = steer = cost_at = trajectory = poly = None
    check_steering(Route())
    assert two_sided(Route()) is False

    class Claims(Route):
        two_sided = True
    with pytest.raises(ProblemError, match=r"model\.two_sided: .*trajectory_ends"):
        check_steering(Claims())
    Claims.trajectory_ends = lambda self, x0, x1, tf, t: None
    check_steering(Claims())


def test_cost_at_broadcasts_one_row_and_refuses_mismatched_rows():
    """One pair at many arrival times (a user's cost curve), many pairs at one time; rows
    that cannot broadcast are a UsageError naming the argument, not a numpy traceback."""
    m = kinorrt.load_model("double_integrator_drag_2d")
    x0, x1 = np.array([[10.0, 10, 0, 0]]), np.array([[11.0, 10, 0, 0]])
    ts = np.array([0.5, 1.0, 2.0, 4.0])
    curve = m.cost_at("fixed", x0, x1, ts)
    each = [m.cost_at("fixed", x0, x1, [t]).cost[0] for t in ts]
    np.testing.assert_array_equal(curve.cost, each)
    assert m.cost_at("fixed", np.repeat(x0, 3, 0), x1, 2.0).cost.shape == (3,)
    with pytest.raises(UsageError, match="x0: expected 1 or 3 rows"):
        m.cost_at("fixed", np.zeros((2, 4)), np.zeros((3, 4)), 1.0)
    with pytest.raises(UsageError, match="tf: expected arrival times"):
        m.cost_at("fixed", x0, x1, "soon")
    with pytest.raises(UsageError, match="target: expected 1 or 2 rows"):
        m.steer("fixed", np.zeros((2, 4)), np.zeros((3, 4)))
