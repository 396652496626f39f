"""The compiled fast paths (`kinorrt.kernels`) against the numpy paths they shortcut."""
import math
from collections import Counter

import numpy as np
import pytest

import ast
import ctypes
from pathlib import Path

from kinorrt import kernels
from kinorrt.kernels import build, layout
from kinorrt.steering import artifacts
from kinorrt.world.geometry import Box, EdgeChecker, Sphere, World
from kinorrt.planners.exact import ExactCost
from kinorrt.steering.model import load_model

pytestmark = pytest.mark.skipif(artifacts.compiler() is None or not kernels.enabled(),
                                reason="no C compiler, or KINORRT_KERNELS=0")


def _world(rng, d, hi):
    obs = [Sphere(rng.uniform(0.1 * hi, 0.9 * hi, d), rng.uniform(0.05, 0.2) * hi[0])
           for _ in range(3)]
    for _ in range(3):
        lo = rng.uniform(0, 0.8 * hi, d)
        obs.append(Box(lo, lo + rng.uniform(0.05, 0.3, d) * hi))
    return World(np.zeros(d), hi, obs, robot_radius=float(rng.choice([0.0, 0.2])))


def _edges(m, kind, K, rng, hi):
    """Steered edges between random states in [0, hi] (positions) and [-0.5, 0.5] (the
    rest), 15% of the domain apart."""
    d = len(hi)
    x0, x1 = rng.uniform(-0.5, 0.5, (K, m.n)), rng.uniform(-0.5, 0.5, (K, m.n))
    x0[:, :d] = rng.uniform(0, hi, (K, d))
    x1[:, :d] = np.clip(x0[:, :d] + rng.normal(0, 0.15, (K, d)) * hi, 0, hi)
    b = m.steer(kind, x0, x1 if kind == "fixed" else x1[:, m.sampled])
    return x0, b


def _both_ways(monkeypatch, make, budget):
    """Grow the planner ``make(flag)`` builds with the kernels (flag "1") and on the numpy
    paths ("0"); assert the same tree (parents and states), best cost and counts (planner
    and checker). Returns the two planners."""
    from kinorrt.settings import Budget
    runs = []
    for flag in ("1", "0"):
        monkeypatch.setenv("KINORRT_KERNELS", flag)
        p = make(flag)
        runs.append((p, p.solve(Budget(**budget))))
    (a, ra), (b, rb) = runs
    np.testing.assert_array_equal(a.tree.parent[:a.tree.n], b.tree.parent[:b.tree.n])
    np.testing.assert_array_equal(a.tree.states[:a.tree.n], b.tree.states[:b.tree.n])
    assert ra.cost == rb.cost
    assert a.counts == b.counts and a.checker.counts == b.checker.counts
    return a, b


def _one_sphere_kernel():
    """di2d's model, a checker of one sphere at (5, 5) in [0, 20]^2, and its EdgeKernel."""
    m = load_model("double_integrator_2d")
    ch = EdgeChecker(World(np.zeros(2), np.full(2, 20.0), [Sphere(np.array([5.0, 5.0]), 1.0)]),
                     np.arange(2))
    return m, ch, kernels.EdgeKernel.for_planner(ch, m)


@pytest.mark.parametrize("model_name,hi,ub", [("double_integrator_2d", [20.0, 20.0], 1.0),
                                              ("quadrotor_10d", [20.0, 10.0, 10.0], 0.2)])
