"""The certified K(t) tables (codegen/ktable.py, ktable_cert.py) against independent references:
tests/reference_long.py's `_mp_K` (the exact form at t in mpmath, Van Loan at the full t, no
doubling) and `LongReference` (scipy BDF on the Riccati ODE). The certificate must hold for
every t in a cell and every z, including z near K's null space (target = the free response);
it must reject a perturbed table; and it must hold on a model nothing was tuned on."""
from __future__ import annotations

import io
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest

from kinorrt.codegen import ktable as kt
from kinorrt.codegen import ktable_cert as kc
from kinorrt.steering import load_model
from reference import mp_blocks, mp_digits
from reference_long import LongReference, _mp_K


def _facts(m):
    return kt.Facts(m.A, m.B, m.R, m.c, m.sampled, m.free, m.S)


_CACHE = {}


def _table(key, m, kind, t_lo, t_hi):
    if key not in _CACHE:
        _CACHE[key] = kt.build(_facts(m), kind, t_lo, t_hi)
    return _CACHE[key]


def _eval(tab, t, z_raw):
    """(z~^T P z~, the certified bound delta sum w z~^2) at t for raw z rows."""
    e = tab["edges"]
    c = int(np.clip(np.searchsorted(e, t) - 1, 0, len(e) - 2))
    a, b = e[c], e[c + 1]
    tau = (2 * np.log(t) - np.log(a) - np.log(b)) / (np.log(b) - np.log(a))
    P = np.polynomial.chebyshev.chebval(tau, tab["coef"][c])
    zt = _exact_zmap(z_raw, tab["zmap"]) * tab["scale"][c]
    return np.einsum("ki,ij,kj->k", zt, P, zt), \
        tab["delta"][c] * np.einsum("ki,i->k", zt ** 2, tab["weight"][c])


def _exact_zmap(z_raw, Z):
    """zmap @ z per row in exact arithmetic, rounded once: the certificate is about the exact
    z~ (the runtime bounds its own rounding of the product)."""
    from fractions import Fraction
    Zf = [[Fraction(float(v)) for v in row] for row in np.asarray(Z)]
    out = np.empty((len(z_raw), len(Zf)))
    for k, row in enumerate(np.atleast_2d(z_raw)):
        zf = [Fraction(float(v)) for v in row]
        for i, zr in enumerate(Zf):
            out[k, i] = float(sum(a * b for a, b in zip(zr, zf) if a))
    return out


def _zs(m, kind, t, rng, k=40, K=None):
    """Random z = [x0; target; 1] (bench-like), half of them near K's null space: the target
    is the free response Phi x0 + g (its sampled rows for PFF) plus 1e-6 where Phi is
    moderate, else (unstable A at large t) K's two least eigen-directions (of D^-1 K D^-1,
    D^2 = diag K) plus 1e-6. The bound holds for every z in R^N, pairs or not."""
    import mpmath as mp
    n = m.n
    rows = list(range(n)) if kind == "fixed" else [int(i) for i in m.sampled]
    x0 = rng.uniform(-1, 1, (k, n))
    x0[:, [int(i) for i in m.sampled]] *= 20
    tg = x0[:, rows] + rng.uniform(-4, 4, (k, len(rows)))
    with mp.workdps(30):
        phi, _, g = mp_blocks(m, t)
    phi = np.array(phi.tolist(), float)
    g = np.array(g.tolist(), float).reshape(-1)
    free = x0 @ phi.T + g
    h = k // 2
    if np.abs(phi).max() < 1e6:
        tg[:h] = free[:h][:, rows] + 1e-6 * rng.standard_normal((h, len(rows)))
        return np.hstack([x0, tg, np.ones((k, 1))])
    z = np.hstack([x0, tg, np.ones((k, 1))])
    d = np.sqrt(np.maximum(np.abs(np.diag(K)), 1e-300))
    _, V = np.linalg.eigh(K / np.outer(d, d))
    for i in range(h):
        v = V[:, i % 2] / d
        z[i] = 20 * v / np.abs(v).max() * (1 + 1e-6 * rng.standard_normal(len(v)))
    return z


