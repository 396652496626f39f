"""World, obstacles and EdgeChecker against an independent dense brute-force reference."""
import numpy as np
import pytest

from kinorrt.world import polynomial as poly
from kinorrt.errors import GeometryError
from kinorrt.world.geometry import Box, EdgeChecker, Sphere, World, sample_step

INF = np.inf


# ---------------------------------------------------------------- brute-force reference

def clearance(world, P):
    """Signed clearance of points P (K, d): < 0 means in collision or out of the domain."""
    c = np.minimum((P - world.lower).min(1), (world.upper - P).min(1))
    for ob in world.obstacles:
        if isinstance(ob, Sphere):
            c = np.minimum(c, np.linalg.norm(P - ob.center, axis=1) - ob.radius
                           - world.robot_radius)
        else:
            g = np.maximum(ob.lo - P, P - ob.hi)
            out = np.linalg.norm(np.maximum(g, 0), axis=1)
            sd = np.where(out > 0, out, g.max(1))
            c = np.minimum(c, sd - world.robot_radius)
    return c


def poly_eval(C, s):
    return np.array([np.polyval(row[::-1], s) for row in C]).T


def dense_margin(checker, Cx, Cu, tf, samples=4001):
    """Smallest margin over dense samples (geometry, state bounds, input bounds)."""
    s = np.linspace(0, tf, samples)
    X = poly_eval(Cx, s)
    m = clearance(checker.world, X[:, checker.position]).min()
    for lo, hi, V in ((checker.state_lower, checker.state_upper, X),
                      (checker.input_lower, checker.input_upper, None if Cu is None
                       else poly_eval(Cu, s))):
        if lo is not None and V is not None:
            m = min(m, np.min(np.where(np.isfinite(lo), V - lo, INF)),
                    np.min(np.where(np.isfinite(hi), hi - V, INF)))
    return m


def ten_point_valid(world, Cx, tf, position):
    """The reference code's check: 10 interior points per edge."""
    s = tf * np.arange(1, 11) / 11
    return bool(world.points_free(poly_eval(Cx, s)[:, position]).all())


def random_world(rng, d, n_sph=4, n_box=3, robot_radius=None):
    lower, upper = np.zeros(d), np.full(d, 10.0)
    obs = [Sphere(rng.uniform(1, 9, d), rng.uniform(0.3, 2.0)) for _ in range(n_sph)]
    for _ in range(n_box):
        lo = rng.uniform(0, 8, d)
        obs.append(Box(lo, lo + rng.uniform(0.2, 3.0, d)))
    rr = rng.choice([0.0, 0.3]) if robot_radius is None else robot_radius
    return World(lower, upper, obs, robot_radius=rr)


def random_edge(rng, world, degree, n_extra=1):
    """Random polynomial edge starting at a free point; extra state rows are derivatives."""
    d = world.dim
    while True:
        p0 = rng.uniform(world.lower, world.upper)
        if world.point_free(p0):
            break
    tf = rng.uniform(0.5, 3.0)
    C = np.zeros((d, degree + 1))
    C[:, 0] = p0
    C[:, 1:] = rng.normal(0, 3.0, (d, degree)) / tf ** np.arange(1, degree + 1)
    rows = [C]
    for _ in range(n_extra):
        D = np.zeros_like(rows[-1])
        D[:, :-1] = rows[-1][:, 1:] * np.arange(1, degree + 1)
        rows.append(D)
    return np.vstack(rows), rows[-1][:, :-1] * 1.0, tf


# ---------------------------------------------------------------- validation

