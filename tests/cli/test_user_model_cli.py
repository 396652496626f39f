"""A user's models through the ``kinorrt`` command: ``codegen`` into a temporary folder,
``plan`` on a problem file naming it, the trajectory file it writes checked by the
independent checker (tests/independent.py, from the file's edges); and the bad inputs a user
writes for such models (specs, problems, flags), each refused with exit code 2, a one-line
message naming the field and the expected form, no traceback, and the files already
written left alone."""
from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import kinorrt
from independent import check_path
from kinorrt.cli.main import main
from kinorrt.problem.load import load_problem
from user_specs import PROBLEMS, SPECS


def _edges_of(traj: dict):
    """The file's edges as the `Edge`-like records check_path reads."""
    return [SimpleNamespace(**{k: (np.array(v, float) if isinstance(v, list) else v)
                               for k, v in e.items()}) for e in traj["edges"]]


@pytest.mark.parametrize("name,planner", [("spiral4", "kino"), ("damped4", "kinodynamic"),
                                          ("penalty4", "kino-informed"),
                                          pytest.param("mixed8", "kino", marks=pytest.mark.slow),
                                          pytest.param("lag3", "kino-informed",
                                                       marks=pytest.mark.slow)])
def test_codegen_then_plan_then_the_written_path_is_valid(user_models, tmp_path, capsys, name,
                                                          planner):
    um = user_models(name)                 # kinorrt codegen SPEC --out FOLDER
    out = tmp_path / "traj.json"
    code = main(["plan", str(um.problem), "--planner", planner, "--nodes", "300", "--seed", "1",
                 "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 0, err
    traj = json.loads(out.read_text())
    assert traj["solved"] and Path(traj["model"]).name == name and traj["planner"] == planner
    problem = load_problem(um.problem)
    model = kinorrt.load_model(problem.model)
    res = SimpleNamespace(solved=True, counts=traj["counts"], path=_edges_of(traj))
    check_path(problem, model, res)
    assert traj["cost"] == pytest.approx(sum(e.cost for e in res.path), rel=1e-9)
    # the samples are the edges' states (a spot check at the middle of each edge)
    t, x = np.array(traj["samples"]["t"]), np.array(traj["samples"]["x"])
    for e in res.path[:3]:
        mid = e.t0 + e.tf / 2
        k = int(np.argmin(np.abs(t - mid)))
        want = model.trajectory(e.x0, e.lam, e.tf, np.array([t[k] - e.t0]), x1=e.x1)[0][0]
        np.testing.assert_allclose(x[k], want, atol=1e-6 * max(1.0, np.abs(want).max()))


# ----------------------------------------------------------------- bad inputs
BASE = SPECS["spiral4"]                  # an unstable model: the modal path of codegen
SPIRAL_B = "B = [[0,0],[0,0],[1,0],[0,1]]"
SPIRAL_R = "R = [[1,0],[0,1]]"
SPIRAL_ROW = "[-1.01,0,0.2,0]"
BAD_SPECS = {
    # id: (spec text, field named, a text of the expected form)
    "uncontrollable": (BASE.replace(SPIRAL_B, "B = [[0,0],[0,0],[1,0],[0,0]]"), "A, B",
                       "rank 2, expected 4"),
    "uncontrollable-one-input": (
        SPECS["jordan4"].replace("[-1,1,0,0]", "[-1,0,0,0]").replace("B = [[0],[0],[0],[1]]",
                                                                     "B = [[0],[0],[1],[1]]"),
        "A, B", "not controllable"),
    "R-indefinite": (BASE.replace(SPIRAL_R, "R = [[1,2],[2,1]]"), "R", "positive definite"),
    "R-asymmetric": (BASE.replace(SPIRAL_R, "R = [[1,0.5],[0,1]]"), "R", "symmetric"),
    "R-not-square": (BASE.replace(SPIRAL_R, "R = [[1,0,0],[0,1,0]]"), "R", "shape 2x2"),
    "R-1e300": (BASE.replace(SPIRAL_R, "R = [[1e300,0],[0,1]]"), "R[0][0]", "[1e-100, 1e+100]"),
    "A-nan": (BASE.replace(SPIRAL_ROW, "[nan,0,0.2,0]"), "A[2][0]", "finite number"),
    "A-inf": (BASE.replace(SPIRAL_ROW, "[-inf,0,0.2,0]"), "A[2][0]", "finite number"),
    "A-1e300": (BASE.replace(SPIRAL_ROW, "[1e300,0,0.2,0]"), "A[2][0]", "double precision"),
    "B-1e300": (BASE.replace(SPIRAL_B, "B = [[0,0],[0,0],[1e300,0],[0,1]]"), "B[2][0]",
                "double precision"),
    "c-inf": (BASE.replace(SPIRAL_R, SPIRAL_R + "\nc = [0, 0, inf, 0]"), "c[2]", "finite"),
    "A-short-row": (BASE.replace(SPIRAL_ROW, "[-1.01,0,0.2]"), "A", "different lengths"),
    "B-rows": (BASE.replace(SPIRAL_B, "B = [[0,0],[1,0],[0,1]]"), "B", "shape 4x2"),
    "c-length": (BASE.replace(SPIRAL_R, SPIRAL_R + "\nc = [0, 1]"), "c", "list of 4"),
    "S-shape": (BASE.replace(SPIRAL_R, SPIRAL_R + "\nS = [[1]]"), "S", "shape 2x2"),
    "S-indefinite": (BASE.replace(SPIRAL_R, SPIRAL_R + "\nS = [[1,3],[3,1]]"), "S",
                     "positive semi-definite"),
    "partition-overlap": (BASE.replace('free = ["vx", "vy"]', 'free = ["px", "vy"]'), "free",
                          "exactly once"),
    "partition-unknown": (BASE.replace('free = ["vx", "vy"]', 'free = ["vx", "vz"]'), "free",
                          "not a state name"),
    "partition-nothing-sampled": (
        BASE.replace('sampled = ["px", "py"]', "sampled = []").replace(
            'free = ["vx", "vy"]', 'free = ["px", "py", "vx", "vy"]'), "sampled", "at least one"),
    # every state sampled: no x2 for the PFF kinds of a model whose A is not nilpotent
    "partition-nothing-free": (
        BASE.replace('sampled = ["px", "py"]', 'sampled = ["px", "py", "vx", "vy"]').replace(
            'free = ["vx", "vy"]', "free = []"), "free", "at least one free"),
}


def _run(argv, capsys):
    code = main(argv)
    return code, capsys.readouterr().err


def _refused(code, err, field, form):
    lines = [ln for ln in err.strip().splitlines() if "scaled to the domain" not in ln]
    assert code == 2, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert len(lines) == 1 and ": error: " in lines[0], err
    assert f"error: {field}" in lines[0] and form in lines[0], err


@pytest.mark.parametrize("case", list(BAD_SPECS))
def test_bad_spec_is_refused_naming_the_field(case, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("KINORRT_DEBUG", raising=False)
    text, field, form = BAD_SPECS[case]
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")       # a user's file in the output folder
    _refused(*_run(["codegen", str(spec), "--out", str(out)], capsys), field, form)
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
    assert (out / "mine.txt").read_text() == "keep"


PROBLEM = PROBLEMS["spiral4"]
BAD_PROBLEMS = {
    "start-in-collision": (("start = [-3, -3, 0, 0]", "start = [0.2, 0, 0, 0]"), "start",
                           "in collision"),
    "goal-in-collision": (("state = [3, 3, 0, 0]", "state = [0, 0.3, 0, 0]"), "goal.state",
                          "in collision"),
    "goal-outside-domain": (("state = [3, 3, 0, 0]", "state = [7, 3, 0, 0]"), "goal.state",
                            "outside the domain"),
    "goal-outside-state-bounds": (("state = [3, 3, 0, 0]", "state = [3, 3, 9, 0]"),
                                  "goal.state", "outside the state bounds"),
    "start-outside-state-bounds": (("start = [-3, -3, 0, 0]", "start = [-3, -3, 0, -8]"),
                                   "start", "outside the state bounds"),
    "start-nan": (("start = [-3, -3, 0, 0]", "start = [-3, nan, 0, 0]"), "start[1]", "finite"),
    "start-1e300": (("start = [-3, -3, 0, 0]", "start = [-3, 1e300, 0, 0]"), "start",
                    "outside the domain"),
    "start-length": (("start = [-3, -3, 0, 0]", "start = [-3, -3, 0]"), "start", "list of 4"),
    "goal-length": (("state = [3, 3, 0, 0]", "state = [3, 3]"), "goal.state", "list of 4"),
    "input-bounds-length": (("input_lower = [-20, -20]", "input_lower = [-20]"),
                            "bounds.input_lower", "list of 2"),
    "input-bounds-crossed": (("input_lower = [-20, -20]", "input_lower = [30, -20]"),
                             "bounds.input_lower", "exceeds"),
    "sampling-length": (("lower = [-2, -2]\nupper = [2, 2]", "lower = [-2, -2, 0]\nupper = [2, 2]"),
                        "sampling.lower", "expected 4 numbers"),
    "obstacle-dimension": (("center = [0, 0]", "center = [0, 0, 0]"), "obstacles[0].center",
                           "list of 2"),
    "model-is-the-spec": (("{folder}", "{folder}.toml"), "model", "manifest.json"),
}


@pytest.mark.parametrize("case", list(BAD_PROBLEMS))
def test_bad_problem_is_refused_before_planning(case, user_models, tmp_path, capsys,
                                                monkeypatch):
    monkeypatch.delenv("KINORRT_DEBUG", raising=False)
    (old, new), field, form = BAD_PROBLEMS[case]
    assert old in PROBLEM
    um = user_models("spiral4")
    path = tmp_path / "p.toml"
    path.write_text(PROBLEM.replace(old, new).format(folder=um.folder))
    out = tmp_path / "traj.json"
    out.write_text("earlier result")
    _refused(*_run(["plan", str(path), "--nodes", "20", "--out", str(out), "--quiet"], capsys),
             field, form)
    assert out.read_text() == "earlier result"


BAD_FLAGS = {
    "nodes-negative": (["--nodes", "-1"], "argument --nodes", "positive integer"),
    "planner-unknown": (["--planner", "rrt"], "argument --planner", "invalid choice"),
    "time-nan": (["--time", "nan"], "argument --time", "positive number"),
    "seed-text": (["--seed", "one"], "argument --seed", "integer >= 0"),
    "refine-non-nilpotent": (["--refine"], "model", "nilpotent"),
    "plot-3d-on-2d": (["--plot-3d", "{tmp}/p.png"], "--plot-3d", "3-D problem"),
    "robot-not-dynobench": (["--robot", "1"], "--robot", "Dynobench"),
    "nlp-on-linear": (["--nlp", "accepted"], "", "[nonlinear]"),
    "nlp-on-linear-names-the-folder": (["--nlp", "accepted"], "", "toml --out /"),
    "plot-extension": (["--plot", "{tmp}/p.foo"], "--plot", "extension"),
    "out-folder": (["--out", "{tmp}"], "--out", "folder"),
}


@pytest.mark.parametrize("case", list(BAD_FLAGS))
def test_bad_flag_is_refused_before_planning(case, user_models, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("KINORRT_DEBUG", raising=False)
    flags, field, form = BAD_FLAGS[case]
    um = user_models("spiral4")
    keep = tmp_path / "keep.json"
    keep.write_text("earlier result")
    argv = ["plan", str(um.problem), "--nodes", "20", "--quiet"]
    argv += [a.replace("{tmp}", str(tmp_path)) for a in flags]
    try:
        code, err = _run(argv, capsys)
    except SystemExit as exc:                # argparse refuses the flag
        code, err = exc.code, capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("usage")
             and not ln.startswith(" ") and "scaled to the domain" not in ln]
    assert code == 2, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert len(lines) == 1 and re.search(r"error: ", lines[0]), err
    assert f"error: {field}" in lines[0] and form in lines[0], err
    assert keep.read_text() == "earlier result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.json"]


def test_an_altered_user_model_names_the_command_that_regenerates_it(user_models, tmp_path,
                                                                     capsys, monkeypatch):
    """The regenerate hint of a user's folder names that folder (the manifest's command,
    ``kinorrt codegen models/<name>.toml``, is the repository's and writes generated/)."""
    import shutil
    monkeypatch.delenv("KINORRT_DEBUG", raising=False)
    um = user_models("spiral4")
    folder = tmp_path / "mine"
    shutil.copytree(um.folder, folder)
    spec = folder / "spec.toml"
    spec.write_text(spec.read_text().replace("R = [[1,0],[0,1]]", "R = [[2,0],[0,1]]"))
    problem = tmp_path / "p.toml"
    problem.write_text(PROBLEM.format(folder=folder))
    code, err = _run(["plan", str(problem), "--nodes", "20", "--quiet"], capsys)
    _refused(code, err, "model", "altered since generation")
    assert f"--out {folder}`" in err and "models/spiral4.toml" not in err, err
