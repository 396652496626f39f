"""Campaign files, parallel execution, resume, executors and the `kinorrt bench` dispatch."""
import math
import sqlite3
import sys
import types
from pathlib import Path

import pytest

from kinorrt.bench import campaign as cmp
from kinorrt.bench.campaign import (CampaignError, expand, load_campaign, parse_campaign,
                              progress_rows, run_campaign, synthetic_run)
from kinorrt.cli.main import main
from kinorrt.bench.executors import ExecutorError, make_executor

ROOT = Path(__file__).resolve().parents[2]
BASE = {"planners": ["kino", "kinodynamic"], "seeds": {"start": 0, "count": 3},
        "problems": ["di2d"], "budgets": [{"nodes": 100}],
        "options": {"executor": "inline", "progress_interval": 0.0}}


def camp(**over):
    raw = {**BASE, **over}
    return parse_campaign(raw, text="x")


def keys(db):
    with sqlite3.connect(db) as conn:
        return [r[0] for r in conn.execute("SELECT run_key FROM runs")]


def test_expand_is_the_cross_product():
    c = camp(budgets=[{"nodes": 100}, {"time": 2, "nodes": 50}],
             problems=["di2d", {"problem": "di2d", "label": "di2d-b", "planner": {"step": 2}}])
    specs = expand(c)
    assert len(specs) == 2 * 3 * 2 * 2
    assert len({s.key for s in specs}) == len(specs)
    assert specs[0].key == "di2d/kino/0/nodes=100"
    assert {s.budget_label for s in specs} == {"nodes=100", "nodes=50,time=2"}
    assert {s.settings for s in specs} == {(), (("step", 2),)}
    assert c.seeds == (0, 1, 2) and c.seeds_label == "0..2"


def test_problem_major_order_and_a_cpu_clock_budget():
    c = camp(problems=["di2d", {"problem": "di2d", "label": "di2d-b"}],
             budgets=[{"time": 2, "clock": "cpu"}], options={"order": "problem"})
    specs = expand(c)
    assert [s.problem for s in specs] == ["di2d"] * 6 + ["di2d-b"] * 6
    assert [s.seed for s in specs[:6]] == [0, 0, 1, 1, 2, 2]
    assert specs[0].key == "di2d/kino/0/clock=cpu,time=2"
    assert {s.problem for s in expand(camp(problems=["di2d", {"problem": "di2d", "label": "b"}])
                                      )[:4]} == {"di2d", "b"}            # seed-major default


@pytest.mark.parametrize("over, match", [
    ({"planners": ["rrt"]}, r"planners: expected a non-empty list"),
    ({"seeds": [1, 1]}, r"seeds: duplicate"),
    ({"seeds": {"count": 0}}, r"seeds: expected integers"),
    ({"budgets": [{"nodez": 3}]}, r"budgets\[0\]: unknown key\(s\) \['nodez'\]"),
    ({"budgets": [{}]}, r"budgets\[0\]: Budget: give at least one"),
    ({"problems": [{"problem": "di2d", "planner": {"stepp": 1}}]},
     r"problems\[0\]\.planner: unknown key"),
    ({"problems": ["di2d", "di2d"]}, r"labels must be unique"),
    ({"problems": ["nowhere/x.toml"]}, r"problems\[0\]\.problem: no file"),
    ({"planners": ["ompl-sst"], "budgets": [{"nodes": 5}]}, r"stop on time only"),
    ({"options": {"workers": 0}}, r"options\.workers"),
    ({"options": {"executor": "ray"}}, r"options\.executor: expected one of"),
    ({"options": {"order": "planner"}}, r"options\.order: expected one of"),
    ({"budgets": [{"time": 1, "clock": "gpu"}]}, r"budgets\[0\]: Budget\.clock: expected"),
    ({"colour": 1}, r"campaign: unknown key\(s\) \['colour'\]"),
])
def test_bad_campaigns_name_the_field(over, match):
    with pytest.raises(CampaignError, match=match):
        camp(**over)


def test_bundled_campaigns_parse():
    names = ["tiny", "paper", "dynobench"]
    for name in names:
        c = load_campaign(ROOT / "campaigns" / f"{name}.toml")
        assert c.name == name and expand(c)
    paper = load_campaign(ROOT / "campaigns" / "paper.toml")
    assert len(paper.seeds) >= 10 and set(paper.planners) >= {
        "kino", "kinodynamic", "kino-delayed", "kinodynamic-delayed"}
    assert {p.model for p in paper.problems} >= {None, "quadrotor_10d_code"}


class Interrupt(BaseException):
    pass


