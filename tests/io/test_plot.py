"""Plots: files are written, and the figure shows the world, tree, path, start and goal."""
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.patches import Circle, Rectangle

from kinorrt.errors import UsageError
from kinorrt.io.plot import plot_result, plot_tree_snapshots, result_figure, snapshots_figure
from kinorrt.problem.load import load_problem
from kinorrt.result import Edge, Result, Status


class LineModel:
    """Straight-line edges from x0 to x0 + lam (lam = x1 - x0 over unit time scale)."""
    def __init__(self, n, d):
        self.n, self.m = n, d
        self.sampled, self.free = np.arange(d), np.arange(d, n)
        self.state_names = [f"p{i}" for i in range(d)] + [f"v{i}" for i in range(n - d)]
        self.bounds = {}

    def trajectory(self, x0, lam, tf, t, x1=None):
        s = (t / tf)[:, None]
        return x0 + s * lam, np.zeros((len(t), self.m))


def path_result(problem, waypoints, tree_n=60, seed=0):
    rng = np.random.default_rng(seed)
    n = problem.n
    xs = [np.r_[w, np.zeros(n - len(w))] for w in waypoints]
    path = [Edge(a, b, 1.0, 2.0, b - a) for a, b in zip(xs[:-1], xs[1:])]
    states = rng.uniform(problem.sample_lower, problem.sample_upper, (tree_n, n))
    states[0] = problem.start
    parents = np.r_[-1, [rng.integers(0, i) for i in range(1, tree_n)]]
    return Result(Status.EXACT, "kino", seed, 2.0 * len(path), path, tree_n, tree_n, 0.1,
                  tree_states=states, tree_parents=parents)


