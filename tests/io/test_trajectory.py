"""Trajectory JSON: contents, dense sampling, round trip, atomic writes."""
import json
import math

import numpy as np
import pytest

import kinorrt.io.trajectory as tio
from kinorrt.errors import TrajectoryError
from kinorrt.result import Edge, Result, Status
from kinorrt.io.trajectory import read_trajectory, write_trajectory


class FakeModel:
    """x(t) = x0 + t * lam (a straight line), u(t) = [t, -t]."""
    name = "fake_2d"
    state_names = ["px", "py", "vx", "vy"]
    input_names = ["ax", "ay"]

    def __init__(self):
        self.calls = []

    def trajectory(self, x0, lam, tf, t, x1=None):
        self.calls.append((tf, len(t), float(t[0]), float(t[-1])))
        return x0 + t[:, None] * lam[None, :], np.stack([t, -t], axis=1)


class FakeProblem:
    name = "toy"
    model = "fake_2d"


def make_result(solved=True):
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    lam1 = np.array([1.0, 2.0, 0.0, 0.0])
    x1 = x0 + 0.5 * lam1
    lam2 = np.array([-1.0, 0.0, 0.0, 1.0])
    x2 = x1 + 0.123 * lam2
    path = [Edge(x0, x1, 0.5, 1.5, lam1, "pff"), Edge(x1, x2, 0.123, 0.7, lam2, "fixed", 0.25)]
    if not solved:
        return Result(Status.TIMEOUT, "kino", 3, math.inf, [], 10, 20, 0.1,
                      history=[(0.1, 10, math.inf)])
    return Result(Status.EXACT, "kino", 7, 2.2, path, 50, 80, 0.25,
                  history=[(0.1, 30, 3.0), (0.25, 50, 2.2)], counts={"steer_calls": 12})


def test_write_contents(tmp_path):
    model, out = FakeModel(), tmp_path / "traj.json"
    write_trajectory(out, make_result(), model, FakeProblem())
    data = json.loads(out.read_text())
    for key in ("status", "cost", "duration", "planner", "seed", "nodes", "iterations",
                "elapsed", "history", "edges", "samples"):
        assert key in data
    assert data["status"] == "EXACT" and data["solved"] is True
    assert data["cost"] == 2.2 and data["duration"] == pytest.approx(0.623)
    assert (data["planner"], data["seed"], data["nodes"], data["iterations"]) == ("kino", 7, 50, 80)
    assert data["problem"] == "toy" and data["model"] == "fake_2d"
    assert data["history"] == [[0.1, 30, 3.0], [0.25, 50, 2.2]]
    e0, e1 = data["edges"]
    assert e0["kind"] == "pff" and e1["kind"] == "fixed" and e1["penalty"] == 0.25
    assert e0["x0"] == [0, 0, 0, 0] and e0["x1"] == [0.5, 1.0, 0, 0] and e0["tf"] == 0.5
    assert e1["t0"] == 0.5 and e1["cost"] == 0.7


def test_samples_dense_and_continuous(tmp_path):
    model, out = FakeModel(), tmp_path / "traj.json"
    write_trajectory(out, make_result(), model, FakeProblem())
    s = read_trajectory(out)["samples"]
    t, x, u = s["t"], s["x"], s["u"]
    assert t[0] == 0 and t[-1] == pytest.approx(0.623)
    gaps = np.diff(t)
    assert gaps.max() <= 0.01 + 1e-12 and gaps.min() >= 0
    assert np.count_nonzero(gaps == 0) == 1                # the junction: left and right
    assert x.shape == (len(t), 4) and u.shape == (len(t), 2)
    # each edge sampled over its whole [0, tf]: 51 and 14 points (ceil(tf/0.01) + 1)
    assert [c[:2] for c in model.calls] == [(0.5, 51), (0.123, 14)]
    np.testing.assert_allclose(x[-1], [0.5 - 0.123, 1.0, 0.0, 0.123])
    k = np.searchsorted(t, 0.5)                # junction: the first edge's last sample, then
                                               # the second's first at the same time
    np.testing.assert_allclose(x[k], [0.5, 1.0, 0, 0])
    assert s["edge"][k] == 0 and s["edge"][k + 1] == 1
    np.testing.assert_allclose(u[k], [0.5, -0.5])