def interrupting_run(after):
    calls = []

    def fn(spec):
        if len(calls) == after:
            raise Interrupt
        calls.append(spec.key)
        return synthetic_run(spec)
    return fn, calls


def test_resume_skips_finished_runs(tmp_path):
    c = camp()
    db = str(tmp_path / "r.db")
    fn, calls = interrupting_run(after=4)
    with pytest.raises(Interrupt):
        run_campaign(c, run_fn=fn, db_path=db, progress=False)
    assert sorted(keys(db)) == sorted(calls) and len(calls) == 4   # committed per run
    with pytest.raises(CampaignError, match="exists: pass --resume"):
        run_campaign(c, run_fn=synthetic_run, db_path=db, progress=False)
    fn2, calls2 = interrupting_run(after=10 ** 6)
    s = run_campaign(c, run_fn=fn2, db_path=db, resume=True, progress=False)
    assert (s.total, s.skipped, s.done) == (6, 4, 2)
    assert not set(calls) & set(calls2) and len(calls2) == 2
    assert sorted(keys(db)) == sorted(x.key for x in expand(c))
    s = run_campaign(c, run_fn=fn2, db_path=db, resume=True, progress=False)
    assert (s.skipped, s.done) == (6, 0) and len(calls2) == 2      # nothing redone
    s = run_campaign(c, run_fn=synthetic_run, db_path=db, overwrite=True, progress=False)
    assert (s.skipped, s.done) == (0, 6) and len(keys(db)) == 6


def test_process_pool_matches_inline(tmp_path):
    c = camp()
    a, b = str(tmp_path / "inline.db"), str(tmp_path / "pool.db")
    run_campaign(c, run_fn=synthetic_run, db_path=a, progress=False)
    s = run_campaign(c, run_fn=synthetic_run, db_path=b, executor="local", workers=2,
                     progress=False)
    assert s.done == 6 and s.crashed == 0
    q = "SELECT run_key, cost, graph_states FROM runs ORDER BY run_key"
    with sqlite3.connect(a) as ca, sqlite3.connect(b) as cb:
        assert ca.execute(q).fetchall() == cb.execute(q).fetchall()


def test_crashes_are_recorded_not_swallowed(tmp_path, monkeypatch):
    c = camp(seeds=[0])

    def boom(spec):
        raise RuntimeError("steering exploded")
    from kinorrt.bench import run as campaign_run
    monkeypatch.setattr(campaign_run, "load_run_problem", boom)   # where run_planner looks
    s = run_campaign(c, run_fn=cmp.run_planner, db_path=str(tmp_path / "c.db"), progress=False)
    assert s.crashed == 2 and "steering exploded" in s.first_error
    with sqlite3.connect(tmp_path / "c.db") as conn:
        rows = conn.execute("SELECT status, solved, error FROM runs").fetchall()
    assert all(r[0] == 7 and r[1] == 0 and "RuntimeError: steering exploded" in r[2]
               for r in rows)
    monkeypatch.undo()
    s = run_campaign(c, run_fn=synthetic_run, db_path=str(tmp_path / "c.db"), resume=True,
                     progress=False)
    assert (s.skipped, s.done) == (2, 0)                   # crashed runs count as finished
    s = run_campaign(c, run_fn=synthetic_run, db_path=str(tmp_path / "c.db"), resume=True,
                     retry_crashed=True, progress=False)
    assert (s.skipped, s.done, s.crashed) == (0, 2, 0)
    with sqlite3.connect(tmp_path / "c.db") as conn:
        assert conn.execute("SELECT COUNT(*), SUM(status = 6) FROM runs").fetchone() == (2, 2)
        assert conn.execute("SELECT COUNT(*) FROM progress WHERE runid NOT IN "
                            "(SELECT id FROM runs)").fetchone() == (0,)   # cascade


def test_executor_errors(tmp_path):
    with pytest.raises(ExecutorError, match="unknown executor 'ray'"):
        make_executor("ray", 1)
    with make_executor("local", 1) as ex:
        with pytest.raises(ExecutorError, match="failed in a worker"):
            list(ex.imap_unordered(int, ["not a number"]))


