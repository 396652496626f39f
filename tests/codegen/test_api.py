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


def test_a_one_state_model_with_no_free_part_is_generated_and_planned(tmp_path):
    """x' = u, every state sampled (free = []): generated (the emitter's slices keep their
    sizes for n = 1), compiled, and planned on a 1-D domain. The optimum of one edge over
    a distance D is tf = D, cost 2 D (cost tf + D^2 / tf), so the best path costs at least
    2 (D - tolerance); its edges join up and it ends in the goal region."""
    from kinorrt.planners.core import make_planner
    from kinorrt.problem.load import parse_problem
    from kinorrt.settings import Budget
    folder = generate_model("si1", [[0.0]], [[1.0]], [[1.0]], sampled=[0], free=[],
                            state=["p"], input=["v"], out=tmp_path / "si1")
    model = kinorrt.load_model(folder)
    assert model.n == 1 and list(model.sampled) == [0]
    b = model.steer("pff", np.array([[1.0]]), np.array([[4.0]]))
    assert b.tf[0] == pytest.approx(3.0, rel=1e-9) and b.cost[0] == pytest.approx(6.0)
    problem = parse_problem({"name": "line", "model": str(folder), "start": [1.0],
                             "domain": {"lower": [0.0], "upper": [10.0]},
                             "obstacles": [], "goal": {"state": [9.0], "tolerance": 0.1}})
    res = make_planner("kino", model, problem, np.random.default_rng(0)).solve(
        Budget(nodes=200))
    assert res.solved
    assert 2 * (8 - 0.1) - 1e-9 <= res.cost <= 16.5
    x = problem.start
    for e in res.path:
        np.testing.assert_allclose(e.x0, x, atol=1e-9)
        x = e.x1
    assert abs(x[0] - 9.0) <= 0.1 + 1e-9
