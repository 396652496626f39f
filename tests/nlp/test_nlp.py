"""NLP steering (kinorrt.nlp.solver) and nonlinear specs (kinorrt.codegen.nonlinear).

The closed-form reference is computed here, independently of the generator: Gramian by the
Van Loan block exponential (checked against quadrature), optimal tf by a dense grid over t plus
bounded refinement of every local minimum of c(t).
"""
from __future__ import annotations

import hashlib
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.optimize import minimize_scalar

from kinorrt.codegen import nonlinear as nl
from kinorrt.codegen.spec import load_spec, parse_spec
from kinorrt.errors import ArtifactError, SettingsError, SpecError, UsageError
from kinorrt.nlp.solver import (NlpGuess, NlpSettings, NlpSteer, accept_edge, closed_form_guess,
                         dense_states, load_nlp, verify_edge)

ROOT = Path(__file__).resolve().parents[2]
QUAD_NL = ROOT / "models" / "quadrotor_nonlinear.toml"
QUAD_LIN = ROOT / "models" / "quadrotor_10d.toml"

# 2-D double integrator, R = I
A_DI = np.zeros((4, 4))
A_DI[0, 2] = A_DI[1, 3] = 1.0
B_DI = np.zeros((4, 2))
B_DI[2, 0] = B_DI[3, 1] = 1.0
S_DI = np.diag([2.0, 3.0])
SAMPLED, FREE = [0, 1], [2, 3]


def _raw(path: Path) -> dict:
    return tomllib.loads(path.read_text())


# ---------------------------------------------------------------- closed-form reference

def gramian(A, B, Rinv, t):
    """(G(t), e^{At}): G = int_0^t e^{A(t-s)} B R^-1 B^T e^{A^T(t-s)} ds by the Van Loan
    block exponential expm([[A, B R^-1 B^T], [0, -A^T]] t) = [[e^{At}, G e^{-A^T t}], ...]."""
    n = A.shape[0]
    C = np.zeros((2 * n, 2 * n))
    C[:n, :n], C[:n, n:], C[n:, n:] = A, B @ Rinv @ B.T, -A.T
    E = expm(C * t)
    return E[:n, n:] @ E[:n, :n].T, E[:n, :n]


def ref_cost(kind, x0, target, t, A=A_DI, B=B_DI, Rinv=np.eye(2), S=S_DI):
    G, eAt = gramian(A, B, Rinv, t)
    xbar = eAt @ x0
    if kind == "fixed":
        d = target - xbar
        return t + d @ np.linalg.solve(G, d)
    d1 = target - xbar[SAMPLED]
    if kind == "pff":
        return t + d1 @ np.linalg.solve(G[np.ix_(SAMPLED, SAMPLED)], d1)
    P = np.linalg.inv(G)   # pffs: minimise over z = x2(tf) - xbar2 in closed form
    P21, P22 = P[np.ix_(FREE, SAMPLED)], P[np.ix_(FREE, FREE)]
    b2 = xbar[FREE]
    z = np.linalg.solve(2 * P22 + S, -(2 * P21 @ d1 + S @ b2))
    d = np.concatenate([d1, z])
    return t + d @ P @ d + 0.5 * (z + b2) @ S @ (z + b2)


def ref_optimum(kind, x0, target):
    """Global minimiser of c(t): grid, then refine every grid-local minimum."""
    ts = np.geomspace(0.05, 50.0, 400)
    cs = np.array([ref_cost(kind, x0, target, t) for t in ts])
    best = (np.inf, np.nan)
    for i in range(1, len(ts) - 1):
        if cs[i] <= cs[i - 1] and cs[i] <= cs[i + 1]:
            r = minimize_scalar(lambda t: ref_cost(kind, x0, target, t), method="bounded",
                                bounds=(ts[i - 1], ts[i + 1]),
                                options={"xatol": 1e-12, "maxiter": 500})
            best = min(best, (float(r.fun), float(r.x)))
    return best[1], best[0]