def _check_exact(m, kind, tab, ts, rng):
    worst = 0.0
    for t in ts:
        K = _mp_K(m, kind, float(t), digits=40)
        z = _zs(m, kind, float(t), rng, K=K)
        exact = np.einsum("ki,ij,kj->k", z, K, z)
        approx, bound = _eval(tab, float(t), z)
        # the exact value itself is rounded to float: allow 1e-15 of |z|_K-scale
        scale = np.einsum("ki,i->k", np.abs(z), np.sqrt(np.abs(np.diag(K)))) ** 2
        err = np.abs(approx - exact)
        assert np.all(err <= bound + 1e-15 * scale), (t, (err / (bound + 1e-300)).max())
        worst = max(worst, float((err / (bound + 1e-300)).max()))
    return worst


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_cartpole_small_t_cells_hold_against_mpmath(kind):
    """Two cells from t_lo (1 s) on: the bound holds at random t in each cell (and at the
    ends) for random z and z near the null space, against the exact mpmath form."""
    m = load_model("cartpole_upright")
    f = _facts(m)
    t_lo = kt.default_range(f)[0]
    tab = _table(("cp", kind, "lo"), m, kind, t_lo, 2 * t_lo)
    assert len(tab["delta"]) == 2 and np.all(np.isfinite(tab["delta"]))
    rng = np.random.default_rng(1)
    e = tab["edges"]
    ts = [e[0], e[1], e[2]] + list(np.exp(rng.uniform(np.log(e[0]), np.log(e[-1]), 5)))
    _check_exact(m, kind, tab, ts, rng)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_cartpole_stiff_cell_holds_against_references(kind):
    """A cell at 64-90 s (g |Acl| ~ 1e3 in tau units, where the proof's metric matters):
    against LongReference (scipy BDF, its own error ~1e-10 of K's scale allowed) at many t,
    and against the exact mpmath form at two t."""
    m = load_model("cartpole_upright")
    tab = _table(("cp", kind, "mid"), m, kind, 64.0, 64.0 * 2 ** 0.5)
    assert np.isfinite(tab["delta"][0])
    rng = np.random.default_rng(2)
    e = tab["edges"]
    _check_exact(m, kind, tab, [e[0] * 1.0001, float(np.sqrt(e[0] * e[1]))], rng)
    L = LongReference(m, kind)
    ts = np.exp(rng.uniform(np.log(e[0]), np.log(e[-1]), 30))
    Ks = L.K(ts).reshape(len(ts), L.N, L.N)
    for t, K in zip(ts, Ks):
        z = _zs(m, kind, float(t), rng, 20, K=K)
        approx, bound = _eval(tab, float(t), z)
        ref = np.einsum("ki,ij,kj->k", z, K, z)
        scale = np.einsum("ki,i->k", np.abs(z), np.sqrt(np.abs(np.diag(K)))) ** 2
        assert np.all(np.abs(approx - ref) <= bound + 1e-10 * scale)


def test_mpmath_doubling_loses_fewer_than_LOST_digits():
    """The certificate's allowance for K(a): the doubled mpmath form at DIGITS agrees with
    the same at DIGITS + 30 to 10^-(DIGITS - LOST) of its largest entry, at 1e4 s."""
    m = load_model("cartpole_upright")
    f = _facts(m)
    for t in (3.0, 1e4):
        lo = kt.fixed_form_mp(f, t, kt.DIGITS)
        hi = kt.fixed_form_mp(f, t, kt.DIGITS + 30)
        diff = max(abs(float(x - y)) for x, y in zip(lo.ravel(), hi.ravel()))
        top = max(abs(float(x)) for x in hi.ravel())
        assert diff <= 10.0 ** -(kt.DIGITS - kc.LOST) * top


@pytest.mark.parametrize("kind", ["fixed", "pff"])
@pytest.mark.parametrize("where", ["lo", 1e-4])
def test_certifier_rejects_a_perturbed_table(kind, where):
    """coef perturbed by a few times delta (in one entry, or the whole cell by a relative
    1e-9) no longer certifies to the same delta: the proof sees the change (at t_lo = 1 s,
    and in the graded range at 1e-4 s)."""
    m = load_model("cartpole_upright")
    f = _facts(m)
    if where == "lo":
        t_lo = kt.default_range(f)[0]
        tab = _table(("cp", kind, "lo"), m, kind, t_lo, 2 * t_lo)
    else:
        tab = _table(("cp", kind, where), m, kind, where, where * 2 ** 0.5)
    c = 0
    a, b = float(tab["edges"][0]), float(tab["edges"][1])
    Z = tab["zmap"]
    zero = kt.structural_zero(f, kind)
    P, s, d0 = tab["coef"][c], tab["scale"][c], tab["delta"][c]
    da = kt.start_digits(s, zero)
    Ka = kt.to_table(kt.kind_form(f, kt.fixed_form_mp(f, a, da), kind, da), Z, da)
    same, _ = kc.certify(f, Z, a, b, s, P, Ka, da, zero)
    assert same == d0
    i = int(np.flatnonzero(~zero)[1])
    for j in (0, 3):                         # the start value, and an interior mode
        Q = P.copy()
        Q[j, i, i] += 5 * d0 * tab["weight"][c][i]
        worse, _ = kc.certify(f, Z, a, b, s, Q, Ka, da, zero)
        assert worse > 2 * d0
    Q = P * (1 + 1e-9)
    worse, _ = kc.certify(f, Z, a, b, s, Q, Ka, da, zero)
    assert worse > 10 * d0


