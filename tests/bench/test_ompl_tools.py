"""OMPL's own tools read the campaign database: ompl_benchmark_statistics.py (OMPL 1.x, views
and the PDF of plots), Planner Arena's loader (read-only), and Planner Arena's pages in a real
browser (marked `browser`; skipped where Chromium, chromedriver or selenium are missing)."""
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kinorrt.bench.campaign import parse_campaign, run_campaign, synthetic_run

ROOT = Path(__file__).resolve().parents[2]
STATISTICS = ROOT.parent / "shared" / "ompl" / "ompl_benchmark_statistics.py"
CAMPAIGN = {
    "name": "tools",
    "planners": ["kino", "kinodynamic", "ompl-sst"],
    "seeds": {"start": 0, "count": 4},
    "problems": [{"problem": "di2d", "label": "di2d"},
                 {"problem": "dynobench/integrator2_2d_v0_park", "label": "park"}],
    "budgets": [{"nodes": 4000, "time": 1.0}],
    "options": {"executor": "inline", "progress_interval": 0.005, "planner_prefix": "control_"},
}


@pytest.fixture(scope="module")
def campaign_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("tools") / "tools.db"
    s = run_campaign(parse_campaign(CAMPAIGN, text="# tools"), run_fn=synthetic_run,
                     db_path=str(path), progress=False)
    assert s.done == 24 and not Path(f"{path}-wal").exists()
    return path


def test_ompl_benchmark_statistics_builds_views_and_pdf(campaign_db, tmp_path):
    if not STATISTICS.is_file():
        pytest.skip(f"OMPL's statistics script is not at {STATISTICS} (shared/ beside the repo)")
    pytest.importorskip("matplotlib")
    db = tmp_path / "copy.db"
    shutil.copy(campaign_db, db)
    proc = subprocess.run([sys.executable, str(STATISTICS), "-d", str(db), "-v", "-p"],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Error" not in proc.stderr and "Traceback" not in proc.stderr
    pdf = db.with_suffix(".pdf")
    assert pdf.is_file() and pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 10_000
    with sqlite3.connect(db) as conn:
        views = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='view'")}
        best = conn.execute("SELECT COUNT(*) FROM bestPlannerConfigsPerExperiment").fetchone()
    assert {"bestPlannerConfigsPerExperiment", "bestPlannerConfigs"} <= views
    assert best[0] == 6                    # per experiment, the best config of each planner


def test_plannerarena_loads_it_read_only(campaign_db, monkeypatch):
    database = pytest.importorskip("plannerarena.database",
                                   reason="Planner Arena is the optional extra 'arena'")
    real = sqlite3.connect
    monkeypatch.setattr(database.sqlite3, "connect",
                        lambda name, *a, **k: real(f"file:{name}?mode=ro", *a, uri=True, **k))
    data = database.load_database(campaign_db)
    assert data["problem_names"] == ["di2d nodes=4000,time=1", "park nodes=4000,time=1"]
    assert data["parameters"] == []                      # nothing varies within a name
    assert data["runs"].height == 24 and "time" in data["attributes"]
    assert set(data["planner_configs"]["planner"].cast(str)) == {"kino", "kinodynamic",
                                                                  "ompl-sst"}
    assert {"best cost", "nodes"} <= set(data["progress"].columns)
    assert data["progress"].height > 24


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _browser():
    """A headless Chromium WebDriver, or a skip message naming what is missing."""
    try:
        from selenium import webdriver
    except ImportError:
        pytest.skip("selenium is not installed (extra 'browser')")
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not chrome or not driver:
        pytest.skip("Debian's chromium and chromium-driver are not installed "
                    "(apt-get install chromium chromium-driver)")
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,1000"):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(driver), options=opts)


def serve_arena(db: Path, port: int) -> subprocess.Popen:
    """Planner Arena's app on 127.0.0.1:port with db as its default database."""
    proc = subprocess.Popen([sys.executable, "-m", "shiny", "run", "--host", "127.0.0.1",
                             "--port", str(port), "plannerarena.app:app"],
                            env={**os.environ, "DATABASE": str(db)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return proc
        except OSError:
            if proc.poll() is not None:
                raise AssertionError(proc.stderr.read().decode()[-2000:])
            time.sleep(0.5)
    proc.kill()
    raise AssertionError("Planner Arena did not start within 60 s")


def page_state(driver, panel: str, timeout: float = 90.0) -> tuple[int, str]:
    """Open a navbar panel; wait until its plots are images (or an error shows): returns
    (number of plot images, error text)."""
    from selenium.webdriver.common.by import By
    driver.find_element(By.LINK_TEXT, panel).click()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        active = driver.find_element(By.CSS_SELECTOR, ".tab-pane.active")
        errors = [e.text for e in active.find_elements(By.CSS_SELECTOR, ".shiny-output-error")
                  if e.text.strip()]
        images = [i for i in active.find_elements(By.CSS_SELECTOR, ".shiny-plot-output img")
                  if (i.get_attribute("src") or "").startswith("data:image")]
        if errors:
            return len(images), " | ".join(errors)
        if images and not active.find_elements(By.CSS_SELECTOR, ".recalculating"):
            return len(images), ""
        time.sleep(0.5)
    return 0, f"no plot within {timeout} s"


@pytest.mark.browser
def test_planner_arena_pages_render_in_chromium(campaign_db, tmp_path):
    pytest.importorskip("plannerarena.app", reason="Planner Arena is the optional extra 'arena'")
    driver = _browser()
    port = _free_port()
    server = serve_arena(campaign_db, port)
    try:
        driver.get(f"http://127.0.0.1:{port}/")
        for panel, plots in (("Overall performance", 1), ("Progress", 2)):
            count, error = page_state(driver, panel)
            driver.save_screenshot(str(tmp_path / f"{panel.split()[0].lower()}.png"))
            assert not error, f"{panel}: {error}"
            assert count >= plots, f"{panel}: {count} plot image(s)"
    finally:
        driver.quit()
        server.terminate()
        server.wait(timeout=30)
