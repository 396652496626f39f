"""The bad-input corpus: specs, problems, Dynobench files, flags, artifacts, caches and
campaigns, each run through the `kinorrt` command in this process (with KINORRT_DEBUG=1, so
the traceback names the exception type) and checked for its exit code, the error type and the
field named. No case may end in an internal error (exit 3) or a stray traceback.

Every case is a `Case(kind, files, argv, code, error, field)`: `files` are written into a
temporary folder (``{tmp}`` in argv and file texts is that folder), `error` is the exception
class name expected (``argparse`` for a flag refused by argparse), `field` a text the message
must contain. `VERDICTS` tallies the outcomes for the report (see test_corpus_size)."""
from __future__ import annotations

import json
import os
import re
import shutil
import warnings
from collections import Counter
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import pytest

from kinorrt.cli.main import main
from kinorrt.steering import model as steering_model

REPO = Path(__file__).resolve().parents[2]
DI2D_MODEL = REPO / "generated" / "double_integrator_2d"
VERDICTS: Counter = Counter()


@dataclass
class Case:
    id: str
    files: dict = dc_field(default_factory=dict)     # relative name -> text or bytes
    argv: list = dc_field(default_factory=list)
    code: int = 2
    error: str = ""
    field: str = ""
    env: dict = dc_field(default_factory=dict)
    setup: str = ""                               # a named extra setup step


# ---------------------------------------------------------------------------- specs
def toml_value(v) -> str:
    if isinstance(v, float) and v != v:
        return "nan"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(v)


