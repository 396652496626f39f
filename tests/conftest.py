"""Shared test setup. pytest puts this folder on sys.path, so the subfolders' tests import the
independent references (`reference`, `regimes`) by name.

Session fixtures for the bundled problems and models: `bundled(name)` gives a bundled
problem with its generated model, each read once per test session (problems are frozen and
models are stateless between calls, so sharing them cannot couple tests); `di2d` and `quad`
are the two most used, `di_model` the 2-D double integrator alone."""
from __future__ import annotations

from functools import lru_cache

import pytest

from kinorrt.problem.load import load_problem
from kinorrt.steering.model import load_model


@pytest.fixture(scope="session")
def bundled():
    """name -> (Problem, Model) of a bundled problem, loaded once per session."""
    @lru_cache(maxsize=None)
    def get(name: str):
        problem = load_problem(name)
        return problem, load_model(problem.model)
    return get


@pytest.fixture(scope="session")
def di2d(bundled):
    """(problem, model) of the bundled di2d (the paper's 2-D double integrator world)."""
    return bundled("di2d")


@pytest.fixture(scope="session")
def quad(bundled):
    """(problem, model) of the bundled quadrotor problem."""
    return bundled("quadrotor")


@pytest.fixture(scope="session")
def di_model():
    """The generated double_integrator_2d model."""
    return load_model("double_integrator_2d")
