"""The reach primitives of the certified tf search (kinorrt/steering/reach.py, the same steps as
the generated C): the cubic's first root against an independent root computation (mpmath at
120 digits) on random and adversarial cubics; the skipped roots and the stopped level scans
change no search (the same arrival times, probes and anchors, with fewer roots)."""
import math

import mpmath as mp
import numpy as np
import pytest

import kinorrt
from kinorrt.bench.steer import _pairs
from kinorrt.steering import reach, walk, walk_frame, walk_left, walk_second
from kinorrt.steering.reach import REACH_FTOL, REACH_TOL, _cubic_reach, _reach_over


@pytest.fixture(autouse=True)
def _walk_only(monkeypatch):
    """The walk is this module's subject: the cart-pole's K(t) tables (which `steer` tries
    first) are turned off, so every pair takes the walk."""
    monkeypatch.setenv("KINORRT_KTABLE", "0")


ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]



def _first_root(a0, a1, a2, a3, h):
    """min(h, the first positive root) of a0 + a1 x + a2 x^2 - a3 x^3 in mpmath at 120 digits
    (exact in the float coefficients): the critical points from f' in closed form, then
    bisection on the first monotone piece that ends non-positive; and the cubic."""
    with mp.workdps(120):
        A0, A1, A2, A3, H = (mp.mpf(v) for v in (a0, a1, a2, a3, h))
        f = lambda x: A0 + x * (A1 + x * (A2 - x * A3))        # noqa: E731
        crit = []
        if A3 != 0:
            d = A2 * A2 + 3 * A3 * A1
            if d > 0:
                crit = [(A2 - mp.sqrt(d)) / (3 * A3), (A2 + mp.sqrt(d)) / (3 * A3)]
        elif A2 != 0:
            crit = [-A1 / (2 * A2)]
        ends = sorted(x for x in crit if 0 < x < H) + [H]
        lo = mp.mpf(0)
        for e in ends:
            if f(e) <= 0:
                hi = e
                for _ in range(200):
                    mid = (lo + hi) / 2
                    if f(mid) > 0:
                        lo = mid
                    else:
                        hi = mid
                return +hi, f
            lo = e
        return H, f


def _scale(a0, a1, a2, a3, x):
    return abs(a0) + abs(a1) * x + abs(a2) * x * x + abs(a3) * x ** 3


def _cases(rng):
    """Random cubics over wide coefficient ranges, and adversarial ones: a double root, a
    root near 0, a root near h, a positive dip before the first root, a3 = 0, a2 = a3 = 0."""
    out = []
    for _ in range(3000):
        e = rng.uniform(-12, 12, 4)
        s = rng.choice([-1.0, 1.0], 2)
        a0, a1, a2, a3 = 10.0 ** e[0], s[0] * 10.0 ** e[1], s[1] * 10.0 ** e[2], 10.0 ** e[3]
        out.append((a0, a1, a2, a3, 10.0 ** rng.uniform(-6, 6)))
    for _ in range(400):
        # (x - u)^2 (v - x) w: the double root u (f touches 0), v > u
        u, v, w = 10.0 ** rng.uniform(-4, 4), 0.0, 10.0 ** rng.uniform(-6, 6)
        v = u * (1.0 + 10.0 ** rng.uniform(-3, 2))
        a0, a1, a2, a3 = u * u * v * w, -(u * u + 2 * u * v) * w, (2 * u + v) * w, w
        out.append((a0, a1, a2, a3, v * rng.uniform(0.5, 3.0)))
        # a root near 0, and a root near h
        t = 10.0 ** rng.uniform(-9, -3)
        out.append((t * w, -w, rng.uniform(-1, 1) * w, w * rng.uniform(0, 2), 1.0))
        hh = 10.0 ** rng.uniform(-3, 3)
        r = hh * (1.0 - 10.0 ** rng.uniform(-12, -2))
        out.append((w * r, -w, 0.0, 0.0, hh))
        out.append((w * r ** 3, 0.0, 0.0, w, hh))
        # a dip that stays positive, then the first root further on (three real roots
        # u < p < q with a0 > 0 needs f > 0 on [0, u): here the positive local minimum)
        m = 10.0 ** rng.uniform(-3, 3)
        out.append((w * (m ** 3) * 0.2, -w * m * m * 0.9, w * m * 1.2, w * 0.35, 4 * m))
    out += [(1.0, 0.0, 0.0, 0.0, 5.0), (1.0, -1.0, 0.0, 0.0, 1.0), (1.0, 0.0, -1.0, 0.0, 2.0),
            (1e-300, -1.0, 0.0, 1.0, 1.0), (1.0, -1e300, 0.0, 0.0, 1.0), (1.0, 1e300, 1e300,
                                                                        1e-300, 1e6)]
    return out