def test_reference_gramian_matches_quadrature():
    t = 1.7
    Q = B_DI @ B_DI.T
    G_quad, _ = quad_vec(lambda s: expm(A_DI * (t - s)) @ Q @ expm(A_DI.T * (t - s)), 0, t,
                         epsabs=1e-13)
    assert np.allclose(gramian(A_DI, B_DI, np.eye(2), t)[0], G_quad, atol=1e-11)


# ---------------------------------------------------------------- double integrator vs closed form

@pytest.fixture(scope="module")
def di():
    return NlpSteer.linear(A_DI, B_DI, R=np.eye(2), S=S_DI, sampled=SAMPLED, free=FREE,
                           settings=NlpSettings(intervals=12), name="di2d")


def _pairs(seed, count):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        x0 = np.concatenate([rng.uniform(0, 20, 2), rng.uniform(-2, 2, 2)])
        x1 = np.concatenate([x0[:2] + rng.uniform(-4, 4, 2), rng.uniform(-2, 2, 2)])
        yield x0, x1


@pytest.mark.parametrize("kind", ["fixed", "pff", "pffs"])
def test_di_matches_closed_form(di, kind):
    for x0, x1 in _pairs(7, 5):
        target = x1 if kind == "fixed" else x1[SAMPLED]
        tf_ref, cost_ref = ref_optimum(kind, x0, target)
        edge = di.solve(kind, x0, target)
        assert edge.success, edge.status
        assert abs(edge.cost - cost_ref) / cost_ref < 1e-6, (edge.cost, cost_ref)
        assert abs(edge.tf - tf_ref) < 1e-4, (edge.tf, tf_ref)
        assert np.isclose(edge.cost, edge.running + edge.penalty)
        # the discretisation is exact for the double integrator: scipy agrees to round-off
        assert verify_edge(di.f, edge, tol=1e-8).ok


def test_di_exact_at_any_resolution():
    x0, x1 = np.array([1.0, 2.0, 0.5, -1.0]), np.array([4.0, 1.0, 0.0, 1.0])
    tf_ref, cost_ref = ref_optimum("fixed", x0, x1)
    for N in (3, 25):
        s = NlpSteer.linear(A_DI, B_DI, R=np.eye(2), sampled=SAMPLED, free=FREE,
                            settings=NlpSettings(intervals=N))
        e = s.solve("fixed", x0, x1)
        assert abs(e.cost - cost_ref) / cost_ref < 1e-6 and abs(e.tf - tf_ref) < 1e-4


def test_warm_start_resampled_and_stats(di):
    x0, x1 = np.array([0.0, 0.0, 0.0, 0.0]), np.array([3.0, -2.0, 0.0, 0.0])
    cold = di.solve("fixed", x0, x1)
    t = np.linspace(0, cold.tf, 7)                     # a different grid than the solver's
    guess = NlpGuess(cold.tf, np.stack([np.interp(t, cold.t, cold.X[:, i]) for i in range(4)], 1),
                     cold.control(t), t)
    before = di.stats.solves
    warm = di.solve("fixed", x0, x1, warm=guess)
    assert warm.success and warm.iterations <= cold.iterations
    assert abs(warm.cost - cold.cost) < 1e-9
    assert di.stats.solves == before + 1 and di.stats.seconds > 0
    assert set(di.stats.as_counts()) == {"nlp_solves", "nlp_failures", "nlp_seconds",
                                         "nlp_iterations"}