def spec_text(spec: dict) -> str:
    top = [f"{k} = {toml_value(v)}" for k, v in spec.items() if not isinstance(v, dict)]
    tables = [f"[{k}]\n" + "\n".join(f"{json.dumps(a)} = {toml_value(b)}" for a, b in v.items())
              for k, v in spec.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "\n".join(tables) + "\n"


def base_spec(**over) -> dict:
    spec = {"name": "di1", "state": ["p", "v"], "input": ["a"], "A": [[0, 1], [0, 0]],
            "B": [[0], [1]], "R": [[1]], "sampled": ["p"], "free": ["v"]}
    spec.update(over)
    return {k: v for k, v in spec.items() if v is not None}


def spec_case(id_, spec_or_text, field_, error="SpecError", argv_extra=()):
    text = spec_or_text if isinstance(spec_or_text, (str, bytes)) else spec_text(spec_or_text)
    return Case(f"spec-{id_}", {"m.toml": text},
                ["codegen", "{tmp}/m.toml", "--out", "{tmp}/out", "--no-compile", *argv_extra],
                2, error, field_)


def entry(value) -> dict:
    return base_spec(A=[[0, value], [0, 0]])


EXPRESSIONS = [
    ("inject-import", "__import__('os').system('touch pwned') + 1"),
    ("inject-eval", "eval('1')"),
    ("inject-lambda", "(lambda: 1)()"),
    ("inject-attr", "p.__class__"),
    ("inject-subscript", "().__class__.__bases__[0]"),
    ("inject-dunder-name", "__builtins__"),
    ("inject-sympy-func", "Symbol('x')"),
    ("inject-getattr", "getattr(1, 'real')"),
    ("huge-power", "10**100000000"),
    ("tower-power", "9**9**9"),
    ("nested-power", "((2**64)**64)**64"),
    ("huge-literal-exp", "1e100000000"),
    ("huge-int-literal", "1" * 80),
    ("long-text", "1+" * 1200 + "1"),
    ("deep-parens", "(" * 250 + "1" + ")" * 250),
    ("xor", "2^3"),
    ("comparison", "1 < 2"),
    ("boolop", "1 and 2"),
    ("ifexp", "1 if 1 else 2"),
    ("string-literal", "'abc'"),
    ("bool-literal", "True"),
    ("none-literal", "None"),
    ("complex-literal", "1j"),
    ("list", "[1, 2]"),
    ("tuple", "(1, 2)"),
    ("dict", "{1: 2}"),
    ("set", "{1}"),
    ("fstring", "f'{1}'"),
    ("walrus", "(x := 1)"),
    ("starred", "sin(*[1])"),
    ("keyword-arg", "sin(x=1)"),
    ("unknown-function", "gamma(2)"),
    ("open-call", "open('/etc/passwd')"),
    ("wrong-arity", "atan2(1)"),
    ("div-zero", "1/0"),
    ("pow-zero-neg", "0**-1"),
    ("log-zero", "log(0)"),
    ("sqrt-negative", "sqrt(-1)"),
    ("undefined-name", "1/x"),
    ("empty", ""),
    ("blank", "   "),
    ("syntax", "1 +"),
    ("modulo", "7 % 2"),
    ("floordiv", "7 // 2"),
    ("matmul", "p @ p"),
    ("bitand", "1 & 2"),
    ("not", "not 1"),
    ("symbolic-exponent", "2**p"),
    ("big-exponent", "2**65"),
    ("exponent-denominator", "2**(1/9)"),
    ("statement", "import os"),
    ("semicolon", "1; 2"),
]
SPECS = [spec_case(f"expr-{i}", entry(e), "A[0][1]") for i, e in EXPRESSIONS]
SPECS += [spec_case(f"expr-{i}-in-constant", base_spec(constants={"k": e}), "constants.k")
          for i, e in EXPRESSIONS[:12]]
SPECS += [
    spec_case("const-cycle", base_spec(constants={"g": "h", "h": "g"}), "g -> h -> g"),
    spec_case("const-self", base_spec(constants={"g": "g + 1"}), "g -> g"),
    spec_case("const-cycle3", base_spec(constants={"g": "h", "h": "k", "k": "g*2"}),
              "g -> h -> k -> g"),
    spec_case("const-clash-state", base_spec(constants={"p": 1}), "constants"),
    spec_case("const-bool", base_spec(constants={"k": True}), "constants.k"),
    spec_case("const-nan", base_spec(constants={"k": float("nan")}), "constants.k"),
    spec_case("const-undefined", base_spec(constants={"k": "q + 1"}), "constants.k"),
    spec_case("const-not-table", base_spec(constants=[1, 2]), "constants"),
    spec_case("const-bad-name", base_spec(constants={"a b": 1}), "constants"),
    spec_case("const-list-value", base_spec(constants={"k": [1]}), "constants.k"),
]
for key in ("name", "state", "input", "A", "B", "R", "sampled", "free"):
    SPECS.append(spec_case(f"missing-{key}", base_spec(**{key: None}), key))
SPECS += [
    spec_case("unknown-key", base_spec(colour=1), "spec"),
    spec_case("name-space", base_spec(name="has space"), "name"),
    spec_case("name-number", base_spec(name=3), "name"),
    spec_case("state-empty", base_spec(state=[]), "state"),
    spec_case("state-dup", base_spec(state=["p", "p"]), "state"),
    spec_case("state-numbers", base_spec(state=[1, 2]), "state"),
    spec_case("input-empty", base_spec(input=[]), "input"),
    spec_case("A-shape", base_spec(A=[[0, 1]]), "A"),
    spec_case("A-ragged", base_spec(A=[[0, 1], [0]]), "A"),
    spec_case("A-not-matrix", base_spec(A=[0, 1]), "A"),
    spec_case("A-bool", entry(True), "A[0][1]"),
    spec_case("A-nan", entry(float("nan")), "A[0][1]"),
    spec_case("A-table", entry({"x": 1}), "A[0][1]"),
    spec_case("B-shape", base_spec(B=[[1, 0], [0, 1]]), "B"),
    spec_case("uncontrollable", base_spec(B=[[1], [0]]), "A, B"),
    spec_case("nearly-uncontrollable", base_spec(A=[[-1, 1e-52], [0, -1.001]], B=[[1], [1]],
                                                 R=[[1e-23]]), "A, B: the Gramian at t"),
    spec_case("coupled-huge-B", base_spec(A=[[-8.52, 8.52], [0, -8.52852]], B=[[1e28], [1e28]],
                                          R=[[8.52]]), "A, B: the Gramian at t"),   # was SVD
    spec_case("R-negative", base_spec(R=[[-1]]), "R"),
    spec_case("R-shape", base_spec(R=[[1, 2]]), "R"),
    spec_case("R-zero", base_spec(R=[[0]]), "R"),
    spec_case("R-asymmetric", base_spec(input=["a", "b"], B=[[1, 0], [0, 1]],
                                        R=[[1, 2], [0, 1]]), "R"),
    spec_case("S-negative", base_spec(S=[[-1]]), "S"),
    spec_case("S-shape", base_spec(S=[[1, 0], [0, 1]]), "S"),
    spec_case("c-length", base_spec(c=[0]), "c"),
    spec_case("sampled-unknown", base_spec(sampled=["q"]), "sampled"),
    spec_case("sampled-index", base_spec(sampled=[7]), "sampled"),
    spec_case("sampled-empty", base_spec(sampled=[], free=["p", "v"]), "sampled"),
    spec_case("free-repeated", base_spec(free=["v", "p"]), "free"),
    spec_case("free-missing", base_spec(free=[]), "free"),
    spec_case("bounds-unknown", base_spec(bounds={"speed": [1]}), "bounds"),
    spec_case("bounds-length", base_spec(bounds={"state_lower": [0]}), "bounds.state_lower"),
    spec_case("bounds-nan", base_spec(bounds={"state_lower": [float("nan"), 0]}),
              "bounds.state_lower[0]"),
    spec_case("bounds-nan-string", base_spec(bounds={"input_upper": ["nan"]}),
              "bounds.input_upper[0]"),
    spec_case("bounds-bool", base_spec(bounds={"input_upper": [True]}), "bounds.input_upper[0]"),
    spec_case("bounds-word", base_spec(bounds={"input_upper": ["big"]}), "bounds.input_upper[0]"),
    spec_case("bounds-crossed", base_spec(bounds={"input_lower": [1], "input_upper": [0]}),
              "bounds.input_lower"),
    spec_case("bounds-not-table", base_spec(bounds=[1]), "bounds"),
]
NONLIN = {"f": ["v", "a - sin(p)"], "x_op": [0, 0], "u_op": [0]}
SPECS += [
    spec_case("nl-f-length", base_spec(A=None, B=None, nonlinear={**NONLIN, "f": ["v"]}),
              "nonlinear.f"),
    spec_case("nl-f-inject", base_spec(A=None, B=None, nonlinear={
        **NONLIN, "f": ["v", "__import__('os').getcwd()"]}), "nonlinear.f[1]"),
    spec_case("nl-f-unknown-fn", base_spec(A=None, B=None, nonlinear={
        **NONLIN, "f": ["v", "erf(p)"]}), "nonlinear.f[1]"),
    spec_case("nl-f-undefined", base_spec(A=None, B=None, nonlinear={
        **NONLIN, "f": ["v", "a*q"]}), "nonlinear.f[1]"),
    spec_case("nl-f-power", base_spec(A=None, B=None, nonlinear={
        **NONLIN, "f": ["v", "p**100000"]}), "nonlinear.f[1]"),
    spec_case("nl-xop-missing", base_spec(A=None, B=None, nonlinear={
        "f": NONLIN["f"], "u_op": [0]}), "nonlinear.x_op"),
    spec_case("nl-xop-symbolic", base_spec(A=None, B=None, nonlinear={
        **NONLIN, "x_op": ["p", 0]}), "nonlinear.x_op[0]"),
    spec_case("nl-intervals", base_spec(A=None, B=None, nonlinear={**NONLIN, "intervals": 0}),
              "nonlinear.intervals"),
    spec_case("nl-unknown-key", base_spec(A=None, B=None, nonlinear={**NONLIN, "colour": 1}),
              "nonlinear"),
    spec_case("nl-not-table", base_spec(A=None, B=None, nonlinear=[1]), "nonlinear"),
    spec_case("file-binary", b"\x00\x01\xff\xfe\x80", "spec"),
    spec_case("file-invalid-toml", "name = [", "spec"),
    spec_case("A-scalar", base_spec(A=1), "A"),
    spec_case("file-only-A", "A = 1\n", "name"),
    Case("spec-file-missing", {}, ["codegen", "{tmp}/nope.toml", "--no-compile"], 2,
         "SpecError", "spec"),
    Case("spec-file-directory", {"d/x": ""}, ["codegen", "{tmp}/d", "--no-compile"], 2,
         "SpecError", "spec"),
    Case("codegen-out-file", {"m.toml": spec_text(base_spec()), "f": "x"},
         ["codegen", "{tmp}/m.toml", "--out", "{tmp}/f", "--no-compile"], 2, "OutputError",
         "--out"),
    Case("codegen-out-under-file", {"m.toml": spec_text(base_spec()), "f": "x"},
         ["codegen", "{tmp}/m.toml", "--out", "{tmp}/f/sub", "--no-compile"], 2,
         "OutputError", "--out"),
    Case("codegen-out-proc", {"m.toml": spec_text(base_spec())},
         ["codegen", "{tmp}/m.toml", "--out", "/proc/kinorrt-out", "--no-compile"], 2,
         "OutputError", "--out"),
    Case("codegen-out-two-specs", {"m.toml": spec_text(base_spec())},
         ["codegen", "{tmp}/m.toml", "{tmp}/m.toml", "--out", "{tmp}/o", "--no-compile"], 2,
         "UsageError", "--out"),
]

# ---------------------------------------------------------------------------- problems
PROBLEM = """model = "double_integrator_2d"
robot_radius = 0.1
start = [2, 2, 0, 0]
[domain]
lower = [0, 0]
upper = [20, 20]
[[obstacles]]
type = "sphere"
center = [10, 10]
radius = 2
[goal]
state = [18, 18, 0, 0]
tolerance = 0.1
[sampling]
lower = [-2, -2]
upper = [2, 2]
"""


def problem_case(id_, old, new, field_, error="ProblemError", text=None, name="p.toml"):
    body = text if text is not None else PROBLEM.replace(old, new, 1)
    assert text is not None or old in PROBLEM or old == "", id_
    if old == "" and text is None:
        body = new + PROBLEM if not new.startswith("[") else PROBLEM + new
    return Case(f"problem-{id_}", {name: body},
                ["plan", "{tmp}/" + name, "--nodes", "20", "--quiet"], 2, error, field_)


PROBLEMS = [
    problem_case("missing-model", 'model = "double_integrator_2d"\n', "", "model"),
    problem_case("missing-start", "start = [2, 2, 0, 0]\n", "", "start"),
    problem_case("missing-domain", "[domain]\nlower = [0, 0]\nupper = [20, 20]\n", "",
                 "domain"),
    problem_case("missing-goal", "[goal]\nstate = [18, 18, 0, 0]\ntolerance = 0.1\n", "",
                 "goal"),
    problem_case("unknown-key", "", "colour = 1\n", "problem"),
    problem_case("domain-1-axis", "lower = [0, 0]\nupper = [20, 20]",
                 "lower = [0]\nupper = [20]", "domain"),
    problem_case("domain-3-axes", "lower = [0, 0]\nupper = [20, 20]",
                 "lower = [0, 0, 0]\nupper = [20, 20, 20]", "domain"),
    problem_case("domain-5-axes", "lower = [0, 0]\nupper = [20, 20]",
                 "lower = [0, 0, 0, 0, 0]\nupper = [1, 1, 1, 1, 1]", "domain"),
    problem_case("domain-crossed", "upper = [20, 20]", "upper = [20, -1]", "domain"),
    problem_case("domain-overflow", "lower = [0, 0]\nupper = [20, 20]",
                 "lower = [-1e300, -1e300]\nupper = [1e300, 1e300]", "domain"),
    problem_case("domain-inf", "upper = [20, 20]", 'upper = [20, "inf"]', "domain.upper[1]"),
    problem_case("domain-nan", "upper = [20, 20]", "upper = [20, nan]", "domain.upper[1]"),
    problem_case("domain-string", "upper = [20, 20]", 'upper = [20, "x"]', "domain.upper[1]"),
    problem_case("domain-length", "upper = [20, 20]", "upper = [20]", "domain.upper"),
    problem_case("domain-unknown-key", "upper = [20, 20]", "upper = [20, 20]\nmid = 1",
                 "domain"),
    problem_case("start-length", "start = [2, 2, 0, 0]", "start = [2, 2]", "start"),
    problem_case("start-collision", "start = [2, 2, 0, 0]", "start = [10, 10, 0, 0]",
                 "start"),
    problem_case("start-outside", "start = [2, 2, 0, 0]", "start = [30, 2, 0, 0]", "start"),
    problem_case("start-bool", "start = [2, 2, 0, 0]", "start = [true, 2, 0, 0]", "start[0]"),
    problem_case("goal-length", "state = [18, 18, 0, 0]", "state = [18, 18]", "goal"),
    problem_case("goal-collision", "state = [18, 18, 0, 0]", "state = [10, 11, 0, 0]", "goal"),
    problem_case("goal-tolerance-negative", "tolerance = 0.1", "tolerance = -1", "goal"),
    problem_case("obstacles-not-list", "", "obstacles = 3\n", "obstacles",
                 text='obstacles = 3\n' + PROBLEM.replace(
                     '[[obstacles]]\ntype = "sphere"\ncenter = [10, 10]\nradius = 2\n', "")),
    problem_case("obstacle-type", 'type = "sphere"', 'type = "torus"', "obstacles[0]"),
    problem_case("obstacle-radius", "radius = 2", "radius = -2", "obstacles[0]"),
    problem_case("obstacle-center", "center = [10, 10]", "center = [10]", "obstacles[0]"),
    problem_case("robot-radius-negative", "robot_radius = 0.1", "robot_radius = -1",
                 "robot_radius"),
    problem_case("robot-radius-bool", "robot_radius = 0.1", "robot_radius = true",
                 "robot_radius"),
    problem_case("position-name", "", "position = [0, 7]\n", "position"),
    problem_case("position-length", "", "position = [0]\n", "position"),
    problem_case("sampling-length", "lower = [-2, -2]", "lower = [-2]", "sampling.lower"),
    problem_case("sampling-unknown", "upper = [2, 2]\n", "upper = [2, 2]\nmid = 0\n",
                 "sampling"),
    problem_case("bounds-unknown", "", "[bounds]\nspeed = [1]\n", "bounds"),
    problem_case("bounds-length", "", "[bounds]\nstate_lower = [0]\n", "bounds.state_lower"),
    problem_case("bounds-start-violates", "", '[bounds]\nstate_lower = ["-inf", "-inf", 1, 1]\n',
                 "start"),
    problem_case("planner-unknown", "", "[planner]\nspeed = 1\n", "planner"),
    problem_case("planner-step", "", "[planner]\nstep = -1\n", "planner.step"),
    problem_case("planner-not-table", "", "planner = 3\n", "planner"),
    problem_case("model-unknown", 'model = "double_integrator_2d"', 'model = "no_such_model"',
                 "no_such_model"),
    problem_case("model-number", 'model = "double_integrator_2d"', "model = 3", "model"),
    problem_case("name-number", "", "name = 3\n", "name"),
    problem_case("invalid-toml", "", "", "problem", text="model = ["),
    problem_case("binary", "", "", "problem", text=b"\x00\xff\xfe\x81"),
    problem_case("yaml-invalid", "", "", "problem", text="a: [1, 2\n", name="p.yaml"),
    problem_case("yaml-list", "", "", "problem", text="- 1\n- 2\n", name="p.yaml"),
    problem_case("yaml-robot-model-file", "", "", "problem",
                 text="dynamics: unicycle\nmax_vel: 1\n", name="p.yaml"),
    Case("problem-not-found", {}, ["plan", "{tmp}/none.toml", "--quiet"], 2, "ProblemError",
         "problem"),
    Case("problem-unknown-bundled", {}, ["plan", "no_such_bundled", "--quiet"], 2,
         "ProblemError", "problem"),
]

# ---------------------------------------------------------------------------- dynobench
DYNO = """name: test
environment:
  min: [0.0, -0.5]
  max: [3.5, 2.5]
  obstacles:
    - {type: box, center: [2.5, 2.0], size: [0.5, 0.25]}
robots:
  - type: integrator2_2d_v0
    start: [0.7, 0.6, 0, 0]
    goal: [1.9, 0.6, 0, 0]
"""


def dyno_case(id_, old, new, field_, extra=None):
    assert old in DYNO, id_
    files = {"i.yaml": DYNO.replace(old, new, 1), **(extra or {})}
    return Case(f"dynobench-{id_}", files, ["plan", "{tmp}/i.yaml", "--nodes", "20",
                                             "--quiet"], 2, "ProblemError", field_)


DYNOBENCH = [
    dyno_case("type-unicycle", "type: integrator2_2d_v0", "type: unicycle1_v0",
              "robots[0].type"),
    dyno_case("type-missing", "  - type: integrator2_2d_v0\n    start", "  - start",
              "robots[0].type"),
    dyno_case("type-number", "type: integrator2_2d_v0", "type: 3", "robots[0].type"),
    dyno_case("type-quadrotor", "type: integrator2_2d_v0", "type: quad3d_v0",
              "robots[0].type"),
    dyno_case("environment-missing", "environment:", "env:", "problem"),
    dyno_case("min-length", "min: [0.0, -0.5]", "min: [0.0]", "environment.min"),
    dyno_case("min-crossed", "min: [0.0, -0.5]", "min: [4.0, -0.5]", "environment"),
    dyno_case("obstacle-sphere", "type: box", "type: sphere", "environment.obstacles[0].type"),
    dyno_case("obstacle-size", "size: [0.5, 0.25]", "size: [-0.5, 0.25]",
              "environment.obstacles[0].size"),
    dyno_case("obstacles-not-list", "  obstacles:\n    - {type: box, center: [2.5, 2.0], "
                                    "size: [0.5, 0.25]}", "  obstacles: 3",
              "environment.obstacles"),
    dyno_case("robots-empty", "robots:\n  - type: integrator2_2d_v0\n    start: [0.7, 0.6, 0, "
                              "0]\n    goal: [1.9, 0.6, 0, 0]\n", "robots: []\n", "robots"),
    dyno_case("start-length", "start: [0.7, 0.6, 0, 0]", "start: [0.7, 0.6]", "robots[0].start"),
    dyno_case("start-collision", "start: [0.7, 0.6, 0, 0]", "start: [2.5, 2.0, 0, 0]",
              "robots[0].start"),
    dyno_case("start-too-fast", "start: [0.7, 0.6, 0, 0]", "start: [0.7, 0.6, 3, 0]",
              "robots[0].start"),
    dyno_case("robot-unknown-key", "    goal:", "    colour: 1\n    goal:", "robots[0]"),
    dyno_case("top-unknown-key", "name: test", "name: test\ncolour: 1", "problem"),
    dyno_case("model-file-yaml", "name: test", "name: test",
              "model_integrator2_2d_v0.yaml",
              {"model_integrator2_2d_v0.yaml": "radius: [1, 2\n"}),
    dyno_case("model-file-max-vel", "name: test", "name: test",
              "model_integrator2_2d_v0.yaml.max_vel",
              {"model_integrator2_2d_v0.yaml": "max_vel: -1\n"}),
    dyno_case("model-file-list", "name: test", "name: test", "model_integrator2_2d_v0.yaml",
              {"model_integrator2_2d_v0.yaml": "- 1\n"}),
]

# ---------------------------------------------------------------------------- flags
def flag_case(id_, argv, code, error, field_, files=None, env=None):
    return Case(f"flag-{id_}", files or {}, argv, code, error, field_, env or {})


FLAGS = [
    flag_case("nodes-zero", ["plan", "di2d", "--nodes", "0"], 2, "argparse", "--nodes"),
    flag_case("nodes-negative", ["plan", "di2d", "--nodes", "-5"], 2, "argparse", "--nodes"),
    flag_case("nodes-word", ["plan", "di2d", "--nodes", "many"], 2, "argparse", "--nodes"),
    flag_case("iterations-float", ["plan", "di2d", "--iterations", "1.5"], 2, "argparse",
              "--iterations"),
    flag_case("time-zero", ["plan", "di2d", "--time", "0"], 2, "argparse", "--time"),
    flag_case("time-nan", ["plan", "di2d", "--time", "nan"], 2, "argparse", "--time"),
    flag_case("time-inf", ["plan", "di2d", "--time", "inf"], 2, "argparse", "--time"),
    flag_case("target-negative", ["plan", "di2d", "--target-cost", "-1"], 2, "argparse",
              "--target-cost"),
    flag_case("seed-negative", ["plan", "di2d", "--seed", "-1"], 2, "argparse", "--seed"),
    flag_case("planner-unknown", ["plan", "di2d", "--planner", "rrt-magic"], 2, "argparse",
              "--planner"),
    flag_case("nlp-unknown", ["plan", "di2d", "--nlp", "sometimes"], 2, "argparse", "--nlp"),
    flag_case("stall-negative", ["plan", "di2d", "--stall", "-1"], 2, "argparse", "--stall"),
    flag_case("time-cap-negative", ["plan", "di2d", "--time-cap", "-3"], 2, "argparse",
              "--time-cap"),
    flag_case("clock-unknown", ["plan", "di2d", "--time", "1", "--clock", "gpu"], 2, "argparse",
              "--clock"),
    flag_case("time-not-a-number", ["plan", "di2d", "--nodes", "5", "--time", "soon"], 2,
              "argparse", "--time"),
    flag_case("unknown-flag", ["plan", "di2d", "--colour", "red"], 2, "argparse", "--colour"),
    flag_case("no-subcommand", [], 2, "argparse", "COMMAND"),
    flag_case("unknown-subcommand", ["fly"], 2, "argparse", "fly"),
    flag_case("out-directory", ["plan", "di2d", "--out", "{tmp}", "--quiet"], 2, "OutputError",
              "--out"),
    flag_case("out-under-file", ["plan", "di2d", "--out", "{tmp}/f/t.json", "--quiet"], 2,
              "OutputError", "--out", {"f": "x"}),
    flag_case("out-proc", ["plan", "di2d", "--out", "/proc/kinorrt/t.json", "--quiet"], 2,
              "OutputError", "--out"),
    flag_case("out-sys", ["plan", "di2d", "--out", "/sys/kinorrt.json", "--quiet"], 2,
              "OutputError", "--out"),
    flag_case("out-trailing-slash", ["plan", "di2d", "--out", "{tmp}/new/", "--quiet"], 2,
              "OutputError", "--out"),
    flag_case("plot-bmp", ["plan", "di2d", "--plot", "{tmp}/p.bmp", "--quiet"], 2,
              "OutputError", "--plot"),
    flag_case("plot-no-extension", ["plan", "di2d", "--plot", "{tmp}/plot", "--quiet"], 2,
              "OutputError", "--plot"),
    flag_case("plot-proc", ["plan", "di2d", "--plot", "/proc/p.png", "--quiet"], 2,
              "OutputError", "--plot"),
    flag_case("plot-directory", ["plan", "di2d", "--plot", "{tmp}/d.png", "--quiet"], 2,
              "OutputError", "--plot", {"d.png/x": ""}),
    flag_case("plot-under-file", ["plan", "di2d", "--plot", "{tmp}/f/p.png", "--quiet"], 2,
              "OutputError", "--plot", {"f": "x"}),
    flag_case("refine-with-nlp", ["plan", "di2d", "--refine", "--nlp", "accepted", "--quiet"],
              2, "UsageError", "--refine"),
    flag_case("kernels-env", ["plan", "di2d", "--nodes", "5", "--quiet"], 2, "ConfigError",
              "KINORRT_KERNELS", env={"KINORRT_KERNELS": "maybe"}),
    flag_case("bench-unknown-flag", ["bench", "steer", "--colour"], 2, "argparse", "--colour"),
]

# ---------------------------------------------------------------------------- artifacts
def tamper_manifest(key_path, value):
    def edit(folder: Path):
        doc = json.loads((folder / "manifest.json").read_text())
        node = doc
        for k in key_path[:-1]:
            node = node[k]
        node[key_path[-1]] = value
        (folder / "manifest.json").write_text(json.dumps(doc))
    return edit


def append_bytes(name, data):
    def edit(folder: Path):
        with open(folder / name, "ab") as f:
            f.write(data)
    return edit


def remove(name):
    return lambda folder: (folder / name).unlink()


ARTIFACT_EDITS = {
    "manifest-R": (tamper_manifest(["model", "R"], [[2.0, 0.0], [0.0, 1.0]]), "model.R"),
    "manifest-A": (tamper_manifest(["model", "A"], [[0.0] * 4] * 4), "model.A"),
    "manifest-B": (tamper_manifest(["model", "B"], [[1.0, 0], [0, 1], [0, 0], [0, 0]]),
                   "model.B"),
    "manifest-c": (tamper_manifest(["model", "c"], [0, 0, 1, 0]), "model.c"),
    "manifest-bounds": (tamper_manifest(["model", "bounds"], {"input_upper": [1.0, 1.0]}),
                        "model.bounds"),
    "manifest-n": (tamper_manifest(["model", "n"], 5), "model.n"),
    "manifest-state": (tamper_manifest(["model", "state"], ["a", "b", "c", "d"]),
                       "model.state"),
    "manifest-sampled": (tamper_manifest(["model", "sampled"], [0]), "model.sampled"),
    "manifest-nilpotent": (tamper_manifest(["model", "nilpotent"], False), "model.nilpotent"),
    "manifest-kinds": (tamper_manifest(["model", "kinds"], ["fixed"]), "model.kinds"),
    "manifest-function-width": (tamper_manifest(["functions", "fixed_opt", "outputs"],
                                                [["tf", 1, 1]] * 7), "function table"),
    "manifest-function-missing": (tamper_manifest(["functions", "traj"], None),
                                  "function table"),
    "manifest-files-number": (tamper_manifest(["files"], 3), "malformed"),
    "manifest-functions-number": (tamper_manifest(["functions"], 3), "malformed"),
    "manifest-list": (lambda f: (f / "manifest.json").write_text("[1, 2]"), "malformed"),
    "manifest-no-model": (tamper_manifest(["model"], None), "model"),
    "manifest-format": (tamper_manifest(["format"], 99), "format"),
    "manifest-spec-hash": (tamper_manifest(["spec_hash"], "0" * 64), "spec.toml"),
    "manifest-not-json": (lambda f: (f / "manifest.json").write_text("{"), "manifest.json"),
    "c-altered": (append_bytes("double_integrator_2d.c", b"\n/* x */\n"), "hash mismatch"),
    "casadi-altered": (append_bytes("double_integrator_2d.casadi", b"x"), "hash mismatch"),
    "spec-altered": (append_bytes("spec.toml", b'\n# comment\ncolour = "red"\n'),
                     "spec.toml"),
    "c-missing": (remove("double_integrator_2d.c"), "missing"),
    "spec-missing": (remove("spec.toml"), "spec.toml"),
}


def artifact_case(id_, edit, field_):
    problem = PROBLEM.replace('model = "double_integrator_2d"', 'model = "{tmp}/model"')
    # the problem reader reports the model it cannot load as its field `model`
    return Case(f"artifact-{id_}", {"p.toml": problem}, ["plan", "{tmp}/p.toml", "--quiet"], 2,
                "ProblemError", field_, setup=id_)


ARTIFACTS = [artifact_case(k, e, f) for k, (e, f) in ARTIFACT_EDITS.items()]
ARTIFACTS.append(Case("artifact-model-folder-missing", {"p.toml": PROBLEM.replace(
    'model = "double_integrator_2d"', 'model = "{tmp}/nothing"')},
    ["plan", "{tmp}/p.toml", "--quiet"], 2, "ProblemError", "not found"))

# ---------------------------------------------------------------------------- caches
# an unusable compile cache is not fatal: the serialized functions run, with one warning
# naming KINORRT_CACHE (exit 0); a fresh copy of the model forces a first load
ARTIFACT_EDITS["copy"] = (lambda folder: None, "")
CACHES = [Case(f"cache-{id_}", {"p.toml": PROBLEM.replace('model = "double_integrator_2d"',
                                                           'model = "{tmp}/model"'), "f": "x"},
               ["plan", "{tmp}/p.toml", "--nodes", "15", "--quiet"], 0, "", "KINORRT_CACHE",
               {"KINORRT_CACHE": where}, setup="copy")
          for id_, where in (("a-file", "{tmp}/f"), ("under-a-file", "{tmp}/f/cache"),
                             ("under-proc", "/proc/kinorrt-cache"),
                             ("under-sys", "/sys/kinorrt-cache"))]

# ---------------------------------------------------------------------------- campaigns
CAMPAIGN = """name = "c"
planners = ["kino"]
seeds = [0]
[[problems]]
problem = "di2d"
[[budgets]]
nodes = 20
[options]
db = "{tmp}/c.db"
"""


def campaign_case(id_, old, new, error, field_, files=None, argv=()):
    assert old in CAMPAIGN, id_
    return Case(f"campaign-{id_}", {"c.toml": CAMPAIGN.replace(old, new, 1), **(files or {})},
                ["bench", "{tmp}/c.toml", "--no-progress", *argv], 2, error, field_)


COLLIDE = PROBLEM.replace("start = [2, 2, 0, 0]", "start = [10, 10, 0, 0]")
CAMPAIGNS = [
    campaign_case("planner-unknown", 'planners = ["kino"]', 'planners = ["magic"]',
                  "CampaignError", "planners"),
    campaign_case("planners-missing", 'planners = ["kino"]\n', "", "CampaignError",
                  "planners"),
    campaign_case("seeds-duplicate", "seeds = [0]", "seeds = [1, 1]", "CampaignError", "seeds"),
    campaign_case("problems-empty", '[[problems]]\nproblem = "di2d"\n', "problems = []\n",
                  "CampaignError", "problems"),
    campaign_case("problem-missing-file", 'problem = "di2d"', 'problem = "nothere.toml"',
                  "CampaignError", "problems[0].problem"),
    campaign_case("budget-unknown", "nodes = 20", "speed = 20", "CampaignError", "budgets[0]"),
    campaign_case("budget-zero", "nodes = 20", "nodes = 0", "CampaignError", "budgets[0]"),
    campaign_case("options-unknown", "[options]", "[options]\ncolour = 1", "CampaignError",
                  "options"),
    campaign_case("start-in-collision", 'problem = "di2d"', 'problem = "collide.toml"',
                  "CampaignError", "problems[0]", {"collide.toml": COLLIDE}),
    campaign_case("db-not-sqlite", "nodes = 20", "nodes = 20", "OutputError", "db",
                  {"c.db": "this is not a database, just text" * 50}, ("--resume",)),
    campaign_case("db-directory", 'db = "{tmp}/c.db"', 'db = "{tmp}/dbdir"', "OutputError",
                  "db", {"dbdir/x": ""}, ("--resume",)),
    campaign_case("db-under-file", 'db = "{tmp}/c.db"', 'db = "{tmp}/f/c.db"', "OutputError",
                  "db", {"f": "x"}),
    campaign_case("csv-under-file", "nodes = 20", "nodes = 20", "OutputError", "csv",
                  {"f": "x"}, ("--csv", "{tmp}/f/c.csv")),
    campaign_case("db-exists", "nodes = 20", "nodes = 20", "CampaignError", "db",
                  {"c.db": ""}),
    campaign_case("invalid-toml", "nodes = 20", "nodes = [", "CampaignError", "campaign"),
    Case("campaign-file-missing", {}, ["bench", "{tmp}/none.toml"], 2, "CampaignError",
         "campaign"),
]

CASES = SPECS + PROBLEMS + DYNOBENCH + FLAGS + ARTIFACTS + CACHES + CAMPAIGNS


def _materialize(case: Case, tmp: Path) -> list[str]:
    for name, content in case.files.items():
        path = tmp / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content.replace("{tmp}", str(tmp)))
    if case.setup:
        shutil.copytree(DI2D_MODEL, tmp / "model")
        ARTIFACT_EDITS[case.setup][0](tmp / "model")
    return [a.replace("{tmp}", str(tmp)) for a in case.argv]


