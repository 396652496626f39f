"""Figures and tables from a campaign database (`kinorrt bench report DB --out DIR`).

- cost vs time: median and interquartile band over seeds, per problem and planner (the
  paper's Figures 5 and 9: Kinodynamic RRT* vs Kino-RRT*; Figures 8 and 12: each planner vs
  its delayed variant), and cost vs nodes;
- a table against the paper's numbers (Zheng & Tsiotras, section V: nodes, time, best cost);
- the headline ratios: how much sooner Kino-RRT* reaches the cost Kinodynamic RRT* has at its
  last checkpoint (4000 nodes DI, 2000 quadrotor; paper: over 50x on the DI), and how much
  faster per node the delayed variants grow (paper: 3x DI, 2x quadrotor);
- a per-planner summary (success, both costs: ours = time + control energy, Dynobench's =
  time only, OMPL peers' clipped solutions);
- with ``--trees``: tree snapshots at the first solution and the paper's node counts
  (Figures 3, 4, 10, 11), by re-running the campaign's first seed of Kinodynamic RRT* and
  Kino-RRT* under the problem's node budget (deterministic per seed, so the same tree).

Statistics over seeds treat a run without a solution yet as cost +inf, and use order
statistics (no interpolation), so "median" is a real run's value and inf where half the
runs have no solution.
"""
from __future__ import annotations

import argparse
import math
import os
import sqlite3
import tomllib
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from kinorrt.bench.campaign import RunSpec, load_run_problem, parse_campaign
from kinorrt.bench.ompl_db import iter_runs, read_progress
from kinorrt.errors import CampaignError
from kinorrt.planners import make_planner
from kinorrt.settings import Budget
from kinorrt.steering.model import load_model

# Zheng & Tsiotras, section V (MATLAB, i5-8250U): problem -> planner -> [(nodes, time s, best cost)];
# the first row of each is the first solution.
PAPER = {
    "di2d": {"kinodynamic": [(94, 0.053, 86.76), (400, 0.22, 47.56), (2000, 2.38, 27.99),
                             (4000, 8.17, 25.72)],
             "kino": [(85, 0.015, 37.46), (400, 0.14, 25.97), (2000, 2.12, 18.72),
                      (4000, 7.64, 16.42)]},
    "quadrotor": {"kinodynamic": [(159, 0.147, 58.10), (400, 0.48, 30.92), (1000, 1.92, 24.84),
                                  (2000, 6.18, 24.61)],
                  "kino": [(133, 0.19, 20.31), (400, 0.84, 19.13), (1000, 3.72, 15.56),
                           (2000, 11.35, 15.52)]},
}
PAPER_CLAIMS = {"di2d": {"sooner": 50.0, "delayed": 3.0}, "quadrotor": {"sooner": None,
                                                                         "delayed": 2.0}}
LABELS = {"kinodynamic": "Kinodynamic RRT*", "kino": "Kino-RRT*",
          "kinodynamic-delayed": "Kinodynamic RRT* with delay", "kino-delayed": "KinoD-RRT*",
          "ompl-sst": "OMPL control SST (Python bindings)",
          "ompl-rrt": "OMPL control RRT (Python bindings)",
          "ompl-cpp-sst": "OMPL control SST (C++)", "ompl-cpp-rrt": "OMPL control RRT (C++)",
          "kino-informed": "Kino-RRT* converging (kino-informed)"}
PREFIXES = ("control_", "geometric_")


def planner_key(name: str) -> str:
    for p in PREFIXES:
        if name.startswith(p):
            return name[len(p):]
    return name


