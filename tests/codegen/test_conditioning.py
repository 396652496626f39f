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
])
def test_refused_with_the_field(over, field, pattern):
    with pytest.raises(SpecError, match=f"^{field}: .*{pattern}"):
        check(parse_spec(spec(**over)))


def test_well_scaled_oscillator_passes():
    check(parse_spec(spec()))


def test_pipeline_refuses_before_deriving(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nstate = ["p", "v"]\ninput = ["a"]\n'
                    'A = [[0, 1], [-4, 0]]\nB = [[0], [1]]\nR = [[1e300]]\n'
                    'sampled = ["p"]\nfree = ["v"]\n')
    with pytest.raises(SpecError, match=r"R\[0\]\[0\]"):
        generate_files(path)