_ERROR_LINE = re.compile(r"^(?:[\w.]+\.)?(\w+Error): (.*)$", re.M)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("KINORRT_DEBUG", "1")
    for k, v in case.env.items():
        monkeypatch.setenv(k, v.replace("{tmp}", str(tmp_path)))
    argv = _materialize(case, tmp_path)
    monkeypatch.setitem(steering_model._WARNED, "cache", False)   # one warning per process
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:          # argparse refuses the flag before main's handlers
            code = exc.code
            kind = "argparse"
        else:
            kind = None
    err = capsys.readouterr().err
    warned = "\n".join(str(w.message) for w in caught)
    found = _ERROR_LINE.findall(err)
    VERDICTS[(code, kind or (found[-1][0] if found else "warning" if warned else "none"))] += 1
    assert code == case.code, err
    assert "internal error" not in err, err
    if case.code == 0:                     # a fallback: it worked, and said so once
        assert case.field in warned and "serialized" in warned, warned
        assert "Traceback" not in err
        return
    if case.error == "argparse":
        assert kind == "argparse" and "error:" in err, err
    else:
        found = _ERROR_LINE.findall(err)
        assert found, f"no exception line in: {err}"
        assert found[-1][0] == case.error, err
        assert err.count("Traceback") <= 1, err
        summary = [ln for ln in err.splitlines() if ln.startswith("kinorrt ")]
        assert summary and ": error: " in summary[-1], err
    assert case.field in err, f"field {case.field!r} not named in: {err}"
    assert not (tmp_path / "pwned").exists() and not Path("pwned").exists()


