"""Gaps found on a user's models (tests/user_specs.py) in the certified tf search
(codegen/walk*.py): open ones are strict xfails, so that a fix shows up as an XPASS to be
turned into a plain test; fixed ones are plain tests."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import kinorrt
from kinorrt.codegen.pipeline import generate_files
from user_specs import SPECS


def test_generating_a_stable_lag_chain_warns_nothing(tmp_path):
    """The growth bound beyond the sampled range overflowed in numpy (a RuntimeWarning
    printed while generating the lag chain, whose backward growth is e^{2 tau})."""
    spec = tmp_path / "lag3.toml"
    spec.write_text(SPECS["lag3"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        generate_files(spec)


@pytest.mark.xfail(strict=True, reason="gap: the certified search of the stable lag chain "
                   "lag3 stops at its limits (NaN cost, a rejected candidate) for moves of "
                   "a few hundred units (optimal tf ~ 1e3 - 5e4; 39 of 40 pairs of the "
                   "sweep's scaled_1e3 regime)")
def test_lag_chain_steers_long_moves(user_models):
    model = kinorrt.load_model(user_models("lag3").folder)
    rng = np.random.default_rng(1)
    x0, x1 = rng.uniform(-1, 1, (5, 3)) * 300, rng.uniform(-1, 1, (5, 3)) * 300
    assert not np.isnan(model.steer("fixed", x0, x1).cost).any()
