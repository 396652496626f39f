"""kinorrt.codegen.api: a model from numpy arrays or a python-control StateSpace, through the
ordinary pipeline, equals the one generated from the hand-written spec."""
import numpy as np
import pytest

import kinorrt
from kinorrt.codegen.api import from_statespace, generate_model, spec_text
from kinorrt.codegen.spec import load_spec
from kinorrt.errors import SpecError

A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]], float)
B = np.array([[0, 0], [0, 0], [1, 0], [0, 1]], float)
R = np.eye(2)


def _same_steering(folder):
    ours = kinorrt.load_model(folder, backend="serialized")
    ref = kinorrt.load_model("double_integrator_2d", backend="serialized")
    rng = np.random.default_rng(5)
    x0, tg = rng.uniform(-3, 3, (20, 4)), rng.uniform(-3, 3, (20, 2))
    a, b = ours.steer("pff", x0, tg), ref.steer("pff", x0, tg)
    np.testing.assert_allclose(a.tf, b.tf, rtol=1e-12)
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-12)
    return ours


def test_arrays_give_the_bundled_double_integrator(tmp_path):
    folder = generate_model("di_arrays", A, B, R, sampled=["px", "py"],
                            state=["px", "py", "vx", "vy"], input=["ax", "ay"],
                            bounds={"input_lower": [-2, -2], "input_upper": [2, 2]},
                            out=tmp_path / "di_arrays", compile=False)
    assert (folder / "manifest.json").is_file()
    spec = load_spec(folder / "spec.toml")
    assert list(spec.free) == [2, 3]                 # free defaults to the rest
    model = _same_steering(folder)
    np.testing.assert_array_equal(model.bounds["input_upper"], [2, 2])
    assert list(model.state_names) == ["px", "py", "vx", "vy"]


def test_statespace(tmp_path):
    control = pytest.importorskip("control", reason="python-control is optional")
    sys = control.ss(A, B, np.eye(4), np.zeros((4, 2)), states=["px", "py", "vx", "vy"],
                     inputs=["ax", "ay"])
    folder = from_statespace(sys, "di_ss", R, sampled=[0, 1], out=tmp_path / "di_ss",
                             compile=False)
    _same_steering(folder)
    with pytest.raises(SpecError, match="sys: expected a continuous-time system"):
        from_statespace(control.ss(A, B, np.eye(4), 0, dt=0.1), "d", R, sampled=[0, 1],
                        out=tmp_path / "d", compile=False)


def test_bad_arrays_name_the_field(tmp_path):
    with pytest.raises(SpecError, match=r"B: expected a 4x2 array"):
        spec_text("x", A, B[:3], R, sampled=[0, 1])
    with pytest.raises(SpecError, match=r"sampled: index 7 is out of range"):
        spec_text("x", A, B, R, sampled=[7])
    with pytest.raises(SpecError, match=r"A, B.*not controllable"):
        generate_model("x", A, np.zeros((4, 2)), R, sampled=[0, 1], out=tmp_path / "x",
                       compile=False)
    with pytest.raises(SpecError, match=r"bounds: unknown key"):
        spec_text("x", A, B, R, sampled=[0, 1], bounds={"speed": [1]})
    assert 'state_upper = ["inf", 1.5' in spec_text(
        "x", A, B, R, sampled=[0, 1], bounds={"state_upper": [np.inf, 1.5, 1, 1]})
