"""`kinorrt bench TARGET ...`: micro-benchmarks and benchmark campaigns.

TARGET is ``steer``, ``nlp``, ``planner``, ``geometry``, ``refine``, ``delayed`` or
``fingerprint`` (the modules kinorrt.bench.<target>, each with its own options), ``report``
(figures and tables from a campaign database, kinorrt.bench.report), or a campaign file
(TOML, see kinorrt.bench.campaign)::

    kinorrt bench campaigns/paper.toml --workers 2 --resume
    kinorrt bench campaigns/paper.toml --executor dask --address tcp://scheduler:8786
    kinorrt bench report bench-results/paper.db --out docs/figures
    kinorrt bench steer --help
"""
from __future__ import annotations

import argparse
import importlib

from kinorrt.flags import positive_int

MODULES = {"steer": "kinorrt.bench.steer", "nlp": "kinorrt.bench.nlp",
           "planner": "kinorrt.bench.planner", "report": "kinorrt.bench.report",
           "geometry": "kinorrt.bench.geometry", "refine": "kinorrt.bench.refine",
           "delayed": "kinorrt.bench.delayed", "fingerprint": "kinorrt.bench.fingerprint"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = __doc__.splitlines()[0]
    parser.add_argument("target", help="steer | nlp | planner | geometry | refine | delayed | "
                                       "fingerprint | report | CAMPAIGN.toml")
    parser.add_argument("rest", nargs=argparse.REMAINDER,
                        help="options of the target (see `kinorrt bench TARGET --help`)")


def campaign_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="parallel runs (default: the campaign's, else the CPU count)")
    parser.add_argument("--executor", choices=("local", "inline", "dask"), default=None,
                        help="local processes (default), this process, or Dask distributed")
    parser.add_argument("--address", default=None,
                        help="Dask scheduler address (default: a LocalCluster)")
    parser.add_argument("--resume", action="store_true",
                        help="continue an interrupted campaign; finished runs are kept")
    parser.add_argument("--retry-crashed", action="store_true",
                        help="with --resume: run the runs recorded as crashed again")
    parser.add_argument("--overwrite", action="store_true",
                        help="delete the campaign database first")
    parser.add_argument("--db", default=None, help="SQLite output (default: the campaign's)")
    parser.add_argument("--csv", default=None, help="tidy CSV output (default: the campaign's)")
    parser.add_argument("--dry-run", action="store_true",
                        help="synthetic runs instead of planners: checks the campaign wiring")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_campaign(path: str, argv: list[str]) -> int:
    from kinorrt.bench import campaign as cmp
    parser = argparse.ArgumentParser(prog=f"kinorrt bench {path}",
                                     description="run a benchmark campaign")
    campaign_arguments(parser)
    args = parser.parse_args(argv)
    c = cmp.load_campaign(path)
    summary = cmp.run_campaign(
        c, run_fn=cmp.synthetic_run if args.dry_run else cmp.run_planner,
        executor=args.executor, workers=args.workers, address=args.address,
        resume=args.resume, overwrite=args.overwrite, retry_crashed=args.retry_crashed, db_path=args.db, csv_path=args.csv,
        progress=not args.no_progress)
    db = args.db or c.db_path
    print(f"{c.name}: {summary.done} runs done, {summary.skipped} already in {db}, "
          f"{summary.crashed} crashed, {summary.wall:.1f} s")
    if summary.crashed:
        print(f"first crash: {summary.first_error}")
        return 1
    return 0


def run(args: argparse.Namespace) -> int:
    module = MODULES.get(args.target)
    if module is None:
        return _run_campaign(args.target, args.rest)
    mod = importlib.import_module(module)
    parser = argparse.ArgumentParser(prog=f"kinorrt bench {args.target}")
    mod.add_arguments(parser)
    return int(mod.run(parser.parse_args(args.rest)) or 0)
