"""A control engineer's own models, none of them in the repo: written as TOML specs, generated
with `kinorrt codegen`'s pipeline into a temporary folder, planned on a problem file that
names the generated folder, and every returned edge checked independently
(tests/independent.py). Specs a double-precision closed form cannot serve are refused with
a SpecError naming the field."""
from __future__ import annotations

import numpy as np
import pytest

from kinorrt.cli.main import main
from kinorrt.codegen.pipeline import generate
from kinorrt.errors import SpecError
from kinorrt.planners.core import Budget, make_planner
from kinorrt.problem.load import load_problem
from kinorrt.steering.model import load_model
from independent import check_path

# x'' = -k (x - 10) - c x' + u per axis: a damped oscillator whose equilibrium, the middle of
# the world, comes from the drift c
DAMPED = """name = "damped_osc_2d"
state = ["px", "py", "vx", "vy"]
input = ["ax", "ay"]
A = [[0, 0, 1, 0], [0, 0, 0, 1], ["-k", 0, "-c", 0], [0, "-k", 0, "-c"]]
B = [[0, 0], [0, 0], [1, 0], [0, 1]]
c = [0, 0, "10*k", "10*k"]
R = [[1, 0], [0, 1]]
sampled = ["px", "py"]
free = ["vx", "vy"]
[constants]
k = 0.5
c = 0.3
"""
DAMPED_PROBLEM = """model = "{folder}"
start = [2, 2, 0, 0]
robot_radius = 0.1
[domain]
lower = [0, 0]
upper = [20, 20]
[[obstacles]]
type = "sphere"
center = [6, 6]
radius = 3
[[obstacles]]
type = "sphere"
center = [15, 14]
radius = 3
[[obstacles]]
type = "box"
lo = [13, 3]
hi = [17, 7]
[goal]
state = [18, 18, 0, 0]
tolerance = 0.3
[sampling]
lower = [-3, -3]
upper = [3, 3]
"""
# a torque pendulum about upright (unstable, rate sqrt(g/l)), planned in its phase plane
# around a disc of slow states near upright, with a torque limit
PENDULUM = """name = "pendulum_upright"
state = ["th", "om"]
input = ["tau"]
A = [[0, 1], ["g/l", 0]]
B = [[0], ["1/(m*l**2)"]]
R = [[0.5]]
sampled = ["th"]
free = ["om"]
[constants]
g = 9.81
l = 1
m = 1
"""
PENDULUM_PROBLEM = """model = "{folder}"
start = [-0.8, 0]
position = ["th", "om"]
[domain]
lower = [-1.0, -3.0]
upper = [1.0, 3.0]
[[obstacles]]
type = "sphere"
center = [0, 0]
radius = 0.4
[goal]
state = [0.8, 0]
tolerance = 0.05
[bounds]
input_lower = [-20]
input_upper = [20]
"""
# 6 states: a damped axis, an oscillating one (equilibrium 5 by the drift) and a free one
# under gravity drift
MIXED = """name = "mixed6"
state = ["x", "y", "z", "vx", "vy", "vz"]
input = ["ax", "ay", "az"]
A = [[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1],[0,0,0,-0.4,0,0],[0,-1.5,0,0,0,0],[0,0,0,0,0,0]]
B = [[0,0,0],[0,0,0],[0,0,0],[1,0,0],[0,1,0],[0,0,1]]
c = [0, 0, 0, 0, 7.5, -0.5]
R = [[1,0,0],[0,2,0],[0,0,1]]
sampled = ["x", "y", "z"]
free = ["vx", "vy", "vz"]
"""
MIXED_PROBLEM = """model = "{folder}"
start = [1, 1, 1, 0, 0, 0]
[domain]
lower = [0, 0, 0]
upper = [10, 10, 10]
[[obstacles]]
type = "sphere"
center = [5, 5, 5]
radius = 2
[goal]
state = [9, 9, 9, 0, 0, 0]
tolerance = 0.3
[sampling]
lower = [-2, -2, -2]
upper = [2, 2, 2]
"""

CASES = {"damped": (DAMPED, DAMPED_PROBLEM, 200, 1),
         "pendulum": (PENDULUM, PENDULUM_PROBLEM, 150, 1),
         "mixed6": (MIXED, MIXED_PROBLEM, 200, 1)}


def _setup(tmp_path, spec, problem_text):
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(spec)
    _, folder = generate(spec_path, tmp_path / "model")
    prob_path = tmp_path / "problem.toml"
    prob_path.write_text(problem_text.format(folder=folder))
    problem = load_problem(prob_path)
    return problem, load_model(problem.model)


@pytest.mark.parametrize("name", ["damped", "pendulum", "mixed6"])
def test_user_model_generated_planned_and_independently_valid(name, tmp_path):
    spec, problem_text, nodes, seed = CASES[name]
    problem, model = _setup(tmp_path, spec, problem_text)
    assert not model.nilpotent
    res = make_planner("kino", model, problem, np.random.default_rng(seed)).solve(
        Budget(nodes=nodes))
    check_path(problem, model, res)


def test_user_model_through_the_command_line(tmp_path, capsys):
    """kinorrt codegen then kinorrt plan on the files, as a user runs them."""
    (tmp_path / "spec.toml").write_text(DAMPED)
    assert main(["codegen", str(tmp_path / "spec.toml"), "--out", str(tmp_path / "m")]) == 0
    (tmp_path / "p.toml").write_text(DAMPED_PROBLEM.format(folder=tmp_path / "m"))
    out = tmp_path / "traj.json"
    assert main(["plan", str(tmp_path / "p.toml"), "--nodes", "150", "--seed", "1",
                 "--out", str(out), "--quiet"]) == 0
    assert out.exists()


NEARLY_UNCONTROLLABLE = """name = "lags"
state = ["p", "q"]
input = ["a"]
A = [[-1, 1e-52], [0, -1.001]]
B = [[1], [1]]
R = [[1e-23]]
sampled = ["p"]
free = ["q"]
"""


def test_nearly_uncontrollable_spec_is_refused_naming_the_fields(tmp_path):
    """Two lags driven alike: controllable exactly, well conditioned at t_ref, but the
    Gramian is singular in doubles at the times R = 1e-23 makes moves take."""
    path = tmp_path / "lags.toml"
    path.write_text(NEARLY_UNCONTROLLABLE)
    with pytest.raises(SpecError, match=r"^A, B: the Gramian at t = .* nearly uncontrollable"):
        generate(path, tmp_path / "out")
    # the same pair with a plain R is served
    path.write_text(NEARLY_UNCONTROLLABLE.replace("1e-23", "1").replace("1e-52", "1"))
    generate(path, tmp_path / "out")
