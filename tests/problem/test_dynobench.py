"""Dynobench / db-CBS instances: every bundled one loads for every robot type it uses, the
robot-type table, multi-robot selection, model files, and the refusals."""
import numpy as np
import pytest

from kinorrt.errors import ProblemError
from kinorrt.problem.dynobench import ROBOT_TYPES, robot_of
from kinorrt.problem.load import BUNDLED_DIR, bundled_problems, load_problem

DYNO = BUNDLED_DIR / "dynobench"
INSTANCES = [n for n in bundled_problems() if n.startswith("dynobench/")]


def test_bundle_has_license_and_sources():
    text = (DYNO / "SOURCES.md").read_text()
    assert "MIT License" in (DYNO / "LICENSE.dynobench").read_text()
    assert "MIT License" in (DYNO / "LICENSE.db-cbs").read_text()
    for f in DYNO.glob("*.yaml"):
        assert f"| {f.name} |" in text, f"{f.name} has no source row"
    assert len(INSTANCES) >= 9


@pytest.mark.parametrize("name", INSTANCES)
def test_every_bundled_instance_loads_every_robot(name):
    kinorrt = pytest.importorskip("kinorrt.steering.model")
    type_name, rt, count = robot_of(BUNDLED_DIR / f"{name}.yaml")
    for k in range(count):
        p = load_problem(name, robot=k)
        model = kinorrt.load_model(p.model)
        assert p.model == rt.model and (p.n, p.m) == (model.n, model.m) == (rt.n, rt.dim)
        assert p.world.dim == rt.dim and p.position.tolist() == list(range(rt.dim))
        assert p.name.endswith(f".robot{k}") == (count > 1)
        bound = rt.max_acc if rt.order == 2 else rt.max_vel
        np.testing.assert_array_equal(p.input_upper, np.full(rt.dim, bound))
        np.testing.assert_array_equal(p.goal.tolerance[rt.dim:], 0)


def test_robot_types_table():
    assert set(ROBOT_TYPES) == {"integrator2_2d_v0", "double_integrator_0", "integrator2_3d_v0",
                                "integrator1_2d_v0"}
    si = load_problem("dynobench/integrator1_2d_v0_empty")
    assert si.model == "single_integrator_2d" and si.world.robot_radius == 0.0   # box, no obstacles
    np.testing.assert_array_equal(si.input_upper, [0.5, 0.5])
    di3 = load_problem("dynobench/integrator2_3d_v0_swap2", robot=1)
    np.testing.assert_array_equal(di3.start, [4, 2.5, 3, 0, 0, 0])
    np.testing.assert_array_equal(di3.state_upper[3:], [0.5] * 3)


def test_multi_robot_selection():
    a = load_problem("dynobench/dbcbs_forest")
    b = load_problem("dynobench/dbcbs_forest", robot=3)
    np.testing.assert_array_equal(a.start, [0, -1, 0, 0])
    np.testing.assert_array_equal(b.start, [0.5, -1, 0, 0])
    with pytest.raises(ProblemError, match=r"--robot: expected a robot index in 0\.\.3"):
        load_problem("dynobench/dbcbs_forest", robot=4)
    with pytest.raises(ProblemError, match="--robot: .* not a Dynobench instance"):
        load_problem("di2d", robot=0)


def _write(tmp_path, text, model=None, name="inst.yaml"):
    (tmp_path / name).write_text(text)
    if model is not None:
        (tmp_path / "model_integrator2_2d_v0.yaml").write_text(model)
    return tmp_path / name


PARK = (DYNO / "integrator2_2d_v0_park.yaml").read_text()


def test_unsupported_type_names_the_supported_ones(tmp_path):
    with pytest.raises(ProblemError, match=r"robots\[0\]\.type: robot type 'unicycle1_v0' is not "
                                           r"supported; expected one of \['double_integrator_0'"):
        load_problem(_write(tmp_path, PARK.replace("integrator2_2d_v0", "unicycle1_v0")))


def test_dimension_follows_the_type(tmp_path):
    text = PARK.replace("integrator2_2d_v0", "integrator2_3d_v0")
    with pytest.raises(ProblemError, match=r"environment\.min: expected a list of 3 numbers"):
        load_problem(_write(tmp_path, text))


def test_box_robot_among_obstacles_is_refused(tmp_path):
    text = (DYNO / "integrator1_2d_v0_empty.yaml").read_text().replace(
        "max: [1.0, 1.0]", "max: [1.0, 1.0]\n  obstacles:\n    - {type: box, center: [0.6, 0.5], "
                           "size: [0.1, 0.1]}")
    with pytest.raises(ProblemError, match="box shape .* shape: sphere"):
        load_problem(_write(tmp_path, text))


def test_model_file_overrides_and_is_validated(tmp_path):
    p = load_problem(_write(tmp_path, PARK, "dynamics: integrator2_2d\nshape: sphere\n"
                                            "radius: 0.05\nmax_vel: 0.8\nmax_acc: 1.5\n"))
    assert p.world.robot_radius == 0.05
    np.testing.assert_array_equal(p.state_upper[2:], [0.8, 0.8])
    np.testing.assert_array_equal(p.input_upper, [1.5, 1.5])
    for bad, match in [("max_vel: -1\n", r"max_vel: expected a positive"),
                       ("colour: red\n", r"unknown key"),
                       ("max_acc: 2\nmin_acc: -1\n", r"min_acc: expected -max"),
                       ("shape: cylinder\n", r"shape: expected 'sphere' or 'box'")]:
        with pytest.raises(ProblemError, match=match):
            load_problem(_write(tmp_path, PARK, bad))


def test_package_data_ships_every_bundled_file():
    import fnmatch
    import tomllib
    root = BUNDLED_DIR.parents[1]                                  # kinorrt/
    globs = tomllib.loads((root.parent / "pyproject.toml").read_text())[
        "tool"]["setuptools"]["package-data"]["kinorrt"]
    for f in BUNDLED_DIR.rglob("*"):
        if f.is_file():
            rel = f.relative_to(root).as_posix()
            assert any(fnmatch.fnmatch(rel, g) and rel.count("/") == g.count("/")
                       for g in globs), f"{rel} is not in the wheel's package-data"