@pytest.mark.parametrize("bounds", [False, True])
def test_edge_kernel_agrees_with_poly_valid(model_name, hi, ub, bounds):
    """Over random worlds (spheres and boxes, with and without a robot radius) and, with
    ``bounds``, state and input bounds (inputs within ``ub``): every edge the kernel decides
    gets the verdict of `EdgeChecker.poly_valid` and the same rejection cause, and it
    decides most of them, valid and invalid, with every cause."""
    m = load_model(model_name)
    hi = np.array(hi)
    rng = np.random.default_rng(5)
    decided = {True: 0, False: 0}
    causes = Counter()
    total = 0
    for trial in range(4):
        world = _world(rng, len(hi), hi)
        kw = {}
        if bounds:      # state bounds on even trials, input bounds alone on odd ones
            sb = 1.0 if trial % 2 == 0 else np.inf
            kw = dict(state_lower=np.full(m.n, -sb), state_upper=np.full(m.n, sb),
                      input_lower=np.full(m.m, -ub), input_upper=np.full(m.m, ub))
            kw["state_lower"][:len(hi)], kw["state_upper"][:len(hi)] = -np.inf, np.inf
        ch = EdgeChecker(world, np.arange(len(hi)), **kw)
        chk = EdgeChecker(world, np.arange(len(hi)), **kw)
        ek = kernels.EdgeKernel.for_planner(chk, m)
        assert ek is not None
        for kind in m.kinds:
            x0, b = _edges(m, kind, 150, rng, hi)
            for i in range(len(x0)):
                cx, cu = m.poly(x0[i], b.lam[i], b.tf[i])
                before = dict(ch.counts)
                ref = ch.poly_valid(cx, cu, b.tf[i])
                got = ek.valid(x0[i], b.lam[i], b.tf[i])
                total += 1
                if got is not None:
                    assert got is ref, (kind, i)
                    decided[ref] += 1
                    causes[tuple(k for k in ch.counts if ch.counts[k] != before[k])] += 1
                else:                        # the planner then asks poly_valid
                    chk.poly_valid(cx, cu, b.tf[i])
                assert chk.counts == ch.counts   # the same cause of every rejection
    assert decided[True] > 0.05 * total and decided[False] > 0.05 * total
    for cause in ["rejected_obstacle", "rejected_domain"] + \
            (["rejected_state_bound", "rejected_input_bound"] if bounds else []):
        assert causes[("checks", cause)] > 0, (cause, causes)


@pytest.mark.parametrize("model_name,d", [("double_integrator_2d", 2),
                                          ("double_integrator_3d", 3)])
def test_edge_kernel_decides_polytopes_as_poly_valid(model_name, d):
    """Worlds of random polytopes (with a sphere and a box, robot radius 0 or 0.2): every edge
    the kernel decides gets poly_valid's verdict and cause; it decides most of them, rejects
    some for a polytope itself, and leaves none it should not (the numpy path agrees)."""
    from scipy.spatial import ConvexHull

    from kinorrt.world.polytope import Polytope
    m = load_model(model_name)
    hi = np.full(d, 20.0)
    rng = np.random.default_rng(11)
    decided = {True: 0, False: 0}
    total = by_polytope = 0
    for trial in range(4):
        obs = []
        for _ in range(4):
            pts = rng.uniform(2, 18, d) + rng.normal(0, 2.0, (10, d))
            eq = ConvexHull(pts).equations
            obs.append(Polytope(eq[:, :d], -eq[:, d]))
        only = World(np.zeros(d), hi, obs, robot_radius=0.2 * (trial % 2))
        world = only if trial < 2 else World(np.zeros(d), hi, obs + [
            Sphere(rng.uniform(2, 18, d), 1.5), Box(np.full(d, 9.0), np.full(d, 11.0))],
            robot_radius=0.2 * (trial % 2))
        ch, chk = EdgeChecker(world, np.arange(d)), EdgeChecker(world, np.arange(d))
        ek = kernels.EdgeKernel.for_planner(chk, m)
        assert ek is not None
        seen = 0
        for kind in m.kinds:
            x0, b = _edges(m, kind, 150, rng, hi)
            for i in range(len(x0)):
                cx, cu = m.poly(x0[i], b.lam[i], b.tf[i])
                ref = ch.poly_valid(cx, cu, b.tf[i])
                got = ek.valid(x0[i], b.lam[i], b.tf[i])
                total += 1
                if got is not None:
                    assert got is ref, (trial, kind, i)
                    decided[ref] += 1
                    by_polytope += world is only and chk.counts["rejected_obstacle"] > seen
                    seen = chk.counts["rejected_obstacle"]
                else:
                    chk.poly_valid(cx, cu, b.tf[i])
                    seen = chk.counts["rejected_obstacle"]
                assert chk.counts == ch.counts
    assert decided[True] > 0.2 * total and decided[False] > 0.1 * total, (decided, total)
    assert by_polytope > 0


