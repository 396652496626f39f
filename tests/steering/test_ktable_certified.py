"""The two halves of the K(t) table together: a table PROVEN by the generator
(codegen/ktable.py, ktable_cert.py) searched by the runtime (kinorrt/steering/ktable.py).

tests/steering/test_ktable.py checks the search on test-only tables (measured error times a
safety factor) and tests/codegen/test_ktable_gen.py the proof against the references; here the
certified table goes through `Model.steer` and every answer is held to the walk's certified
search: a certified pair's cost is the walk's global minimum to the search's EPS_REL, and a
pair the table does not certify comes back from the walk bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

import kinorrt.kernels  # noqa: F401  (registers the C passes of the table search)
from kinorrt.codegen import ktable as kt
from kinorrt.steering import artifacts, load_model
from kinorrt.steering.model import Model

import ktable_ref


@pytest.fixture(scope="module")
def drag(tmp_path_factory):
    """double_integrator_drag_2d (stable, drift-free) with a certified fixed table on [1, 64] s."""
    m = load_model("double_integrator_drag_2d")
    facts = kt.Facts(m.A, m.B, m.R, m.c, m.sampled, m.free, m.S)
    tab = kt.build(facts, "fixed", 1.0, 64.0)
    assert np.all(np.isfinite(tab["delta"]))
    folder = ktable_ref.folder_with(artifacts.GENERATED / "double_integrator_drag_2d",
                                    tmp_path_factory.mktemp("ktc") / "double_integrator_drag_2d",
                                    {"fixed": tab})
    return m, Model(folder)


@pytest.mark.parametrize("seed,box,reach", [(0, 20.0, 4.0), (1, 4.0, 2.0)])
def test_certified_table_agrees_with_the_walk(drag, seed, box, reach):
    m, mt = drag
    rng = np.random.default_rng(seed)
    K = 300
    x0 = rng.uniform(-1, 1, (K, m.n))
    x1 = rng.uniform(-1, 1, (K, m.n))
    x0[:, m.sampled] = rng.uniform(0, box, (K, len(m.sampled)))
    x1[:, m.sampled] = x0[:, m.sampled] + rng.uniform(-reach, reach, (K, len(m.sampled)))
    walk = m.steer("fixed", x0, x1)
    stats = {}
    name = mt._cost["fixed"]

    def cost(a, b, t):
        return mt._call(name, a.shape[0], [np.ascontiguousarray(a), np.ascontiguousarray(b),
                                           np.ascontiguousarray(t).reshape(-1, 1)])
    _, ok, _ = mt._ktables["fixed"].search(x0, x1, cost, stats)
    got = mt.steer("fixed", x0, x1)
    eps = mt._ktables["fixed"].eps       # the walk's eps_rel, from the manifest
    # not vacuous: the proven table serves some pairs (from t_lo = 1 s its left bound, the
    # dual bound of (0, t_lo], excludes the short times for only a few of them)
    assert ok.sum() >= 10, stats
    # certified: the walk's global minimum within the guarantee (eps_rel), never a worse local one
    assert np.all(got.cost[ok] <= walk.cost[ok] * (1 + eps))
    assert np.all(got.cost[ok] >= walk.cost[ok] * (1 - eps))
    # not certified: the walk's answer, bit for bit
    assert np.array_equal(got.tf[~ok], walk.tf[~ok])
    assert np.array_equal(got.cost[~ok], walk.cost[~ok])
