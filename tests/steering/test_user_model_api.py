"""A user's model through the Python API the README documents: `generate_model` from arrays
(codegen/api.py) into a temporary folder, `kinorrt.load_model`, `steer`, `cost_at` and
`trajectory`, against the independent reference; and the bad inputs of those calls, each a
typed error naming the argument and the expected form."""
from __future__ import annotations

import numpy as np
import pytest

import kinorrt
from kinorrt.codegen.api import generate_model
from kinorrt.errors import SpecError, UsageError
from reference import NumericModel

# the unstable spiral 0.1 +- i on two axes, from arrays
A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-1.01, 0, 0.2, 0], [0, -1.01, 0, 0.2]])
B = np.vstack([np.zeros((2, 2)), np.eye(2)])


@pytest.fixture(scope="module")
def spiral(tmp_path_factory):
    folder = generate_model("spiral_api", A, B, np.eye(2), sampled=[0, 1],
                            state=["px", "py", "vx", "vy"],
                            out=tmp_path_factory.mktemp("api") / "spiral_api")
    return kinorrt.load_model(folder)


def test_generated_from_arrays_steers_as_the_reference(spiral):
    ref = NumericModel.of(spiral)
    rng = np.random.default_rng(2)
    x0 = rng.uniform(-1, 1, (6, 4)) * [5, 5, 1, 1]
    x1 = rng.uniform(-1, 1, (6, 4)) * [5, 5, 1, 1]
    for kind, tg in (("fixed", x1), ("pff", x1[:, :2])):
        b = spiral.steer(kind, x0, tg)
        best = ref.costs(kind, x0, tg, ref.search_grid(float(b.cost.max()) * 1.01)).min(1)
        assert (b.cost <= best * (1 + 1e-6)).all()
        np.testing.assert_allclose(b.cost, ref.costs_at(kind, x0, tg, b.tf), rtol=1e-8)
    # the edge reaches its target: from both ends, and forward from its costate
    b = spiral.steer("fixed", x0[:1], x1[:1])
    tf = float(b.tf[0])
    xe = spiral.trajectory(x0[0], b.lam[0], tf, np.array([0.0, tf]), x1=b.xf[0])[0]
    np.testing.assert_allclose(xe, [x0[0], x1[0]], atol=1e-9)
    xf = spiral.trajectory(x0[0], b.lam[0], tf, np.array([tf]))[0][0]
    np.testing.assert_allclose(xf, x1[0], atol=1e-6)


@pytest.mark.parametrize("call,field,form", [
    (lambda m: m.steer("fixed", np.full((1, 4), np.nan), np.ones((1, 4))), "x0", "finite"),
    (lambda m: m.steer("pff", np.zeros((1, 4)), [[np.inf, 0]]), "target", "finite"),
    (lambda m: m.cost_at("fixed", np.zeros((1, 4)), [[1, 2, np.nan, 0]], [1.0]), "target",
     "finite"),
    (lambda m: m.steer("fixed", [["a"] * 4], np.ones((1, 4))), "x0", "rows of 4 numbers"),
    (lambda m: m.steer("pff", np.zeros((2, 4)), np.ones((2, 4))), "target", "2 columns"),
    (lambda m: m.steer("pffs", np.zeros((1, 4)), np.ones((1, 2))), "kind", "expected one of"),
    (lambda m: m.steer("fixed", np.zeros((3, 4)), np.ones((2, 4))), "target", "1 or 3 rows"),
    (lambda m: m.trajectory(np.zeros(4), np.zeros(3), 1.0, [0.5]), "lam", "4 numbers"),
    (lambda m: m.trajectory(np.zeros(4), np.zeros(4), 1.0, [0.5], x1=np.zeros(5)), "x1",
     "4 numbers"),
    (lambda m: m.trajectory(np.zeros((2, 4)), np.zeros(4), 1.0, [0.5]), "x0", "4 numbers"),
])
def test_bad_steering_arguments_are_typed_errors(spiral, call, field, form):
    with pytest.raises(UsageError) as exc:
        call(spiral)
    assert exc.value.field == field and form in str(exc.value), str(exc.value)


def _gen(tmp_path, **over):
    args = dict(A=A, B=B, R=np.eye(2), sampled=[0, 1])
    args.update(over)
    return generate_model("bad", args.pop("A"), args.pop("B"), args.pop("R"),
                          out=tmp_path / "bad", **args)


@pytest.mark.parametrize("over,field,form", [
    (dict(c=[0, 0, np.inf, 0]), "c", "finite number"),
    (dict(A=np.where(A == 0.2, np.nan, A)), "A", "finite number"),
    (dict(S=np.array([[1.0, np.inf], [np.inf, 1]])), "S", "finite number"),
    (dict(A=A[:3]), "A", "3x3 array"),
    (dict(R=np.eye(3)), "R", "2x2"),
    (dict(R=np.array([[1.0, 2], [2, 1]])), "R", "positive definite"),
    (dict(B=np.vstack([np.zeros((2, 2)), [[1, 0], [0, 0]]])), "A, B", "not controllable"),
    (dict(sampled=[0, 1, 2, 3]), "free", "at least one free"),
    (dict(sampled=[0, 7]), "sampled", "out of range"),
])
def test_bad_arrays_are_refused_naming_the_field(tmp_path, over, field, form):
    with pytest.raises(SpecError) as exc:
        _gen(tmp_path, **over)
    assert exc.value.field == field and form in str(exc.value), str(exc.value)
    assert not (tmp_path / "bad").exists()


def test_infinite_bounds_from_arrays_still_mean_unbounded(tmp_path):
    folder = _gen(tmp_path, bounds={"input_lower": [-np.inf, -3], "input_upper": [np.inf, 3]})
    m = kinorrt.load_model(folder)
    assert m.bounds["input_lower"][0] == -np.inf and m.bounds["input_upper"][1] == 3
