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
      "history": [[elapsed_s, nodes, best_cost | null], ...],
      "edges": [{"x0": [..n], "x1": [..n], "tf": 1.2, "cost": 3.4, "kind": "pff",
                 "lam": [..n], "penalty": 0.0, "t0": 0.0,     # t0: edge start time
                 "dense": false}, ...],     # true: solved on nonlinear f, see below
      "samples": {"dt_max": 0.01,
                  "t": [..T],         # global time, strictly increasing, spacing <= dt_max
                  "x": [[..n], ..T],  # state at t
                  "u": [[..m], ..T],  # input at t (at an edge junction: the earlier edge's)
                  "edge": [..T]},     # index of the edge each sample belongs to
      "refined": {...}    # only with `kinorrt plan --refine` (kinorrt.nlp.refine): "cost",
                          # "duration", "h" (interval), "knots" [[..n], ..N+1], "controls"
                          # [[..m], ..N] (zero-order hold), "samples" {"t", "x", "u"}
    }

Each edge is sampled at ``ceil(tf / dt_max) + 1`` evenly spaced times with
``model.trajectory(x0, lam, tf, t)``, or, for an edge solved on nonlinear dynamics (its
``dense`` trajectory, planner NLP modes; edge key ``"dense": true``), with
``dense.states(t)`` / ``dense.inputs(t)``; the first sample of every edge after the first is
dropped (it repeats the previous edge's last state).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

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
            x, u = model.trajectory(np.asarray(e.x0, float), np.asarray(e.lam, float), tf, t)
        x, u = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(u, float))
        if x.shape[0] != count or u.shape[0] != count:
            raise UsageError("model", f"model.trajectory returned {x.shape[0]} / {u.shape[0]} rows "
                                     f"for {count} times")
        cut = 1 if k > 0 else 0
        ts.append(t0 + t[cut:])
        xs.append(x[cut:])
        us.append(u[cut:])
        es.append(np.full(count - cut, k))
        t0 += tf
    if not ts:
        return {"t": np.zeros(0), "x": np.zeros((0, 0)), "u": np.zeros((0, 0)),
                "edge": np.zeros(0, int)}
    return {"t": np.concatenate(ts), "x": np.vstack(xs), "u": np.vstack(us),
            "edge": np.concatenate(es)}


def trajectory_dict(result, model, problem=None, dt_max: float = DT_MAX) -> dict:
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
        "edges": edges,
        "samples": {"dt_max": dt_max, "t": _list(s["t"]), "x": _list(s["x"]),
                    "u": _list(s["u"]), "edge": np.asarray(s["edge"], int).tolist()},
    }


def write_json_atomic(path: str | Path, data) -> None:
    """Write JSON to a temporary file beside path, then os.replace it into place."""
    with atomic_file(path, "w") as fh:
        json.dump(data, fh, sort_keys=True, allow_nan=False)
        fh.write("\n")


def write_trajectory(path: str | Path, result, model, problem=None,
                     dt_max: float = DT_MAX, refined=None) -> dict:
    """Write the trajectory JSON of result to path (atomically); returns the dict written.
    refined: a valid `kinorrt.nlp.refine.Refined` adds the ``refined`` key."""
    data = trajectory_dict(result, model, problem, dt_max)
    if refined is not None and refined.valid:
        s = refined.samples(model, dt_max)
        data["refined"] = {"cost": float(refined.cost), "duration": float(refined.duration),
                           "h": float(refined.h), "knots": _list(refined.X),
                           "controls": _list(refined.U),
                           "samples": {"t": _list(s["t"]), "x": _list(s["x"]),
                                       "u": _list(s["u"])}}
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
