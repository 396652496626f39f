"""Problem files: bundled problems, Dynobench instances, and every kind of bad input."""
import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import kinorrt.problem.core
import kinorrt.problem.load as kp
from kinorrt.problem.dynobench import load_dynobench
from kinorrt.errors import ArtifactError, ProblemError
from kinorrt.problem.load import Goal, load_problem

DYNOBENCH = kp.BUNDLED_DIR / "dynobench"         # bundled copies (SOURCES.md there)
INSTANCES = ["integrator2_2d_v0_empty.yaml", "integrator2_2d_v0_park.yaml",
             "dbcbs_forest.yaml"]


def fake_model(n=4, m=2, d=2, bounds=None):
    names = ["px", "py", "pz"][:d] + [f"s{i}" for i in range(n - d)]
    return SimpleNamespace(n=n, m=m, sampled=np.arange(d), free=np.arange(d, n),
                           state_names=names, bounds=bounds or {})


DI2 = fake_model()
BASE = """
model = "double_integrator_2d"
robot_radius = 0.1
start = [2, 2, 0, 0]
[domain]
lower = [0, 0]
upper = [20, 20]
[[obstacles]]
type = "sphere"
center = [10, 10]
radius = 3
[goal]
state = [18, 18, 0, 0]
tolerance = 0.2
[sampling]
lower = [-2, -2]
upper = [2, 2]
"""


def write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load_text(tmp_path, text, model=DI2, name="p.toml"):
    return load_problem(write(tmp_path, text, name), model_info=model)


def test_bundled_di2d_matches_paper():
    p = load_problem("di2d", model_info=DI2)
    assert p.name == "di2d" and p.model == "double_integrator_2d"
    assert [(o.center.tolist(), o.radius) for o in p.world.obstacles] == [
        ([6, 6], 3), ([15, 14], 3), ([10, 11], 2), ([5, 15], 3.5), ([15, 5], 3)]
    assert p.world.robot_radius == 0.1
    np.testing.assert_array_equal(p.start, [2, 2, 0, 0])
    np.testing.assert_array_equal(p.goal.state, [18, 18, 0, 0])
    np.testing.assert_array_equal(p.goal.tolerance, [0.1, 0.1, 0, 0])
    np.testing.assert_array_equal(p.sample_lower, [0, 0, -2, -2])
    np.testing.assert_array_equal(p.sample_upper, [20, 20, 2, 2])
    assert (p.planner.step, p.planner.radius, p.planner.gamma) == (4, 3, 60)
    np.testing.assert_array_equal(p.position, [0, 1])
    assert np.all(np.isinf(p.state_upper)) and p.m == 2 and p.n == 4


