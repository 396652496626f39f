"""Gaps found on a user's models (tests/user_specs.py) in the certified tf search
(codegen/walk*.py): open ones are strict xfails, so that a fix shows up as an XPASS to be
turned into a plain test; fixed ones are plain tests."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import kinorrt
from kinorrt.codegen.pipeline import generate_files
import sweep
from user_specs import SPECS


def test_generating_a_stable_lag_chain_warns_nothing(tmp_path):
    """The growth bound beyond the sampled range overflowed in numpy (a RuntimeWarning
    printed while generating the lag chain, whose backward growth is e^{2 tau})."""
    spec = tmp_path / "lag3.toml"
    spec.write_text(SPECS["lag3"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        generate_files(spec)


def test_lag_chain_steers_long_moves(user_models):
    """Moves of a few hundred units of the stable lag chain (optimal tf ~ 1e2 - 5e3): the
    search stopped at its limits (a NaN cost, 39 of 40 pairs of the scaled_1e3 regime) while
    the growth bound N(h) was two-sided (e^{2 h} backwards, even right of an anchor); with one
    table per side (codegen/walk_tables.py growth_sides) every pair is certified and is the
    reference's global minimum."""
    um = user_models("lag3")
    model = kinorrt.load_model(um.folder)
    rng = np.random.default_rng(1)
    x0, x1 = rng.uniform(-1, 1, (5, 3)) * 300, rng.uniform(-1, 1, (5, 3)) * 300
    assert not np.isnan(model.steer("fixed", x0, x1).cost).any()
    for kind in model.kinds:
        s = sweep.run(str(um.folder), kind, "scaled_1e3", 20, seed=5)
        assert not np.isnan(s.got.cost).any(), (kind, int(np.isnan(s.got.cost).sum()))
        assert s.cost_err <= 1e-8, (kind, s.cost_err)
        assert s.wrong.size == 0, (kind, s.got.cost[s.wrong[:3]], s.best[s.wrong[:3]])
        assert np.median(s.got.tf) > 100.0      # the long moves this is about


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="gap: mixed8's oscillating axes make ~1e3 local minima "
                   "within 0.1% of the best over tf in [1e3, 2e4] (scaled_1e3); beyond the "
                   "table grid (t < 78) each anchor is an exact probe and 3 of these 10 pairs "
                   "reach MAX_PROBES (a NaN cost; 9 of 10 with the two-sided growth table)")
def test_mixed_chain_steers_long_moves(user_models):
    s = sweep.run(str(user_models("mixed8").folder), "fixed", "scaled_1e3", 10, seed=5)
    assert not np.isnan(s.got.cost).any(), int(np.isnan(s.got.cost).sum())