def test_bad_inputs_raise_problem_error():
    with pytest.raises(GeometryError, match="lo <= hi"):
        Box([0, 2], [1, 1])
    with pytest.raises(GeometryError, match="length 2"):
        Box([0, 0], [1, 1, 1])
    with pytest.raises(GeometryError, match="radius"):
        Sphere([0, 0], -1.0)
    with pytest.raises(GeometryError, match="finite"):
        Sphere([0, np.nan], 1.0)
    with pytest.raises(GeometryError, match=r"obstacles\[1\].*dimension 2, got 3"):
        World([0, 0], [1, 1], [Sphere([0, 0], 1), Sphere([0, 0, 0], 1)])
    with pytest.raises(GeometryError, match="lower <= upper"):
        World([0, 2], [1, 1])
    with pytest.raises(GeometryError, match="robot_radius"):
        World([0, 0], [1, 1], robot_radius=-0.1)
    with pytest.raises(GeometryError, match="Box, Sphere or Polytope"):
        World([0, 0], [1, 1], ["wall"])
    w = World([0, 0], [1, 1])
    with pytest.raises(GeometryError, match="position"):
        EdgeChecker(w, [0])
    with pytest.raises(GeometryError, match="position"):
        EdgeChecker(w, [0, 0])
    with pytest.raises(GeometryError, match="out of range"):
        EdgeChecker(w, [0, 5], [0] * 4, [1] * 4)
    with pytest.raises(GeometryError, match="state_upper: expected length 4"):
        EdgeChecker(w, [0, 1], [0] * 4, [1] * 3)
    with pytest.raises(GeometryError, match="state_bounds: expected lower <= upper"):
        EdgeChecker(w, [0, 1], [0, 0, 2, 0], [1] * 4)
    with pytest.raises(GeometryError, match="input_bounds: expected both"):
        EdgeChecker(w, [0, 1], input_lower=[0])
    ch = EdgeChecker(w, [0, 1], [-INF] * 4, [INF] * 4, [-1], [1])
    with pytest.raises(GeometryError, match="tf"):
        ch.poly_valid(np.zeros((4, 2)), np.zeros((1, 1)), -1.0)
    with pytest.raises(GeometryError, match="Cx"):
        ch.poly_valid(np.zeros((3, 2)), np.zeros((1, 1)), 1.0)
    with pytest.raises(GeometryError, match="Cu"):
        ch.poly_valid(np.full((4, 2), 0.5), np.zeros((2, 1)), 1.0)
    with pytest.raises(GeometryError, match="finite coefficients"):
        ch.poly_valid(np.full((4, 2), np.nan), np.zeros((1, 1)), 1.0)
    with pytest.raises(GeometryError, match="non-decreasing"):
        ch.sampled_valid([0, 2, 1], np.full((3, 4), 0.5), None, 1.0)
    with pytest.raises(GeometryError, match="samples"):
        ch.sampled_valid([0, 1], np.full((3, 4), 0.5), None, 1.0)
    with pytest.raises(GeometryError, match="positive"):
        sample_step(0.0, 0.1)


def test_world_points_and_equality():
    w = World([0, 0], [10, 10], [Sphere([5, 5], 1), Box([0, 0], [2, 2])], robot_radius=0.5)
    assert w.dim == 2 and w == World([0, 0], [10, 10], (Sphere([5, 5], 1),
                                                        Box([0, 0], [2, 2])), 0.5)
    P = np.array([[5, 6.5], [5, 6.4], [2.4, 2.4], [2.3, 2.3], [2.0, 2.6], [10, 10], [10.1, 5]])
    expect = [True, False, True, False, True, True, False]     # exact rounded corner at (2, 2)
    np.testing.assert_array_equal(w.points_free(P), expect)
    assert [w.point_free(p) for p in P] == expect
    np.testing.assert_array_equal(w.points_free(P), clearance(w, P) >= 0)


# ---------------------------------------------------------------- exactness of poly_valid

@pytest.mark.parametrize("d,degree", [(2, 3), (2, 5), (3, 3), (3, 1)])
def test_poly_valid_matches_dense_sampling(d, degree):
    rng = np.random.default_rng(100 * d + degree)
    disagree = valid = 0
    for trial in range(40):
        world = random_world(rng, d)
        ch = EdgeChecker(world, np.arange(d), np.r_[np.full(d, -INF), np.full(d, -4.0)],
                         np.r_[np.full(d, INF), np.full(d, 4.0)],
                         np.full(d, -6.0), np.full(d, 6.0))
        for _ in range(8):
            Cx, Cu, tf = random_edge(rng, world, degree)
            ok = ch.poly_valid(Cx, Cu, tf)
            m = dense_margin(ch, Cx, Cu, tf)
            valid += ok
            if ok:
                assert m >= -1e-7, (trial, m)                  # never accept a violation
            elif m > 0:
                disagree += 1                                  # a violation between samples:
                assert dense_margin(ch, Cx, Cu, tf, 400001) < 1e-6   # confirm it densely
    assert 0 < valid < 320 and disagree <= 3
    assert ch.counts["checks"] == 8


