"""--plot-time and --plot-3d figures: built from the samples, junction jumps kept, 3-D only
where it makes sense."""
import numpy as np
import pytest

from kinorrt.errors import UsageError
from kinorrt.io import plot_time
from kinorrt.result import Edge, Result, Status

steering = pytest.importorskip("kinorrt.steering.model")


def one_edge(problem, model):
    x0, x1 = problem.start, problem.goal.state
    b = model.steer("fixed", x0[None], x1[None])
    edge = Edge(x0, x1, float(b.tf[0]), float(b.cost[0]), b.lam[0], "fixed")
    return Result(Status.EXACT, "kino", 0, float(b.cost[0]), [edge, edge], 2, 2, 0.0)


def test_time_figure_and_3d_view(tmp_path):
    from kinorrt.problem.load import load_problem
    problem = load_problem("di3d")
    model = steering.load_model(problem.model)
    result = one_edge(problem, model)
    fig = plot_time.time_figure(plot_time.sample_path(result.path, model),
                                list(model.state_names), list(model.input_names))
    ax_x, ax_u = fig.axes[:2]
    assert len(ax_x.lines) == model.n and len(ax_u.lines) == model.m
    t = ax_u.lines[0].get_xdata()
    assert np.count_nonzero(np.diff(t) == 0) == 1          # the junction: left and right u
    out = plot_time.plot_time(tmp_path / "t.png", result, model, problem)
    assert out.read_bytes()[:4] == b"\x89PNG"
    fig3 = plot_time.path3d_figure(result, model, problem)
    ax = fig3.axes[0]
    assert ax.name == "3d" and ax.get_zlabel() == "pz"
    assert plot_time.plot_path3d(tmp_path / "p.png", result, model, problem).is_file()
    flat = load_problem("di2d")
    with pytest.raises(UsageError, match="--plot-3d: expected a 3-D problem"):
        plot_time.path3d_figure(result, model, flat)


def test_inflated_boxes_are_drawn_rounded():
    from matplotlib.patches import FancyBboxPatch, Rectangle
    from kinorrt.io.plot import result_figure
    from kinorrt.problem.load import load_problem
    problem = load_problem("dynobench/integrator2_2d_v0_park")       # radius 0.1, two boxes
    model = steering.load_model(problem.model)
    empty = Result(Status.TIMEOUT, "kino", 0, float("inf"), [], 1, 1, 0.0)
    ax = result_figure(empty, model, problem).axes[0]
    rounded = [p for p in ax.patches if isinstance(p, FancyBboxPatch)]
    assert len(rounded) == 2 and sum(isinstance(p, Rectangle) for p in ax.patches) == 2
    style = rounded[0].get_boxstyle()
    assert style.pad == pytest.approx(0.1) and style.rounding_size == pytest.approx(0.1)