def test_plot_2d(tmp_path):
    model = LineModel(4, 2)
    problem = load_problem("di2d", model_info=model)
    result = path_result(problem, [[2, 2], [10, 3], [18, 18]])
    fig = result_figure(result, model, problem)
    (ax,) = fig.axes
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 10                     # 5 obstacles + 5 inflated outlines
    assert sorted(c.radius for c in circles)[-1] == pytest.approx(3.6)
    (tree,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(tree.get_segments()) == 59
    best = [ln for ln in ax.lines if ln.get_label() == "best path"][0]
    xy = best.get_xydata()
    np.testing.assert_allclose(xy[0], [2, 2])
    np.testing.assert_allclose(xy[-1], [18, 18])
    assert len(xy) > 100                          # densely sampled, not just the waypoints
    assert "di2d" in fig._suptitle.get_text() and "EXACT" in fig._suptitle.get_text()
    out = plot_result(tmp_path / "sub" / "di2d.png", result, model, problem, title="t")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_plot_3d_projections(tmp_path):
    model = LineModel(10, 3)
    problem = load_problem("quadrotor", model_info=model)
    result = path_result(problem, [[2, 2, 2], [10, 6, 7], [18, 8, 8]])
    fig = result_figure(result, model, problem)
    xy, xz = fig.axes
    assert (xy.get_xlabel(), xy.get_ylabel(), xz.get_ylabel()) == ("p0", "p1", "p2")
    assert sum(isinstance(p, Rectangle) for p in xz.patches) == 4
    assert xz.get_ylim() == (0, 10) and xy.get_xlim() == (0, 20)
    best = [ln for ln in xz.lines if ln.get_label() == "best path"][0]
    np.testing.assert_allclose(best.get_xydata()[-1], [18, 8])
    assert plot_result(tmp_path / "q.png", result, model, problem).is_file()


def test_no_solution_and_snapshots(tmp_path):
    model = LineModel(4, 2)
    problem = load_problem("di2d", model_info=model)
    result = path_result(problem, [[2, 2]], tree_n=300)
    parents = result.tree_parents.copy()
    parents[10] = 200                             # node 10 was rewired to a later node
    result = Result(Status.TIMEOUT, "kino", 0, np.inf, [], 300, 300, 0.1,
                    tree_states=result.tree_states, tree_parents=parents)
    fig = result_figure(result, model, problem)
    assert not [ln for ln in fig.axes[0].lines if ln.get_label() == "best path"]
    assert "none" in fig._suptitle.get_text()
    small = Result(Status.TIMEOUT, "kino", 0, np.inf, [], 50, 50, 0.1,
                   tree_states=result.tree_states[:50], tree_parents=parents[:50])
    solved = path_result(problem, [[2, 2], [18, 18]], tree_n=300)
    fig = snapshots_figure([small, result, solved], problem, model=model)
    assert [ax.get_title() for ax in fig.axes] == ["50 nodes, no solution",
                                                   "300 nodes, no solution",
                                                   f"300 nodes, cost {solved.cost:.2f}"]
    segs = [len([c for c in ax.collections if isinstance(c, LineCollection)][0].get_segments())
            for ax in fig.axes]
    assert segs == [48, 299, 299]     # whole trees (node 10 of the 50-node cut has no parent)
    paths = [[ln for ln in ax.lines if ln.get_label() == "best path"] for ax in fig.axes]
    assert [len(p) for p in paths] == [0, 0, 1]   # the best path of the stage that has one
    assert plot_tree_snapshots(tmp_path / "s.png", [small, result], problem).is_file()
    with pytest.raises(UsageError, match="hold their tree"):
        snapshots_figure([SimpleNamespace(tree_states=None, tree_parents=None)], problem)


def test_polygons_and_polytopes_are_drawn_as_checked(tmp_path):
    """2-D: each polygon filled at its true size plus the dashed polygon the checker uses
    (faces moved out by the robot radius: every outline vertex within the grown faces and on
    one of them); 3-D: each polytope's shadow in both projections."""
    from matplotlib.patches import Polygon
    from kinorrt.io import plot_time
    model = LineModel(4, 2)
    problem = load_problem("di2d_polygons", model_info=model)
    ax = result_figure(path_result(problem, [[2, 2], [18, 18]]), model, problem).axes[0]
    polys = [p for p in ax.patches if isinstance(p, Polygon)]
    filled, dashed = [p for p in polys if p.get_fill()], [p for p in polys if not p.get_fill()]
    assert len(filled) == len(dashed) == 5
    for ob, out in zip(problem.world.obstacles, dashed):
        V = out.get_xy()[:-1]
        slack = V @ ob.A.T - ob.b                           # distances to the true faces
        assert (slack <= 0.1 + 1e-9).all() and np.isclose(slack.max(1), 0.1).all()
    model3 = LineModel(6, 3)
    problem3 = load_problem("di3d_polytope", model_info=model3)
    res3 = path_result(problem3, [[2, 18, 2], [18, 2, 18]])
    for axis in result_figure(res3, model3, problem3).axes:
        assert sum(isinstance(p, Polygon) for p in axis.patches) == 3   # no radius: no outline
    from kinorrt.steering.model import load_model
    empty = Result(Status.TIMEOUT, "kino", 0, float("inf"), [], 1, 1, 0.0)
    ax3 = plot_time.path3d_figure(empty, load_model(problem3.model), problem3).axes[0]
    assert len(ax3.lines) == 12 + 6 + 12          # octahedron, tetrahedron, slab edges
    assert plot_result(tmp_path / "poly.png", res3, model3, problem3).is_file()


def test_a_long_title_stays_inside_the_figure_above_the_axes():
    """A user's problem file with a long name: the title wraps (it used to run past both
    edges of the 6-inch figure, 'amped4_problem: kinodynamic-delayed, ... EXAC')."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    model = LineModel(4, 2)
    problem = load_problem("di2d", model_info=model)
    result = path_result(problem, [[2, 2], [10, 3], [18, 18]])
    title = ("damped_oscillator_with_drift_problem: kinodynamic-delayed, 200 nodes, "
             "cost 773.82, EXACT")
    for fig in (result_figure(result, model, problem, title=title),
                snapshots_figure([result], problem, model, title=title)):
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        box = fig._suptitle.get_window_extent(canvas.get_renderer())
        assert 0 <= box.x0 and box.x1 <= fig.bbox.x1, (box, fig.bbox)
        top = max(ax.get_window_extent(canvas.get_renderer()).y1 for ax in fig.axes)
        assert box.y0 >= top - 1, (box, top)
