"""Generated steering against the independent numeric reference (tests/reference.py)."""
import numpy as np
import pytest

import kinorrt
from kinorrt.errors import ProblemError
from kinorrt.nlp.solver import load_nlp
from kinorrt.steering.artifacts import locate
from kinorrt.steering.model import load_model
from kinorrt.steering.protocol import ClosedFormSteering, SteerKind, Steering, check_steering
from reference import NumericModel
from regimes import REGIMES, pairs
import sweep

MODELS = ["double_integrator_2d", "double_integrator_3d", "quadrotor_10d",
          "double_integrator_drag_2d", "cartpole_upright", "spring_mass_2d",
          "clohessy_wiltshire"]
# Known gaps of the non-nilpotent search (codegen/walk.py): the cart-pole with positions and
# velocities scaled by 1e3 (costs ~1e8-1e9, minima at 1e4-2e5 s). The reference is sound there
# now (tests/reference_long.py, the Riccati ODE; the float doubling drifted past 1e4 s), and on
# 100 pairs (seed 2026) every certified pair is its global minimum, but the search leaves 42
# fixed and 74 pff pairs uncertified (NaN: never accepted). Fixed: the tail bound
# (codegen/walk_frame_tail.py) leaves the cart's zero-eigenvalue modes out, so it cuts only
# from about 4/3 t* on. PFF: 27 reach the search's limits; the other 47 are the safety net's
# (codegen/walk_small.py): the frame row's J at tf ~ 1e4 s differs from the final cost
# (within 6e-12 of the reference) by more than 1e-6 relative.
GAPS = {("cartpole_upright", "fixed", "scaled_1e3"), ("cartpole_upright", "pff", "scaled_1e3")}
# Known gaps of the 10,000-pair sweep only (strict xfails): none. (Pair 5165 of seed 2026 of
# the cart-pole's nearby pff regime, targets 2e-4 and 2e-3 from the start: the search stops at
# the sharp local minimum at tf = 1.442e-3, cost 400.83, the global one (60-digit mpmath;
# the reference's float grid skips such t, its best was 2354 at tf = 55 s), where the closed
# form was NaN until the small-tf closed form of codegen/graded.py.)
SLOW_GAPS: set = set()
SLOW_DEFAULT = {("clohessy_wiltshire", "scaled_1e3"), ("spring_mass_2d", "scaled_1e3")}


def cases():
    for name in MODELS:
        model = kinorrt.load_model(name)
        for kind in model.kinds:
            yield name, kind


@pytest.mark.parametrize("name,kind", list(cases()))
def test_cost_at_matches_numeric(name, kind):
    model = kinorrt.load_model(name)
    ref = NumericModel.of(model)
    rng = np.random.default_rng(1)
    x0, tg = pairs(model, kind, "nominal", 40, rng)
    tf = rng.uniform(0.2, 8.0, 40)
    got = model.cost_at(kind, x0, tg, tf)
    want = np.array([ref.costs(kind, x0[i:i + 1], tg[i:i + 1], tf[i:i + 1])[0, 0]
                     for i in range(40)])
    assert np.all(np.abs(got.cost - want) <= 1e-8 * np.abs(want))
    # the returned final state and costate reproduce the same edge
    if kind != "fixed":
        for i in range(5):
            x2, J = ref.pff_free_state(kind, x0[i], tg[i], tf[i])
            # BFGS on an ill-conditioned quadratic: the state agrees loosely, the cost tightly
            assert np.allclose(got.xf[i, model.free], x2, rtol=1e-6, atol=1e-6)
            assert np.allclose(got.xf[i, model.sampled], tg[i])
            assert abs(J - got.cost[i]) <= 1e-8 * J


