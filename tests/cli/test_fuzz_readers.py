"""Property-based fuzzing of the spec and problem readers: whatever the input, the reader
returns a valid object or raises a typed `KinorrtError`; never another exception, never a
hang, never code execution. Example counts: `EXAMPLES` per test (the default run), more with
``KINORRT_FUZZ_EXAMPLES=N``."""
from __future__ import annotations

import copy
import os
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinorrt.codegen.expr import parse_expression
from kinorrt.codegen.spec import LinearModel, load_spec, parse_spec
from kinorrt.errors import KinorrtError
from kinorrt.problem.dynobench import parse_dynobench
from kinorrt.problem.load import Problem, parse_problem

EXAMPLES = int(os.environ.get("KINORRT_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# expression-like text: names of the base spec, numbers, operators, functions, junk
TOKENS = ["p", "v", "a", "k", "g", "x", "1", "2", "0", "9.81", "1e3", "1e400", "+", "-", "*",
          "/", "**", "^", "(", ")", " ", "sin", "cos", "exp", "log", "sqrt", "abs", ",", ".",
          "__", "import", "lambda", "'", "[", "]", "64", "99", "nan", "inf", "pi", "atan2",
          "==", "if", "j", "_"]
expr_text = st.lists(st.sampled_from(TOKENS), max_size=14).map("".join)
scalars = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
                    st.booleans(), expr_text, st.none(), st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=4),
                                                                       inner, max_size=3)),
                      max_leaves=12)

BASE_SPEC = {"name": "di1", "state": ["p", "v"], "input": ["a"], "A": [[0, 1], [0, 0]],
             "B": [[0], [1]], "R": [[1]], "sampled": ["p"], "free": ["v"],
             "constants": {"k": 2, "g": "k/2"},
             "bounds": {"state_lower": ["-inf", -1], "input_upper": [1.0]}}
SPEC_KEYS = sorted(BASE_SPEC) + ["c", "S", "nonlinear", "description", "colour"]


def _paths(obj, prefix=()):
    """Every (path, value) inside nested dicts/lists."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _set(obj, path, value):
    if not path:
        return value
    node = obj
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return obj


@st.composite
def mutated(draw, base, keys):
    """The base document with a few values replaced, keys dropped or added."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        choice = draw(st.integers(0, 2))
        paths = [p for p, _ in _paths(doc) if p]
        if choice == 0 and paths:
            doc = _set(doc, draw(st.sampled_from(paths)), draw(values))
        elif choice == 1 and doc:
            doc.pop(draw(st.sampled_from(sorted(doc))), None)
        else:
            doc[draw(st.sampled_from(keys))] = draw(values)
    return doc


def _typed_or_valid(fn, raw, kind):
    try:
        out = fn(raw)
    except KinorrtError:
        return
    assert isinstance(out, kind), type(out)


@FUZZ
@given(mutated(BASE_SPEC, SPEC_KEYS))
def test_spec_reader(raw):
    _typed_or_valid(parse_spec, raw, LinearModel)


@FUZZ
@given(expr_text)
def test_expression_parser(text):
    names = {"p": __import__("sympy").Symbol("p"), "k": __import__("sympy").Integer(2)}
    try:
        out = parse_expression(text, "f", names)
    except KinorrtError:
        return
    assert not out.has(__import__("sympy").zoo)


@FUZZ
@given(st.binary(max_size=200))
def test_spec_file_bytes(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "m.toml"
    path.write_bytes(data)
    _typed_or_valid(load_spec, path, LinearModel)


DI2 = SimpleNamespace(n=4, m=2, sampled=np.arange(2), free=np.arange(2, 4),
                      state_names=["px", "py", "vx", "vy"], bounds={})
BASE_PROBLEM = {
    "model": "double_integrator_2d", "robot_radius": 0.1, "start": [2, 2, 0, 0],
    "domain": {"lower": [0, 0], "upper": [20, 20]},
    "obstacles": [{"type": "sphere", "center": [10, 10], "radius": 2},
                  {"type": "box", "lo": [3, 12], "hi": [5, 14]}],
    "goal": {"state": [18, 18, 0, 0], "tolerance": 0.1},
    "sampling": {"lower": [-2, -2], "upper": [2, 2]},
    "bounds": {"state_lower": ["-inf", "-inf", -3, -3]},
    "planner": {"step": 4.0, "radius": 3.0},
}
PROBLEM_KEYS = sorted(BASE_PROBLEM) + ["position", "name", "colour"]


@FUZZ
@given(mutated(BASE_PROBLEM, PROBLEM_KEYS))
def test_problem_reader(raw):
    _typed_or_valid(lambda r: parse_problem(r, model_info=DI2), raw, Problem)


BASE_DYNO = {"name": "t", "environment": {"min": [0.0, -0.5], "max": [3.5, 2.5], "obstacles": [
    {"type": "box", "center": [2.5, 2.0], "size": [0.5, 0.25]}]},
    "robots": [{"type": "integrator2_2d_v0", "start": [0.7, 0.6, 0, 0],
                "goal": [1.9, 0.6, 0, 0]}]}


@FUZZ
@given(mutated(BASE_DYNO, ["name", "environment", "robots", "colour"]))
def test_dynobench_reader(raw):
    _typed_or_valid(lambda r: parse_dynobench(r, model_info=DI2), raw, Problem)


def test_base_documents_are_valid():
    """The fuzzers mutate valid documents (else they would only test the first check)."""
    assert isinstance(parse_spec(copy.deepcopy(BASE_SPEC)), LinearModel)
    assert isinstance(parse_problem(copy.deepcopy(BASE_PROBLEM), model_info=DI2), Problem)
    assert isinstance(parse_dynobench(copy.deepcopy(BASE_DYNO), model_info=DI2), Problem)


@pytest.mark.slow
@settings(max_examples=3000, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated(BASE_SPEC, SPEC_KEYS))
def test_spec_reader_long(raw):
    _typed_or_valid(parse_spec, raw, LinearModel)