@dataclass
class Run:
    problem: str
    budget: str
    planner: str
    seed: int
    row: dict
    t: np.ndarray        # progress times
    cost: np.ndarray     # best cost (inf: none yet)
    nodes: np.ndarray

    def cost_at_time(self, ts):
        i = np.searchsorted(self.t, ts, side="right") - 1
        return np.where(i >= 0, self.cost[np.maximum(i, 0)], math.inf)

    def cost_at_nodes(self, ns):
        i = np.searchsorted(self.nodes, ns, side="right") - 1
        out = np.where(i >= 0, self.cost[np.maximum(i, 0)], math.inf)
        return np.where(np.asarray(ns) <= self.nodes[-1], out, np.nan)

    def time_at_nodes(self, n):
        """Elapsed seconds when the tree first had n nodes (linear between samples)."""
        if n > self.nodes[-1]:
            return math.nan
        return float(np.interp(n, self.nodes, self.t))

    def time_to_cost(self, c):
        hit = np.flatnonzero(self.cost <= c)
        return float(self.t[hit[0]]) if hit.size else math.inf

    def first_solution(self):
        hit = np.flatnonzero(np.isfinite(self.cost))
        if not hit.size:
            return None
        i = hit[0]
        return int(self.nodes[i]), float(self.t[i]), float(self.cost[i])


def load(db_path: str) -> list[Run]:
    conn = sqlite3.connect(db_path)
    try:
        runs = []
        for r in list(iter_runs(conn)):
            prog = read_progress(conn, r["id"])
            if not prog:
                continue
            t = np.array([p[0] for p in prog], float)
            c = np.array([math.inf if p[1] is None else p[1] for p in prog], float)
            n = np.array([p[2] if p[2] is not None else 0 for p in prog], float)
            c = np.minimum.accumulate(c)
            n = np.maximum.accumulate(n)
            runs.append(Run(r["problem"], r["budget"], planner_key(r["planner"]), r["seed"],
                            dict(r), t, c, n))
        return runs
    finally:
        conn.close()


