"""Generation-time identity checks of the modal path (kinorrt.codegen.expo.identity_checks):
an unstable model passes them at e^{40} growth, a wrong dc/dt or traj_ends fails them."""
import casadi as ca
import numpy as np
import pytest

from kinorrt.codegen import expo
from kinorrt.codegen.spec import parse_spec
from kinorrt.errors import DerivationError

CARTPOLE = {"name": "cp", "state": ["p", "th", "v", "om"], "input": ["f"],
            "A": [[0, 0, 1, 0], [0, 0, 0, 1], [0, "-981/1000", 0, 0], [0, "21582/1000", 0, 0]],
            "B": [[0], [0], [1], [-2]], "R": [[1]], "sampled": ["p", "th"], "free": ["v", "om"]}


@pytest.fixture(scope="module")
def emitted():
    md = expo._Modal(parse_spec(CARTPOLE))
    return md, expo.emit_modal(parse_spec(CARTPOLE)).functions     # ran the checks


def test_check_times_reach_e40_for_unstable_models():
    A = np.array([[0, 1.0], [4.0, 0]])
    t = expo.check_times(A, 2.0)
    assert t[-1] * 2 * 2.0 == pytest.approx(40.0) and len(t) == expo.CHECK_POINTS
    assert expo.check_times(np.zeros((2, 2)), 0.0)[-1] == pytest.approx(10.0)


def _perturbed(fn, output, factor):
    ins = [ca.MX.sym(fn.name_in(i), fn.size1_in(i), fn.size2_in(i)) for i in range(fn.n_in())]
    outs = list(fn(*ins))
    outs[output] = outs[output] * factor
    return ca.Function(fn.name(), ins, outs, fn.name_in(), fn.name_out())


def test_a_wrong_dcdt_fails_the_check(emitted):
    md, fns = emitted
    expo.identity_checks(md, fns)
    bad = dict(fns, pff_cost=_perturbed(fns["pff_cost"], 5, 1 + 1e-6))
    with pytest.raises(DerivationError, match="pff: the dc/dt identity failed"):
        expo.identity_checks(md, bad)


def test_a_wrong_traj_ends_fails_the_check(emitted):
    md, fns = emitted
    bad = dict(fns, traj_ends=_perturbed(fns["traj_ends"], 0, 1 + 1e-9))
    with pytest.raises(DerivationError, match="traj_ends: misses the end states"):
        expo.identity_checks(md, bad)


@pytest.mark.parametrize("A,B,R", [([[0, 0.152], [0.1, 0]], [[0], [0.1]], [[5.95]]),
                                   ([[0, 1], [400, 0]], [[0], [1]], [[1]])])
def test_unstable_models_do_not_fail_the_checks_by_rounding(A, B, R, tmp_path):
    """Found by the long scaling corpus and a new user's fast pendulum (rate 20): traj_ends
    missed its end states by 1.6e-13 (250 eps) where the modal Gramian is diagonal (cond 1)
    and the tolerance ignored the state coordinates' conditioning. Generated, the costs are
    the independent reference's."""
    import sys
    from pathlib import Path
    from kinorrt.codegen.pipeline import generate
    from kinorrt.steering.model import Model
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from reference import NumericModel
    spec = tmp_path / "u.toml"
    spec.write_text(f'name = "u"\nstate = ["p", "v"]\ninput = ["a"]\nA = {A}\nB = {B}\n'
                    f'R = {R}\nsampled = ["p"]\nfree = ["v"]\n')
    _, folder = generate(spec, tmp_path / "u")
    m = Model(folder, backend="serialized")
    ref = NumericModel.of(m)
    rng = np.random.default_rng(0)
    x0, x1 = rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2))
    for t in (0.01, 0.3, 2.0):
        got = m.cost_at("fixed", x0, x1, t).cost
        want = ref.costs_at("fixed", x0, x1, np.full(3, t))
        np.testing.assert_allclose(got, want, rtol=1e-8)