def test_edge_kernel_counts_like_the_checker():
    m, ch, ek = _one_sphere_kernel()
    b = m.steer("fixed", np.array([[2.0, 2.0, 0, 0], [2.0, 2.0, 0, 0]]),
                np.array([[8.0, 8.0, 0, 0], [2.0, 8.0, 0, 0]]))
    assert ek.valid(np.array([2.0, 2.0, 0, 0]), b.lam[0], b.tf[0]) is False
    assert ek.valid(np.array([2.0, 2.0, 0, 0]), b.lam[1], b.tf[1]) is True
    assert ch.counts["checks"] == 2 and ch.counts["rejected_obstacle"] == 1


@pytest.mark.parametrize("model_name", ["double_integrator_2d", "double_integrator_3d",
                                        "quadrotor_10d"])
def test_exact_kernel_matches_numpy(model_name, monkeypatch):
    """h, estimate and the sign test in C equal the numpy forms (h and the estimate to
    rounding; the verdicts exactly), for one shared start, one shared target, and pairs."""
    m = load_model(model_name)
    rng = np.random.default_rng(11)
    for kind in m.kinds:
        rows = np.arange(m.n) if kind == "fixed" else m.sampled
        fast = ExactCost.for_model(m, rows)
        monkeypatch.setenv("KINORRT_KERNELS", "0")
        slow = ExactCost.for_model(m, rows)
        monkeypatch.delenv("KINORRT_KERNELS")
        assert fast.kernel is not None and slow.kernel is None
        K = 300
        x0 = rng.uniform(-2, 2, (K, m.n))
        tg = rng.uniform(-2, 2, (K, len(rows)))
        opt = m.steer(kind, x0, tg).cost
        s = opt * rng.uniform(0.5, 2.0, K)
        for a, t in ((x0, tg), (x0[0], tg), (x0, tg[0])):
            hf, hs = fast.h(a, t), slow.h(a, t)
            np.testing.assert_allclose(hf, hs, rtol=1e-11, atol=1e-11 * np.abs(hs).max())
            np.testing.assert_allclose(fast.estimate(hf), slow.estimate(hs), rtol=1e-11)
            np.testing.assert_array_equal(fast.can_matter_h(hf, s), slow.can_matter_h(hs, s))
            sub = rng.permutation(K)[:100]
            np.testing.assert_array_equal(fast.can_matter_h(hf, s[sub], sub),
                                          slow.can_matter_h(hs, s[sub], sub))


@pytest.mark.parametrize("problem_name,planner_name", [
    ("di2d", "kino"), ("di2d", "kinodynamic"), ("di2d", "kino-delayed"),
    ("di2d", "kinodynamic-delayed"), ("di2d_region", "kino"), ("quadrotor", "kino"),
    ("quadrotor", "kino-delayed")])
def test_kernels_off_gives_the_same_tree(problem_name, planner_name, monkeypatch):
    """KINORRT_KERNELS=0 (numpy paths) grows the same tree, with the same counts, as the
    compiled paths."""
    from kinorrt.planners.core import make_planner
    from kinorrt.problem.load import load_problem
    problem = load_problem(problem_name)
    m = load_model(problem.model)

    def make(flag):
        p = make_planner(planner_name, m, problem, np.random.default_rng(4))
        for k in (p.edge_kernel, p.choose_kernel, p.rewire_kernel):
            assert (k is None) == (flag == "0")
        return p
    _both_ways(monkeypatch, make, dict(nodes=500))