def test_progress_rows_on_a_regular_grid():
    rows = progress_rows([(0.1, 10, 9.0), (0.3, 30, 7.0)], elapsed=0.45, nodes=45,
                         iterations=50, interval=0.2)
    assert [r[0] for r in rows] == [0.0, 0.2, 0.4]          # k * interval, like OMPL's thread
    assert [r[1] for r in rows] == [float("inf"), 9.0, 7.0]  # exact step function of history
    assert [r[2] for r in rows] == [1, 20, 40]               # interpolated between events
    assert all(r[3] is None for r in rows)
    sampled = progress_rows([(0.1, 10, 9.0)], elapsed=0.5, nodes=50, iterations=60,
                            interval=0.2, samples=[(0.05, 9.5, 5, 6), (0.21, 9.0, 21, 25),
                                                   (0.23, 9.0, 23, 27), (0.41, 9.0, 41, 45)])
    assert [r[:4] for r in sampled] == [(0.0, float("inf"), 1, None), (0.21, 9.0, 21, 25),
                                        (0.41, 9.0, 41, 45)]   # the first in each bin
    short = progress_rows([(0.01, 3, 4.0)], elapsed=0.03, nodes=5, iterations=7, interval=0.2)
    assert short == ((0.0, float("inf"), 1, None), (0.03, 4.0, 5, 7))   # shorter than a step
    every = progress_rows([(0.1, 10, 9.0), (0.3, 30, 7.0)], elapsed=0.45, nodes=45,
                          iterations=50, interval=0)
    assert [r[0] for r in every] == [0.0, 0.1, 0.3, 0.45] and every[-1][2:] == (45, 50)


def test_cli_runs_a_campaign_dry(tmp_path, capsys):
    db = tmp_path / "tiny.db"
    argv = ["bench", str(ROOT / "campaigns" / "tiny.toml"), "--dry-run", "--executor",
            "inline", "--db", str(db), "--no-progress"]
    assert main(argv) == 0
    assert "4 runs done, 0 already" in capsys.readouterr().out
    assert main(argv) == 2                                  # exists, no --resume
    assert "pass --resume" in capsys.readouterr().err
    assert main(argv + ["--resume"]) == 0
    assert "0 runs done, 4 already" in capsys.readouterr().out
    assert db.with_suffix(".csv").is_file()


def test_cli_dispatches_micro_benchmarks(monkeypatch):
    seen = {}
    mod = types.ModuleType("kinorrt.bench.steer")
    mod.add_arguments = lambda p: p.add_argument("--pairs", type=int, default=1)
    mod.run = lambda args: seen.setdefault("pairs", args.pairs) and 0
    monkeypatch.setitem(sys.modules, "kinorrt.bench.steer", mod)
    assert main(["bench", "steer", "--pairs", "7"]) == 0
    assert seen == {"pairs": 7}
    assert main(["bench", "missing.toml"]) == 2


@pytest.mark.cluster
def test_dask_local_cluster(tmp_path):
    pytest.importorskip("distributed", reason="the optional extra 'cluster' (dask) is not "
                                              "installed: pip install -e '.[cluster]'")
    c = camp()
    s = run_campaign(c, run_fn=synthetic_run, db_path=str(tmp_path / "dask.db"),
                     executor="dask", workers=2, progress=False)
    assert (s.done, s.crashed) == (6, 0)
    assert sorted(keys(tmp_path / "dask.db")) == sorted(x.key for x in expand(c))
    with make_executor("dask", 2) as ex:
        assert len(ex.client.scheduler_info()["workers"]) == 2
        got = sorted(r for _, r in ex.imap_unordered(abs, [-1, -2, 3]))
    assert got == [1, 2, 3]


def test_report_tables_ratios_and_figures(tmp_path):
    from kinorrt.bench import report as rep
    c = camp(planners=["kinodynamic", "kino", "kinodynamic-delayed", "kino-delayed"],
             seeds=[0, 1, 2, 3], budgets=[{"nodes": 4000}],
             options={"executor": "inline", "progress_interval": 0.0,
                      "planner_prefix": "control_"})
    db = str(tmp_path / "rep.db")
    run_campaign(c, run_fn=synthetic_run, db_path=db, progress=False)
    runs = rep.load(db)
    assert len(runs) == 16 and {r.planner for r in runs} == set(c.planners)  # prefix stripped
    r = runs[0]
    # synthetic runs grow 20000 nodes/s (40000 delayed): time at n nodes is n / rate
    rate = 40000.0 if r.planner.endswith("delayed") else 20000.0
    assert r.time_at_nodes(2000) == pytest.approx(2000 / rate)
    assert math.isnan(r.time_at_nodes(10 ** 6))
    assert all(a >= b for a, b in zip(r.cost, r.cost[1:]))
    groups = rep.group(runs)
    lines = rep.headline(groups)
    delayed = [ln for ln in lines if "faster per node" in ln]
    assert len(delayed) == 2 and all("**2x faster per node**" in ln for ln in delayed)
    sooner = [ln for ln in lines if "sooner" in ln]
    assert len(sooner) == 1 and "4000 nodes" in sooner[0] and "4/4 seeds" in sooner[0]
    table = rep.paper_table(groups)
    assert sum("| di2d | Kino-RRT* |" in ln for ln in table) == 4     # first, 400, 2000, 4000
    assert any("| 2000 | 2.38 |" in ln for ln in table)
    text = rep.report(db, str(tmp_path / "out"))
    pngs = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert any(p.startswith("fig5_9_cost_time_di2d") for p in pngs)
    assert any(p.startswith("fig8_12_delayed_di2d") for p in pngs)
    assert any(p.startswith("cost_nodes_di2d") for p in pngs)
    assert "## Against the paper" in text and (tmp_path / "out" / "report.md").is_file()
    assert main(["bench", "report", db, "--out", str(tmp_path / "o2"), "--no-plots"]) == 0
    rows = (tmp_path / "o2" / "report.md").read_text().count("| di2d |")
    assert rows == 8 + 4 + 4                    # paper table, all planners, cost at times