def refined_margin(world, C, tf):
    """Geometric margin of an edge: dense samples, then a bounded 1-D refinement."""
    from scipy.optimize import minimize_scalar
    s = np.linspace(0, tf, 2001)
    m = clearance(world, poly_eval(C, s))
    j = int(m.argmin())
    f = lambda x: clearance(world, poly_eval(C, np.array([x])))[0]   # noqa: E731
    r = minimize_scalar(f, bounds=(s[max(j - 1, 0)], s[min(j + 1, len(s) - 1)]),
                        method="bounded", options={"xatol": 1e-13})
    return min(m[j], r.fun), s[j]


def test_grazing_random_edges():
    """Random edges translated until they graze their closest obstacle (or the domain
    wall) with margin +-2e-6: the verdict must follow the sign of the true margin."""
    rng = np.random.default_rng(11)
    seen, tested = set(), 0
    for trial in range(30):
        d = 2 + trial % 2
        world = random_world(rng, d)
        ch = EdgeChecker(world, np.arange(d))
        C, _, tf = random_edge(rng, world, int(rng.choice([1, 2, 3, 5])), n_extra=0)
        m, s_min = refined_margin(world, C, tf)
        p = poly_eval(C, np.array([s_min]))
        e = 1e-6 * np.eye(d)
        grad = (clearance(world, p + e) - clearance(world, p - e)) / 2e-6
        if np.linalg.norm(grad) < 0.5:
            continue
        for target in (2e-6, -2e-6):
            C2 = C.copy()
            for _ in range(2):
                C2[:, 0] += (target - m) * grad / np.linalg.norm(grad)
                m, _ = refined_margin(world, C2, tf)
            if abs(m) > 1e-7:
                assert ch.poly_valid(C2, None, tf) is bool(m > 0), (trial, target, m)
                seen.add(bool(m > 0))
                tested += 1
    assert seen == {True, False} and tested >= 20


def test_tiny_clip_missed_by_ten_points_is_caught():
    world = World([0, 0], [20, 20], [Sphere([5.0, 5.0], 0.2)])
    ch = EdgeChecker(world, [0, 1])
    tf = 11.0                                  # reference samples at s = 1, ..., 10
    Cx = np.array([[0.5, 1.0], [5.15, 0.0]])   # line y = 5.15 crossing x = 5 at s = 4.5
    assert ten_point_valid(world, Cx, tf, [0, 1])
    assert not ch.poly_valid(Cx, None, tf)
    assert ch.counts["rejected_obstacle"] == 1
    # a parabola whose apex pokes 1e-4 into the circle's bottom between two samples
    world = World([-2000, -2000], [2000, 2000], [Sphere([5.0, 5.0], 0.2)])
    ch = EdgeChecker(world, [0, 1])
    s0, depth = 4.5, 1e-4
    Cx = np.array([[0.5, 1.0, 0.0], [4.8 + depth - 40.0 * s0 ** 2, 80.0 * s0, -40.0]])
    assert ten_point_valid(world, Cx, tf, [0, 1])
    s = np.linspace(s0 - 0.01, s0 + 0.01, 20001)
    assert clearance(world, poly_eval(Cx, s)).min() < -0.5 * depth
    assert not ch.poly_valid(Cx, None, tf)
    Cx[1, 0] -= 2 * depth                      # the same apex 1e-4 below the circle: free
    assert ch.poly_valid(Cx, None, tf)


