"""Linear models a user brings (none of them in the repository) and a problem for each:
model specs as TOML text, problem files as templates naming the generated folder, and
`UserModels`, which generates them through ``kinorrt codegen`` (the CLI) into a temporary
folder once per test session (the `user_models` fixture of tests/conftest.py).

The class of issue 10: stable (damped), oscillating (a repeated frequency, a Jordan block),
unstable (upright pendulum, an unstable spiral, a saddle), mixed with drift, one input
driving several states, R with off-diagonal terms, a terminal penalty S, partitions whose
sampled part is not the positions, 2 to 8 states."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

SPECS = {
    # stable: an overdamped axis (poles -1, -2) and an underdamped one (-0.2 +- 2i), one
    # input coupled into both axes, R with off-diagonal terms, drift (equilibrium (5, 5))
    "damped4": """name = "damped4"
state = ["px", "py", "vx", "vy"]
input = ["ax", "ay"]
A = [[0, 0, 1, 0], [0, 0, 0, 1], [-2, 0, -3, 0], [0, -4, 0, -0.4]]
B = [[0, 0], [0, 0], [1, 0], [0.5, 1]]
c = [0, 0, 10, 20]
R = [[2, 0.5], [0.5, 1]]
sampled = ["px", "py"]
free = ["vx", "vy"]
""",
    # oscillating, 6 states: frequencies 1, 1 (a repeated pair +-i) and 2
    "osc6": """name = "osc6"
state = ["x", "y", "z", "vx", "vy", "vz"]
input = ["ax", "ay", "az"]
A = [[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1],[-1,0,0,0,0,0],[0,-1,0,0,0,0],[0,0,-4,0,0,0]]
B = [[0,0,0],[0,0,0],[0,0,0],[1,0,0],[0,1,0],[0,0,1]]
R = [[1,0,0],[0,1,0],[0,0,1]]
sampled = ["x", "y", "z"]
free = ["vx", "vy", "vz"]
""",
    # a Jordan block at +-i: two identical oscillators in series, one input driving all four
    # states (x'' = -x + y, y'' = -y + u)
    "jordan4": """name = "jordan4"
state = ["x", "y", "vx", "vy"]
input = ["u"]
A = [[0,0,1,0],[0,0,0,1],[-1,1,0,0],[0,-1,0,0]]
B = [[0],[0],[0],[1]]
R = [[1]]
sampled = ["x", "y"]
free = ["vx", "vy"]
""",
    # unstable spiral 0.1 +- i on both axes
    "spiral4": """name = "spiral4"
state = ["px", "py", "vx", "vy"]
input = ["ax", "ay"]
A = [[0,0,1,0],[0,0,0,1],[-1.01,0,0.2,0],[0,-1.01,0,0.2]]
B = [[0,0],[0,0],[1,0],[0,1]]
R = [[1,0],[0,1]]
sampled = ["px", "py"]
free = ["vx", "vy"]
""",
    # a real unstable pole (1.19) with a stable one (-1.69) on one axis, a double integrator
    # on the other
    "saddle4": """name = "saddle4"
state = ["px", "py", "vx", "vy"]
input = ["ax", "ay"]
A = [[0,0,1,0],[0,0,0,1],[2,0,-0.5,0],[0,0,0,0]]
B = [[0,0],[0,0],[1,0],[0,1]]
R = [[1,0],[0,1]]
sampled = ["px", "py"]
free = ["vx", "vy"]
""",
    # a torque pendulum about upright with friction (rate ~ 4.4)
    "pend2": """name = "pend2"
state = ["th", "om"]
input = ["tau"]
A = [[0, 1], ["g/l", "-b/(m*l**2)"]]
B = [[0], ["1/(m*l**2)"]]
R = [[0.2]]
sampled = ["th"]
free = ["om"]
[constants]
g = 9.81
l = 0.5
m = 0.3
b = 0.05
""",
    # a terminal penalty S on the free velocities (pffs), a damped axis and a free one
    # under a drift
    "penalty4": """name = "penalty4"
