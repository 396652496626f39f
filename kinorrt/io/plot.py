"""Figures like the paper's: obstacles, the tree, the best trajectory, start and goal.

2-D problems get one axes; 3-D problems get xy and xz projections side by side. Figures are
built with `matplotlib.figure.Figure` and saved through the Agg canvas: no display, no pyplot
state, and the global backend is left alone. Obstacles are drawn at their true size, with the
robot-radius inflation as a dashed outline (boxes: rounded, as the edge checker sees them;
polygons and polytopes: their faces moved out by the radius, as it checks them). In 3-D
projections a polytope is drawn as its shadow.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyBboxPatch, Polygon, Rectangle

from kinorrt.errors import UsageError
from kinorrt.io.paths import atomic_file, check_output_file
from kinorrt.io.trajectory import sample_path
from kinorrt.world.polytope import Polytope, outline

OBSTACLE = dict(facecolor="0.55", edgecolor="0.3", alpha=0.8)
FORMATS = tuple(sorted(FigureCanvasAgg.get_supported_filetypes()))   # png, pdf, svg, ...


def _views(d: int) -> list[tuple[int, int]]:
    if d < 2:
        raise UsageError("plot", f"expected a 2-D or 3-D domain, got {d}-D")
    return [(0, 1)] if d == 2 else [(0, 1), (0, 2)]


def _draw_world(ax, world, axes: tuple[int, int]) -> None:
    i, j = axes
    lo, hi = np.asarray(world.lower, float), np.asarray(world.upper, float)
    r = float(getattr(world, "robot_radius", 0.0))
    for ob in getattr(world, "obstacles", ()):
        if isinstance(ob, Polytope):
            ax.add_patch(Polygon(outline(ob.vertices, i, j), closed=True, **OBSTACLE))
            if r > 0:       # the half-spaces moved out by r: what the checker uses
                grown = ob.checked(r).vertices
                ax.add_patch(Polygon(outline(grown, i, j), closed=True, fill=False, ls="--",
                                     ec="0.4", lw=0.7))
        elif hasattr(ob, "radius"):
            c = np.asarray(ob.center, float)
            ax.add_patch(Circle((c[i], c[j]), ob.radius, **OBSTACLE))
            if r > 0:
                ax.add_patch(Circle((c[i], c[j]), ob.radius + r, fill=False, ls="--",
                                    ec="0.4", lw=0.7))
        else:
            a, b = np.asarray(ob.lo, float), np.asarray(ob.hi, float)
            ax.add_patch(Rectangle((a[i], a[j]), b[i] - a[i], b[j] - a[j], **OBSTACLE))
            if r > 0:       # the Minkowski sum the checker uses: a box with rounded corners
                ax.add_patch(FancyBboxPatch((a[i], a[j]), b[i] - a[i], b[j] - a[j],
                                            boxstyle=f"round,pad={r},rounding_size={r}",
                                            fill=False, ls="--", ec="0.4", lw=0.7))
    ax.set_xlim(lo[i], hi[i])
    ax.set_ylim(lo[j], hi[j])
    ax.set_aspect("equal")


def _axis_names(problem, model) -> list[str]:
    names = list(getattr(model, "state_names", []) or [])
    pos = problem.position
    return [names[k] if k < len(names) else f"x{k}" for k in pos]


def _draw_tree(ax, states, parents, problem, axes, count: int | None = None) -> None:
    if states is None or parents is None:
        return
    states, parents = np.asarray(states, float), np.asarray(parents, int)
    k = len(states) if count is None else min(count, len(states))
    P = states[:k][:, problem.position]
    child = np.arange(k)
    par = parents[:k]
    keep = (par >= 0) & (par < k)
    i, j = axes
    segs = np.stack([P[par[keep]][:, [i, j]], P[child[keep]][:, [i, j]]], axis=1)
    ax.add_collection(LineCollection(segs, colors="tab:blue", linewidths=0.4, alpha=0.5))
    ax.plot(P[:, i], P[:, j], ".", ms=1.5, color="tab:blue", alpha=0.6)


def _draw_path(ax, result, samples, problem, axes) -> None:
    """The best path (dense samples) and its knots."""
    if samples is None or not len(samples["t"]):
        return
    i, j = axes
    X = samples["x"][:, problem.position]
    ax.plot(X[:, i], X[:, j], "-", color="tab:orange", lw=2.0, label="best path", zorder=4)
    ends = np.array([np.asarray(e.x1, float)[problem.position] for e in result.path])
    ax.plot(ends[:, i], ends[:, j], "o", color="tab:orange", ms=3, zorder=4)


def _draw_ends(ax, problem, axes) -> None:
    i, j = axes
    s = problem.start[problem.position]
    g = problem.goal.state[problem.position]
    ax.plot(s[i], s[j], "o", color="tab:green", ms=7, label="start", zorder=5)
    ax.plot(g[i], g[j], "*", color="tab:red", ms=11, label="goal", zorder=5)


def check_plot_path(path, field: str = "--plot") -> Path:
    """OutputError unless path has a format matplotlib writes and its folder is writable."""
    return check_output_file(path, field, FORMATS)


def _save(fig: Figure, path_png, dpi: int) -> Path:
    """Atomically: a kill mid-write leaves the previous file (or none), never a part."""
    path_png = check_plot_path(path_png, "plot")
    with atomic_file(path_png, "wb") as fh:
        fig.savefig(fh, format=path_png.suffix.lower().lstrip("."), dpi=dpi)
    return path_png


def plot_result(path_png: str | Path, result, model, problem, title: str | None = None,
                tree: bool = True) -> Path:
    """Save a figure of the world, the tree (if in result) and the best path to path_png."""
    return _save(result_figure(result, model, problem, title, tree), path_png, 120)


def result_figure(result, model, problem, title: str | None = None, tree: bool = True
                  ) -> Figure:
    """The figure of plot_result (one axes in 2-D; xy and xz projections in 3-D)."""
    d = len(problem.position)
    views = _views(d)
    span = np.asarray(problem.world.upper, float) - np.asarray(problem.world.lower, float)
    aspect = max(span[j] / span[i] for i, j in views)
    fig = Figure(figsize=(6 * len(views), min(max(6 * aspect, 3.0), 9.0) + 0.8))
    axs = fig.subplots(1, len(views), squeeze=False)
    names = _axis_names(problem, model)
    samples = sample_path(result.path, model) if result.path else None
    for ax, (i, j) in zip(axs[0], views):
        _draw_world(ax, problem.world, (i, j))
        if tree:
            _draw_tree(ax, result.tree_states, result.tree_parents, problem, (i, j))
        _draw_path(ax, result, samples, problem, (i, j))
        _draw_ends(ax, problem, (i, j))
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
    axs[0][0].legend(loc="upper left", fontsize=8)
    if title is None:
        cost = f"{result.cost:.2f}" if np.isfinite(result.cost) else "none"
        title = (f"{problem.name}: {result.planner}, {result.nodes} nodes, "
                 f"cost {cost}, {result.status.name}")
    fig.suptitle(title, wrap=True)     # a long problem name: two lines, not cut off
    fig.tight_layout()
    return fig


def plot_tree_snapshots(path_png: str | Path, stages, problem, model=None,
                        title: str | None = None) -> Path:
    """Save the trees of several stages of one run side by side (see snapshots_figure)."""
    return _save(snapshots_figure(stages, problem, model, title), path_png, 110)


def snapshots_figure(stages, problem, model=None, title: str | None = None) -> Figure:
    """Each stage (a `Result` of the same planner grown further, e.g. by
    `kinorrt.bench.report.grow_in_stages`) drawn as it was then: its whole tree and its
    best path, in the first projection. model is needed to draw the paths."""
    stages = list(stages)
    if not stages or any(r.tree_states is None or r.tree_parents is None for r in stages):
        raise UsageError("plot_tree_snapshots", "expected results that hold their tree "
                                                "(tree_states)")
    fig = Figure(figsize=(4.5 * len(stages), 4.8))
    axs = fig.subplots(1, len(stages), squeeze=False)
    names = _axis_names(problem, model)
    view = _views(len(problem.position))[0]
    for ax, r in zip(axs[0], stages):
        _draw_world(ax, problem.world, view)
        _draw_tree(ax, r.tree_states, r.tree_parents, problem, view)
        if model is not None and r.path:
            _draw_path(ax, r, sample_path(r.path, model), problem, view)
        _draw_ends(ax, problem, view)
        cost = f"cost {r.cost:.2f}" if np.isfinite(r.cost) else "no solution"
        ax.set_title(f"{r.nodes} nodes, {cost}")
        ax.set_xlabel(names[view[0]])
        ax.set_ylabel(names[view[1]])
    fig.suptitle(title or f"{problem.name}: {stages[0].planner} tree", wrap=True)
    fig.tight_layout()
    return fig