def test_grazing_and_tangent_edges():
    rr = 0.25
    world = World([0, 0], [10, 10], [Sphere([5, 5], 1.0), Box([2, 7], [3, 8])], robot_radius=rr)
    ch = EdgeChecker(world, [0, 1])
    touch = 5 - 1.0 - rr
    assert ch.poly_valid([[0.0, 1.0], [touch, 0.0]], None, 10.0)          # tangent: allowed
    assert not ch.poly_valid([[0.0, 1.0], [touch + 1e-6, 0.0]], None, 10.0)
    # parabolas y = touch + a (x - 5)^2 tangent to the circle's bottom: a below the
    # circle's curvature 1 / (2 R) = 0.4 stays outside (a double root), above it enters
    for a, lift, ok in ((0.3, 0.0, True), (0.3, 1e-6, False), (0.45, 0.0, False)):
        Cx = [[3.0, 1.0, 0.0], [touch + lift + 4 * a, -4 * a, a]]     # x = 3 + s, s in [0, 4]
        assert ch.poly_valid(Cx, None, 4.0) is ok, a
    # exact rounded box: passing the corner (3, 7) diagonally at distance 0.2 < rr collides,
    # at distance 0.3 > rr is free although it is inside the box grown by rr on each side
    u = np.array([1.0, 1.0]) / np.sqrt(2)
    for dist, ok in ((0.2, False), (0.3, True), (rr, True), (rr - 1e-6, False)):
        c = np.array([3.0, 7.0]) + dist * np.array([1.0, -1.0]) / np.sqrt(2)
        Cx = np.stack([c - 2 * u, u], 1)
        assert ch.poly_valid(Cx, None, 4.0) is ok, dist
    # sliding along a box face (touching) is allowed with r = 0; entering is not
    w0 = World([0, 0], [10, 10], [Box([2, 2], [4, 4])])
    c0 = EdgeChecker(w0, [0, 1])
    assert c0.poly_valid([[1.0, 1.0], [4.0, 0.0]], None, 4.0)
    assert c0.poly_valid([[1.0, 1.0], [4.0, 0.0]], None, 4.0)
    assert not c0.poly_valid([[1.0, 1.0], [4.0 - 1e-6, 0.0]], None, 4.0)
    assert w0.point_free([4.0, 3.0]) and not w0.point_free([4.0 - 1e-6, 3.0])


def test_state_input_and_domain_bounds():
    world = World([0, 0], [10, 10])
    ch = EdgeChecker(world, [0, 1], [-INF, -INF, -1.0, -1.0], [INF, INF, 1.0, 1.0],
                     [-4.5, -INF], [4.5, INF])
    # velocity v(s) = 4 s (1 - s) on [0, 1]: peak exactly 1 (touch) then 1 + 1e-6
    for peak, ok in ((1.0, True), (1.0 + 1e-6, False)):
        Cx = np.array([[5, 0, 2 * peak, -4 * peak / 3], [5, 0, 0, 0],
                       [0, 4 * peak, -4 * peak, 0], [0, 0, 0, 0]], dtype=float)
        Cu = np.array([[4 * peak, -8 * peak], [0.0, 0.0]])
        assert ch.poly_valid(Cx, Cu, 1.0) is ok
    assert ch.counts["rejected_state_bound"] == 1
    # input crossing 4.5 only mid-edge, second input unbounded and huge
    Cx = np.array([[5, 0, 0, 0], [5, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]], dtype=float)
    Cu = np.array([[0.0, 18.1, -18.0], [1e9, 0, 0]])        # peak 18.1^2 / 72 > 4.5
    assert not ch.poly_valid(Cx, Cu, 1.0)
    assert ch.counts["rejected_input_bound"] == 1
    # a bulge out of the domain mid-edge (endpoints inside)
    Cx = np.array([[9.9, 0.0, 1.0, -1.0], [5, 0, 0, 0], [0] * 4, [0] * 4], dtype=float)
    assert not ch.poly_valid(Cx, np.zeros((2, 1)), 1.0)
    assert ch.counts["rejected_domain"] == 1 and ch.counts["checks"] == 4
    # degenerate edge tf = 0 is a point check
    assert ch.poly_valid(np.array([[5.0, 1e9], [5.0, 0], [0, 0], [0, 0]]), np.zeros((2, 1)), 0)


