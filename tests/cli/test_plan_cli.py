"""`kinorrt plan`: argument errors, problem errors (exit 2, naming the field), and the run path
with a stand-in planner (exit 0 / 1, summary, --out, --plot, progress)."""
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import kinorrt.cli.plan as plan_cli
import kinorrt.problem.core
import kinorrt.problem.load as kp
from kinorrt.cli.main import main
from kinorrt.result import Edge, Result, Status
from kinorrt.settings import Budget


class LineModel:
    name = "double_integrator_2d"
    n, m = 4, 2
    sampled, free = np.arange(2), np.arange(2, 4)
    state_names = ["px", "py", "vx", "vy"]
    input_names = ["ax", "ay"]
    bounds = {}

    def trajectory(self, x0, lam, tf, t, x1=None):
        return x0 + (t / tf)[:, None] * lam, np.zeros((len(t), 2))


class FakePlanner:
    """Records the budget; 'solves' with one straight edge start -> goal (or fails)."""
    made = []

    def __init__(self, name, model, problem, rng, solved=True):
        self.name, self.problem, self.rng, self.solved = name, problem, rng, solved
        self.calls = []
        FakePlanner.made.append(self)

    def solve(self, budget, progress=None):
        self.calls.append((budget, progress))
        if progress is not None:
            progress(100, 40, math.inf)
            progress(200, 80, 12.5)
        p = self.problem
        path = [Edge(p.start, p.goal.state, 2.0, 12.5, p.goal.state - p.start)] \
            if self.solved else []
        return Result(Status.EXACT if self.solved else Status.TIMEOUT, self.name, 5,
                      12.5 if self.solved else math.inf, path, 80, 200, 0.05,
                      tree_states=np.array([p.start, p.goal.state]),
                      tree_parents=np.array([-1, 0]))


@pytest.fixture
def fake_backend(monkeypatch):
    FakePlanner.made.clear()
    monkeypatch.setattr(kinorrt.problem.core, "_load_model", lambda name: LineModel())
    monkeypatch.setattr(plan_cli, "_make_planner", FakePlanner)
    return FakePlanner.made


@pytest.mark.parametrize("argv, message", [
    (["di2d", "--nodes", "0"], "positive integer"),
    (["di2d", "--iterations", "many"], "positive integer"),
    (["di2d", "--time", "-1"], "positive number"),
    (["di2d", "--target-cost", "inf"], "positive number"),
    (["di2d", "--seed", "-3"], "integer >= 0"),
    (["di2d", "--planner", "rrt"], "invalid choice"),
    ([], "required: problem"),
])
def test_argument_errors_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plan"] + argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_problem_errors_exit_2_naming_field(tmp_path, capsys, fake_backend):
    assert main(["plan", "no_such_problem"]) == 2
    assert "error: problem: no file 'no_such_problem'" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text((kp.BUNDLED_DIR / "di2d.toml").read_text().replace(
        "start = [2, 2, 0, 0]", "start = [6, 6, 0, 0]"))
    assert main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "error: start:" in err and "collision" in err
    bad.write_text("colour = 3\n" + (kp.BUNDLED_DIR / "di2d.toml").read_text())
    assert main(["plan", str(bad)]) == 2
    assert "unknown key(s) ['colour']" in capsys.readouterr().err
    assert fake_backend == []                    # never got as far as planning


def test_unknown_model_exit_2(tmp_path, capsys, monkeypatch):
    def missing(name):
        raise kp.ProblemError("model", f"no model {name!r}")   # any KinorrtError is wrapped
    monkeypatch.setattr(kinorrt.problem.core, "_load_model", missing)
    assert main(["plan", "di2d"]) == 2
    assert "error: model: cannot load model 'double_integrator_2d'" in capsys.readouterr().err


