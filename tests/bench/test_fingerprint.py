"""kinorrt bench fingerprint: deterministic tree hashes that see any change of a tree."""
import json

import numpy as np
import pytest

from kinorrt.bench import fingerprint as fp
from kinorrt.cli.main import main
from kinorrt.planners import make_planner
from kinorrt.problem.load import load_problem
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model

CASE = [("di2d", 60, 0)]


def test_same_seed_same_hash_and_any_change_shows():
    got = fp.fingerprints(("kino",), CASE, echo=lambda s: None)
    assert got == fp.fingerprints(("kino",), CASE, echo=lambda s: None)
    other = fp.fingerprints(("kino",), [("di2d", 60, 1)], echo=lambda s: None)
    assert other["di2d/kino/n60/s1"] != got["di2d/kino/n60/s0"]
    p = load_problem("di2d")
    pl = make_planner("kino", load_model(p.model), p, np.random.default_rng(0))
    res = pl.solve(Budget(nodes=60))
    h = fp.fingerprint(pl, res)
    assert h == got["di2d/kino/n60/s0"]
    pl.tree.cost[pl.tree.n - 1] = np.nextafter(pl.tree.cost[pl.tree.n - 1], np.inf)
    assert fp.fingerprint(pl, res) != h          # one ulp of one cost


def test_compare_reports_differences(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(fp, "CASES", CASE)
    monkeypatch.setattr(fp, "fingerprints",
                        lambda planners, cases=CASE, echo=print: {"di2d/kino/n60/s0": "ab"})
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps({"di2d/kino/n60/s0": "ab"}))
    assert main(["bench", "fingerprint", "--planners", "kino", "--compare", str(ref)]) == 0
    assert "1/1 identical" in capsys.readouterr().out
    ref.write_text(json.dumps({"di2d/kino/n60/s0": "cd"}))
    assert main(["bench", "fingerprint", "--planners", "kino", "--compare", str(ref)]) == 1
    assert "DIFFERS di2d/kino/n60/s0" in capsys.readouterr().out


@pytest.mark.parametrize("text", ["not json", "[1, 2]"])
def test_bad_compare_file_is_a_usage_error(tmp_path, capsys, text):
    ref = tmp_path / "ref.json"
    ref.write_text(text)
    assert main(["bench", "fingerprint", "--compare", str(ref)]) == 2
    assert "--compare" in capsys.readouterr().err
