"""States and inputs against time, and a 3-D view of a path (the quadrotor's).

`time_figure`: one axes of the states and one of the inputs against time, from the
trajectory samples (`kinorrt.io.trajectory.sample_path`; edge junctions hold two samples, so
the drawn control jumps where it does). `path3d_figure`: the 3-D position path with the
obstacles at their true size (boxes as their edges, spheres as wire meshes; the robot-radius
inflation is drawn by the 2-D projections of `kinorrt.io.plot`), start and goal.
Both built on `matplotlib.figure.Figure` (no pyplot state) like `kinorrt.io.plot`.
"""
from __future__ import annotations

from itertools import product
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from kinorrt.errors import UsageError
from kinorrt.io.trajectory import sample_path
from kinorrt.world.polytope import Polytope, edges


def _save(fig: Figure, path, dpi: int = 120) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def time_figure(samples: dict, state_names, input_names, title: str = "") -> Figure:
    """States (top) and inputs (bottom) against time."""
    t = np.asarray(samples["t"], float)
    x = np.asarray(samples["x"], float).reshape(len(t), -1)
    u = np.asarray(samples["u"], float).reshape(len(t), -1)
    fig = Figure(figsize=(9, 6.5))
    ax_x, ax_u = fig.subplots(2, 1, sharex=True)
    for k in range(x.shape[1]):
        ax_x.plot(t, x[:, k], lw=1.2, label=state_names[k] if k < len(state_names) else f"x{k}")
    for k in range(u.shape[1]):
        ax_u.plot(t, u[:, k], lw=1.2, label=input_names[k] if k < len(input_names) else f"u{k}")
    ax_x.set_ylabel("state")
    ax_u.set_ylabel("input")
    ax_u.set_xlabel("time (s)")
    for ax in (ax_x, ax_u):
        ax.grid(alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_time(path_png, result, model, problem) -> Path:
    """Save the states-and-inputs-against-time figure of a solved result."""
    if not result.path:
        raise UsageError("--plot-time", "no solution to plot")
    return _save(time_figure(sample_path(result.path, model), list(model.state_names),
                             list(model.input_names),
                             f"{problem.name}: {result.planner}, cost {result.cost:.3f}"),
                 path_png)


def _box_edges(lo, hi):
    corners = np.array(list(product(*zip(lo, hi))))
    for a, b in product(range(8), range(8)):
        if a < b and np.count_nonzero(corners[a] != corners[b]) == 1:
            yield corners[[a, b]]


def path3d_figure(result, model, problem, title: str = "") -> Figure:
    """The 3-D position path among the obstacles (3-D problems)."""
    if len(problem.position) != 3:
        raise UsageError("--plot-3d", f"expected a 3-D problem, got {len(problem.position)}-D")
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    for ob in problem.world.obstacles:
        if isinstance(ob, Polytope):
            for seg in edges(ob.A, ob.b, ob.vertices):
                ax.plot(*seg.T, color="0.35", lw=0.9)
        elif hasattr(ob, "radius"):
            u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 18), np.linspace(0, np.pi, 10))
            c, r = np.asarray(ob.center, float), float(ob.radius)
            ax.plot_wireframe(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                              c[2] + r * np.cos(v), color="0.45", lw=0.5)
        else:
            for seg in _box_edges(np.asarray(ob.lo, float), np.asarray(ob.hi, float)):
                ax.plot(*seg.T, color="0.35", lw=0.9)
    pos = problem.position
    if result.path:
        x = sample_path(result.path, model)["x"][:, pos]
        ax.plot(*x.T, color="tab:red", lw=2.0, label="path")
    ax.scatter(*problem.start[pos], color="tab:green", s=40, label="start")
    ax.scatter(*problem.goal.state[pos], color="tab:blue", s=40, marker="*", label="goal")
    lo, hi = np.asarray(problem.world.lower, float), np.asarray(problem.world.upper, float)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    names = list(model.state_names)
    ax.set_xlabel(names[pos[0]])
    ax.set_ylabel(names[pos[1]])
    ax.set_zlabel(names[pos[2]])
    ax.legend(loc="upper left", fontsize=8)
    cost = f"{result.cost:.3f}" if np.isfinite(result.cost) else "none"
    fig.suptitle(title or f"{problem.name}: {result.planner}, cost {cost}")
    return fig


def plot_path3d(path_png, result, model, problem) -> Path:
    """Save the 3-D view of a result's path."""
    return _save(path3d_figure(result, model, problem), path_png)
