"""kinorrt bench steer: its flag for a generated cost above the numeric route's."""
from kinorrt.bench.steer import _margin
from kinorrt.cli.main import main
from kinorrt.steering import load_model


def test_margin_is_the_search_guarantee():
    """The exact nilpotent path is flagged at 1e-9; a certified non-nilpotent search at its
    EPS_REL (within that of the global minimum), not at a tighter margin it never promised."""
    exact = load_model("double_integrator_2d")
    assert all(_margin(exact, k) == 1e-9 for k in exact.kinds)
    walked = load_model("spring_mass_2d")
    eps = {k: walked.manifest["model"]["walk"][str(k)]["eps_rel"] for k in walked.kinds}
    assert all(e > 1e-9 for e in eps.values())
    assert all(_margin(walked, k) == eps[k] for k in walked.kinds)


def test_bench_steer_prints_one_row_per_kind(capsys):
    assert main(["bench", "steer", "--models", "double_integrator_2d", "--repeats", "1",
                 "--numeric-pairs", "2"]) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("double")]
    assert len(rows) == 2 and not any("worse" in r or "uncertified" in r for r in rows)