def test_quadrature_gramian_agrees_with_van_loan():
    model = kinorrt.load_model("quadrotor_10d")
    ref = NumericModel.of(model)
    for t in (0.3, 2.0):
        assert np.allclose(ref.gram_quad(t), ref.blocks([t])[2][0], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name,kind", list(cases()))
@pytest.mark.parametrize("regime", REGIMES)
def test_global_optimum_sample(name, kind, regime):
    """A small version of the 10,000-pair sweep (the full one is marked slow)."""
    if (name, kind, regime) in GAPS:
        pytest.skip("known gap of the non-nilpotent walk (see GAPS)")
    check_global(name, kind, regime, 4 if (name, regime) in SLOW_DEFAULT else 25, seed=7)


def check_global(name, kind, regime, count, seed):
    """`sweep.run` (tests/sweep.py) of ``count`` pairs: no wrong minimum, and the returned
    cost is the reference's cost at the returned tf (first 50 pairs)."""
    s = sweep.run(name, kind, regime, count, seed, cost_pairs=50)
    # a search that cannot certify its minimum within its limits flags it (NaN cost: a
    # rejected candidate), never returns it silently; none of the regimes here reaches them
    assert not np.isnan(s.got.cost).any(), f"{np.isnan(s.got.cost).sum()} uncertified"
    assert s.cost_err <= sweep.COST_REL, s.cost_err
    wrong = s.wrong
    assert wrong.size == 0, f"{wrong.size} wrong minima, e.g. pair {wrong[:3]}: " \
                            f"{s.got.cost[wrong[:3]]} vs {s.best[wrong[:3]]}"
    return s.got, s.best


@pytest.mark.slow
@pytest.mark.parametrize("name,kind", list(cases()))
@pytest.mark.parametrize("regime", REGIMES)
def test_global_optimum_sweep_10000(name, kind, regime, request):
    if (name, kind, regime) in GAPS:
        pytest.xfail("known gap of the non-nilpotent walk (see GAPS)")
    if (name, kind, regime) in SLOW_GAPS:
        request.node.add_marker(pytest.mark.xfail(
            strict=True, reason="one uncertified pair of the non-nilpotent walk (SLOW_GAPS)"))
    check_global(name, kind, regime, 10000, seed=2026)


def test_model_and_nlp_steering_satisfy_the_steering_protocol():
    """The generated Model is a ClosedFormSteering and the NLP steering a Steering; the
    kinds are SteerKind values; a model lacking protocol attributes is a typed error."""
    m = load_model("double_integrator_2d")
    assert isinstance(m, ClosedFormSteering) and isinstance(m, Steering)
    assert [SteerKind(k) for k in m.kinds] == [SteerKind.FIXED, SteerKind.PFF]
    nlp = load_nlp(locate("quadrotor_nonlinear"))
    assert isinstance(nlp, Steering) and not isinstance(nlp, ClosedFormSteering)
    assert SteerKind.PFFS in nlp.kinds and f"{SteerKind.PFFS}_opt" == "pffs_opt"
    assert [SteerKind.of_code(k.code) for k in SteerKind] == list(SteerKind)

    class Half:
        n, m, sampled, free, kinds, R = 2, 1, [0], [1], ("fixed",), [[1.0]]
    with pytest.raises(ProblemError, match="lacks A, B, c, nilpotent, steer"):
        check_steering(Half())
    check_steering(Half(), closed_form=False)


def test_sweep_confirm_clears_true_minima_and_keeps_worse_ones():
    """`sweep.confirm` (the mpmath check of a pair the float reference flags): the reference's
    own minimum is cleared, a tf twice as long (a cost well above it) stays wrong."""
    model = kinorrt.load_model("spring_mass_2d")
    ref = NumericModel.of(model)
    x0, tg = pairs(model, "fixed", "nominal", 2, np.random.default_rng(3))
    t_b, c_b = ref.brute_force("fixed", x0, tg)
    grid = ref.search_grid(float(c_b.max()) * 3)
    for k in range(2):
        assert not sweep.confirm(model, ref, "fixed", x0[k], tg[k], t_b[k], c_b[k], grid)
        t_w = 2 * t_b[k]
        c_w = ref.costs("fixed", x0[k:k + 1], tg[k:k + 1], np.array([t_w]))[0, 0]
        assert c_w > c_b[k] * 1.01
        assert sweep.confirm(model, ref, "fixed", x0[k], tg[k], t_w, c_w, grid)
