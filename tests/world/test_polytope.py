"""Convex polygon / polytope obstacles (`kinorrt.world.polytope`): validation, and the exact
edge check against an independent dense-sampling checker."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from kinorrt.errors import GeometryError
from kinorrt.world.geometry import Box, EdgeChecker, Sphere, World
from kinorrt.world.polytope import Polytope, edges, outline

SAMPLES = 4001


def _inside_hull(V, X, slack=0.0):
    """Points of X strictly inside the convex hull of V (Qhull's facets of the vertices)."""
    eq = ConvexHull(V).equations
    return (X @ eq[:, :-1].T + eq[:, -1]).max(1) < slack


def _seg_dist(P, a, b):
    """Distance of the points P (K, 2) to the segment [a, b]."""
    ab = b - a
    s = np.clip(((P - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(P - (a + s[:, None] * ab), axis=1)


def dense_true_hit(V, r, X):
    """Independent truth, from the obstacle's vertices V only (Qhull facets, segment distances):
    whether a point of X (K, d) lies in the open polytope (r = 0) or within r of it (2-D)."""
    inside = _inside_hull(V, X)
    if r <= 0:
        return inside
    H = V[ConvexHull(V).vertices]
    dist = np.min([_seg_dist(X, H[i], H[(i + 1) % len(H)]) for i in range(len(H))], axis=0)
    return inside | (dist < r)


def curve(C, tf, T=SAMPLES):
    s = np.linspace(0.0, tf, T)
    return (C @ (s[None, :] ** np.arange(C.shape[1])[:, None])).T, s


def random_polytope(rng, d):
    c = rng.uniform(3, 7, d)
    pts = c + rng.normal(0, 1.2, (12, d))
    eq = ConvexHull(pts).equations
    return Polytope(eq[:, :d], -eq[:, d])


def test_construction_from_vertices_and_halfspaces_agree():
    sq = Polytope.from_vertices([[1, 1], [3, 1], [3, 2], [1, 2]])
    hs = Polytope([[2, 0], [-1, 0], [0, 5], [0, -1]], [6, -1, 10, -1])
    assert sq == hs                                       # rows normalised, facets sorted
    np.testing.assert_allclose(np.abs(hs.A).sum(1), 1.0)
    assert hs.inradius == pytest.approx(0.5)
    assert sorted(map(tuple, np.round(hs.vertices, 9))) == [(1, 1), (1, 2), (3, 1), (3, 2)]
    cube = Polytope.from_vertices([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
    assert cube.A.shape == (6, 3)                          # coplanar triangles merged
    assert len(edges(cube.A, cube.b, cube.vertices)) == 12
    assert len(outline(cube.vertices, 0, 2)) == 4


@pytest.mark.parametrize("make,match", [
    (lambda: Polytope.from_vertices([[0, 0], [1, 0], [1, 1], [0.2, 0.5], [0, 1]]),
     r"vertices: expected a convex polygon.*turns the other way at vertex 3"),
    (lambda: Polytope.from_vertices([[0, 0], [1, 0], [2, 0], [1, 1]]),
     "strictly convex.*collinear"),
    (lambda: Polytope.from_vertices([[0, 0], [0, 1], [1, 0], [1, 1]]), "turns the other way"),
    (lambda: Polytope.from_vertices([[0, 0], [1, 0], [1, 0], [0, 1]]), "coincide"),
    (lambda: Polytope.from_vertices([[0, 0], [2, 0], [0.2, 1.9], [1.6, -1.2], [1.0, 1.9]]),
     "turns the other way|more than once"),
    (lambda: Polytope.from_vertices([[0, 0], [1, 0]]), "at least 3 vertices"),
    (lambda: Polytope.from_vertices([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]),
     "non-empty interior"),
    (lambda: Polytope.from_vertices([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1],
                                     [.1, .1, .1]]), "convex position.*point 4"),
    (lambda: Polytope([[1, 0], [0, 1]], [1, 1]), "bounded"),
    (lambda: Polytope([[1, 0], [-1, 0], [0, 1], [0, -1]], [1, -2, 1, 1]), "empty"),
    (lambda: Polytope([[1, 0], [-1, 0], [0, 1], [0, -1]], [1, -1, 1, 1]), "flat"),
    (lambda: Polytope([[0, 0], [-1, 0], [0, 1]], [1, 1, 1]), "non-zero rows"),
    (lambda: Polytope([[1, 0], [-1, 0]], [1]), r"polytope.b: expected 2 finite"),
    (lambda: World([0, 0, 0], [1, 1, 1], [Polytope.from_vertices([[0, 0], [1, 0], [0, 1]])]),
     "dimension 3, got 2"),
])
def test_bad_polytopes_are_refused_naming_the_problem(make, match):
    with pytest.raises(GeometryError, match=match):
        make()


def test_points_and_margins_against_a_triangle():
    tri = Polytope.from_vertices([[4, 4], [8, 4], [6, 8]])
    w = World([0, 0], [10, 10], [tri], robot_radius=0.5)
    assert not w.point_free([6, 5]) and not w.point_free([6, 3.6]) and w.point_free([6, 3.4])
    assert w.point_free([1, 1])
    P = np.array([[6, 5], [6, 3.6], [6, 3.4], [6, 3.2], [1, 1]], float)
    np.testing.assert_array_equal(w.points_free(P), [False, False, True, True, True])
    np.testing.assert_array_equal(w.points_free(P, margin=0.25), [False, False, False,
                                                                  True, True])
    # the single-point test and the vectorised one agree everywhere
    rng = np.random.default_rng(0)
    Q = rng.uniform(0, 10, (400, 2))
    assert [w.point_free(q) for q in Q] == w.points_free(Q).tolist()


@st.composite
def worlds_and_edges(draw, d):
    seed = draw(st.integers(0, 2 ** 31 - 1))
    rng = np.random.default_rng(seed)
    poly = random_polytope(rng, d)
    r = 0.0 if d == 3 else draw(st.sampled_from([0.0, 0.0, 0.2, 0.5]))
    degree = draw(st.integers(1, 5))
    tf = draw(st.floats(0.3, 3.0))
    C = np.zeros((d, degree + 1))
    C[:, 0] = rng.uniform(0, 10, d)
    C[:, 1:] = rng.normal(0, 4.0, (d, degree)) / tf ** np.arange(1, degree + 1)
    # aim some edges through the obstacle and some tangent to a face
    aim = draw(st.sampled_from(["free", "through", "graze"]))
    if aim != "free":
        target = poly.center if aim == "through" else poly.vertices[0]
        C[:, 1] += (target - C[:, 0]) / tf
    return poly, r, C, tf


def _check_against_dense(poly, r, C, tf):
    d = poly.dim
    world = World(np.full(d, -100.0), np.full(d, 100.0), [poly], robot_radius=r)
    ch = EdgeChecker(world, np.arange(d))
    ok = ch.poly_valid(C, None, tf)
    X, s = curve(C, tf)
    if ok:      # never accept an edge dense sampling finds in collision (beyond tol)
        truth = dense_true_hit(poly.vertices, r, X)
        hs = world.polytopes[0]
        deep = (X @ hs.A.T - hs.b).max(1) < -1e-7
        assert not (truth & deep).any() and not deep.any()
    elif ch.counts["rejected_obstacle"]:    # real: a sample within speed * ds of the inside
        speed = np.abs(np.diff(X, axis=0)).sum(1).max() / (s[1] - s[0])
        hs = world.polytopes[0]
        gap = (X @ hs.A.T - hs.b).max(1).min()
        assert gap <= speed * (s[1] - s[0]) + 1e-9
    return ok


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds_and_edges(2))
def test_polygon_edges_agree_with_dense_sampling(case):
    _check_against_dense(*case)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds_and_edges(3))
def test_polytope_edges_agree_with_dense_sampling(case):
    _check_against_dense(*case)


def test_the_exact_stage_is_reached_and_decides_both_ways():
    """Edges the piece certificates leave open (grazing a face, the lowest point mid-piece)
    are decided by root finding, both ways: a pass 1e-6 above the face is accepted, a dip
    1e-6 into it rejected."""
    sq = Polytope.from_vertices([[4, 4], [6, 4], [6, 6], [4, 6]])
    sm = 2 * 32.5 / 64                               # tf = 2: the middle of piece 32 of 64
    for e, want in ((-1e-6, True), (1e-6, False)):
        ch = EdgeChecker(World([0, 0], [10, 10], [sq]), np.arange(2))
        C = np.array([[4.2, 0.8, 0.0], [6 - e + 0.5 * sm * sm, -sm, 0.5]])
        assert ch.poly_valid(C, None, 2.0) is want
        assert ch.counts["exact_solves"] == 1


def test_sampled_edges_use_the_lipschitz_margin():
    """sampled_valid inflates a polytope by the margin: a chord between two free samples that
    cuts the apex is rejected when the margin covers the gap, accepted when it is zero."""
    tri = Polytope.from_vertices([[4, 4], [8, 4], [6, 8]])
    world = World([0, 0], [10, 10], [tri])
    ch = EdgeChecker(world, np.arange(2))
    t = np.array([0.0, 1.0])
    X = np.array([[5.5, 7.8], [6.5, 7.8]])      # both outside; the midpoint is inside
    assert world.points_free(X).all() and not world.point_free([6.0, 7.8])
    assert ch.sampled_valid(t, X, max_speed=0.0)
    assert not ch.sampled_valid(t, X, max_speed=1.0)


def test_mixed_worlds_decide_polytopes_with_spheres_and_boxes():
    """A world of every kind: poly_valid agrees with a point-by-point dense check on random
    edges (rejections need a sample near collision, acceptances no sample in collision)."""
    rng = np.random.default_rng(3)
    obs = [Sphere([2, 8], 1.0), Box([7, 1], [9, 3]), random_polytope(rng, 2),
           Polytope.from_vertices([[1, 1], [3, 1.5], [2, 3]])]
    world = World([0, 0], [10, 10], obs, robot_radius=0.1)
    ch = EdgeChecker(world, np.arange(2))
    seen = {True: 0, False: 0}
    for _ in range(300):
        C = np.zeros((2, 4))
        C[:, 0] = rng.uniform(0, 10, 2)
        C[:, 1:] = rng.normal(0, 2.0, (2, 3))
        if not world.point_free(C[:, 0]):
            continue
        ok = ch.poly_valid(C, None, 1.0)
        X, _ = curve(C, 1.0)
        inside = bool(((X >= world.lower) & (X <= world.upper)).all())
        if ok:
            assert inside and world.points_free(X).all()
        else:       # a sample within speed * ds / 2 of a collision or of the boundary
            ds = 1.0 / (SAMPLES - 1)
            speed = np.linalg.norm(np.diff(X, axis=0), axis=1).max() / ds
            assert not world.points_free(X, margin=speed * ds / 2 + 1e-9).all()
        seen[ok] += 1
    assert seen[True] > 30 and seen[False] > 30
