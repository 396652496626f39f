"""CLI habits: --version, a clean --help, -v through logging, the first-use compile line."""
import logging
import shutil

import pytest

from kinorrt import __version__
from kinorrt.cli.main import main
from kinorrt.steering import artifacts


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"kinorrt {__version__}"


def test_help_is_whole_sentences(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "generated closed-form steering." in out and "Exit codes: 0 success" in out
    assert "so the\n" not in out and "--verbose" in out
    with pytest.raises(SystemExit):
        main(["plan", "--help"])
    out = capsys.readouterr().out
    assert "--dynobench-out" in out and "whichever comes first" in out.replace("\n  ", " ")


@pytest.mark.parametrize("argv", [["-v", "plan"], ["plan", "-v"], ["-vv", "plan"]])
def test_verbose_sets_the_kinorrt_logger(argv, monkeypatch):
    from kinorrt.cli import plan as plan_cli
    monkeypatch.setattr(plan_cli, "run", lambda args: 0)
    assert main(argv + ["di2d"]) == 0
    level = logging.getLogger("kinorrt").level
    assert level == (logging.DEBUG if "-vv" in argv else logging.INFO)
    main(["plan", "di2d"])
    assert logging.getLogger("kinorrt").level == logging.WARNING
    assert logging.getLogger("kinorrt.build").level == logging.INFO   # compile line always


def test_first_use_compile_message(tmp_path, monkeypatch, caplog):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("KINORRT_CACHE", str(tmp_path))
    text = b"double kr_twice(double x) { return 2 * x; }\n"
    with caplog.at_level(logging.INFO, logger="kinorrt.build"):
        lib = artifacts.build_text("twice", text, cc)
        again = artifacts.build_text("twice", text, cc)       # cached: no message
    lines = [r.getMessage() for r in caplog.records if r.name == "kinorrt.build"]
    assert again == lib and len(lines) == 2
    assert lines[0] == f"compiling twice (first use, cached in {lib.parent}) ..."
    assert lines[1].startswith("compiled twice in ") and lines[1].endswith(" s")


def test_failure_summary_names_the_dominant_cause():
    from kinorrt.cli.plan import failure_summary
    from kinorrt.result import Result, Status
    r = Result(Status.TIMEOUT, "kino", 0, float("inf"), [], 1, 300, 0.1,
               counts={"checker_rejected_input_bound": 290, "checker_rejected_obstacle": 10})
    line = failure_summary(r)
    assert "300 edge checks rejected, by input bounds 290 (97%), obstacles 10 (3%)" in line
    only = Result(Status.TIMEOUT, "kino", 0, float("inf"), [], 1, 300, 0.1,
                  counts={"checker_rejected_input_bound": 301})
    assert "every rejected edge broke the input bounds" in failure_summary(only)
    assert failure_summary(Result(Status.TIMEOUT, "kino", 0, float("inf"), [], 1, 3, 0.1)) == ""


def test_log_lines_go_to_the_current_stderr_after_a_redirect(monkeypatch):
    """main() run twice in one process, stderr redirected each time and the first stream
    closed: the second run's log lines reach the second stream (the handler used to keep
    the first, closed stream: 'Logging error ... I/O operation on closed file')."""
    import contextlib
    import io
    from kinorrt.cli import plan as plan_cli

    def run(args):
        logging.getLogger("kinorrt.problem").info("a log line")
        return 0
    monkeypatch.setattr(plan_cli, "run", run)
    for _ in range(2):
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf):
            assert main(["plan", "di2d"]) == 0
        assert buf.getvalue() == "kinorrt: a log line\n"
        buf.close()