def test_failures_are_reported_not_raised():
    x0, x1 = np.zeros(4), np.array([10.0, 10.0, 0.0, 0.0])
    one = NlpSteer.linear(A_DI, B_DI, R=np.eye(2), sampled=SAMPLED, free=FREE,
                          settings=NlpSettings(intervals=8, max_iter=1))
    e = one.solve("fixed", x0, x1)
    assert not e.success and e.status == "Maximum_Iterations_Exceeded"
    assert one.stats.failures == 1 and one.stats.solves == 1
    weak = NlpSteer.linear(A_DI, B_DI, R=np.eye(2), sampled=SAMPLED, free=FREE,
                           input_lower=[-0.01, -0.01], input_upper=[0.01, 0.01],
                           settings=NlpSettings(intervals=8, tf_max=2.0))
    e = weak.solve("pff", x0, x1[SAMPLED])             # 10 m in 2 s at 0.01 m/s^2: infeasible
    assert not e.success and e.status != "Solve_Succeeded"
    assert not verify_edge(weak.f, e).ok


def test_bad_arguments_raise():
    with pytest.raises(UsageError, match="input_lower: exceeds"):
        NlpSteer.linear(A_DI, B_DI, R=np.eye(2), sampled=SAMPLED, free=FREE,
                        input_lower=[1, 1], input_upper=[0, 0])
    s = NlpSteer.linear(A_DI, B_DI, R=np.eye(2), sampled=SAMPLED, free=FREE)
    with pytest.raises(UsageError, match="kind"):
        s.solve("pffs", np.zeros(4), np.ones(2))       # no S
    with pytest.raises(UsageError, match="target"):
        s.solve("fixed", np.zeros(4), np.ones(2))
    with pytest.raises(SettingsError, match="intervals"):
        NlpSettings(intervals=0)


def test_verify_detects_wrong_controls(di):
    e = di.solve("pff", np.zeros(4), np.array([2.0, 1.0]))
    assert verify_edge(di.f, e).ok
    bad = type(e)(**{**e.__dict__, "U": e.U * 1.01})
    v = verify_edge(di.f, bad)
    assert not v.ok and v.error > 1e-4


class _FakeClosedForm:
    """Duck-typed kinorrt.steering.model Model replaying a known edge (steer + trajectory)."""

    def __init__(self, edge):
        self.edge = edge

    def steer(self, kind, x0, target):
        return type("B", (), {"tf": np.array([self.edge.tf]), "lam": np.zeros((1, 4)),
                              "xf": self.edge.X[-1:].copy()})

    def trajectory(self, x0, lam, tf, t, x1=None):
        e = self.edge
        return dense_states(lambda x, u: A_DI @ x + B_DI @ u, e, t), e.control(t)


class _FakeChecker:
    def __init__(self, answer):
        self.answer, self.calls = answer, []

    def sampled_valid(self, t, X, U, max_speed):
        self.calls.append((t, X, U, max_speed))
        return self.answer


def test_closed_form_warm_start_and_accept_edge(di):
    from scipy.integrate import solve_ivp
    x0, x1 = np.array([1.0, 1.0, 1.0, 0.0]), np.array([4.0, 2.0])
    ref = di.solve("pff", x0, x1)
    model = _FakeClosedForm(ref)
    guess = closed_form_guess(model, di, "pff", x0, x1)
    assert guess.X.shape == (13, 4) and np.allclose(guess.X, ref.X)
    e = di.solve("pff", x0, x1, warm=guess)
    assert e.success and abs(e.cost - ref.cost) < 1e-10
    # dense Hermite samples are exact for the double integrator's cubic states
    t = np.linspace(0, ref.tf, 101)
    sol = solve_ivp(lambda s, x: A_DI @ x + B_DI @ ref.control([s])[0], (0, ref.tf), x0,
                    t_eval=t, rtol=1e-12, atol=1e-12)
    assert np.allclose(dense_states(di.f, ref, t), sol.y.T, atol=1e-8)
    yes, no = _FakeChecker(True), _FakeChecker(False)
    assert accept_edge(di, model, "pff", x0, x1, yes, position=[0, 1]).success
    t, X, U, speed = yes.calls[0]
    assert t[0] == 0 and np.isclose(t[-1], ref.tf) and X.shape == (len(t), 4)
    assert speed >= np.max(np.linalg.norm(X[:, 2:], axis=1))
    assert accept_edge(di, model, "pff", x0, x1, no, position=[0, 1]) is None


