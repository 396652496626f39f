"""The single integrator (Dynobench integrator1_2d_v0): closed forms against the analytic ones.

x' = u, R = 4 I: the fixed-final-state cost is c(t) = t + 4 |d|^2 / t (d = target - x0),
minimised at t* = 2 |d| with c* = 4 |d|, i.e. at speed 1/2 (Dynobench's max_vel); the control
is constant, u = d / t. With x2 empty PFF is "fixed"."""
import numpy as np
import pytest

import kinorrt


@pytest.fixture(scope="module")
def model():
    return kinorrt.load_model("single_integrator_2d")


def test_partition_and_kinds(model):
    assert (model.n, model.m, model.nilpotent) == (2, 2, True)
    assert model.sampled.tolist() == [0, 1] and model.free.tolist() == []


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_optimum_is_analytic(model, kind):
    rng = np.random.default_rng(3)
    x0, tg = rng.uniform(-5, 5, (50, 2)), rng.uniform(-5, 5, (50, 2))
    b = model.steer(kind, x0, tg)
    d = np.linalg.norm(tg - x0, axis=1)
    assert np.allclose(b.tf, 2 * d, rtol=1e-9) and np.allclose(b.cost, 4 * d, rtol=1e-9)
    assert np.allclose(b.xf, tg, atol=1e-12)
    tf = rng.uniform(0.1, 10, 50)
    at = model.cost_at(kind, x0, tg, tf)
    assert np.allclose(at.cost, tf + 4 * d ** 2 / tf, rtol=1e-9)


def test_trajectory_is_a_straight_constant_speed_line(model):
    x0, tg = np.array([0.2, 0.2]), np.array([0.3, 0.9])
    b = model.steer("fixed", x0[None], tg[None])
    t = np.linspace(0, b.tf[0], 7)
    x, u = model.trajectory(x0, b.lam[0], b.tf[0], t)
    assert np.allclose(x, x0 + np.outer(t / b.tf[0], tg - x0), atol=1e-12)
    assert np.allclose(u, (tg - x0) / b.tf[0], atol=1e-12)