def test_report_names_the_cpu_clock(tmp_path):
    from kinorrt.bench import report as rep
    assert rep.time_label("clock=cpu,time=30") == "CPU time (s)"
    assert rep.time_label("time=30") == "time (s)"
    c = camp(planners=["kino", "kino-informed"], seeds=[0, 1],
             budgets=[{"time": 2.0, "clock": "cpu"}])
    db = str(tmp_path / "cpu.db")
    run_campaign(c, run_fn=synthetic_run, db_path=db, progress=False)
    table = rep.anytime_table(rep.group(rep.load(db)))
    assert table[0].startswith("| problem | budget | planner |")
    assert any("| di2d | clock=cpu,time=2 | Kino-RRT* converging (kino-informed) |" in ln
               for ln in table)


def test_quantiles_are_inf_safe():
    from kinorrt.bench.report import quantiles
    q25, q50, q75 = quantiles([1.0, 2.0, float("inf"), float("inf")])
    assert (q25, q50, q75) == (1.0, 2.0, float("inf"))
    assert quantiles([[1.0, float("inf")], [3.0, float("inf")]], axis=0)[1].tolist() == \
        [1.0, float("inf")]


def test_tiny_campaign_with_the_real_planner(tmp_path):
    """End to end: load problem + model, make_planner, solve(budget), record, CSV."""
    c = load_campaign(ROOT / "campaigns" / "tiny.toml")
    db = tmp_path / "tiny.db"
    s = run_campaign(c, executor="inline", db_path=str(db), progress=False)
    assert (s.done, s.crashed) == (4, 0), s.first_error
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT status, solved, cost, best_cost, graph_states, iterations, "
                            "solution_duration, seed FROM runs ORDER BY run_key").fetchall()
        settings = conn.execute("SELECT settings FROM plannerConfigs").fetchall()
        prog = conn.execute("SELECT runid, nodes, best_cost FROM progress ORDER BY runid, "
                            "time").fetchall()
    for status, solved, cost, best, nodes, its, dur, seed in rows:
        assert status in (4, 6) and bool(solved) == (status == 6)
        assert nodes == 60 and its >= 59 and seed in (0, 1)      # the node budget
        if solved:
            assert 0 < dur < cost == best
    assert all('"step": 4.0' in t and "budget" not in t for (t,) in settings)
    ends = {}
    for rid, n, _ in prog:
        ends[rid] = n
    assert ends and all(1 <= n <= 60 for n in ends.values())
    with sqlite3.connect(db) as conn:
        times = conn.execute("SELECT r.id, r.time, GROUP_CONCAT(p.time) FROM runs r JOIN "
                             "progress p ON p.runid = r.id GROUP BY r.id").fetchall()
        memory = [m for (m,) in conn.execute("SELECT memory FROM runs")]
        mode = conn.execute("PRAGMA journal_mode").fetchone()[0]
    for _, elapsed, ts in times:                   # one row per 0.05 s bin (a run shorter
        ts = sorted(float(t) for t in ts.split(","))   # than a bin: 0 and its end)
        bins = [int(t // 0.05) for t in ts]
        assert ts[0] == 0 and (bins == sorted(set(bins)) or ts == pytest.approx([0, elapsed]))
    assert mode == "delete" and all(0 < m < 4096 for m in memory)


def test_tree_snapshots_rerun_the_first_seed(tmp_path, monkeypatch):
    from kinorrt.bench import report as rep
    monkeypatch.setattr(rep, "PAPER", {"di2d": {p: [(0, 0, 0), (40, 0, 0), (80, 0, 0)]
                                                for p in ("kinodynamic", "kino")}})
    c = camp(seeds=[5], budgets=[{"nodes": 80}])
    out = rep.tree_snapshots("unused.db", str(tmp_path), campaign=c)
    assert [Path(p).name for p in out] == ["trees_di2d_kinodynamic.png", "trees_di2d_kino.png"]
    assert all(Path(p).stat().st_size > 10_000 for p in out)


def test_grow_in_stages_gives_the_states_of_one_run(di2d):
    """Stages of a staged run are the tree as one uninterrupted run had it: the last stage
    equals a single run to the same size, and every earlier stage is a prefix of it."""
    import numpy as np

    from kinorrt.bench import report as rep
    from kinorrt.planners.core import make_planner
    from kinorrt.settings import Budget
    problem, model = di2d
    for name in ("kino", "kinodynamic"):
        stages = rep.grow_in_stages(make_planner(name, model, problem,
                                                 np.random.default_rng(4)), [150, 60, 300])
        assert [s.nodes for s in stages] == [60, 150, 300]
        one = make_planner(name, model, problem, np.random.default_rng(4)).solve(
            Budget(nodes=300))
        np.testing.assert_array_equal(stages[-1].tree_states, one.tree_states)
        np.testing.assert_array_equal(stages[-1].tree_parents, one.tree_parents)
        assert stages[-1].cost == one.cost
        for s in stages[:-1]:
            np.testing.assert_array_equal(s.tree_states, one.tree_states[:s.nodes])
        assert [s.cost for s in stages] == sorted((s.cost for s in stages), reverse=True)
        # the first solution found one node at a time is the one of the uninterrupted run
        grower = make_planner(name, model, problem, np.random.default_rng(4))
        first = rep.first_solution(grower, 300)
        n_first = next(n for _, n, c in one.history if np.isfinite(c))
        assert first.solved and first.nodes == n_first
        np.testing.assert_array_equal(first.tree_states, one.tree_states[:n_first])
        last = rep.grow_in_stages(grower, [300])[-1]
        np.testing.assert_array_equal(last.tree_parents, one.tree_parents)


def test_campaign_problem_and_settings_tables_share_one_checker():
    """Unknown and missing keys read the same in campaign files, problem files and planner
    settings (one helper, kinorrt.errors.checked_table), each with its own error class."""
    from kinorrt.errors import ProblemError, SettingsError
    from kinorrt.problem.parse import table
    from kinorrt.settings import PlannerSettings
    with pytest.raises(CampaignError, match=r"^seeds: unknown key\(s\) \['x'\]; known: "
                                            r"\['count', 'start'\]$"):
        cmp._table({"count": 1, "x": 2}, "seeds", {"start", "count"}, ("count",))
    with pytest.raises(CampaignError, match=r"^seeds\.count: required key is missing$"):
        cmp._table({}, "seeds", {"start", "count"}, ("count",))
    with pytest.raises(ProblemError, match=r"^goal\.state: required key is missing$"):
        table({}, "goal", {"state"}, ("state",))
    with pytest.raises(SettingsError, match=r"^planner: unknown key\(s\) \['stepp'\]"):
        PlannerSettings.from_dict({"stepp": 1})
    with pytest.raises(CampaignError, match="expected a table"):
        parse_campaign({"planners": ["kino"], "seeds": [0], "problems": ["di2d"],
                        "budgets": [{"nodes": 10}], "options": 3})


def test_issue10_campaign_lists_the_non_nilpotent_problems():
    """campaigns/issue10.toml loads, its problems exist, and it expands to 3 x 2 x 5 runs."""
    c = load_campaign(ROOT / "campaigns" / "issue10.toml")
    cmp.check_problems(c)
    assert [p.label for p in c.problems] == ["cartpole", "spring_mass", "cw_rendezvous"]
    assert len(expand(c)) == 3 * 2 * 5


@pytest.mark.parametrize("path", sorted(p.name for p in (ROOT / "campaigns").glob("*.toml")
                                        if p.name != "di2d_routes.toml"))   # a refine file
def test_every_bundled_campaign_loads_and_its_problems_exist(path):
    """Each committed campaign file parses and names problems that load (their worlds, models
    and the Dynobench instances), so its documented command runs as written."""
    text = (ROOT / "campaigns" / path).read_text()
    if "../shared/" in text and not (ROOT.parent / "shared").is_dir():
        pytest.skip("names ../shared's Dynobench files, absent beside this checkout")
    c = load_campaign(ROOT / "campaigns" / path)
    cmp.check_problems(c)
    assert expand(c)