def test_stopped_by(tmp_path):
    """What ended solve() (Result.stopped_by / stop_detail) is one key; null when unset."""
    import dataclasses
    out = tmp_path / "stop.json"
    res = dataclasses.replace(make_result(), stopped_by="stall",
                              stop_detail="no new node in 500 iterations (obstacles)")
    write_trajectory(out, res, FakeModel(), FakeProblem())
    assert json.loads(out.read_text())["stopped_by"] == {
        "reason": "stall", "detail": "no new node in 500 iterations (obstacles)"}
    assert read_trajectory(out)["stopped_by"]["reason"] == "stall"
    write_trajectory(out, make_result(), FakeModel(), FakeProblem())
    assert json.loads(out.read_text())["stopped_by"] is None


def test_no_solution_round_trip(tmp_path):
    out = tmp_path / "none.json"
    write_trajectory(out, make_result(solved=False), FakeModel(), FakeProblem())
    assert json.loads(out.read_text())["cost"] is None      # valid JSON, no Infinity
    data = read_trajectory(out)
    assert data["cost"] == math.inf and data["history"][0][2] == math.inf
    assert data["edges"] == [] and data["samples"]["x"].shape == (0, 4)
    assert data["status"] == "TIMEOUT" and data["solved"] is False


def test_atomic_write_keeps_old_file(tmp_path, monkeypatch):
    out = tmp_path / "traj.json"
    write_trajectory(out, make_result(), FakeModel(), FakeProblem())
    before = out.read_text()

    def broken_dump(data, fh, **kw):
        fh.write('{"half": ')
        raise OSError("disk full")
    monkeypatch.setattr(tio.json, "dump", broken_dump)
    with pytest.raises(OSError, match="disk full"):
        write_trajectory(out, make_result(solved=False), FakeModel(), FakeProblem())
    assert out.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.json"]    # no temp left


def test_read_rejects_other_files(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text('{"format": "something"}')
    with pytest.raises(TrajectoryError, match="kinorrt-trajectory"):
        read_trajectory(bad)
    bad.write_text("{not json")
    with pytest.raises(TrajectoryError, match="cannot read"):
        read_trajectory(bad)


def test_written_file_gets_the_umask_mode(tmp_path):
    """Atomic writing goes through mkstemp (mode 0600); the file must end up like one
    written with open(): 0666 & ~umask."""
    import os

    from kinorrt.io.trajectory import write_json_atomic
    old = os.umask(0o022)
    try:
        write_json_atomic(tmp_path / "a.json", {"x": 1})
        assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644
        os.umask(0o077)
        write_json_atomic(tmp_path / "b.json", {"x": 1})
        assert (tmp_path / "b.json").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def test_junctions_carry_left_and_right_controls(tmp_path):
    """Two samples at each junction: linear interpolation of u then reproduces the piecewise
    control (FakeModel's u(t) = [t, -t] restarts at 0 on every edge)."""
    s = tio.sample_path(make_result().path, FakeModel())
    t, u, e = s["t"], s["u"], s["edge"]
    assert np.all(np.diff(t) >= 0)
    k = np.flatnonzero(np.diff(t) == 0)
    assert k.tolist() == [50] and t[50] == 0.5 and (e[50], e[51]) == (0, 1)
    np.testing.assert_allclose(u[50], [0.5, -0.5])          # left: the ending edge's
    np.testing.assert_allclose(u[51], [0.0, 0.0])           # right: the next edge's
    tq = np.linspace(0.4999, 0.5001, 5)
    want = np.where(tq < 0.5, tq, tq - 0.5)                 # the true control, first axis
    got = np.interp(tq, t, u[:, 0])
    assert np.abs(got[tq != 0.5] - want[tq != 0.5]).max() < 1e-9


def test_csv_and_npz_exports_with_metadata(tmp_path):
    from kinorrt.settings import Budget
    model = FakeModel()
    res = make_result()
    js = write_trajectory(tmp_path / "t.json", res, model, FakeProblem(),
                          budget=Budget(nodes=50, time=2.0))
    write_trajectory(tmp_path / "t.csv", res, model, FakeProblem(), budget=Budget(nodes=50))
    write_trajectory(tmp_path / "t.npz", res, model, FakeProblem(), budget=Budget(nodes=50))
    meta = js["meta"]
    assert meta["kinorrt_version"] == tio.__version__
    assert {k: meta["budget"][k] for k in ("nodes", "time")} == {"nodes": 50, "time": 2.0}
    assert meta["budget"]["stall"] == Budget(nodes=1).stall    # the termination limits too
    assert meta["planner"] == "kino" and meta["seed"] == 7
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert lines[0].startswith("# kinorrt-trajectory 1 {")
    head = json.loads(lines[0].split(" ", 3)[3])
    assert head["budget"]["nodes"] == 50 and "time" not in head["budget"]
    assert head["status"] == "EXACT" and head["cost"] == 2.2
    assert lines[1] == "t,edge,px,py,vx,vy,ax,ay"
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[2:]])
    s = tio.sample_path(res.path, model)
    np.testing.assert_array_equal(rows[:, 0], s["t"])
    np.testing.assert_array_equal(rows[:, 2:6], s["x"])
    np.testing.assert_array_equal(rows[:, 6:], s["u"])
    z = np.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(z["x"], s["x"]) and np.testing.assert_array_equal(z["t"], s["t"])
    assert z["state_names"].tolist() == ["px", "py", "vx", "vy"]
    assert json.loads(str(z["meta"]))["seed"] == 7