# ---------------------------------------------------------------- sampled fallback

@pytest.mark.parametrize("d", [2, 3])
def test_sampled_valid_is_conservative(d):
    rng = np.random.default_rng(d)
    accepted = 0
    for trial in range(150):
        world = random_world(rng, d, robot_radius=0.1)
        ch = EdgeChecker(world, np.arange(d))
        Cx, _, tf = random_edge(rng, world, 3, n_extra=0)
        s = np.linspace(0, tf, 20001)
        X = poly_eval(Cx, s)
        V = poly_eval(Cx[:, 1:] * np.arange(1, 4), s)
        vmax = np.linalg.norm(V, axis=1).max() * 1.001
        T = int(rng.integers(20, 200))
        t = np.sort(np.r_[0.0, tf, rng.uniform(0, tf, T)])
        ok = ch.sampled_valid(t, poly_eval(Cx, t), None, vmax)
        free = clearance(world, X).min() >= 0
        assert free or not ok, trial
        accepted += ok
        if ok:
            assert ch.poly_valid(Cx, None, tf)
    assert accepted > 10


def test_sampled_bounds_and_sample_step():
    world = World([0, 0], [10, 10], [Sphere([5, 5], 1.0)])
    ch = EdgeChecker(world, [0, 1], [-INF, -INF, -1, -1], [INF, INF, 1, 1], [-1, -1], [1, 1])
    dt = sample_step(1.0, 0.05)
    assert dt == pytest.approx(0.1)
    t = np.arange(0, 6 + 1e-12, dt)
    X = np.stack([1 + t, np.full_like(t, 3.9), np.ones_like(t), 0 * t], 1)
    assert ch.sampled_valid(t, X, np.zeros((len(t), 2)), 1.0)
    X2 = X.copy()
    X2[:, 1] = 3.96                                   # clearance 0.04 < margin 0.05
    assert not ch.sampled_valid(t, X2, None, 1.0) and ch.counts["rejected_obstacle"] == 1
    assert ch.sampled_valid(t, X2, None, 0.5)         # margin 0.025
    X3 = X.copy()
    X3[5, 2] = 1.5
    assert not ch.sampled_valid(t, X3, None, 1.0)
    assert not ch.sampled_valid(t, X, np.full((len(t), 2), 1.5), 1.0)
    assert ch.counts["rejected_state_bound"] == 1 and ch.counts["rejected_input_bound"] == 1


# ---------------------------------------------------------------- prefilters vs plain exact

def exact_reference(ch, Cx, Cu, tf):
    """Verdict of the plain exact algorithm (no Bernstein prefilters, no samples): exact
    range of every bounded row, exact minimum of |p - c|^2 - r^2 per sphere, `box_hit`
    per box (the decisions poly_valid must reproduce)."""
    from kinorrt.world.geometry import REL_TOL
    w = ch.world
    A = np.asarray(Cx, float) * tf ** np.arange(np.shape(Cx)[1])

    def leaves(a, lo, hi):
        if not (np.isfinite(lo) or np.isfinite(hi)):
            return False
        vmin, vmax = poly.range01(a)
        lo = lo - REL_TOL * max(1.0, abs(lo)) if np.isfinite(lo) else lo
        hi = hi + REL_TOL * max(1.0, abs(hi)) if np.isfinite(hi) else hi
        return vmin < lo or vmax > hi
    for j, p in enumerate(ch.position):
        vmin, vmax = poly.range01(A[p])
        if vmin < w.lower[j] - w.tol or vmax > w.upper[j] + w.tol:
            return False
    if ch.state_lower is not None and any(
            leaves(A[i], ch.state_lower[i], ch.state_upper[i]) for i in range(len(A))):
        return False
    if ch.input_lower is not None:
        Au = np.asarray(Cu, float) * tf ** np.arange(np.shape(Cu)[1])
        if any(leaves(Au[i], ch.input_lower[i], ch.input_upper[i]) for i in range(len(Au))):
            return False
    P = A[ch.position]
    sq = sum(np.convolve(q, q) for q in P)
    shrink = max(w.tol - w.robot_radius, 0.0)
    for ob in w.obstacles:
        if isinstance(ob, Sphere):
            r = ob.radius + w.robot_radius - w.tol
            f = sq.copy()
            f[: P.shape[1]] -= 2.0 * (ob.center @ P)
            f[0] += ob.center @ ob.center - r * r
            if r > 0 and poly.range01(f)[0] < 0:
                return False
        elif poly.box_hit(P, ob.lo + shrink, ob.hi - shrink, max(w.robot_radius - w.tol, 0)):
            return False
    return True