def test_bundled_di2d_region_differs_only_in_the_goal():
    """di2d_region is di2d with the velocity left free at the goal."""
    a, b = load_problem("di2d", model_info=DI2), load_problem("di2d_region", model_info=DI2)
    np.testing.assert_array_equal(b.goal.tolerance, [0.1, 0.1, math.inf, math.inf])
    np.testing.assert_array_equal(a.goal.state, b.goal.state)
    assert a.world == b.world and a.planner == b.planner
    for f in ("start", "sample_lower", "sample_upper", "state_lower", "state_upper"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_bundled_di3d_and_quadrotor():
    p = load_problem("di3d", model_info=fake_model(6, 3, 3))
    centers = sorted(tuple(o.center.tolist()) for o in p.world.obstacles)
    assert len(centers) == 9 and (10, 10, 10) in centers and (5, 15, 5) in centers
    np.testing.assert_array_equal(p.sample_lower, [0, 0, 0, -1, -1, -1])
    assert (p.planner.step, p.planner.radius) == (5, 5)
    q = load_problem("quadrotor", model_info=fake_model(10, 3, 3))
    assert [o.lo.tolist() + o.hi.tolist() for o in q.world.obstacles][0] == [6, 0, 0, 8, 5, 10]
    np.testing.assert_array_equal(q.sample_upper, [20, 10, 10, 2, 2, 2, 1, 1, 4, 4])
    np.testing.assert_array_equal(q.goal.state[:3], [18, 8, 8])
    assert q.goal.tolerance[3:].max() == 0 and q.planner.step == 4


def test_bundled_rect_world_has_velocity_and_input_bounds():
    p = load_problem("di2d_rect_bounded", model_info=fake_model(4, 2, 2))
    assert len(p.world.obstacles) == 6 and all(hasattr(o, "lo") for o in p.world.obstacles)
    np.testing.assert_array_equal(p.state_upper[2:], [1.5, 1.5])
    np.testing.assert_array_equal(p.state_lower[2:], [-1.5, -1.5])
    np.testing.assert_array_equal(p.input_upper, [1.5, 1.5])
    assert np.isinf(p.state_upper[:2]).all() and p.goal.tolerance[2:].max() == 0
    assert not p.world.point_free([10, 7]) and p.world.point_free([15, 7])   # the gap


def test_problem_is_frozen_and_read_only():
    p = load_problem("di2d", model_info=DI2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.name = "x"
    with pytest.raises(ValueError):
        p.start[0] = 5.0


def test_goal_tolerance_forms(tmp_path):
    text = BASE.replace("tolerance = 0.2", 'tolerance = [0.5, 0.5, "inf", "inf"]')
    g = load_text(tmp_path, text).goal
    np.testing.assert_array_equal(g.free, [2, 3])
    assert g.contains([18.4, 17.6, 3.0, -9.0]) and not g.contains([18.6, 18, 0, 0])
    exact = Goal(np.zeros(2), np.zeros(2))
    assert exact.contains([0, 0]) and not exact.contains([0, 1e-9])
    with pytest.raises(ProblemError, match="goal.tolerance"):
        Goal(np.zeros(2), np.array([-1.0, 0.0]))


def test_yaml_same_format_and_box_forms(tmp_path):
    text = """
model: double_integrator_2d
start: [2, 2, 0, 0]
position: [px, py]
domain: {lower: [0, 0], upper: [20, 20]}
obstacles:
  - {type: box, center: [10, 10], size: [4, 2]}
  - {type: box, lo: [0, 15], hi: [3, 16]}
goal: {state: [18, 18, 0, 0]}
bounds: {state_lower: [-.inf, "-inf", -1, -1], state_upper: [.inf, "inf", 1, 1]}
"""
    p = load_text(tmp_path, text, name="w.yaml")
    box = p.world.obstacles[0]
    np.testing.assert_array_equal(box.lo, [8, 9])
    np.testing.assert_array_equal(box.hi, [12, 11])
    # sampling defaults: domain for positions, finite state bounds for the rest
    np.testing.assert_array_equal(p.sample_lower, [0, 0, -1, -1])
    np.testing.assert_array_equal(p.goal.tolerance, [0, 0, 0, 0])
    assert p.name == "w"


def test_model_bounds_used_and_overridden(tmp_path):
    model = fake_model(bounds={"input_lower": [-3, -3], "input_upper": [3, 3]})
    p = load_text(tmp_path, BASE, model=model)
    np.testing.assert_array_equal(p.input_upper, [3, 3])
    p = load_text(tmp_path, BASE + "[bounds]\ninput_upper = [1, 2]\n", model=model)
    np.testing.assert_array_equal(p.input_upper, [1, 2])
    np.testing.assert_array_equal(p.input_lower, [-3, -3])


@pytest.mark.parametrize("edit, field, message", [
    (("", "colour = 1\n"), "problem", "unknown key.*'colour'.*known:.*'obstacles'"),
    (("start = [2, 2, 0, 0]", "start = [2, 2, 0]"), "start", "list of 4 numbers"),
    (("start = [2, 2, 0, 0]", "start = [10, 11, 0, 0]"), "start", "collision"),
    (("start = [2, 2, 0, 0]", "start = [2, 20.5, 0, 0]"), "start", "outside the domain"),
    (("state = [18, 18, 0, 0]", "state = [25, 18, 0, 0]"), "goal.state", "outside the domain"),
    (("upper = [20, 20]", 'upper = [20, "abc"]'), "domain.upper[1]", "expected a number"),
    (("upper = [20, 20]", "upper = [20, nan]"), "domain.upper[1]", "finite"),
    (("lower = [-2, -2]\n", ""), "sampling.lower", "required.*s0"),
    (("lower = [-2, -2]\n", "lower = [-2, -2, 0]\n"), "sampling.lower", "4 numbers"),
    (('type = "sphere"', 'type = "cone"'), "obstacles[0].type", "'sphere', 'box', 'polygon' or 'polytope'"),
    (("radius = 3", "radius = 3\nheight = 2"), "obstacles[0]", "unknown key.*height"),
    (("radius = 3", "radius = -3"), "obstacles[0].radius", "positive"),
    (("center = [10, 10]", "center = [10, 10, 1]"), "obstacles[0].center", "2 numbers"),
    (("tolerance = 0.2", "tolerance = -1"), "goal.tolerance", ">= 0"),
    (("tolerance = 0.2", "tolerance = 0.2\nspeed = 1"), "goal", "unknown key"),
    (("", "[planner]\nstep = -1\n"), "planner.step", "positive"),
    (("", "[planner]\nstepp = 1\n"), "planner", "unknown key.*stepp.*known"),
    (("", "[bounds]\nstate_lower = [0, 0, 1, 1]\n"), "start", "state bounds"),
    (("", "position = [0, 7]\n"), "position", "not a state name"),
    (("robot_radius = 0.1", "robot_radius = true"), "robot_radius", "expected a number"),
])
def test_bad_problem_names_field(tmp_path, edit, field, message):
    old, new = edit
    if old:
        text = BASE.replace(old, new, 1)
    else:   # a table goes at the end, a top-level key at the start
        text = BASE + new if new.startswith("[") else new + BASE
    with pytest.raises(ProblemError, match=message) as exc:
        load_text(tmp_path, text)
    assert exc.value.field == field


@pytest.mark.parametrize("obstacle, field, message", [
    ('type = "polygon"\nvertices = [[4, 4], [6, 8], [8, 4], [7, 7]]', "obstacles[1].vertices",
     "convex polygon.*turns the other way at vertex"),
    ('type = "polygon"\nvertices = [[4, 4], [6, 4], [8, 4], [6, 6]]', "obstacles[1].vertices",
     "collinear"),
    ('type = "polygon"\nvertices = [[4, 4, 0], [6, 4, 0], [6, 6, 0]]',
     "obstacles[1].vertices[0]", "2 numbers"),
    ('type = "polygon"\nvertices = [[4, 4], [6, 4]]', "obstacles[1].vertices",
     "at least 3 vertices"),
    ('type = "polygon"\nA = [[1, 0]]', "obstacles[1]", "unknown key.*'A'"),
    ('type = "polytope"\nA = [[1, 0], [0, 1]]\nb = [5, 5]', "obstacles[1]", "bounded"),
    ('type = "polytope"\nA = [[1, 0], [-1, 0], [0, 1], [0, -1]]\nb = [5, -6, 5, -4]',
     "obstacles[1]", "non-empty interior.*empty"),
    ('type = "polytope"\nA = [[1, 0], [-1, 0], [0, 1], [0, -1]]\nb = [5, -5, 5, -4]',
     "obstacles[1]", "non-empty interior.*flat"),
    ('type = "polytope"\nA = [[1, 0], [-1, 0]]\nb = [5]', "obstacles[1].b", "2 numbers"),
    ('type = "polytope"\nA = [[1, 0, 0]]\nb = [5]', "obstacles[1].A[0]", "2 numbers"),
    ('type = "polytope"\nA = [[1, 0]]', "obstacles[1]", "either vertices.*or half-spaces"),
    ('type = "polytope"\nvertices = [[4, 4], [6, 4], [6, 6]]\nb = [1]', "obstacles[1]",
     "either vertices"),
])
def test_bad_polygons_and_polytopes_name_the_field(tmp_path, obstacle, field, message):
    with pytest.raises(ProblemError, match=message) as exc:
        load_text(tmp_path, BASE + "\n[[obstacles]]\n" + obstacle + "\n")
    assert exc.value.field == field


def test_polygons_and_polytopes_load_and_block_the_start(tmp_path):
    tri = '[[obstacles]]\ntype = "polygon"\nvertices = [[1, 1], [4, 1], [2.5, 4]]\n'
    with pytest.raises(ProblemError, match="collision") as exc:
        load_text(tmp_path, BASE + "\n" + tri)
    assert exc.value.field == "start"
    box = ('[[obstacles]]\ntype = "polytope"\nA = [[1, 0], [-1, 0], [0, 1], [0, -1]]\n'
           'b = [16, -14, 6, -4]\n')
    p = load_text(tmp_path, BASE + "\n" + box)
    ob, (h,) = p.world.obstacles[1], p.world.polytopes        # as given, as checked (+0.1)
    assert sorted(map(tuple, np.round(ob.vertices, 6))) == [(14, 4), (14, 6), (16, 4), (16, 6)]
    np.testing.assert_allclose(h.lo, [13.9, 3.9], atol=1e-7)
    assert not p.world.point_free([15, 5]) and p.world.point_free([13.85, 5])


def test_missing_required_and_dimension_mismatch(tmp_path):
    with pytest.raises(ProblemError) as exc:
        load_text(tmp_path, BASE.replace("start = [2, 2, 0, 0]\n", ""))
    assert exc.value.field == "start"
    with pytest.raises(ProblemError, match="list of 6 numbers") as exc:
        load_text(tmp_path, BASE, model=fake_model(6, 3, 2))
    assert exc.value.field == "start"


def test_unknown_model_and_unknown_problem(tmp_path, monkeypatch):
    def no_model(name):
        raise ArtifactError(f"no generated model {name!r}")
    monkeypatch.setattr(kinorrt.problem.core, "_load_model", no_model)
    with pytest.raises(ProblemError, match="cannot load model 'nope'") as exc:
        load_problem(write(tmp_path, BASE.replace("double_integrator_2d", "nope")))
    assert exc.value.field == "model"
    with pytest.raises(ProblemError, match="bundled:.*di2d") as exc:
        load_problem("no_such_problem")
    assert exc.value.field == "problem"
    with pytest.raises(ProblemError, match="cannot read"):
        load_problem(write(tmp_path, "start = [1, 2"), model_info=DI2)


def test_model_path_resolved_relative_to_file(tmp_path):
    sub = tmp_path / "probs"
    sub.mkdir()
    p = load_problem(write(sub, BASE.replace('"double_integrator_2d"', '"../gen/my_model"')),
                     model_info=DI2)
    assert Path(p.model) == (tmp_path / "gen" / "my_model").resolve()


@pytest.mark.parametrize("name", ["di2d", "di2d_region", "di2d_rect_bounded", "di3d", "quadrotor",
                                  "quadrotor_code"])
def test_bundled_problems_fit_real_models(name):
    steering = pytest.importorskip("kinorrt.steering.model")
    p = load_problem(name)                       # dimensions checked against the real model
    model = steering.load_model(p.model)
    assert (p.n, p.m) == (model.n, model.m)
    np.testing.assert_array_equal(p.position, model.sampled)


@pytest.mark.parametrize("name", INSTANCES)
def test_dynobench_instances_load(name):
    p = load_problem(DYNOBENCH / name, model_info=DI2)
    assert p.model == "double_integrator_2d" and p.world.robot_radius == pytest.approx(0.1)
    np.testing.assert_array_equal(p.state_upper, [math.inf, math.inf, 0.5, 0.5])
    np.testing.assert_array_equal(p.input_lower, [-2.0, -2.0])
    np.testing.assert_array_equal(p.sample_upper[2:], [0.5, 0.5])
    np.testing.assert_array_equal(p.goal.tolerance[2:], [0, 0])
    size = np.max(p.world.upper - p.world.lower)
    assert p.planner.step == pytest.approx(0.2 * size)
    assert p.planner.radius == pytest.approx(0.15 * size)
    assert load_dynobench(DYNOBENCH / name, model_info=DI2).name == p.name


def test_dynobench_contents():
    park = load_problem(DYNOBENCH / "integrator2_2d_v0_park.yaml", model_info=DI2)
    assert park.name == "Integrator2_2d_v0-park"
    np.testing.assert_allclose(park.world.obstacles[0].lo, [0.45, 0.075])
    np.testing.assert_allclose(park.world.obstacles[0].hi, [0.95, 0.325])
    np.testing.assert_array_equal(park.goal.state, [1.9, 0.2, 0, 0])
    forest = load_problem(DYNOBENCH / "dbcbs_forest.yaml", model_info=DI2)
    assert forest.name == "dbcbs_forest.robot0" and len(forest.world.obstacles) == 9
    np.testing.assert_array_equal(forest.start, [0, -1, 0, 0])     # robots[0]
    other = load_dynobench(DYNOBENCH / "dbcbs_forest.yaml", model_info=DI2, robot=2)
    np.testing.assert_array_equal(other.start, [-0.5, 2, 0, 0])
    with pytest.raises(ProblemError, match="robot model file"):  # a model file, not a world
        load_problem(DYNOBENCH / "model_integrator2_2d_v0.yaml", model_info=DI2)


def test_dynobench_bad_instances(tmp_path):
    good = (DYNOBENCH / "integrator2_2d_v0_park.yaml").read_text()
    bad = {"goal: [1.9, 0.2, 0, 0]": ("goal: [0.7, 0.2, 0, 0]", "robots[0].goal", "collision"),
           "start: [0.7, 0.6, 0, 0]": ("start: [0.7, 0.6, 0.9, 0]", "robots[0].start",
                                      "state bounds"),
           "size: [0.5, 0.25]": ("size: [0.5, -0.25]", "environment.obstacles[0].size",
                                 "positive")}
    for old, (new, field, message) in bad.items():
        with pytest.raises(ProblemError, match=message) as exc:
            load_text(tmp_path, good.replace(old, new, 1), name="bad.yaml")
        assert exc.value.field == field


def test_problem_built_in_code_is_validated():
    from kinorrt.world.geometry import World
    from kinorrt.settings import PlannerSettings
    world = World([0, 0], [1, 1])
    kw = dict(name="c", model="double_integrator_2d", world=world, start=[0.5, 0.5, 0, 0],
              goal=Goal(np.array([0.9, 0.9, 0, 0]), np.zeros(4)), sample_lower=[0, 0, -1, -1],
              sample_upper=[1, 1, 1, 1], position=[0, 1], planner=PlannerSettings(),
              state_lower=[-np.inf] * 4, state_upper=[np.inf] * 4, input_lower=[-1, -1],
              input_upper=[1, 1])
    p = kp.Problem(**kw)
    assert p.source == "" and p.position.dtype.kind == "i" and p.m == 2
    for change, field in [(dict(position=[0]), "position"), (dict(position=[0, 0]), "position"),
                          (dict(sample_upper=[1, 1, 1]), "sample_upper"),
                          (dict(sample_upper=[1, 1, -2, 1]), "sampling"),
                          (dict(input_upper=[1, 1, 1]), "input_upper"),
                          (dict(input_upper=[-2, 1]), "bounds.input_lower"),
                          (dict(goal=Goal(np.zeros(3), np.zeros(3))), "goal.state")]:
        with pytest.raises(ProblemError) as exc:
            kp.Problem(**{**kw, **change})
        assert exc.value.field == field