def test_cubic_reach_is_below_the_first_root_and_within_tolerance_of_it():
    """Never beyond the first root (up to the cubic's rounding: f >= -1e-14 of its terms' size
    on [0, s], checked in mpmath on a fine grid and at the roots), and within REACH_TOL of it
    or where f <= REACH_FTOL a0 (the stopping rules) in at least 90% of the cases (measured:
    90.6%; Illinois's 12 steps end short on brackets spanning orders of magnitude, and on
    double roots)."""
    rng = np.random.default_rng(2026)
    cases = _cases(rng)
    loose = 0
    for a0, a1, a2, a3, h in cases:
        s = _cubic_reach(a0, a1, a2, a3, h)
        assert 0.0 <= s <= h, (a0, a1, a2, a3, h, s)
        rho, f = _first_root(a0, a1, a2, a3, h)
        if mp.mpf(s) > rho:
            # past the first root only by rounding: f never below its rounding on [0, s]
            xs = [mp.mpf(s) * j / 400 for j in range(401)] + [rho]
            with mp.workdps(120):
                low = min(f(x) / _scale(a0, a1, a2, a3, x) for x in xs if x <= s)
            assert low >= -1e-14, (a0, a1, a2, a3, h, s, float(rho), float(low))
        close = mp.mpf(s) >= (1 - REACH_TOL) * rho * (1 - 1e-12) or \
            f(mp.mpf(s)) <= REACH_FTOL * a0 * (1 + 1e-9) + 1e-14 * _scale(a0, a1, a2, a3, s)
        loose += not close
    assert loose <= 0.10 * len(cases), loose


def test_reach_over_is_the_larger_reach():
    """_reach_over(r, ...) == max(r, _cubic_reach(...)) on random cubics and floors r, and
    never above it (a skipped root is one that cannot exceed r)."""
    rng = np.random.default_rng(7)
    same = 0
    cases = _cases(rng)
    for a0, a1, a2, a3, h in cases:
        s = _cubic_reach(a0, a1, a2, a3, h)
        for r in (0.0, s * 0.5, s, s * 1.01 + 1e-300, h * rng.uniform(), h, 2 * h):
            v = _reach_over(r, a0, a1, a2, a3, h)
            assert v <= max(r, s), (a0, a1, a2, a3, h, r, v, s)
            assert v >= r
            same += v == max(r, s)
    assert same >= 0.999 * 7 * len(cases), same


def _plain(monkeypatch):
    """The reaches without the skipped roots and the stopped level scans (the previous
    steps): every root computed, every level evaluated."""
    over = lambda r, a0, a1, a2, a3, h: max(r, reach._cubic_reach(a0, a1, a2, a3, h))  # noqa
    scan = reach.scan_levels

    def full(need, kmin, nt, fn, r=0.0):
        return scan(need, kmin, nt, lambda k, h, rr: max(fn(k, h, rr), 0.0), r)
    for m in (walk, walk_frame, walk_left, walk_second):
        if hasattr(m, "_reach_over"):
            monkeypatch.setattr(m, "_reach_over", over)
        if hasattr(m, "scan_levels"):
            monkeypatch.setattr(m, "scan_levels", full)


@pytest.mark.parametrize("name,count", [("cartpole_upright", 3), ("spring_mass_2d", 6),
                                        ("clohessy_wiltshire", 6)])
