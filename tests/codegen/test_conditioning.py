"""kinorrt.codegen.conditioning: specs that cannot be evaluated in doubles are refused by field."""
import pytest

from kinorrt.codegen.conditioning import check
from kinorrt.codegen.pipeline import generate_files
from kinorrt.codegen.spec import parse_spec
from kinorrt.errors import SpecError


def spec(**over):
    raw = {"name": "osc", "state": ["p", "v"], "input": ["a"], "A": [[0, 1], [-4, 0]],
           "B": [[0], [1]], "R": [[1]], "sampled": ["p"], "free": ["v"]}
    raw.update(over)
    return raw


@pytest.mark.parametrize("over,field,pattern", [
    ({"R": [[1e300]]}, r"R\[0\]\[0\]", "cannot be evaluated in double"),
    ({"B": [[0], [1e-300]]}, r"B\[1\]\[0\]", "cannot be evaluated in double"),
    ({"A": [[0, 1], [-4, 1e120]]}, r"A\[1\]\[1\]", "magnitude"),
    ({"input": ["a", "b"], "B": [[0, 0], [1, 1]], "R": [[1, 0], [0, 1e12]]}, "R",
     "condition number"),
    ({"B": [[0], [1e-60]]}, "B, R", r"B R\^-1 B\^T"),
    ({"state": ["p", "q"], "A": [[-1, 0], [0, "-1 - 1/10**10"]], "B": [[1], [1]],
      "sampled": ["p"], "free": ["q"]}, "A, B", "not in double precision"),
    ({"A": [[0, 1], [-1e8, 0]]}, "A", "too stiff"),
    # the units' time scale: optimal times far below what the search resolves, or costs of
    # ~1e155 for unit moves
    ({"A": [[0, 1e30], [0, 0]], "B": [[0], [1e30]], "R": [[1e-30]]}, "B, R",
     r"t ~ 1e-12, outside"),
    ({"A": [[0, 1e-90], [0, 0]]}, "B, R", r"t ~ inf, outside"),
    ({"A": [[0, 1e-20], [1e-20, 0]]}, "B, R", "rescale the state, input or time units"),
])
def test_refused_with_the_field(over, field, pattern):
    with pytest.raises(SpecError, match=f"^{field}: .*{pattern}"):
        check(parse_spec(spec(**over)))


def test_well_scaled_oscillator_passes():
    check(parse_spec(spec()))


def test_every_bundled_model_passes_and_has_a_unit_time_in_range():
    import numpy as np
    from pathlib import Path
    from kinorrt.codegen.conditioning import T_UNIT_HI, T_UNIT_LO, unit_time
    from kinorrt.codegen.spec import load_spec
    specs = sorted((Path(__file__).resolve().parents[2] / "models").glob("*.toml"))
    assert len(specs) >= 11
    for path in specs:
        m = load_spec(path)
        check(m)
        A, B, R = (np.array(M, dtype=float) for M in (m.A, m.B, m.R))
        assert T_UNIT_LO <= unit_time(A, B @ np.linalg.solve(R, B.T)) <= T_UNIT_HI


def test_pipeline_refuses_before_deriving(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nstate = ["p", "v"]\ninput = ["a"]\n'
                    'A = [[0, 1], [-4, 0]]\nB = [[0], [1]]\nR = [[1e300]]\n'
                    'sampled = ["p"]\nfree = ["v"]\n')
    with pytest.raises(SpecError, match=r"R\[0\]\[0\]"):
        generate_files(path)
