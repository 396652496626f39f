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
