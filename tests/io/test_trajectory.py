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

    def trajectory(self, x0, lam, tf, t):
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
    assert gaps.max() <= 0.01 + 1e-12 and gaps.min() > 0
    assert x.shape == (len(t), 4) and u.shape == (len(t), 2)
    # each edge sampled over its whole [0, tf]: 51 and 14 points (ceil(tf/0.01) + 1)
    assert [c[:2] for c in model.calls] == [(0.5, 51), (0.123, 14)]
    np.testing.assert_allclose(x[-1], [0.5 - 0.123, 1.0, 0.0, 0.123])
    k = np.searchsorted(t, 0.5)                # junction: the first edge's last sample
    np.testing.assert_allclose(x[k], [0.5, 1.0, 0, 0])
    assert s["edge"][k] == 0 and s["edge"][k + 1] == 1
    np.testing.assert_allclose(u[k], [0.5, -0.5])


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