def test_corpus_size():
    """At least 150 cases over the required kinds (the issue's bar)."""
    kinds = Counter(c.id.split("-")[0] for c in CASES)
    assert len(CASES) >= 150, len(CASES)
    assert {"spec", "problem", "dynobench", "flag", "artifact", "campaign"} <= set(kinds)


@pytest.fixture(scope="module", autouse=True)
def _verdicts_report():
    """With KINORRT_CORPUS_REPORT=1 (and pytest -s): print the tally of (exit code, error)."""
    yield
    if os.environ.get("KINORRT_CORPUS_REPORT"):
        print(f"\ncorpus: {sum(VERDICTS.values())} cases")
        for (code, kind), count in sorted(VERDICTS.items(), key=lambda kv: (kv[0][0], kv[0][1])):
            print(f"  exit {code} {kind}: {count}")


def test_internal_error_is_exit_3_one_line_traceback_only_with_debug(monkeypatch, capsys):
    import kinorrt.cli.plan as plan

    def broken(args):
        raise RuntimeError("boom\nsecond line")
    monkeypatch.setattr(plan, "run", broken)
    monkeypatch.delenv("KINORRT_DEBUG", raising=False)
    assert main(["plan", "di2d"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().count("\n") == 0
    assert "internal error: RuntimeError: boom" in err and "--debug" in err
    for argv in (["--debug", "plan", "di2d"], ["plan", "di2d", "--debug"]):
        assert main(argv) == 3
        assert "Traceback" in capsys.readouterr().err
    monkeypatch.setenv("KINORRT_DEBUG", "1")
    assert main(["plan", "di2d"]) == 3
    assert "Traceback" in capsys.readouterr().err


def test_bad_input_has_no_traceback_without_debug(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("KINORRT_DEBUG", raising=False)
    assert main(["plan", "di2d", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("kinorrt plan: error: --out:")