def graze(world, C, tf, target):
    """C translated so that its geometric margin is about ``target`` (unchanged if the
    closest point has no usable gradient)."""
    d = C.shape[0]
    m, s_min = refined_margin(world, C, tf)
    p = poly_eval(C, np.array([s_min]))
    e = 1e-6 * np.eye(d)
    grad = (clearance(world, p + e) - clearance(world, p - e)) / 2e-6
    if np.linalg.norm(grad) < 0.5:
        return C
    C = C.copy()
    for _ in range(2):
        C[:, 0] += (target - m) * grad / np.linalg.norm(grad)
        m, _ = refined_margin(world, C, tf)
    return C


@pytest.mark.parametrize("d,degree,n_sph,n_box", [(2, 3, 5, 0), (2, 5, 3, 3), (3, 7, 0, 4),
                                                  (3, 3, 2, 2), (2, 1, 2, 2)])
def test_prefilters_match_plain_exact(d, degree, n_sph, n_box):
    """poly_valid (hulls, subdivision, samples, batched roots) against the plain exact
    algorithm on random and grazing edges: the verdicts agree wherever the true margin is
    not within 1e-7 of zero."""
    rng = np.random.default_rng(1000 * d + 10 * degree + n_box)
    tested = borderline = 0
    for trial in range(25):
        world = random_world(rng, d, n_sph, n_box)
        bounded = trial % 2 == 0
        ch = EdgeChecker(world, np.arange(d), *((np.r_[np.full(d, -INF), np.full(d, -4.0)],
                                                 np.r_[np.full(d, INF), np.full(d, 4.0)],
                                                 np.full(d, -6.0), np.full(d, 6.0))
                                                if bounded else ()))
        for _ in range(12):
            Cx, Cu, tf = random_edge(rng, world, degree)
            if rng.random() < 0.5:                     # translate it to graze an obstacle
                Cx[:d] = graze(world, Cx[:d], tf, rng.choice([-2e-6, 2e-6]))
            ok = ch.poly_valid(Cx, Cu, tf)
            ref = exact_reference(ch, Cx, Cu if bounded else None, tf)
            if ok != ref:
                assert abs(dense_margin(ch, Cx, Cu if bounded else None, tf, 40001)) < 1e-7
                borderline += 1
            tested += 1
    assert tested == 300 and borderline <= 2


def test_grazing_boxes_point_robot_high_degree():
    """Degree-7 curves tangent to a box face from outside (free) and pushed 1e-6 in (hit):
    the batched face-root test must tell them apart where samples and hulls cannot."""
    world = World([0, 0, 0], [20, 10, 10], [Box([6, 0, 0], [8, 5, 10]),
                                            Box([12, 5, 0], [14, 10, 10])])
    ch = EdgeChecker(world, [0, 1, 2])
    rng = np.random.default_rng(3)
    for trial in range(40):
        s0 = rng.uniform(0.2, 0.8)
        C = np.zeros((3, 8))
        C[2, :2] = [5.0, rng.uniform(-1, 1)]
        # y = 5 + a u^2 + b u^4 + c u^6, u = s - s0: touches the face y = 5 at s = s0,
        # inside the wall's x slab; x gets a degree-7 term
        u = np.polynomial.Polynomial([-s0, 1.0])
        a, b, c = rng.uniform(0.5, 2.0), rng.uniform(0.0, 1.0), rng.uniform(-0.1, 0.1)
        y = 5.0 + a * u ** 2 + b * u ** 4 + abs(c) * u ** 6
        C[1, : len(y.coef)] = y.coef
        C[0] = (6.5 + 4.0 * u + c * u ** 7).coef
        for lift, ok in ((0.0, True), (-1e-6, False), (1e-6, True)):
            C2 = C.copy()
            C2[1, 0] += lift
            assert ch.poly_valid(C2, None, 1.0) is ok, (trial, lift)
            assert exact_reference(ch, C2, None, 1.0) is ok


