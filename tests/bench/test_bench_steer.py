"""kinorrt bench steer: its flag for a generated cost above the numeric route's."""
from kinorrt.bench import steer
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


def test_bench_steer_times_two_folders_of_one_model_on_the_same_pairs(monkeypatch):
    """An A/B of two artifacts of one model: each folder gets the same pairs (one rng for all
    folders gave the second different pairs), so their rows agree but for the timings."""
    argv = ["bench", "steer", "--models", "double_integrator_2d", "double_integrator_2d",
            "--repeats", "1", "--numeric-pairs", "1"]
    seen = []
    real = steer._pairs
    monkeypatch.setattr(steer, "_pairs", lambda *a: seen.append(real(*a)) or seen[-1])
    assert main(argv) == 0
    assert len(seen) == 4
    for a, b in zip(seen[:2], seen[2:]):
        assert all((u == v).all() for u, v in zip(a, b))