@pytest.mark.parametrize("problem_name,seed,nodes", [
    ("di2d", 0, 700), ("di2d_region", 1, 700),
    ("di2d_rect_bounded", 3, 1500), ("quadrotor_code", 2, 250)])
def test_kernels_off_gives_the_same_converging_planner(problem_name, seed, nodes,
                                                        monkeypatch):
    """kino-informed with KINORRT_KERNELS=0 (the grid's numpy twin, the numpy ChooseParent,
    Rewire and edge checks) grows the same tree, to the same cost, with the same counts
    (refinements included; their CPU seconds aside), as with the kernels."""
    from kinorrt.planners.core import make_planner
    from kinorrt.planners.counts import Count
    from kinorrt.problem.load import load_problem
    from kinorrt.settings import Budget
    from kinorrt.world.grid import GridIndex
    problem = load_problem(problem_name)
    m = load_model(problem.model)
    runs = []
    for flag in ("1", "0"):
        monkeypatch.setenv("KINORRT_KERNELS", flag)
        p = make_planner("kino-informed", m, problem, np.random.default_rng(seed))
        assert isinstance(p.index, GridIndex) and (p.index._lib is None) == (flag == "0")
        assert (p.choose_kernel is None) == (flag == "0")
        runs.append((p, p.solve(Budget(nodes=nodes))))
    (a, ra), (b, rb) = runs
    assert a.tree.n == b.tree.n == nodes
    np.testing.assert_array_equal(a.tree.parent[:a.tree.n], b.tree.parent[:b.tree.n])
    np.testing.assert_array_equal(a.tree.states[:a.tree.n], b.tree.states[:b.tree.n])
    np.testing.assert_array_equal(a.tree.cost[:a.tree.n], b.tree.cost[:b.tree.n])
    assert ra.cost == rb.cost < math.inf
    counts = [{k: v for k, v in p.counts.items() if k != Count.REFINE_SECONDS}
              for p in (a, b)]
    assert counts[0] == counts[1] and a.checker.counts == b.checker.counts
    assert counts[0][Count.REFINE_KEPT] >= 1 and counts[0][Count.BNB_PRUNED] > 0


@pytest.mark.parametrize("planner_name", ["kino-delayed", "kinodynamic-delayed", "kino"])
def test_kernels_on_a_non_nilpotent_model(planner_name, monkeypatch):
    """The drag model (edges sampled, no edge kernel): the delayed variants' Rewire kernel
    still applies and grows the same tree as the numpy path."""
    from dataclasses import replace

    from kinorrt.planners.core import make_planner
    from kinorrt.problem.load import load_problem
    problem = replace(load_problem("di2d"), model="double_integrator_drag_2d")
    m = load_model(problem.model)

    def make(flag):
        p = make_planner(planner_name, m, problem, np.random.default_rng(3))
        assert p.edge_kernel is None and p.choose_kernel is None
        assert (p.rewire_kernel is not None) == (flag == "1" and p.delayed)
        return p
    _both_ways(monkeypatch, make, dict(nodes=120))


def test_choose_kernel_calls_back_for_undecided_edges_and_reraises(monkeypatch):
    """Tight velocity bounds leave many edges to `EdgeChecker.poly_valid` (called back from
    C, counted once); an error raised there reaches the caller."""
    from kinorrt.planners.core import make_planner
    from kinorrt.problem.load import load_problem
    from kinorrt.settings import Budget
    problem = load_problem("di2d")
    m = load_model(problem.model)
    lo, hi = np.array([-np.inf, -np.inf, -0.7, -0.7]), np.array([np.inf, np.inf, 0.7, 0.7])

    def make(flag="1"):
        ch = EdgeChecker(problem.world, problem.position, state_lower=lo, state_upper=hi)
        return make_planner("kino", m, problem, np.random.default_rng(2), checker=ch)
    a, _ = _both_ways(monkeypatch, make, dict(nodes=150))
    assert a.checker.counts["rejected_state_bound"] > 0
    monkeypatch.setenv("KINORRT_KERNELS", "1")
    p = make()

    def boom(*a):
        raise RuntimeError("boom")
    from types import SimpleNamespace       # only the call back from C fails
    p.choose_kernel.edges = SimpleNamespace(poly_valid=boom)
    with pytest.raises(RuntimeError, match="boom") as info:
        p.solve(Budget(nodes=150))
    assert any(e.name == "choose" for e in info.traceback)