# ---------------------------------------------------------------- nonlinear spec

def test_linearize_quadrotor_is_exactly_the_linear_model():
    lin = parse_spec(nl.linearize(_raw(QUAD_NL)))
    ref = load_spec(QUAD_LIN)
    assert lin.A == ref.A and lin.B == ref.B and lin.c == ref.c
    assert lin.R == ref.R and lin.S == ref.S
    assert (lin.sampled, lin.free) == (ref.sampled, ref.free)
    assert _raw(QUAD_NL)["constants"] == _raw(QUAD_LIN)["constants"]


def test_linearize_offset_operating_point_has_drift():
    raw = {"name": "pend", "state": ["th", "w"], "input": ["u"], "R": [[1]],
           "sampled": ["th"], "free": ["w"], "constants": {"k": 2},
           "nonlinear": {"f": ["w", "-k*sin(th) + u"], "x_op": ["pi/2", 0], "u_op": [0]}}
    out = nl.linearize(raw)       # A = [[0, 1], [-k cos(pi/2), 0]], c = f(op) - A x_op
    assert out["A"] == [[0, 1], [0, 0]] and out["B"] == [[0], [1]] and out["c"] == [0, -2]
    assert "A" not in raw                               # the input is not modified
    assert nl.linearize(out) == out                     # idempotent on its own output
    assert nl.linearize({**raw, "A": [[0, 1], ["-k*cos(pi/2)", 0]]})["A"] == out["A"]


@pytest.mark.parametrize("change, match", [
    ({"A": [[0, 1], [0, 1]], "nonlinear": {"f": ["w", "u"], "x_op": [0, 0], "u_op": [0]}},
     "differs from the Jacobian"),
    ({"nonlinear": [1]}, "nonlinear: expected a table"),
    ({"nonlinear": {"f": ["w", "u"], "x_op": [0, 0], "u_op": [0], "bogus": 1}}, "bogus"),
    ({"nonlinear": {"f": ["w", "q*u"], "x_op": [0, 0], "u_op": [0]}}, "undefined constant or name"),
    ({"nonlinear": {"f": ["w"], "x_op": [0, 0], "u_op": [0]}}, "expected a list of 2"),
    ({"nonlinear": {"f": ["w", "u"], "x_op": [0, 0]}}, "u_op: required"),
    ({"nonlinear": {"f": ["w", "erf(u)"], "x_op": [0, 0], "u_op": [0]}}, "erf.*not an allowed function"),
])
def test_bad_nonlinear_specs(change, match):
    raw = {"name": "p", "state": ["th", "w"], "input": ["u"], "R": [[1]], "sampled": ["th"],
           "free": ["w"], **change}
    with pytest.raises(SpecError, match=match):
        nl.casadi_dynamics(raw) if "erf" in str(change) else nl.linearize(raw)