def _random_model(seed=5):
    """A controllable 4-state model with two unstable modes, a drift c, 2 inputs and an
    off-diagonal R: nothing in the generator was tuned on it."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    A = Q @ np.diag([0.8, -0.5, 0.3, -1.2]) @ Q.T + 0.3 * rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 2))
    R = np.array([[1.0, 0.3], [0.3, 0.5]])
    c = np.array([0.2, -0.1, 0.05, 0.3])
    return SimpleNamespace(A=A, B=B, R=R, c=c, n=4, sampled=[0, 1], free=[2, 3], S=None)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
def test_untested_model_table_holds(kind):
    m = _random_model()
    f = _facts(m)
    assert not kt.structural_zero(f, kind).any()        # the drift and a full A: no zero rows
    t_lo = kt.default_range(f)[0]
    tab = kt.build(f, kind, t_lo, 2 * t_lo)
    assert np.all(np.isfinite(tab["delta"]))
    rng = np.random.default_rng(3)
    e = tab["edges"]
    ts = [e[0], e[-1]] + list(np.exp(rng.uniform(np.log(e[0]), np.log(e[-1]), 4)))
    _check_exact(m, kind, tab, ts, rng)


def test_table_bytes_are_deterministic():
    m = load_model("cartpole_upright")
    f = _facts(m)
    t_lo = kt.default_range(f)[0]
    tab = _table(("cp", "fixed", "lo"), m, "fixed", t_lo, 2 * t_lo)
    raw = kt.npz_bytes(tab)
    assert raw == kt.npz_bytes(dict(tab))
    with zipfile.ZipFile(io.BytesIO(raw)) as zf:
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in zf.infolist())
    back = np.load(io.BytesIO(raw))
    assert set(back.files) == {"edges", "scale", "coef", "delta", "weight", "zmap", "meta"}
    for k in ("edges", "scale", "coef", "delta", "weight", "zmap"):
        assert back[k].dtype == np.float64 and np.array_equal(back[k], tab[k])
    import json
    meta = json.loads(str(back["meta"]))
    assert meta["version"] == 1 and meta["kind"] == "fixed" and meta["degree"] == kt.DEGREE
    assert np.all(back["weight"] >= 0) and np.all(back["scale"] > 0)


def test_spec_ktable_table_is_validated():
    """[ktable] in a spec: optional t_lo / t_hi, positive, t_lo < t_hi; else a SpecError
    naming the field."""
    import tomllib
    from kinorrt.codegen.spec import SpecError, parse_spec
    from pathlib import Path
    raw = tomllib.loads((Path(__file__).resolve().parents[2] / "models"
                         / "cartpole_upright.toml").read_text())
    assert parse_spec(raw).ktable == {"t_lo": 1e-4, "t_hi": 1e5}      # the bundled spec's
    raw.pop("ktable")
    assert parse_spec(raw).ktable is None
    assert parse_spec({**raw, "ktable": {}}).ktable == {}
    assert parse_spec({**raw, "ktable": {"t_lo": 2, "t_hi": 100.0}}).ktable == \
        {"t_lo": 2.0, "t_hi": 100.0}
    for bad, field in (({"t_lo": -1.0}, "ktable.t_lo"), ({"t_hi": "x"}, "ktable.t_hi"),
                       ({"t_lo": 5.0, "t_hi": 1.0}, "ktable.t_hi"), ({"dt": 1.0}, "ktable"),
                       ([1, 2], "ktable")):
        with pytest.raises(SpecError) as err:
            parse_spec({**raw, "ktable": bad})
        assert err.value.field == field


# -- below 1 s: the graded range (the flag-adapted coordinates, ktable_coords) ----------

def _mp_values(m, kind, t, z):
    """z^T K(t) z for raw rows z = [x0; target; 1], each in mpmath from reference.py's
    Van Loan blocks at `mp_digits` (sound for the Gramian's small-t grading), the PFF minimum
    over the free final state solved per pair: independent of codegen/ktable*."""
    import mpmath as mp
    n = m.n
    rows = list(range(n)) if kind == "fixed" else [int(i) for i in m.sampled]
    free = [] if kind == "fixed" else [int(i) for i in m.free]
    with mp.workdps(mp_digits(m, t) + 20):
        phi, G, g = mp_blocks(m, mp.mpf(float(t)))
        W = mp.inverse(G)
        out = []
        for row in z:
            x0 = mp.matrix([mp.mpf(float(v)) for v in row[:n]])
            a = -(phi * x0) - g * mp.mpf(float(row[-1]))
            for k, i in enumerate(rows):
                a[i] += mp.mpf(float(row[n + k]))
            if free:
                Mf = mp.zeros(n, len(free))
                for k, i in enumerate(free):
                    Mf[i, k] = 1
                a = a + Mf * (-(mp.inverse(Mf.T * W * Mf) * (Mf.T * W * a)))
            out.append((a.T * W * a)[0])
        return out


def _check_graded(m, kind, tab, ts, rng, k=24):
    """The bound against `_mp_values` at each t (random pairs, and targets near the free
    response: z near K's null space); the table's own float evaluation is allowed 1e-13 of
    (sum |z~|)^2 max|P| (its scaled entries are O(1)). Returns the worst error / bound."""
    worst = 0.0
    n = m.n
    rows = list(range(n)) if kind == "fixed" else [int(i) for i in m.sampled]
    for t in ts:
        x0 = rng.uniform(-1, 1, (k, n))
        tg = x0[:, rows] + rng.uniform(-1, 1, (k, len(rows))) * float(t) ** 1.5
        h = k // 2
        with __import__("mpmath").workdps(40):
            phi, _, g = mp_blocks(m, float(t))
        phi = np.array(phi.tolist(), float)
        g = np.array(g.tolist(), float).reshape(-1)
        fr = x0[:h] @ phi.T + g
        tg[:h] = fr[:, rows] * (1 + 1e-9 * rng.standard_normal((h, len(rows))))
        z = np.hstack([x0, tg, np.ones((k, 1))])
        exact = _mp_values(m, kind, float(t), z)
        approx, bound = _eval(tab, float(t), z)
        e = tab["edges"]
        c = int(np.clip(np.searchsorted(e, t) - 1, 0, len(e) - 2))
        zt = _exact_zmap(z, tab["zmap"]) * tab["scale"][c]
        tol = 1e-13 * np.abs(zt).sum(1) ** 2 * np.abs(tab["coef"][c]).max()
        err = np.array([abs(float(__import__("mpmath").mpf(float(ap)) - ex))
                        for ap, ex in zip(approx, exact)])
        w = int(np.argmax(err / (bound + tol)))
        assert np.all(err <= bound + tol), (t, w, err[w], bound[w], tol[w], float(exact[w]))
        worst = max(worst, float((err / (bound + 1e-300)).max()))
    return worst


def test_flag_adapted_zmap():
    """The cart-pole's one input drives v and om (B = [0, 0, 1, -2]): its finest coordinate
    (level 3, K ~ t^-7) is p + th / 2, which vanishes on b, A b, A^2 b; the zmap is exact with
    an exact dyadic inverse. Where each input drives its own chain the zmap is the plain
    difference coordinates [x0; target - C x0; 1] (no change for those models)."""
    from kinorrt.codegen import ktable_coords as kco
    m = load_model("cartpole_upright")
    f = _facts(m)
    for kind in ("fixed", "pff"):
        Z = kt.zmap(f, kind)
        Zi = kco.inverse(Z)
        assert all(v.denominator & (v.denominator - 1) == 0 for v in Zi.ravel())
        assert np.array_equal(np.array([[float(v) for v in r] for r in Zi]) @ Z,
                              np.eye(Z.shape[0]))
    Zs = kco.state_rows(f.A, f.B)
    b = f.B[:, 0]
    K = np.column_stack([np.linalg.matrix_power(f.A, k) @ b for k in range(4)])
    lvl = np.abs(Zs @ K) > 1e-12 * np.abs(Zs).sum(1, keepdims=True) * np.abs(K).max(0)
    # each row is nonzero on some A^k b and zero on every A^j b, j < its level
    levels = [int(np.flatnonzero(r)[0]) for r in lvl]
    assert sorted(levels) == [0, 1, 2, 3]
    assert np.array_equal(Zs[levels.index(3)], [1.0, 0.5, 0.0, 0.0])
    for name in ("double_integrator_drag_2d", "spring_mass_2d"):
        mm = load_model(name)
        ff = _facts(mm)
        for kind in ("fixed", "pff"):
            rows = ff.rows(kind)
            D = np.eye(ff.n + len(rows) + 1)
            for k, i in enumerate(rows):
                D[ff.n + k, i] = -1.0
            assert np.array_equal(kt.zmap(ff, kind), D)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
@pytest.mark.parametrize("a", [1e-4, 3e-3, 0.2])
def test_cartpole_cells_below_1s_hold_against_mpmath(kind, a):
    """A cell at 1e-4, 3e-3 and 0.2 s (K's entries span t^-1 to t^-7, 30 decades at 1e-4 s)
    certifies to < 1e-9 of K's scale, and the bound holds against the independent mpmath
    value at random t in the cell (and its ends), for random pairs and pairs near K's null
    space."""
    m = load_model("cartpole_upright")
    f = _facts(m)
    tab = _table(("cp", kind, a), m, kind, a, a * 2 ** 0.5)
    assert len(tab["delta"]) == 1 and tab["delta"][0] < 1e-9
    rng = np.random.default_rng(int(7 + 1e4 * a))
    e = tab["edges"]
    ts = [e[0], e[1]] + list(np.exp(rng.uniform(np.log(e[0]), np.log(e[1]), 3)))
    _check_graded(m, kind, tab, ts, rng)


def test_mpmath_start_loses_fewer_than_LOST_plus_sr_digits():
    """The allowance of a graded cell's start: K~(a) at `start_digits` agrees with the same
    at 40 more digits to 10^-(digits - LOST - sr) of its largest entry (sr: the decades of
    K's dynamic range), at 1e-4 s and 1e-2 s, in table coordinates."""
    m = load_model("cartpole_upright")
    f = _facts(m)
    for kind in ("fixed", "pff"):
        Z = kt.zmap(f, kind)
        zero = kt.structural_zero(f, kind)
        for t in (1e-4, 1e-2):
            K40 = kt.to_table(kt.kind_form(f, kt.fixed_form_mp(f, t, 40), kind), Z)
            s = kt.cell_scale(K40.astype(float), zero)
            da = kt.start_digits(s, zero)
            sv = s[~zero]
            sr = int(np.ceil(2 * np.log10(sv.max() / sv.min())))
            assert sr >= 25 if t == 1e-4 else sr >= 10
            lo = kt.to_table(kt.kind_form(f, kt.fixed_form_mp(f, t, da), kind, da), Z, da)
            hi = kt.to_table(kt.kind_form(f, kt.fixed_form_mp(f, t, da + 40), kind, da + 40),
                             Z, da + 40)
            diff = max(abs(float(x - y)) for x, y in zip(lo.ravel(), hi.ravel()))
            top = max(abs(float(x)) for x in hi.ravel())
            assert diff <= 10.0 ** -(da - kc.LOST - sr) * top


def _random_model_1u(seed=11):
    """A controllable 4-state model with one input, two unstable modes, a drift and a full A:
    one controllability chain of index 4 mixing all states (the flag-adapted rows are not
    dyadic-exact: the adaptation is approximate, the proof is not)."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    A = Q @ np.diag([1.5, -0.7, 0.4, -2.0]) @ Q.T + 0.3 * rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 1))
    c = np.array([0.1, -0.3, 0.2, 0.05])
    return SimpleNamespace(A=A, B=B, R=np.array([[2.0]]), c=c, n=4, sampled=[0, 1],
                           free=[2, 3], S=None)


@pytest.mark.parametrize("kind", ["fixed", "pff"])
@pytest.mark.parametrize("which", ["1u", "2u"])
def test_untested_models_small_cells_hold(kind, which):
    """Cells at 1e-4 and 1e-2 s of two models nothing was tuned on (1 input, index 4; 2
    inputs): certified (finite delta) and the bound holds against the mpmath value."""
    m = _random_model_1u() if which == "1u" else _random_model()
    f = _facts(m)
    rng = np.random.default_rng(13)
    for a in (1e-4, 1e-2):
        tab = kt.build(f, kind, a, a * 2 ** 0.5)
        assert np.isfinite(tab["delta"][0]) and tab["delta"][0] < 1e-6
        e = tab["edges"]
        _check_graded(m, kind, tab, [e[0], e[1], float(np.sqrt(e[0] * e[1]))], rng, k=12)
