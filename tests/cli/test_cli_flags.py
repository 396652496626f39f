"""Bad flag values of every command exit 2 with a message naming the flag, never a
traceback or an empty run."""
import pytest

from kinorrt.cli.main import main

BAD = [
    (["plan", "di2d", "--seed", "-3"], "--seed"),
    (["plan", "di2d", "--nodes", "0"], "--nodes"),
    (["plan", "di2d", "--time", "nan"], "--time"),
    (["bench", "steer", "--repeats", "0"], "--repeats"),
    (["bench", "steer", "--numeric-pairs", "x"], "--numeric-pairs"),
    (["bench", "planner", "--planners", "kino,rrt"], "--planners"),
    (["bench", "planner", "--problems", ","], "--problems"),
    (["bench", "planner", "--scale-sizes", "1000,0"], "--scale-sizes"),
    (["bench", "planner", "--gamma", "-2"], "--gamma"),
    (["bench", "geometry", "--sizes", "1,x"], "--sizes"),
    (["bench", "geometry", "--repeats", "0"], "--repeats"),
    (["bench", "nlp", "--pairs", "0"], "--pairs"),
    (["bench", "nlp", "--time", "-1"], "--time"),
    (["bench", "refine", "--planners", "kino,foo"], "--planners"),
    (["bench", "refine", "--seeds", "-1"], "--seeds"),
    (["bench", "refine", "--intervals", "x"], "--intervals"),
    (["bench", "campaigns/tiny.toml", "--workers", "0"], "--workers"),
]


@pytest.mark.parametrize("argv,flag", BAD)
def test_bad_flag_exits_2_naming_it(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}" in err and "expected" in err and "Traceback" not in err
