"""Planner settings a problem does not give are scaled to its domain, and it is said."""
import logging

import pytest

from kinorrt.problem.load import load_problem

SMALL = """model = "double_integrator_2d"
start = [0.2, 0.2, 0, 0]
[domain]
lower = [0, 0]
upper = [3, 1.2]
[goal]
state = [2.8, 1.0, 0, 0]
tolerance = 0.05
[sampling]
lower = [-1, -1]
upper = [1, 1]
"""


def test_defaults_scale_with_the_largest_domain_edge(tmp_path, caplog):
    (tmp_path / "small.toml").write_text(SMALL)
    with caplog.at_level(logging.INFO, logger="kinorrt.problem"):
        p = load_problem(tmp_path / "small.toml")
    assert (p.planner.step, p.planner.radius, p.planner.gamma) == pytest.approx((0.6, 0.45, 9))
    assert "step/radius/gamma not given: scaled to the domain (largest edge 3)" in caplog.text
    (tmp_path / "given.toml").write_text(SMALL + "[planner]\nstep = 1.0\n")
    g = load_problem(tmp_path / "given.toml")
    assert g.planner.step == 1.0 and g.planner.radius == pytest.approx(0.45)


def test_bundled_twenty_wide_problems_keep_the_paper_numbers(caplog):
    with caplog.at_level(logging.INFO, logger="kinorrt.problem"):
        p = load_problem("di2d")
    assert (p.planner.step, p.planner.radius, p.planner.gamma) == (4.0, 3.0, 60.0)
    assert "scaled" not in caplog.text