def quantiles(values, axis=0):
    """(q25, median, q75) without interpolation (inf-safe)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return (np.nan,) * 3
    return tuple(np.quantile(v, q, axis=axis, method="inverted_cdf") for q in (0.25, 0.5, 0.75))


def median(values) -> float:
    v = [x for x in values if not (isinstance(x, float) and math.isnan(x))]
    return float(quantiles(v)[1]) if v else math.nan


def group(runs):
    out = defaultdict(list)
    for r in runs:
        out[(r.problem, r.budget, r.planner)].append(r)
    return out


def _fmt(x, digits=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "none"
    return f"{x:.{digits}g}"


def paper_key(problem: str) -> str | None:
    """Which paper setup a campaign problem corresponds to (labels like 'quadrotor-code')."""
    for k in PAPER:
        if problem == k or problem.startswith(k + "-"):
            return k
    return None


def paper_table(groups) -> list[str]:
    lines = ["| problem | planner | nodes | time (s) paper | time (s) here, median [IQR] | "
             "best cost paper | best cost here, median [IQR] | solved |",
             "|---|---|---|---|---|---|---|---|"]
    for (problem, budget, planner), runs in sorted(groups.items()):
        pk = paper_key(problem)
        if pk is None or planner not in PAPER[pk]:
            continue
        rows = PAPER[pk][planner]
        firsts = [r.first_solution() for r in runs]
        ok = [f for f in firsts if f]
        solved = f"{len(ok)}/{len(runs)}"
        if ok:
            qn, qt, qc = (quantiles([f[i] for f in ok]) for i in range(3))
            lines.append(f"| {problem} | {LABELS[planner]} | first: {rows[0][0]} / {_fmt(qn[1])}"
                         f" | {rows[0][1]} | {_fmt(qt[1])} [{_fmt(qt[0])}, {_fmt(qt[2])}] | "
                         f"{rows[0][2]} | {_fmt(qc[1], 4)} [{_fmt(qc[0], 4)}, {_fmt(qc[2], 4)}]"
                         f" | {solved} |")
        for n, pt, pc in rows[1:]:
            ts = [r.time_at_nodes(n) for r in runs]
            cs = [float(r.cost_at_nodes([n])[0]) for r in runs]
            reached = [c for c in cs if not math.isnan(c)]
            qt = quantiles([t for t in ts if not math.isnan(t)])
            qc = quantiles(reached)
            lines.append(f"| {problem} | {LABELS[planner]} | {n} | {pt} | {_fmt(qt[1])} "
                         f"[{_fmt(qt[0])}, {_fmt(qt[2])}] | {pc} | {_fmt(qc[1], 4)} "
                         f"[{_fmt(qc[0], 4)}, {_fmt(qc[2], 4)}] | {len(reached)}/{len(runs)} "
                         f"reached |")
    return lines


def headline(groups) -> list[str]:
    out = []
    problems = sorted({(p, b) for p, b, _ in groups})
    for problem, budget in problems:
        pk = paper_key(problem)
        g = {pl: groups[(problem, budget, pl)] for (p, b, pl) in groups
             if (p, b) == (problem, budget)}
        if "kinodynamic" in g and "kino" in g:
            n_last = PAPER[pk]["kinodynamic"][-1][0] if pk else \
                int(min(r.nodes[-1] for r in g["kinodynamic"]))
            c_base = median([float(r.cost_at_nodes([n_last])[0]) for r in g["kinodynamic"]])
            t_base = median([r.time_at_nodes(n_last) for r in g["kinodynamic"]])
            t_kino = [r.time_to_cost(c_base) for r in g["kino"]]
            tk = median(t_kino)
            ratio = t_base / tk if tk and math.isfinite(tk) and tk > 0 else math.nan
            claim = PAPER_CLAIMS.get(pk, {}).get("sooner")
            out.append(f"- {problem}: Kinodynamic RRT* has median best cost {_fmt(c_base, 4)} "
                       f"at {n_last} nodes, after {_fmt(t_base)} s; Kino-RRT* reaches that cost"
                       f" after {_fmt(tk)} s (median; {sum(math.isfinite(t) for t in t_kino)}/"
                       f"{len(t_kino)} seeds reach it): **{_fmt(ratio)}x sooner**"
                       + (f" (paper: over {claim:g}x)." if claim else "."))
        for base in ("kinodynamic", "kino"):
            d = f"{base}-delayed"
            if base in g and d in g:
                n = int(min(min(r.nodes[-1] for r in g[base]), min(r.nodes[-1] for r in g[d])))
                tb = median([r.time_at_nodes(n) for r in g[base]])
                td = median([r.time_at_nodes(n) for r in g[d]])
                cb = median([float(r.cost_at_nodes([n])[0]) for r in g[base]])
                cd = median([float(r.cost_at_nodes([n])[0]) for r in g[d]])
                claim = PAPER_CLAIMS.get(pk, {}).get("delayed")
                out.append(f"- {problem}: to {n} nodes {LABELS[d]} takes {_fmt(td)} s vs "
                           f"{_fmt(tb)} s: **{_fmt(tb / td if td else math.nan)}x faster per "
                           f"node**; best cost there {_fmt(cd, 4)} vs {_fmt(cb, 4)}"
                           + (f" (paper: {claim:g}x, similar cost)." if claim else "."))
    return out


def summary_table(groups) -> list[str]:
    lines = ["| problem | budget | planner | solved | cost (time + energy), median [IQR] | "
             "time cost (duration), median | run time (s), median | nodes, median | "
             "clipped solutions |", "|---|---|---|---|---|---|---|---|---|"]
    for (problem, budget, planner), runs in sorted(groups.items()):
        solved = [r for r in runs if r.row.get("solved")]
        q = quantiles([r.row["cost"] if r.row.get("solved") and r.row["cost"] is not None
                       else math.inf for r in runs])
        tc = median([r.row["time_cost"] for r in solved if r.row.get("time_cost") is not None])
        clipped = "-"
        if planner.startswith("ompl-cpp"):     # clipped candidates are dropped, not scored
            bad = sum(int(r.row.get("solutions_clipped") or 0) for r in runs)
            seen = sum(int(r.row.get("solutions_checked") or 0) for r in runs)
            clipped = f"{bad}/{seen} candidates dropped"
        elif "correct_solution" in runs[0].row and planner.startswith("ompl"):
            clipped = f"{sum(1 for r in solved if r.row.get('correct_solution') == 0)}/" \
                      f"{len(solved)}"
        lines.append(f"| {problem} | {budget} | {LABELS.get(planner, planner)} | "
                     f"{len(solved)}/{len(runs)} | {_fmt(q[1], 4)} [{_fmt(q[0], 4)}, "
                     f"{_fmt(q[2], 4)}] | {_fmt(tc, 4)} | "
                     f"{_fmt(median([r.row['time'] for r in runs]))} | "
                     f"{_fmt(median([r.row['graph_states'] or 0 for r in runs]), 7)} | {clipped} |")
    return lines


ANYTIME_TIMES = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)


def time_label(budget: str) -> str:
    """What a group's times count: CPU seconds for a budget on the CPU clock
    (``clock=cpu`` in its label, `kinorrt.settings.Budget.clock`), else wall seconds."""
    return "CPU time (s)" if "clock=cpu" in budget.split(",") else "time (s)"


def anytime_table(groups, times=ANYTIME_TIMES) -> list[str]:
    """Best cost at fixed times of the runs' clock (wall, or CPU for budgets with clock=cpu:
    the budget column says; median [IQR] over seeds; a seed without a solution by then counts
    as inf), with the seeds solved by then, for every problem and planner."""
    tmax = max((r.t[-1] for runs in groups.values() for r in runs), default=0.0)
    ts = [t for t in times if t <= tmax * 1.05] or [tmax]
    head = "| problem | budget | planner | " + " | ".join(f"{t:g} s" for t in ts) + " |"
    lines = [head, "|---|---|---|" + "---|" * len(ts)]
    for (problem, budget, planner), runs in sorted(groups.items()):
        cells = []
        for t in ts:
            vals = [float(r.cost_at_time(t)) for r in runs]
            solved = sum(math.isfinite(v) for v in vals)
            q = quantiles(vals)
            cells.append(f"{_fmt(q[1], 4)} [{_fmt(q[0], 4)}, {_fmt(q[2], 4)}] ({solved}/"
                         f"{len(runs)})" if solved else f"- (0/{len(runs)})")
        lines.append(f"| {problem} | {budget} | {LABELS.get(planner, planner)} | "
                     + " | ".join(cells) + " |")
    return lines


def _style(ax, xlabel: str, title: str) -> None:
    """Log-x best-cost axes as every report figure draws them."""
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("best cost")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def _band(ax, x, runs_values, label, style="-"):
    q25, q50, q75 = quantiles(runs_values, axis=0)
    line, = ax.plot(x, np.where(np.isfinite(q50), q50, np.nan), style, label=label)
    ax.fill_between(x, np.where(np.isfinite(q25), q25, np.nan),
                    np.where(np.isfinite(q75), q75, np.nan), color=line.get_color(), alpha=0.2,
                    linewidth=0)


def figures(groups, out_dir: str) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    written = []
    by_problem = defaultdict(dict)
    for (problem, budget, planner), runs in groups.items():
        by_problem[(problem, budget)][planner] = runs

    def time_grid(sets):
        tmax = max(r.t[-1] for rs in sets for r in rs)
        tmin = min([r.t[r.t > 0].min() for rs in sets for r in rs if (r.t > 0).any()]
                   or [tmax / 1e3])
        return np.geomspace(max(tmin, tmax * 1e-4), tmax, 300)

    def save(fig, name):
        path = os.path.join(out_dir, name)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)

    for (problem, budget), g in sorted(by_problem.items()):
        tag = f"{problem}_{budget}".replace("=", "").replace(",", "_").replace(".", "p")
        panels = [("cost_time", [[p for p in g]])]
        if "kino" in g and "kinodynamic" in g:
            panels.append(("fig5_9_cost_time", [["kinodynamic", "kino"]]))
        pairs = [[b, f"{b}-delayed"] for b in ("kinodynamic", "kino")
                 if b in g and f"{b}-delayed" in g]
        if pairs:
            panels.append(("fig8_12_delayed", pairs))
        for name, sets in panels:
            fig, axes = plt.subplots(1, len(sets), figsize=(5.5 * len(sets), 4), squeeze=False)
            for ax, planners in zip(axes[0], sets):
                ts = time_grid([g[p] for p in planners])
                for p in sorted(planners, key=lambda p: p.endswith("delayed")):
                    _band(ax, ts, [r.cost_at_time(ts) for r in g[p]],
                          f"{LABELS.get(p, p)} (n={len(g[p])})",
                          "--" if p.endswith("delayed") else "-")
                _style(ax, time_label(budget), f"{problem}, {budget}: median, IQR over seeds")
            save(fig, f"{name}_{tag}.png")
        if any(p.startswith("ompl-cpp") for p in g):
            fig, ax = plt.subplots(figsize=(6, 4.2))
            ts = time_grid(list(g.values()))
            ax.set_xscale("log")
            for p in sorted(g):
                _band(ax, ts, [r.cost_at_time(ts) for r in g[p]],
                      f"{LABELS.get(p, p)} (n={len(g[p])})",
                      "--" if p.startswith("ompl") else "-")
            _style(ax, time_label(budget)[:-1] + ", log)", f"{problem}, {budget}: median, IQR")
            save(fig, f"anytime_{tag}.png")
        fig, ax = plt.subplots(figsize=(5.5, 4))
        nmax = int(max(r.nodes[-1] for rs in g.values() for r in rs))
        ns = np.unique(np.geomspace(1, max(nmax, 2), 300).astype(int))
        for p, runs in sorted(g.items()):
            vals = np.array([r.cost_at_nodes(ns) for r in runs])
            vals = np.where(np.isnan(vals), np.inf, vals)     # past a run's end: unknown
            keep = (np.isfinite(vals) | np.isinf(vals)).all(0)
            _band(ax, ns[keep], vals[:, keep], LABELS.get(p, p),
                  "--" if p.endswith("delayed") else "-")
        _style(ax, "nodes", f"{problem}, {budget}: cost vs nodes")
        save(fig, f"cost_nodes_{tag}.png")
    panels = [(k, g) for k, g in sorted(by_problem.items())
              if any(p.startswith("ompl-cpp") for p in g)]
    if len(panels) > 1:                      # every problem side by side, shared legend
        cols = min(3, len(panels))
        rows = -(-len(panels) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.8 * rows), squeeze=False)
        for ax, ((problem, budget), g) in zip(axes.flat, panels):
            ts = time_grid(list(g.values()))
            ax.set_xscale("log")
            ax.set_yscale("log")
            for p in sorted(g):
                _band(ax, ts, [r.cost_at_time(ts) for r in g[p]], LABELS.get(p, p),
                      "--" if p.startswith("ompl") else "-")
            _style(ax, time_label(budget)[:-1] + ", log)", f"{problem}, {budget}")
            ax.set_ylabel("best cost (log)")
            if ax is not axes.flat[0] and ax.get_legend():
                ax.get_legend().remove()
        for ax in list(axes.flat)[len(panels):]:
            ax.set_visible(False)
        save(fig, "anytime_panels.png")
    return written


def grow_in_stages(planner, counts) -> list:
    """Grow one planner's tree to each node count in turn (solve continues the same tree)
    and return the Result of every stage: the trees of one run as they were."""
    return [planner.solve(Budget(nodes=int(k))) for k in sorted(set(counts))]


def first_solution(planner, limit: int):
    """Grow the planner's tree one node at a time until it has a solution (at most limit
    nodes): that stage's Result, or None. The planner can then keep growing."""
    for n in range(planner.tree.n + 1, limit + 1):
        stage = planner.solve(Budget(nodes=n))
        if stage.solved:
            return stage
    return None