def test_metadata_hashes_the_model_and_problem(tmp_path):
    kinorrt = pytest.importorskip("kinorrt.steering.model")
    from kinorrt.problem.load import load_problem
    import hashlib
    model, problem = kinorrt.load_model("double_integrator_2d"), load_problem("di2d")
    meta = tio.metadata(make_result(), model, problem)
    assert meta["model_artifact_sha256"] == hashlib.sha256(
        (model.folder / "manifest.json").read_bytes()).hexdigest()
    assert meta["problem_sha256"] == hashlib.sha256(
        open(problem.source, "rb").read()).hexdigest()
    assert meta["planner_settings"]["step"] == problem.planner.step


def test_refined_knots_carry_left_and_right_controls():
    steering = pytest.importorskip("kinorrt.steering.model")
    from kinorrt.nlp.refine import Refined, interval_polys
    model = steering.load_model("double_integrator_2d")
    U = np.array([[1.0, 0.0], [-1.0, 0.5], [0.0, -0.5]])
    h, X = 0.25, [np.zeros(4)]
    for u in U:                                     # exact propagation of each interval
        Cx, _ = interval_polys(model, X[-1][None], u[None])
        X.append(Cx[0] @ h ** np.arange(Cx.shape[2]))
    r = Refined(np.array(X), U, h, 0.0, True, 0.0, "ok")
    s = r.samples(model, dt_max=0.1)
    t, u = s["t"], s["u"]
    knots = np.flatnonzero(np.diff(t) == 0)
    assert len(knots) == 2 and np.allclose(t[knots], [0.25, 0.5])
    for k, i in enumerate(knots):
        np.testing.assert_array_equal(u[i], U[k])
        np.testing.assert_array_equal(u[i + 1], U[k + 1])
        np.testing.assert_array_equal(s["x"][i], s["x"][i + 1])
    tq = np.linspace(0, 0.75, 301)
    want = U[np.minimum((tq / h).astype(int), 2)]
    off = np.abs(tq / h - np.round(tq / h)) > 1e-9                  # away from the knots
    got = np.stack([np.interp(tq, t, u[:, j]) for j in range(2)], 1)
    assert np.abs(got[off] - want[off]).max() < 1e-12
