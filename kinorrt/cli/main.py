"""The `kinorrt` command: dispatches subcommands to their modules (imported lazily, so the
runtime never pulls in the generator or sympy unless `kinorrt codegen` runs).

Exit codes: 0 success, 1 planning found no solution, 2 bad input (with a message, no
traceback)."""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from kinorrt import __version__
from kinorrt.errors import KinorrtError

DESCRIPTION = ("Optimal kinodynamic motion planning (Kino-RRT*, Kinodynamic RRT*) with "
               "generated closed-form steering.")
EPILOG = "Exit codes: 0 success, 1 no solution within the budget, 2 bad input."


def setup_logging(verbose: int) -> None:
    """kinorrt's log lines on stderr: the first-use compile messages always (logger
    kinorrt.build), everything at INFO with -v, DEBUG with -vv."""
    log = logging.getLogger("kinorrt")
    if not any(getattr(h, "_kinorrt", False) for h in log.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("kinorrt: %(message)s"))
        handler._kinorrt = True
        log.addHandler(handler)
    log.setLevel(logging.DEBUG if verbose > 1 else logging.INFO if verbose else logging.WARNING)
    for name in ("kinorrt.build", "kinorrt.problem"):    # compile lines, scaled defaults
        logging.getLogger(name).setLevel(logging.DEBUG if verbose > 1 else logging.INFO)

# subcommand -> (module, help); each module has add_arguments(parser) and run(args) -> int
SUBCOMMANDS = {
    "codegen": ("codegen.cli", "generate closed-form steering for a model spec"),
    "plan": ("kinorrt.cli.plan", "plan a problem and write the trajectory / plot"),
    "bench": ("kinorrt.cli.bench", "benchmarks: 'steer', 'nlp', or a campaign file"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kinorrt", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"kinorrt {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log what happens (-vv: debug)")
    verbose = argparse.ArgumentParser(add_help=False)
    verbose.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                         help="log what happens (-vv: debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    modules = {}
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    for name, (module, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_[0].upper() + help_[1:] + ".",
                           epilog=EPILOG, parents=[verbose])
        try:
            mod = importlib.import_module(module) if words[:1] == [name] else None
        except ModuleNotFoundError as exc:
            print(f"kinorrt {name}: unavailable ({exc})", file=sys.stderr)
            return 2
        if mod is not None:
            mod.add_arguments(p)
            modules[name] = mod
    args = parser.parse_args(argv)
    setup_logging(args.verbose)
    try:
        return int(modules[args.command].run(args) or 0)
    except KinorrtError as exc:
        print(f"kinorrt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