def test_run_solved_writes_outputs(tmp_path, capsys, fake_backend):
    out, png = tmp_path / "t.json", tmp_path / "p.png"
    code = main(["plan", "di2d", "--planner", "kinodynamic", "--seed", "9",
                 "--out", str(out), "--plot", str(png)])
    assert code == 0
    (planner,) = fake_backend
    budget, progress = planner.calls[0]
    assert budget == Budget(nodes=2000) and progress is not None      # default budget
    assert planner.name == "kinodynamic" and planner.problem.name == "di2d"
    np.testing.assert_array_equal(planner.rng.random(3), np.random.default_rng(9).random(3))
    text = capsys.readouterr().out
    assert "status EXACT" in text and "cost 12.5" in text and "nodes 80" in text
    data = json.loads(out.read_text())
    assert data["status"] == "EXACT" and data["problem"] == "di2d" and len(data["edges"]) == 1
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_run_no_solution_quiet(tmp_path, capsys, fake_backend, monkeypatch):
    monkeypatch.setattr(plan_cli, "_make_planner",
                        lambda *a: FakePlanner(*a, solved=False))
    assert main(["plan", "di2d", "--iterations", "50", "--target-cost", "20", "--quiet"]) == 1
    budget, progress = fake_backend[0].calls[0]
    assert budget == Budget(iterations=50, target_cost=20.0) and progress is None
    assert capsys.readouterr().out == ""


def test_budgets_combine_whichever_first(fake_backend, capsys):
    assert main(["plan", "di2d", "--nodes", "10", "--time", "2", "--quiet"]) == 0
    assert fake_backend[0].calls[0][0] == Budget(nodes=10, time=2.0)
    assert main(["plan", "di2d", "--time", "2", "--clock", "cpu", "--quiet"]) == 0
    assert fake_backend[1].calls[0][0] == Budget(time=2.0, clock="cpu")


def test_progress_support_is_inspected(fake_backend, monkeypatch, capsys):
    class NoProgress(FakePlanner):
        def solve(self, budget):                 # an older planner without the parameter
            return super().solve(budget)
    monkeypatch.setattr(plan_cli, "_make_planner", NoProgress)
    assert main(["plan", "di2d", "--time", "1.5"]) == 0
    assert fake_backend[0].calls[0] == (Budget(time=1.5), None)
    assert plan_cli.accepts_progress(lambda budget, **kw: None)
    assert not plan_cli.accepts_progress(lambda budget: None)


def test_end_to_end_dynobench(tmp_path, capsys):
    pytest.importorskip("kinorrt.world.nearest")       # the real planner stack
    problem = "dynobench/integrator2_2d_v0_park"                  # bundled
    out = tmp_path / "park.json"
    code = main(["plan", problem, "--nodes", "200", "--seed", "1", "--out", str(out)])
    data = json.loads(out.read_text())
    assert code == (0 if data["solved"] else 1) and data["nodes"] == 200 and data["seed"] == 1
    if data["solved"]:
        x = np.array(data["samples"]["x"])
        np.testing.assert_allclose(x[-1], [1.9, 0.2, 0, 0], atol=1e-6)
        assert np.abs(x[:, 2:]).max() <= 0.5 + 1e-6          # Dynobench velocity limit


def test_progress_bar_reads_planner_calls():
    bar = plan_cli.ProgressBar(Budget(nodes=100), enabled=False)
    bar(300, 40, math.inf)                       # (iterations, nodes, best_cost)
    assert bar.bar.n == 40
    bar(iterations=400, nodes=150, best_cost=3.0)
    assert bar.bar.n == 100                      # clipped to the total
    bar(SimpleNamespace(iterations=1, nodes=7, best_cost=1.0))
    assert bar.bar.n == 7
    bar.close()
    it_bar = plan_cli.ProgressBar(Budget(iterations=10), enabled=False)
    it_bar({"iterations": 4, "nodes": 2, "best_cost": math.inf})
    assert it_bar.bar.n == 4
    it_bar.close()


def test_refine_flag(tmp_path, capsys):
    """--refine adds a valid refined trajectory to the JSON; it is refused (exit 2, before
    planning) with --nlp and for a model whose edges are not polynomials."""
    out = tmp_path / "r.json"
    assert main(["plan", "di2d", "--nodes", "400", "--seed", "1", "--refine", "--quiet",
                 "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    ref = data["refined"]
    assert ref["cost"] <= data["cost"]
    assert len(ref["knots"]) == len(ref["controls"]) + 1
    assert np.diff(ref["samples"]["t"]).max() <= 0.01 + 1e-12
    assert main(["plan", "di2d", "--refine", "--nlp", "accepted"]) == 2
    assert "--refine" in capsys.readouterr().err
    drag = tmp_path / "drag.toml"
    drag.write_text(kp.resolve("di2d").read_text().replace(
        '"double_integrator_2d"', '"double_integrator_drag_2d"'))
    assert main(["plan", str(drag), "--refine", "--out", str(tmp_path / "d.json")]) == 2
    assert "nilpotent" in capsys.readouterr().err
    assert not (tmp_path / "d.json").exists()
