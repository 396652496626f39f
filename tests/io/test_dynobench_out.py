"""`kinorrt plan ... --dynobench-out`: the written states and actions re-integrate with
Dynobench's own rule (Model_robot::step: x + dt * calcV(x, u)) to the written states, start
at the start, end in the goal, respect the bounds, and cost dt * len(actions)."""
import numpy as np
import pytest
import yaml

from kinorrt.cli.main import main
from kinorrt.problem.load import load_problem

pytest.importorskip("kinorrt.world.nearest")


def calc_v(robot_type: str, x, u):
    """Dynobench's calcV of the integrator robots, written out from its sources."""
    if robot_type == "integrator1_2d_v0":
        return np.array([u[0], u[1]])
    if robot_type in ("integrator2_2d_v0", "double_integrator_0"):
        return np.array([x[2], x[3], u[0], u[1]])
    if robot_type == "integrator2_3d_v0":
        return np.array([x[3], x[4], x[5], u[0], u[1], u[2]])
    raise AssertionError(robot_type)


@pytest.mark.parametrize("name,robot,robot_type,dt", [
    ("dynobench/integrator2_2d_v0_park", None, "integrator2_2d_v0", 0.1),
    ("dynobench/dbcbs_forest", 2, "double_integrator_0", 0.1),
    ("dynobench/integrator1_2d_v0_empty", None, "integrator1_2d_v0", 0.1),
    ("dynobench/integrator2_3d_v0_swap2", 1, "integrator2_3d_v0", 0.1),
])
def test_result_reintegrates_with_dynobench_euler(tmp_path, capsys, name, robot, robot_type, dt):
    out = tmp_path / "result.yaml"
    args = ["plan", name, "--nodes", "600", "--seed", "2", "--dynobench-out", str(out),
            "--out", str(tmp_path / "t.json")]
    if robot is not None:
        args += ["--robot", str(robot)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    if robot is not None:
        assert f"planning robots[{robot}] ({robot_type})" in printed
    data = yaml.safe_load(out.read_text())
    X, U = np.array(data["states"]), np.array(data["actions"])
    problem = load_problem(name, robot=robot)
    assert X.shape == (data["num_states"], problem.n) and U.shape == (data["num_actions"], problem.m)
    assert len(X) == len(U) + 1 and data["cost"] == pytest.approx(dt * len(U))
    np.testing.assert_array_equal(X[0], problem.start)
    x = X[0].copy()
    for k, u in enumerate(U):
        x = x + dt * calc_v(robot_type, x, u)
        np.testing.assert_allclose(x, X[k + 1], atol=1e-9)
    d = problem.world.dim
    assert np.linalg.norm(x[:d] - problem.goal.state[:d]) <= 0.05 * np.sqrt(d) + 1e-9
    np.testing.assert_allclose(x[d:], problem.goal.state[d:], atol=1e-6)
    assert np.all(np.abs(U) <= problem.input_upper + 1e-12)
    assert np.all(np.abs(X[:, d:]) <= problem.state_upper[d:] + 1e-9)
    assert problem.world.points_free(X[:, :d]).all()
    info = data["info"]
    assert data["feasible"] == 1 and info["goal_reached"] and info["collision_free"]
    assert info["max_position_deviation"] <= dt / 2 * 0.5 * np.sqrt(d) + 1e-6   # dt/2 |v|
    assert info["planned_duration"] <= data["cost"] < info["planned_duration"] + dt + 1e-9


def test_dynobench_out_needs_a_dynobench_problem(tmp_path, capsys):
    assert main(["plan", "di2d", "--nodes", "50", "--dynobench-out", str(tmp_path / "r.yaml")]) == 2
    assert "--dynobench-out: expected a Dynobench problem" in capsys.readouterr().err
    assert not (tmp_path / "r.yaml").exists()