def test_skipped_roots_change_no_search(monkeypatch, name, count):
    """The twin's search (the serialized route) on the bench's pairs: the same arrival times,
    costs, exact probes and table anchors with and without the skips, with fewer roots.
    The walk itself (the module's fixture turns the cart-pole's K(t) tables off)."""
    model = kinorrt.load_model(name, backend="serialized")
    rng = np.random.default_rng(3)
    calls = {}
    orig = reach._cubic_reach

    def counted(*a):
        calls[on] += 1
        return orig(*a)
    monkeypatch.setattr(reach, "_cubic_reach", counted)
    for kind in model.kinds:
        x0, xt = _pairs(model, kind, count, rng)
        res = {}
        for on in (True, False):
            calls[on] = 0
            with monkeypatch.context() as mp_:
                if not on:
                    _plain(mp_)
                stats = []
                orig_walk = walk.walk

                def recording(*a, **k):
                    st = a[4] if len(a) > 4 else k.get("stats")
                    out = orig_walk(*a, **k)
                    stats.append(dict(st))
                    return out
                mp_.setattr(walk, "walk", recording)
                b = model.steer(kind, x0, xt)
                res[on] = (b.tf.copy(), b.cost.copy(), stats)
        np.testing.assert_array_equal(res[True][0], res[False][0])
        np.testing.assert_array_equal(res[True][1], res[False][1])
        assert np.isfinite(res[True][1]).all()
        for s1, s0 in zip(res[True][2], res[False][2]):
            assert (s1["exact"], s1["tab"]) == (s0["exact"], s0["tab"]), (s1, s0)
        assert calls[True] <= calls[False], calls
        if name == "cartpole_upright":
            assert calls[True] < 0.8 * calls[False], calls
        assert math.isfinite(float(res[True][0].sum()))


def test_cancellation_of_the_critical_point():
    """With a3 tiny, (a2 - r) / (3 a3) rounds to 0 where the first critical point is near
    -a1 / (2 a2): the reach must stop at the quadratic part's first root (1.04e-3 here; the
    previous steps returned h = 89.4)."""
    c = (5502588.254515517, -5313215561.005934, 2119826389.3424566, 1.4048434434451947e-10,
         89.38057201017916)
    rho, _ = _first_root(*c)
    s = _cubic_reach(*c)
    assert 0.9 * float(rho) <= s <= float(rho), (s, float(rho))


@pytest.mark.parametrize("name", ["spring_mass_2d", "cartpole_upright"])
def test_generated_c_cubic_is_the_twin_s(tmp_path, name):
    """The generated C's kr_fixed_cubic_reach and kr_fixed_over (compiled alone, the
    artifacts' flags) return the twin's values bit for bit on the cases above."""
    import ctypes
    import shutil
    import subprocess
    from kinorrt.steering.artifacts import CFLAGS
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    text = (ROOT / "generated" / name / f"{name}.c").read_text()
    i0 = text.index("static casadi_real kr_fixed_cubic(")
    i1 = text.index("\n}\n", text.index("static casadi_real kr_fixed_over(")) + 3
    src = tmp_path / "cubic.c"
    src.write_text("#include <math.h>\n#define casadi_real double\n" + text[i0:i1] +
                   "double reach(double a0, double a1, double a2, double a3, double h)"
                   " { return kr_fixed_cubic_reach(a0, a1, a2, a3, h); }\n"
                   "double over(double r, double a0, double a1, double a2, double a3, double h)"
                   " { return kr_fixed_over(r, a0, a1, a2, a3, h); }\n")
    lib = tmp_path / "cubic.so"
    subprocess.run([cc, *CFLAGS, "-o", str(lib), str(src), "-lm"], check=True)
    so = ctypes.CDLL(str(lib))
    so.reach.restype = so.over.restype = ctypes.c_double
    so.reach.argtypes = [ctypes.c_double] * 5
    so.over.argtypes = [ctypes.c_double] * 6
    rng = np.random.default_rng(11)
    for a0, a1, a2, a3, h in _cases(rng):
        s = _cubic_reach(a0, a1, a2, a3, h)
        assert so.reach(a0, a1, a2, a3, h) == s, (a0, a1, a2, a3, h)
        for r in (0.0, 0.5 * s, s, 0.3 * h):
            assert so.over(r, a0, a1, a2, a3, h) == _reach_over(r, a0, a1, a2, a3, h)
