"""Fault tests: kill -9 and SIGTERM during trajectory and plot writes, concurrent first loads
of one library, a corrupted cached library, a campaign whose parent is killed or interrupted.
"""
from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest

from kinorrt.steering import artifacts

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}

WRITER = textwrap.dedent("""
    import sys, signal
    from kinorrt.cli.main import _terminate
    signal.signal(signal.SIGTERM, _terminate)
    kind, path = sys.argv[1], sys.argv[2]
    if kind == "json":
        from kinorrt.io.trajectory import write_json_atomic
        data = {"x": [[float(i), float(i) / 3.0] for i in range(200000)]}
        def write(i):
            data["i"] = i
            write_json_atomic(path, data)
    else:
        import numpy as np
        from matplotlib.figure import Figure
        from kinorrt.io.plot import _save
        fig = Figure(figsize=(8, 8))
        ax = fig.subplots()
        ax.plot(np.random.default_rng(0).normal(size=(20000, 2)), ",")
        def write(i):
            ax.set_title(str(i))
            _save(fig, path, 150)
    print("ready", flush=True)
    i = 0
    while True:
        write(i)
        i += 1
""")


def _start_writer(kind: str, path: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", WRITER, kind, str(path)], env=ENV,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def _complete_png(path: Path) -> bool:
    data = path.read_bytes()
    return data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82")


def _complete_json(path: Path) -> bool:
    doc = json.loads(path.read_text())
    return len(doc["x"]) == 200000


@pytest.mark.parametrize("kind,check", [("json", _complete_json), ("png", _complete_png)])
def test_kill9_during_writes_leaves_a_complete_file(tmp_path, kind, check):
    """kill -9 at several moments of repeated writes: the file at the path is always a
    complete one (the previous or the new), never a truncated one."""
    path = tmp_path / f"out.{kind}"
    for delay in (0.05, 0.4, 1.0):
        proc = _start_writer(kind, path)
        deadline = time.monotonic() + 60
        while not path.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(delay)
        proc.kill()
        proc.wait()
        assert check(path), f"{path} incomplete after kill -9 at +{delay} s"


@pytest.mark.parametrize("kind", ["json", "png"])
def test_sigterm_during_writes_removes_temporary_files(tmp_path, kind):
    path = tmp_path / f"out.{kind}"
    proc = _start_writer(kind, path)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    left = [p.name for p in tmp_path.iterdir() if p.name != path.name]
    assert left == [], f"temporary files left after SIGTERM: {left}"


TINY_C = b"int kr_answer(void) { return 42; }\n"


def _cc_logger(tmp_path: Path) -> Path:
    """A C compiler wrapper that logs each call and is slow enough for processes to race."""
    log = tmp_path / "cc.log"
    cc = tmp_path / "cc-logged"
    cc.write_text(f"#!/bin/sh\necho called >> {log}\nsleep 1\nexec {artifacts.compiler()} "
                  '"$@"\n')
    cc.chmod(0o755)
    return cc


LOADER = textwrap.dedent("""
    import ctypes, sys
    from kinorrt.steering import artifacts
    lib = artifacts.build_text("tiny", sys.argv[2].encode(), sys.argv[1])
    print(lib, ctypes.CDLL(str(lib)).kr_answer())
""")


@pytest.mark.skipif(artifacts.compiler() is None, reason="needs a C compiler")
def test_concurrent_first_loads_compile_once(tmp_path):
    cc = _cc_logger(tmp_path)
    env = {**ENV, "KINORRT_CACHE": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", LOADER, str(cc), TINY_C.decode()],
                              env=env, stdout=subprocess.PIPE, text=True) for _ in range(4)]
    outs = [p.communicate(timeout=120)[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert len({o[0] for o in outs}) == 1 and all(o[1] == "42" for o in outs)
    assert (tmp_path / "cc.log").read_text().count("called") == 1


@pytest.mark.skipif(artifacts.compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("damage", ["truncate", "random", "sidecar"])
def test_corrupted_cached_library_is_rebuilt_with_one_warning(tmp_path, monkeypatch, damage):
    monkeypatch.setenv("KINORRT_CACHE", str(tmp_path / "cache"))
    cc = artifacts.compiler()
    lib = artifacts.build_text("tiny", TINY_C, cc)
    assert artifacts.library_ok(lib)
    if damage == "truncate":
        lib.write_bytes(lib.read_bytes()[:200])
    elif damage == "random":
        lib.write_bytes(os.urandom(lib.stat().st_size))
    else:
        lib.with_name(lib.name + ".sha256").write_text("0" * 64 + "\n")
    assert not artifacts.library_ok(lib)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = artifacts.build_text("tiny", TINY_C, cc)
    assert again == lib and artifacts.library_ok(lib)
    assert [str(w.message) for w in caught if "recorded hash" in str(w.message)].__len__() == 1
    assert ctypes.CDLL(str(lib)).kr_answer() == 42


def test_unusable_cache_is_a_cache_error(tmp_path, monkeypatch):
    from kinorrt.errors import CacheError
    (tmp_path / "file").write_text("x")
    for where in (tmp_path / "file", tmp_path / "file" / "sub", Path("/proc/kinorrt-cache")):
        monkeypatch.setenv("KINORRT_CACHE", str(where))
        with pytest.raises(CacheError, match="KINORRT_CACHE"):
            artifacts.build_text("tiny", TINY_C + str(where).encode(), "cc")


@pytest.mark.skipif(artifacts.compiler() is None, reason="needs a C compiler")
def test_plan_with_a_file_as_cache_falls_back_with_a_warning(tmp_path):
    (tmp_path / "file").write_text("x")
    proc = subprocess.run([sys.executable, "-m", "kinorrt.cli.main", "plan", "di2d",
                           "--nodes", "30", "--quiet"], capture_output=True, text=True,
                          env={**ENV, "KINORRT_CACHE": str(tmp_path / "file")}, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "KINORRT_CACHE" in proc.stderr and "serialized" in proc.stderr
    assert "Traceback" not in proc.stderr


CAMPAIGN = """name = "kill"
planners = ["kino"]
seeds = [0, 1, 2, 3, 4, 5]
[[problems]]
problem = "di2d"
[[budgets]]
time = 30.0
[options]
workers = 2
db = "{db}"
"""


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start_campaign(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    toml = tmp_path / "c.toml"
    toml.write_text(CAMPAIGN.format(db=tmp_path / "c.db"))
    proc = subprocess.Popen([sys.executable, "-m", "kinorrt.cli.main", "bench", str(toml),
                             "--no-progress"], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    kids: list[int] = []
    while time.monotonic() < deadline:
        kids = _children(proc.pid)
        if len(kids) >= 3:          # two workers and the resource tracker
            break
        time.sleep(0.5)
    assert len(kids) >= 3, f"campaign did not start its workers: {kids}"
    time.sleep(3.0)
    return proc, kids


@pytest.mark.slow
def test_campaign_workers_exit_when_the_parent_is_killed(tmp_path):
    proc, kids = _start_campaign(tmp_path)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 20
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_alive(k) for k in kids), f"orphans left: {[k for k in kids if _alive(k)]}"


@pytest.mark.slow
def test_interrupted_campaign_exports_its_csv(tmp_path):
    proc, kids = _start_campaign(tmp_path)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)
    assert (tmp_path / "c.csv").is_file(), proc.stderr.read()
    assert (tmp_path / "c.csv").read_text().splitlines()[0].startswith("campaign")