def test_artifacts_are_deterministic_across_processes():
    raw = _raw(QUAD_NL)
    files = nl.nlp_artifacts(raw, parse_spec(raw))
    digest = hashlib.sha256("".join(files[k] for k in sorted(files)).encode()).hexdigest()
    code = ("import hashlib, tomllib; from kinorrt.codegen import nonlinear as nl; "
            "from kinorrt.codegen.spec import parse_spec; "
            f"r = tomllib.loads(open({str(QUAD_NL)!r}).read()); f = nl.nlp_artifacts(r, parse_spec(r)); "
            "print(hashlib.sha256(''.join(f[k] for k in sorted(f)).encode()).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == digest


def test_runtime_does_not_import_sympy_or_codegen():
    code = "import sys, kinorrt.nlp.solver; print(any(m.split('.')[0] in ('sympy', 'codegen') " \
           "for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "False"


@pytest.fixture(scope="module")
def quad_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("gen") / "quadrotor_nonlinear"
    folder.mkdir()
    raw = _raw(QUAD_NL)
    for name, text in nl.nlp_artifacts(raw, parse_spec(raw)).items():
        (folder / name).write_text(text)
    return folder


def test_load_nlp_rejects_altered_artifacts(quad_folder, tmp_path):
    s = load_nlp(quad_folder)
    assert (s.n, s.m, s.kinds) == (10, 3, ("fixed", "pff", "pffs"))
    assert s.settings.intervals == 30 and s.settings.substeps == 4
    bad = tmp_path / "quadrotor_nonlinear"
    bad.mkdir()
    for p in quad_folder.iterdir():
        (bad / p.name).write_text(p.read_text())
    text = (bad / "nlp_f.casadi").read_text()
    k = len(text) // 2
    (bad / "nlp_f.casadi").write_text(text[:k] + ("b" if text[k] != "b" else "c") + text[k + 1:])
    with pytest.raises(ArtifactError, match="kinorrt codegen models/quadrotor_nonlinear.toml"):
        load_nlp(bad)
    with pytest.raises(ArtifactError, match="no usable NLP"):
        load_nlp(tmp_path / "missing")


def test_quadrotor_edges_reach_their_end_state(quad_folder):
    """Seeded edges on the nonlinear f, each integrated by scipy: end state within 1e-4.
    Warm starts come from the same NLP on the linearization (as the closed form would)."""
    quad = load_nlp(quad_folder)
    A, B, _ = nl.jacobians(_raw(QUAD_NL))
    lin = NlpSteer.linear(np.array(A.tolist(), dtype=float), np.array(B.tolist(), dtype=float),
                          R=quad.R, S=quad.S, sampled=quad.sampled, free=quad.free,
                          settings=quad.settings)
    rng = np.random.default_rng(3)
    for i in range(4):
        x0 = np.zeros(10)
        x0[:3], x0[3:6] = rng.uniform(0, 10, 3), rng.uniform(-1, 1, 3)
        p1 = x0[:3] + rng.uniform(-3, 3, 3)
        kind = ("pff", "pffs", "fixed", "pff")[i]
        target = np.concatenate([p1, np.zeros(7)]) if kind == "fixed" else p1
        guess = lin.solve(kind, x0, target)
        for warm in (None, guess):
            e = quad.solve(kind, x0, target, warm=warm)
            assert e.success, e.status
            check = quad.verify(e)
            assert check.ok and check.error < 1e-4, check
            assert np.allclose(e.X[-1][quad.sampled], p1, atol=1e-8)
            assert np.allclose(e.X[0], x0, atol=1e-8)
        # the nonlinear edge differs from its linearization only mildly on these short hops
        assert abs(e.cost - guess.cost) < 0.5 * guess.cost
    assert quad.stats.failures == 0 and quad.stats.solves == 8


def test_bench_nlp_runs(quad_folder, capsys):
    import argparse
    from kinorrt.bench import nlp as bench_nlp
    parser = argparse.ArgumentParser()
    bench_nlp.add_arguments(parser)
    assert bench_nlp.run(parser.parse_args(["--pairs", "2", "--quad", str(quad_folder)])) == 0
    out = capsys.readouterr().out
    assert "di2d" in out and "quadrotor_nl" in out and "pffs" in out


def test_bench_nlp_plan_runs(quad_folder, capsys):
    """`kinorrt bench nlp --plan`: the nonlinear quadrotor planned in each mode (tiny budget)."""
    import argparse
    from kinorrt.bench import nlp as bench_nlp
    parser = argparse.ArgumentParser()
    bench_nlp.add_arguments(parser)
    args = parser.parse_args(["--models", "quadrotor", "--pairs", "1", "--quad", str(quad_folder),
                              "--plan", "1", "--nodes", "3"])
    assert bench_nlp.run(args) == 0
    out = capsys.readouterr().out
    assert "quadrotor_nonlinear problem" in out and "ms/solve" in out
    for mode in ("off", "accepted", "every"):
        assert any(line.startswith(mode) for line in out.splitlines())