def test_a_failed_build_falls_back_with_a_warning(monkeypatch):
    """A compiler that fails leaves the numpy paths, with one warning naming the error."""
    from kinorrt.steering import artifacts
    from kinorrt.errors import BuildError

    def broken(*a, **k):
        raise BuildError("compiling kernels.c failed (exit 1): boom")
    kernels.library.cache_clear()
    monkeypatch.setattr(artifacts, "build_text", broken)
    try:
        with pytest.warns(RuntimeWarning, match="numpy paths.*boom"):
            assert kernels.library() is None
        m = load_model("double_integrator_2d")
        assert ExactCost.for_model(m, m.sampled).kernel is None
    finally:
        kernels.library.cache_clear()


def test_the_library_agrees_with_the_python_declarations():
    """The loaded library's layout table names every struct field and constant that
    kinorrt.kernels.layout declares, with the same sizes, offsets and values, and the
    header declares every function layout.py does, with the same signature."""
    lib = kernels.library()
    assert lib is not None
    assert layout.table(lib) == layout.expected()
    assert "ChooseParams.widths" in layout.expected() and layout.expected()["C_N"] == 11
    assert set(layout.prototypes(build.HEADER.read_text())) == set(layout.FUNCTIONS)
    assert layout.mismatches(lib, build.HEADER.read_text()) == []


class _Reordered(ctypes.Structure):       # ExactParams with ncoarse and reach swapped
    _fields_ = [(k, ctypes.c_longlong) for k in ("n", "r", "E", "N", "b2", "pieces", "grid")] \
        + [(k, ctypes.POINTER(ctypes.c_double)) for k in ("M", "T", "cst", "bern1", "bern",
                                                          "vgrid")] \
        + [("reach", ctypes.c_longlong), ("ncoarse", ctypes.c_longlong),
           ("coarse", ctypes.POINTER(ctypes.c_longlong))]


@pytest.mark.parametrize("change, named", [
    (lambda mp: mp.setitem(layout.STRUCTS, "ExactParams", _Reordered), "ExactParams.ncoarse"),
    (lambda mp: mp.setattr(layout, "COUNTS", ("C_CAND", "C_STEER") + layout.COUNTS[2:]),
     "C_CAND"),
    (lambda mp: mp.setattr(layout, "COUNTS", layout.COUNTS[:-1]), "C_N"),
    (lambda mp: mp.setattr(layout, "KMAX", 32), "KMAX"),
    (lambda mp: mp.setitem(layout.FUNCTIONS, "kr_within",
                           (ctypes.c_longlong, layout.FUNCTIONS["kr_within"][1][:-1])),
     "kr_within"),
], ids=["field-offset", "count-order", "count-number", "constant", "signature"])
def test_a_header_python_mismatch_falls_back_with_one_warning(monkeypatch, change, named):
    """A Python declaration that differs from csrc/kernels.h (a field, the count enum, a
    constant, a function signature) is found when the library loads: the kernels are
    unavailable, with one warning naming the difference, and the numpy paths run."""
    import warnings
    change(monkeypatch)
    kernels.library.cache_clear()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert kernels.library() is None
            assert kernels.library() is None            # cached: no second warning
            m = load_model("double_integrator_2d")
            assert ExactCost.for_model(m, m.sampled).kernel is None
        assert len(caught) == 1 and issubclass(caught[0].category, RuntimeWarning)
        assert "kernels.h and kinorrt/kernels/layout.py disagree" in str(caught[0].message)
        assert named in str(caught[0].message)
    finally:
        monkeypatch.undo()
        kernels.library.cache_clear()
    assert kernels.library() is not None


