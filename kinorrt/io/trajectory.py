"""Trajectory files: a planner `Result` as JSON (written atomically) and back.

JSON format (keys sorted; ``null`` stands for an infinite cost, i.e. no solution)::

    {
      "format": "kinorrt-trajectory", "version": 1,
      "problem": "di2d", "model": "double_integrator_2d",
      "state_names": ["px", ...], "input_names": ["ax", ...],
      "status": "EXACT",            # kinorrt.result.Status name
      "solved": true,
      "cost": 18.7 | null, "duration": 9.1,          # duration = sum of edge tf (s)
      "planner": "kino", "seed": 0,
      "nodes": 2000, "iterations": 2450, "elapsed": 2.1,
      "counts": {"steer_calls": ...},
      "stopped_by": {"reason": "nodes", "detail": "..."} | null,  # what ended solve()
                          # (kinorrt.planners.termination); null: it never ran (bad start)
      "history": [[elapsed_s, nodes, best_cost | null], ...],
      "edges": [{"x0": [..n], "x1": [..n], "tf": 1.2, "cost": 3.4, "kind": "pff",
                 "lam": [..n], "penalty": 0.0, "t0": 0.0,     # t0: edge start time
                 "dense": false}, ...],     # true: solved on nonlinear f, see below
      "samples": {"dt_max": 0.01,
                  "t": [..T],         # global time, non-decreasing, spacing <= dt_max
                  "x": [[..n], ..T],  # state at t
                  "u": [[..m], ..T],  # input at t
                  "edge": [..T]},     # index of the edge each sample belongs to
      "refined": {...}    # only with `kinorrt plan --refine` (kinorrt.nlp.refine): "cost",
                          # "duration", "h" (interval), "knots" [[..n], ..N+1], "controls"
                          # [[..m], ..N] (zero-order hold), "samples" {"t", "x", "u"}
    }

Each edge is sampled at ``ceil(tf / dt_max) + 1`` evenly spaced times with
``model.trajectory(x0, lam, tf, t)``, or, for an edge solved on nonlinear dynamics (its
``dense`` trajectory, planner NLP modes; edge key ``"dense": true``), with
``dense.states(t)`` / ``dense.inputs(t)``.

Junctions: at the time where one edge ends and the next begins there are TWO samples at the
same time, the ending edge's last (its state and its final control, the left limit) and the
next edge's first (the same state, up to rounding, and its initial control, the right limit);
likewise at every knot of a refined zero-order-hold trajectory (the control of the interval
that ends, then of the one that starts). So interpolating u linearly between samples
reproduces the piecewise control exactly at the junctions (a consumer that wants one sample
per time keeps the second of each pair: the right-continuous control).

CSV and .npz (`write_trajectory` by the path's extension): the samples as columns
``t, edge, <state names>, <input names>`` (the refined trajectory's as ``refined_*`` arrays in
the .npz, a second file ``<stem>.refined.csv`` beside a CSV), and the same ``meta`` dict as the
JSON (kinorrt version, model artifact hash, problem hash, budget, planner settings, seed,
status, cost) in the CSV's ``#`` header lines (one JSON object) and the .npz's ``meta`` entry.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path

import numpy as np

from kinorrt import __version__
from kinorrt.errors import TrajectoryError, UsageError
from kinorrt.io.paths import atomic_file

FORMAT = "kinorrt-trajectory"
VERSION = 1
DT_MAX = 0.01


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _list(a) -> list:
    return np.asarray(a, float).tolist()


def sample_path(path, model, dt_max: float = DT_MAX) -> dict:
    """Dense samples of a path of Edges: dict of arrays t (T,), x (T, n), u (T, m), edge (T,)."""
    ts, xs, us, es = [], [], [], []
    t0 = 0.0
    for k, e in enumerate(path):
        tf = float(e.tf)
        count = max(2, int(math.ceil(tf / dt_max - 1e-9)) + 1)
        t = np.linspace(0.0, tf, count)
        dense = getattr(e, "dense", None)
        if dense is not None:
            x, u = dense.states(t), dense.inputs(t)
        else:
            x, u = model.trajectory(np.asarray(e.x0, float), np.asarray(e.lam, float), tf, t,
                                    x1=np.asarray(e.x1, float))
        x, u = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(u, float))
        if x.shape[0] != count or u.shape[0] != count:
            raise UsageError("model", f"model.trajectory returned {x.shape[0]} / {u.shape[0]} rows "
                                     f"for {count} times")
        ts.append(t0 + t)                 # junctions: two samples, left and right control
        xs.append(x)
        us.append(u)
        es.append(np.full(count, k))
        t0 += tf
    if not ts:
        return {"t": np.zeros(0), "x": np.zeros((0, 0)), "u": np.zeros((0, 0)),
                "edge": np.zeros(0, int)}
    return {"t": np.concatenate(ts), "x": np.vstack(xs), "u": np.vstack(us),
            "edge": np.concatenate(es)}


def _sha256(path) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except (OSError, TypeError):
        return None


def _plain(v):
    if isinstance(v, float):
        return _num(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    return v


def metadata(result, model, problem=None, budget=None) -> dict:
    """What reproduces a trajectory: kinorrt version, model artifact hash (sha256 of its
    manifest.json), problem hash (sha256 of the problem file, None for one built in code),
    budget, planner settings, planner, seed."""
    folder = getattr(model, "folder", None)
    settings = getattr(problem, "planner", None)
    if is_dataclass(settings):
        settings = {f.name: _plain(getattr(settings, f.name)) for f in fields(settings)}
    if is_dataclass(budget):
        budget = {k: _plain(v) for k, v in asdict(budget).items() if v is not None}
    return {"kinorrt_version": __version__,
            "model": getattr(problem, "model", None) or getattr(model, "name", None),
            "model_artifact_sha256": _sha256(Path(folder) / "manifest.json") if folder else None,
            "problem": getattr(problem, "name", None),
            "problem_source": str(getattr(problem, "source", "") or "") or None,
            "problem_sha256": _sha256(getattr(problem, "source", "")) if getattr(
                problem, "source", "") else None,
            "budget": budget, "planner_settings": settings,
            "planner": result.planner, "seed": result.seed}


def trajectory_dict(result, model, problem=None, dt_max: float = DT_MAX, budget=None) -> dict:
    """The JSON-ready dict of a Result (see the module docstring)."""
    edges, t0 = [], 0.0
    for e in result.path:
        edges.append({"x0": _list(e.x0), "x1": _list(e.x1), "tf": float(e.tf),
                      "cost": _num(e.cost), "kind": str(e.kind), "lam": _list(e.lam),
                      "penalty": float(e.penalty), "t0": t0,
                      "dense": getattr(e, "dense", None) is not None})
        t0 += float(e.tf)
    s = sample_path(result.path, model, dt_max)
    return {
        "format": FORMAT, "version": VERSION,
        "meta": metadata(result, model, problem, budget),
        "problem": getattr(problem, "name", None),
        "model": getattr(problem, "model", None) or getattr(model, "name", None),
        "state_names": list(getattr(model, "state_names", []) or []),
        "input_names": list(getattr(model, "input_names", []) or []),
        "status": result.status.name, "solved": bool(result.solved),
        "cost": _num(result.cost), "duration": float(result.duration),
        "planner": result.planner, "seed": result.seed,
        "nodes": int(result.nodes), "iterations": int(result.iterations),
        "elapsed": float(result.elapsed),
        "counts": {k: (v if isinstance(v, int) else _num(v))
                   for k, v in sorted(result.counts.items())},
        "history": [[float(t), int(nn), _num(c)] for t, nn, c in result.history],
        "stopped_by": {"reason": result.stopped_by, "detail": result.stop_detail}
        if result.stopped_by else None,
        "edges": edges,
        "samples": {"dt_max": dt_max, "t": _list(s["t"]), "x": _list(s["x"]),
                    "u": _list(s["u"]), "edge": np.asarray(s["edge"], int).tolist()},
    }


def write_json_atomic(path: str | Path, data) -> None:
    """Write JSON to a temporary file beside path, then os.replace it into place."""
    with atomic_file(path, "w") as fh:
        json.dump(data, fh, sort_keys=True, allow_nan=False)
        fh.write("\n")


def _atomic_bytes(path: Path, data: bytes) -> None:
    with atomic_file(path, "wb") as fh:
        fh.write(data)


def _csv_text(meta: dict, names: list[str], columns: list[np.ndarray]) -> str:
    buf = io.StringIO()
    buf.write(f"# {FORMAT} {VERSION} {json.dumps(meta, sort_keys=True)}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for row in zip(*columns):
        w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row])
    return buf.getvalue()


def _columns(data: dict, samples: dict, with_edge: bool = True):
    names = (["t"] + (["edge"] if with_edge else []) + list(data["state_names"])
             + list(data["input_names"]))
    t = np.asarray(samples["t"], float)
    x = np.asarray(samples["x"], float).reshape(len(t), -1)
    u = np.asarray(samples["u"], float).reshape(len(t), -1)
    cols = [t] + ([np.asarray(samples["edge"], int)] if with_edge else [])
    cols += [x[:, i] for i in range(x.shape[1])] + [u[:, j] for j in range(u.shape[1])]
    return names, cols


def write_trajectory(path: str | Path, result, model, problem=None,
                     dt_max: float = DT_MAX, refined=None, budget=None) -> dict:
    """Write the trajectory of result to path (atomically); returns the dict (JSON form).

    The format follows the extension: ``.json`` (the default for others), ``.csv`` (the
    samples as columns, the metadata in a ``#`` header; a valid refined trajectory goes to
    ``<stem>.refined.csv`` beside it) or ``.npz`` (arrays t, edge, x, u, state_names,
    input_names, meta (JSON text), and refined_t/x/u/knots/controls). refined: a valid
    `kinorrt.nlp.refine.Refined` adds the ``refined`` key; budget: the `Budget` planned with,
    recorded in ``meta``."""
    data = trajectory_dict(result, model, problem, dt_max, budget)
    if refined is not None and refined.valid:
        s = refined.samples(model, dt_max)
        data["refined"] = {"cost": float(refined.cost), "duration": float(refined.duration),
                           "h": float(refined.h), "knots": _list(refined.X),
                           "controls": _list(refined.U),
                           "samples": {"t": _list(s["t"]), "x": _list(s["x"]),
                                       "u": _list(s["u"])}}
    path = Path(path)
    suffix = path.suffix.lower()
    meta = {**data["meta"], "status": data["status"], "cost": data["cost"]}
    if suffix == ".csv":
        names, cols = _columns(data, data["samples"])
        _atomic_bytes(path, _csv_text(meta, names, cols).encode())
        if "refined" in data:
            names, cols = _columns(data, data["refined"]["samples"], with_edge=False)
            _atomic_bytes(path.with_name(f"{path.stem}.refined.csv"),
                          _csv_text(meta, names, cols).encode())
    elif suffix == ".npz":
        s = data["samples"]
        n, m = len(data["state_names"]), len(data["input_names"])
        arrays = {"t": np.asarray(s["t"], float),
                  "edge": np.asarray(s["edge"], int),
                  "x": np.asarray(s["x"], float).reshape(-1, n),
                  "u": np.asarray(s["u"], float).reshape(-1, m),
                  "state_names": np.array(data["state_names"], dtype=str),
                  "input_names": np.array(data["input_names"], dtype=str),
                  "meta": np.array(json.dumps(meta, sort_keys=True))}
        if "refined" in data:
            r = data["refined"]
            arrays.update(refined_t=np.asarray(r["samples"]["t"], float),
                          refined_x=np.asarray(r["samples"]["x"], float),
                          refined_u=np.asarray(r["samples"]["u"], float),
                          refined_knots=np.asarray(r["knots"], float),
                          refined_controls=np.asarray(r["controls"], float))
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        _atomic_bytes(path, buf.getvalue())
    else:
        write_json_atomic(path, data)
    return data


def read_trajectory(path: str | Path) -> dict:
    """Read a trajectory JSON: the dict as written, with cost None -> inf and the samples
    (t, x, u, edge) as numpy arrays."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise TrajectoryError("trajectory", f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise TrajectoryError("trajectory", f"{path}: expected a {FORMAT!r} file")
    if data.get("version") != VERSION:
        raise TrajectoryError("trajectory", f"{path}: expected version {VERSION}, got "
                                         f"{data.get('version')!r}")
    inf = math.inf
    data["cost"] = inf if data["cost"] is None else data["cost"]
    data["history"] = [(t, nn, inf if c is None else c) for t, nn, c in data["history"]]
    for e in data["edges"]:
        e["cost"] = inf if e["cost"] is None else e["cost"]
    s = data["samples"]
    n, m = len(data["state_names"]), len(data["input_names"])
    s["t"] = np.asarray(s["t"], float)
    s["x"] = np.asarray(s["x"], float).reshape(len(s["t"]), -1 if s["t"].size else n)
    s["u"] = np.asarray(s["u"], float).reshape(len(s["t"]), -1 if s["t"].size else m)
    s["edge"] = np.asarray(s["edge"], int)
    return data