def tree_snapshots(db_path: str, out_dir: str, campaign=None) -> list[str]:
    """Figures 3, 4, 10, 11: re-run seed 0 of kinodynamic / kino with a node budget and draw
    the tree at the first solution and the paper's node counts. campaign: a Campaign, else
    the one stored in experiments.setup (problem names resolve from the current directory)."""
    from kinorrt.io.plot import plot_tree_snapshots     # matplotlib: only the figures need it
    if campaign is None:
        conn = sqlite3.connect(db_path)
        try:
            setup = conn.execute("SELECT setup FROM experiments LIMIT 1").fetchone()[0]
        finally:
            conn.close()
        campaign = parse_campaign(tomllib.loads(setup))
    written = []
    for entry in campaign.problems:
        pk = paper_key(entry.label)
        if pk is None:
            continue
        for planner in ("kinodynamic", "kino"):
            if planner not in campaign.planners:
                continue
            rows = PAPER[pk][planner]
            budget = {"nodes": rows[-1][0]}
            seed = campaign.seeds[0]
            spec = RunSpec(campaign.name, entry.label, entry.ref, entry.model, entry.settings,
                           planner, seed, tuple(budget.items()))
            problem = load_run_problem(spec)
            model = load_model(problem.model)
            grower = make_planner(planner, model, problem, np.random.default_rng(seed))
            first = first_solution(grower, budget["nodes"])
            stages = ([first] if first else []) + grow_in_stages(
                grower, [r[0] for r in rows[1:] if not first or r[0] > first.nodes])
            path = os.path.join(out_dir, f"trees_{entry.label}_{planner}.png")
            plot_tree_snapshots(path, stages, problem, model=model,
                                title=f"{entry.label}: {LABELS[planner]}, seed {seed} "
                                      f"(paper: {', '.join(str(r[0]) for r in rows)} nodes)")
            written.append(path)
    return written