state = ["px", "py", "vx", "vy"]
input = ["ax", "ay"]
A = [[0,0,1,0],[0,0,0,1],[0,0,-0.5,0],[0,0,0,0]]
B = [[0,0],[0,0],[1,0],[0,1]]
c = [0, 0, 0, -1]
R = [[1,0],[0,1]]
S = [[4, 1], [1, 2]]
sampled = ["px", "py"]
free = ["vx", "vy"]
""",
    # 3 states, one input: a cart p with a velocity lag v and a lagged sensor state q; the
    # sampled part (p, q) is not a position-velocity split
    "lag3": """name = "lag3"
state = ["p", "v", "q"]
input = ["a"]
A = [[0,1,0],[0,-1,0],[0,1,-2]]
B = [[0],[1],[0]]
R = [[1]]
sampled = ["p", "q"]
free = ["v"]
""",
    # the spiral with a velocity sampled too: sampled (px, py, vx), free (vy)
    "partial4": """name = "partial4"
state = ["px", "py", "vx", "vy"]
input = ["ax", "ay"]
A = [[0,0,1,0],[0,0,0,1],[-1.01,0,0.2,0],[0,-1.01,0,0.2]]
B = [[0,0],[0,0],[1,0],[0,1]]
R = [[1,0],[0,1]]
sampled = ["px", "py", "vx"]
free = ["vy"]
""",
    # 8 states: damped, oscillating, damped oscillating and free axes, all with drift
    "mixed8": """name = "mixed8"
state = ["a", "b", "c", "d", "va", "vb", "vc", "vd"]
input = ["ua", "ub", "uc", "ud"]
A = [[0,0,0,0,1,0,0,0],[0,0,0,0,0,1,0,0],[0,0,0,0,0,0,1,0],[0,0,0,0,0,0,0,1],
     [0,0,0,0,-0.3,0,0,0],[0,-1,0,0,0,0,0,0],[0,0,-2,0,0,0,-0.5,0],[0,0,0,0,0,0,0,0]]
B = [[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,0],[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]
c = [0, 0, 0, 0, 1, 2, 4, -1]
R = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]
sampled = ["a", "b", "c", "d"]
free = ["va", "vb", "vc", "vd"]
""",
}

_SQUARE5 = """[domain]
lower = [-5, -5]
upper = [5, 5]
"""
PROBLEMS = {
    "damped4": """model = "{folder}"
start = [1, 1, 0, 0]
robot_radius = 0.1
[domain]
lower = [0, 0]
upper = [10, 10]
[[obstacles]]
type = "sphere"
center = [3, 7]
radius = 1.2
[[obstacles]]
type = "box"
lo = [6, 2]
hi = [8, 4]
[goal]
state = [9, 9, 0, 0]
tolerance = 0.3
[sampling]
lower = [-3, -3]
upper = [3, 3]
[bounds]
state_lower = ["-inf", "-inf", -12, -12]
state_upper = ["inf", "inf", 12, 12]
input_lower = [-60, -60]
input_upper = [60, 60]
""",
    "osc6": """model = "{folder}"
start = [-4, -4, -4, 0, 0, 0]
[domain]
lower = [-5, -5, -5]
upper = [5, 5, 5]
[[obstacles]]
type = "sphere"
center = [0, 0, 0]
radius = 1.5
[[obstacles]]
type = "box"
center = [2.5, -2.5, 0]
size = [1, 1, 6]
[goal]
state = [4, 4, 4, 0, 0, 0]
tolerance = 0.4
[sampling]
lower = [-3, -3, -3]
upper = [3, 3, 3]
[bounds]
input_lower = [-15, -15, -15]
input_upper = [15, 15, 15]
""",
    "jordan4": """model = "{folder}"
start = [-2, -2, 0, 0]
[domain]
lower = [-10, -10]
upper = [10, 10]
[[obstacles]]
type = "polygon"
vertices = [[-0.5, -0.5], [0.5, -0.5], [0.3, 0.5], [-0.3, 0.5]]
[goal]
state = [2, 2, 0, 0]
tolerance = 0.4
[sampling]
lower = [-1, -1]
upper = [1, 1]
[bounds]
input_lower = [-20]
input_upper = [20]
""",
    "spiral4": """model = "{folder}"
