"""A bad-input corpus of badly scaled specs (hypothesis): every spec is either refused by
`kinorrt.codegen.conditioning` with a SpecError naming a spec field, or generated, and then
its costs agree with the independent reference (tests/reference.py) and are never NaN, and its
optimal arrival times are finite, priced as the reference prices them, and no dearer than the
reference's best on a log grid around the units' time scale."""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinorrt.codegen.conditioning import check, unit_time
from kinorrt.codegen.pipeline import generate
from kinorrt.codegen.spec import parse_spec
from kinorrt.errors import SpecError
from kinorrt.steering.model import Model

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reference import NumericModel  # noqa: E402

FIELD = re.compile(r"^(A|B|c|R|S)(\[\d+\](\[\d+\])?)?$|^A, B$|^B, R$")
FAMILIES = {   # 2-state models: (A, B) from scales a, b, d (a, b, d > 0)
    "integrator": lambda a, b, d: ([[0, a], [0, 0]], [[0], [b]]),
    "oscillator": lambda a, b, d: ([[0, a], [-d, 0]], [[0], [b]]),
    "damped": lambda a, b, d: ([[0, a], [0, -d]], [[0], [b]]),
    "unstable": lambda a, b, d: ([[0, a], [d, 0]], [[0], [b]]),
    "coupled": lambda a, b, d: ([[-d, a], [0, -d * (1 + 1e-3)]], [[b], [b]]),
}


def scale():
    return st.integers(-130, 130).map(lambda k: float(f"1e{k}")) | \
        st.floats(0.1, 10.0).map(lambda v: float(f"{v:.3g}"))


@st.composite
def specs(draw):
    fam = draw(st.sampled_from(sorted(FAMILIES)))
    A, B = FAMILIES[fam](draw(scale()), draw(scale()), draw(scale()))
    r = draw(scale())
    raw = {"name": "scaled", "state": ["p", "v"], "input": ["a"], "A": A, "B": B,
           "R": [[r]], "sampled": ["p"], "free": ["v"]}
    if draw(st.booleans()):
        raw["c"] = [0, draw(scale()) * draw(st.sampled_from([-1, 1]))]
    return fam, raw


def _toml(raw) -> str:
    def v(x):
        return repr(x) if isinstance(x, float) else str(x)
    rows = lambda M: "[" + ", ".join("[" + ", ".join(v(x) for x in r) + "]" for r in M) + "]"  # noqa: E731
    text = ['name = "scaled"', 'state = ["p", "v"]', 'input = ["a"]', f"A = {rows(raw['A'])}",
            f"B = {rows(raw['B'])}", f"R = {rows(raw['R'])}", 'sampled = ["p"]',
            'free = ["v"]']
    if "c" in raw:
        text.append("c = [" + ", ".join(v(x) for x in raw["c"]) + "]")
    return "\n".join(text) + "\n"


def refused_or_right(raw, tmp: Path) -> str:
    model = parse_spec(raw)              # well formed: exact checks only
    try:
        check(model)
    except SpecError as exc:
        assert FIELD.match(exc.field), exc.field
        assert str(exc).startswith(f"{exc.field}: ")
        return "refused"
    path = tmp / "scaled.toml"
    path.write_text(_toml(raw))
    _, folder = generate(path, tmp / "scaled")
    m = Model(folder, backend="serialized")
    ref = NumericModel(m.A, m.B, m.c, m.R, m.sampled, m.free)
    t_ref = 1.0 / max(1.0, float(np.abs(m.A).sum(0).max()))
    rng = np.random.default_rng(0)
    x0, x1 = rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2))
    for t in (t_ref, 7 * t_ref, 60 * t_ref):
        got = m.cost_at("fixed", x0, x1, [t] * 3).cost
        want = ref.costs("fixed", x0, x1, np.array([t]))[:, 0]
        assert not np.isnan(got).any(), (raw, t, got)
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[fin], want[fin], rtol=1e-6)
    # the optimal arrival time: finite, c >= t, the reference's cost there, and no grid
    # time of the reference (log grid around the units' time scale) cheaper
    b = m.steer("fixed", x0, x1)
    assert np.isfinite(b.cost).all() and np.isfinite(b.tf).all() and (b.tf > 0).all(), b
    assert (b.cost >= b.tf * (1 - 1e-9)).all()
    at = np.array([ref.costs("fixed", x0[k:k + 1], x1[k:k + 1], b.tf[k:k + 1])[0, 0]
                   for k in range(3)])
    np.testing.assert_allclose(b.cost, at, rtol=1e-6)
    tu = unit_time(m.A, m.B @ np.linalg.solve(m.R, m.B.T))
    grid = tu * np.geomspace(1e-4, 1e4, 400)
    assert (b.cost <= ref.costs("fixed", x0, x1, grid).min(axis=1) * (1 + 1e-6)).all()
    return "generated"


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(specs())
def test_badly_scaled_specs_are_refused_by_field_or_right(tmp_path_factory, case):
    fam, raw = case
    refused_or_right(raw, tmp_path_factory.mktemp(fam))


@pytest.mark.slow
@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(specs())
def test_badly_scaled_corpus_long(tmp_path_factory, case):
    fam, raw = case
    refused_or_right(raw, tmp_path_factory.mktemp(fam))