def machine(db_path: str) -> str:
    conn = sqlite3.connect(db_path)
    try:
        row = conn.execute("SELECT version, hostname, cpuinfo, MIN(date), SUM(totaltime) "
                           "FROM experiments").fetchone()
    finally:
        conn.close()
    return f"{row[0]}; {row[2]}; started {row[3]}; {_fmt(row[4], 4)} s of runs"


def report(db_path: str, out_dir: str, plots: bool = True, command: str = "",
           trees: bool = False) -> str:
    """Write report.md (+ PNG figures) into out_dir; returns the markdown."""
    os.makedirs(out_dir, exist_ok=True)
    runs = load(db_path)
    groups = group(runs)
    md = [f"# Campaign report: {os.path.basename(db_path)}", "",
          f"Machine: {machine(db_path)}."]
    if command:
        md += ["", f"Command: `{command}`"]
    md += ["", "## Against the paper", ""] + paper_table(groups)
    md += ["", "## Headline ratios", ""] + (headline(groups) or ["(needs kino and "
                                                                 "kinodynamic runs)"])
    md += ["", "## All planners", ""] + summary_table(groups)
    md += ["", "## Best cost against time (median [IQR] (solved))", ""] + anytime_table(groups)
    if plots and runs:
        md += ["", "## Figures", ""]
        for path in figures(groups, out_dir):
            md.append(f"![{os.path.basename(path)}]({os.path.basename(path)})")
    if trees:
        md += ["", "## Tree snapshots", ""]
        for path in tree_snapshots(db_path, out_dir):
            md.append(f"![{os.path.basename(path)}]({os.path.basename(path)})")
    text = "\n".join(md) + "\n"
    with open(os.path.join(out_dir, "report.md"), "w", encoding="utf-8") as f:
        f.write(text)
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("db", help="campaign database (SQLite, OMPL schema)")
    parser.add_argument("--out", default=None, help="output folder (default: DB name + _report)")
    parser.add_argument("--no-plots", action="store_true", help="tables only")
    parser.add_argument("--trees", action="store_true",
                        help="also re-run seed 0 of kinodynamic/kino for tree snapshots")


def run(args: argparse.Namespace) -> int:
    if not os.path.isfile(args.db):
        raise CampaignError("db", f"no database {args.db!r}")
    out = args.out or os.path.splitext(args.db)[0] + "_report"
    text = report(args.db, out, plots=not args.no_plots, trees=args.trees,
                  command=f"kinorrt bench report {args.db} --out {out}"
                          + (" --trees" if args.trees else ""))
    print(text)
    print(f"written to {out}/report.md")
    return 0