start = [-3, -3, 0, 0]
""" + _SQUARE5 + """[[obstacles]]
type = "sphere"
center = [0, 0]
radius = 1
[goal]
state = [3, 3, 0, 0]
tolerance = 0.4
[sampling]
lower = [-2, -2]
upper = [2, 2]
[bounds]
state_lower = ["-inf", "-inf", -5, -5]
state_upper = ["inf", "inf", 5, 5]
input_lower = [-20, -20]
input_upper = [20, 20]
""",
    "pend2": """model = "{folder}"
start = [-0.8, 0]
position = ["th", "om"]
[domain]
lower = [-1.0, -4.0]
upper = [1.0, 4.0]
[[obstacles]]
type = "box"
lo = [-0.2, -1.0]
hi = [0.2, 1.0]
[goal]
state = [0.8, 0]
tolerance = 0.05
[bounds]
input_lower = [-5]
input_upper = [5]
""",
    "penalty4": """model = "{folder}"
start = [2, 2, 0, 0]
[domain]
lower = [0, 0]
upper = [20, 20]
[[obstacles]]
type = "sphere"
center = [10, 10]
radius = 3
[[obstacles]]
type = "box"
lo = [3, 8]
hi = [6, 18]
[goal]
state = [18, 18, 0, 0]
tolerance = 0.3
[sampling]
lower = [-3, -3]
upper = [3, 3]
[bounds]
input_lower = [-10, -10]
input_upper = [10, 10]
""",
    "lag3": """model = "{folder}"
start = [-4, 0, -1]
position = ["p", "q"]
[domain]
lower = [-5, -3]
upper = [5, 3]
[[obstacles]]
type = "box"
lo = [-0.5, -3]
hi = [0.5, 0.5]
[goal]
state = [4, 0, 1]
tolerance = 0.3
[sampling]
lower = [-3]
upper = [3]
[bounds]
input_lower = [-20]
input_upper = [20]
""",
    "partial4": """model = "{folder}"
start = [-3, -3, 0, 0]
position = ["px", "py"]
""" + _SQUARE5 + """[[obstacles]]
type = "sphere"
center = [0, 0]
radius = 1
[goal]
state = [3, 3, 0, 0]
tolerance = [0.4, 0.4, 0.5, 0.5]
[sampling]
lower = [-2, -2]
upper = [2, 2]
[bounds]
input_lower = [-20, -20]
input_upper = [20, 20]
""",
    "mixed8": """model = "{folder}"
start = [-3, -3, -3, -3, 0, 0, 0, 0]
[domain]
lower = [-6, -6, -6, -6]
upper = [6, 6, 6, 6]
[[obstacles]]
type = "sphere"
center = [0, 0, 0, 0]
radius = 2
[goal]
state = [3, 3, 3, 3, 0, 0, 0, 0]
tolerance = 0.5
[sampling]
lower = [-1, -1, -1, -1]
upper = [1, 1, 1, 1]
[bounds]
input_lower = [-20, -20, -20, -20]
input_upper = [20, 20, 20, 20]
""",
}
PROBLEMS["saddle4"] = PROBLEMS["spiral4"]


@dataclass(frozen=True)
class UserModel:
    name: str
    spec: Path          # the TOML spec file
    folder: Path        # the generated folder
    problem: Path       # the problem file naming it


class UserModels:
    """name -> `UserModel`, generated by ``kinorrt codegen SPEC --out FOLDER`` on first use."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self._done: dict[str, UserModel] = {}

    def __call__(self, name: str) -> UserModel:
        if name not in self._done:
            from kinorrt.cli.main import main
            spec = self.root / f"{name}.toml"
            spec.write_text(SPECS[name])
            folder = self.root / name
            assert main(["codegen", str(spec), "--out", str(folder)]) == 0, name
            problem = self.root / f"{name}_problem.toml"
            problem.write_text(PROBLEMS[name].format(folder=folder))
            self._done[name] = UserModel(name, spec, folder, problem)
        return self._done[name]