def test_the_c_files_see_only_the_header_and_the_unit_starts_with_it():
    """Each .c file includes kernels.h and nothing else; the unit is the header, then the
    files, their includes replaced by #line markers."""
    for f in build.SOURCES:
        includes = [ln.strip() for ln in f.read_text().splitlines()
                    if ln.lstrip().startswith("#include")]
        assert includes == ['#include "kernels.h"'], f.name
    text = build.unit_text().decode()
    assert text.startswith('#line 1 "kernels.h"') and "#include \"kernels.h\"" not in text
    assert text.index('#line 1 "scan.c"') > text.index('#line 1 "edge.c"')


def test_the_kernels_package_imports_only_the_layers_below():
    """kinorrt.kernels imports kinorrt.errors, kinorrt.settings, kinorrt.steering and
    itself, never kinorrt.world or kinorrt.planners (whose objects export its inputs)."""
    allowed = ("kinorrt.kernels", "kinorrt.errors", "kinorrt.settings", "kinorrt.steering")
    for f in Path(kernels.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [f"kinorrt.{a.name}" for a in node.names] \
                    if node.module == "kinorrt" else [node.module or ""]
            else:
                continue
            for name in names:
                if name.split(".")[0] == "kinorrt":
                    assert name.startswith(allowed), f"{f.name} imports {name}"


def test_edge_kernel_leaves_non_finite_edges_to_the_checker():
    """A NaN or infinite state gives no verdict in C, so poly_valid raises its error."""
    m, ch, ek = _one_sphere_kernel()
    lam = np.array([0.1, -0.2, 0.3, 0.1])
    for bad in (np.nan, np.inf):
        assert ek.valid(np.array([2.0, bad, 0.0, 0.0]), lam, 1.0) is None
        assert ek.valid(np.array([2.0, 2.0, 0.0, 0.0]), lam * bad, 1.0) is None
    assert ek.valid(np.array([2.0, 2.0, 0.0, 0.0]), lam, np.nan) is None


def test_a_checker_subclass_keeps_its_own_checks():
    """The kernels never bypass an EdgeChecker subclass: its poly_valid decides every edge."""
    from kinorrt.planners.core import make_planner
    from kinorrt.problem.load import load_problem
    from kinorrt.settings import Budget

    class NoEdges(EdgeChecker):
        def poly_valid(self, Cx, Cu, tf):
            return False
    problem = load_problem("di2d")
    ch = NoEdges(problem.world, problem.position)
    p = make_planner("kino", load_model(problem.model), problem, np.random.default_rng(0),
                     checker=ch)
    assert p.edge_kernel is None and p.choose_kernel is None
    r = p.solve(Budget(iterations=50))
    assert p.tree.n == 1 and r.status.name == "TIMEOUT"


def test_bench_planner_numpy_comparison_reports_identical_runs():
    """`kinorrt bench planner --numpy`: every run repeated on the numpy paths gives the same
    tree, cost and counts, and the table says so."""
    import os

    from kinorrt.bench.planner import quality
    before = os.environ.get("KINORRT_KERNELS")
    lines = []
    rows = quality(["di2d"], ["kino", "kinodynamic-delayed"], 2, nodes=150,
                   out=lines.append, numpy_too=True)
    assert len(rows) == 2
    assert sum("same tree, cost and counts in 2/2 runs" in s for s in lines) == 2
    assert os.environ.get("KINORRT_KERNELS") == before          # restored


@pytest.mark.parametrize("trial", range(6))
def test_kernels_off_same_tree_on_random_worlds(trial, monkeypatch):
    """Random worlds (spheres and boxes, robot radius 0 / 0.1 / 0.3) with random velocity and
    input bounds: every planner grows the same tree, cost and counts with and without the
    kernels (a wider sweep of 160 runs gave no difference either)."""
    from dataclasses import replace

    from kinorrt.planners.core import make_planner
    from kinorrt.problem.load import load_problem
    base = load_problem("di2d")
    m = load_model(base.model)
    rng = np.random.default_rng(200 + trial)
    obs = []
    while len(obs) < 5:
        c = rng.uniform(3, 17, 2)
        if min(np.linalg.norm(c - 2), np.linalg.norm(c - 18)) < 3.5:
            continue
        obs.append(Sphere(c, rng.uniform(0.5, 2.5)) if rng.random() < 0.5 else
                   Box(c - rng.uniform(0.3, 2, 2), c + rng.uniform(0.3, 2, 2)))
    world = World(np.zeros(2), np.full(2, 20.0), obs, robot_radius=[0.0, 0.1, 0.3][trial % 3])
    vb, ub = [(np.inf, np.inf), (3.0, np.inf), (np.inf, 2.0)][trial % 3]
    kw = dict(state_lower=[-np.inf, -np.inf, -vb, -vb], state_upper=[np.inf, np.inf, vb, vb])
    if np.isfinite(ub):
        kw.update(input_lower=[-ub, -ub], input_upper=[ub, ub])
    problem = replace(base, world=world)
    for name in ("kino", "kinodynamic", "kino-delayed", "kinodynamic-delayed"):
        def make(flag):
            ch = EdgeChecker(world, base.position, **kw)
            return make_planner(name, m, problem, np.random.default_rng(trial), checker=ch)
        _both_ways(monkeypatch, make, dict(nodes=200, iterations=2000))


def test_build_text_caches_by_content_and_reports_compiler_errors(tmp_path, monkeypatch):
    """`artifacts.build_text` (how the kernels are built): the source is written beside the
    shared object, a second build of the same text reuses it, other text builds anew, and a
    compiler error is a BuildError with the compiler's message."""
    from kinorrt.steering import artifacts
    from kinorrt.errors import BuildError
    monkeypatch.setenv("KINORRT_CACHE", str(tmp_path))
    cc = artifacts.compiler()
    lib = artifacts.build_text("k", b"int kr_one(void) { return 1; }\n", cc)
    assert lib.is_file() and lib.with_suffix(".c").read_bytes().startswith(b"int kr_one")
    mtime = lib.stat().st_mtime_ns
    assert artifacts.build_text("k", b"int kr_one(void) { return 1; }\n", cc) == lib
    assert lib.stat().st_mtime_ns == mtime
    assert artifacts.build_text("k", b"int kr_two(void) { return 2; }\n", cc) != lib
    with pytest.raises(BuildError, match="(?s)compiling .*k.c failed.*error"):
        artifacts.build_text("k", b"int kr_bad( {\n", cc)


def test_the_kernels_switch_accepts_on_off_words_and_rejects_others(monkeypatch, tmp_path,
                                                                    capsys):
    """KINORRT_KERNELS: 0/off/false/no and 1/on/true/yes (any case); another value is a
    ConfigError naming the variable, which the CLI reports with exit code 2 before any
    output file is touched."""
    from kinorrt.cli.main import main
    from kinorrt.errors import ConfigError
    for value, on in (("0", False), ("OFF", False), ("no", False), ("false", False),
                      ("1", True), ("On", True), ("yes", True), ("", True)):
        monkeypatch.setenv("KINORRT_KERNELS", value)
        assert kernels.enabled() is on
    monkeypatch.setenv("KINORRT_KERNELS", "maybe")
    with pytest.raises(ConfigError, match="KINORRT_KERNELS: expected .* got 'maybe'"):
        kernels.enabled()
    out = tmp_path / "t.json"
    out.write_text("keep me")
    assert main(["plan", "di2d", "--nodes", "20", "--out", str(out)]) == 2
    assert "KINORRT_KERNELS" in capsys.readouterr().err
    assert out.read_text() == "keep me"