def test_point_free_matches_points_free():
    rng = np.random.default_rng(9)
    for trial in range(30):
        d = 2 + trial % 2
        world = random_world(rng, d)
        P = rng.uniform(-0.5, 10.5, (300, d))
        # points exactly on sphere surfaces, box faces and the domain boundary
        ob = world.obstacles
        on = [o.center + (o.radius + world.robot_radius) * np.eye(d)[0] for o in ob
              if isinstance(o, Sphere)] + [np.where(rng.random(d) < 0.5, o.lo, o.hi)
                                           for o in ob if isinstance(o, Box)]
        P = np.vstack([P, on, world.lower, world.upper, [np.full(d, np.nan)]])
        np.testing.assert_array_equal([world.point_free(p) for p in P], world.points_free(P))
        assert [world.point_free(list(p)) for p in P[:20]] == list(world.points_free(P[:20]))
    with pytest.raises(GeometryError, match="shape"):
        world.point_free([1.0] * (d + 1))


def test_polynomial_tools():
    rng = np.random.default_rng(4)
    for k in (1, 3, 7):
        M = poly.edge_mats(k)
        A = rng.normal(size=(3, k + 1))
        tau = np.linspace(0, 1, 2001)
        V = poly.rows_at(A, tau)
        for L in poly.PIECES:
            W = (A @ M["S"][L]).reshape(3, L, k + 1)
            ends = np.arange(L + 1) / L             # values at the piece ends
            np.testing.assert_allclose(np.concatenate([W[:, :, 0], W[:, -1:, -1]], 1),
                                       poly.rows_at(A, ends), atol=1e-12)
            piece = np.minimum((tau * L).astype(int), L - 1)   # hull property
            assert (V >= W.min(2)[:, piece] - 1e-12).all()
            assert (V <= W.max(2)[:, piece] + 1e-12).all()
        r = np.sort(poly.real_roots(A).reshape(-1))
        ref = np.sort(np.concatenate([np.roots(a[::-1]).real for a in A]))
        np.testing.assert_allclose(r, ref, atol=1e-8)
        vmin, vmax = poly.range01(A[0])
        assert vmin <= V[0].min() + 1e-12 and vmax >= V[0].max() - 1e-12
        assert vmin >= V[0].min() - 1e-3 and vmax <= V[0].max() + 1e-3
    # boxes_entered (batched) agrees with box_hit per box, r = 0
    for trial in range(200):
        A = rng.normal(0, 2, (2, 4))
        lo = rng.uniform(-2, 1, (3, 2))
        hi = lo + rng.uniform(0.1, 2, (3, 2))
        assert poly.boxes_entered(A, lo, hi) is any(poly.box_hit(A, a, b, 0.0)
                                                     for a, b in zip(lo, hi))


def test_real_edges_of_bundled_models(bundled):
    """Edges of the generated di2d and quadrotor models (steer + poly) on the bundled
    problems: poly_valid agrees with the plain exact algorithm and never accepts an edge
    whose dense samples collide."""
    from kinorrt.bench.geometry import _edges
    rng = np.random.default_rng(0)
    for name in ("di2d", "quadrotor"):
        problem, model = bundled(name)
        ch = EdgeChecker(problem.world, problem.position)
        edges = _edges(problem, model, 150, rng)
        verdicts = [ch.poly_valid(cx, cu, tf) for cx, cu, tf in edges]
        assert 0 < sum(verdicts) < len(edges)
        for (cx, cu, tf), ok in zip(edges, verdicts):
            assert ok is exact_reference(ch, cx, None, tf)
            if ok:
                assert dense_margin(ch, cx, None, tf, 2001) >= -1e-7
