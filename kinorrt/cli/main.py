"""The `kinorrt` command: dispatches subcommands to their modules (imported lazily, so the
runtime never pulls in the generator or sympy unless `kinorrt codegen` runs).

Exit codes: 0 success, 1 planning found no solution, 2 bad input (a one-line message naming
the field), 3 an internal error (a one-line message; the traceback with ``--debug`` or
``KINORRT_DEBUG=1``), 130 interrupted (Ctrl-C), 143 terminated (SIGTERM). Temporary files
are removed on every exit path, SIGTERM included (it is turned into SystemExit)."""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys
import threading
import traceback

from kinorrt import __version__
from kinorrt.errors import KinorrtError

DESCRIPTION = ("Optimal kinodynamic motion planning (Kino-RRT*, Kinodynamic RRT*) with "
               "generated closed-form steering.")
EPILOG = ("Exit codes: 0 success, 1 no solution within the budget, 2 bad input, 3 internal "
          "error (traceback with --debug or KINORRT_DEBUG=1), 130 interrupted, 143 terminated.")


class _Stderr(logging.StreamHandler):
    """A handler on whatever ``sys.stderr`` is when a record is written (main() may run
    again in the same process with stderr redirected, and the first stream closed)."""

    def __init__(self):
        logging.Handler.__init__(self)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):           # StreamHandler.setStream; the stream is sys.stderr's
        pass


def setup_logging(verbose: int) -> None:
    """kinorrt's log lines on stderr: the first-use compile messages always (logger
    kinorrt.build), everything at INFO with -v, DEBUG with -vv."""
    log = logging.getLogger("kinorrt")
    if not any(getattr(h, "_kinorrt", False) for h in log.handlers):
        handler = _Stderr()
        handler.setFormatter(logging.Formatter("kinorrt: %(message)s"))
        handler._kinorrt = True
        log.addHandler(handler)
    log.setLevel(logging.DEBUG if verbose > 1 else logging.INFO if verbose else logging.WARNING)
    for name in ("kinorrt.build", "kinorrt.problem"):    # compile lines, scaled defaults
        logging.getLogger(name).setLevel(logging.DEBUG if verbose > 1 else logging.INFO)

# subcommand -> (module, help); each module has add_arguments(parser) and run(args) -> int
SUBCOMMANDS = {
    "codegen": ("kinorrt.codegen.cli", "generate closed-form steering for a model spec"),
    "plan": ("kinorrt.cli.plan", "plan a problem and write the trajectory / plot"),
    "bench": ("kinorrt.cli.bench", "benchmarks: 'steer', 'nlp', or a campaign file"),
}
EXIT_OK, EXIT_NO_SOLUTION, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143
DEBUG_ENV = "KINORRT_DEBUG"


def _debug_env() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip().lower() in ("1", "on", "true", "yes")


def _terminate(signum, frame):
    raise SystemExit(EXIT_TERMINATED)     # unwinds: atomic writers remove their temp files


def _command(argv: list[str]) -> str:
    """The subcommand named in argv (the first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), "")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="kinorrt", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"kinorrt {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log what happens (-vv: debug)")
    parser.add_argument("--debug", action="store_true",
                        help=f"show tracebacks of internal errors (or set {DEBUG_ENV}=1)")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                        help="log what happens (-vv: debug)")
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    modules = {}
    wanted = _command(argv)
    for name, (module, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_[0].upper() + help_[1:] + ".",
                           epilog=EPILOG, parents=[common])
        try:
            mod = importlib.import_module(module) if name == wanted else None
        except ModuleNotFoundError as exc:
            print(f"kinorrt {name}: unavailable ({exc})", file=sys.stderr)
            return EXIT_BAD_INPUT
        if mod is not None:
            mod.add_arguments(p)
            modules[name] = mod
    args = parser.parse_args(argv)
    setup_logging(args.verbose)
    debug = args.debug or _debug_env()
    previous = signal.signal(signal.SIGTERM, _terminate) \
        if threading.current_thread() is threading.main_thread() and \
        signal.getsignal(signal.SIGTERM) is signal.SIG_DFL else None
    try:
        return int(modules[args.command].run(args) or 0)
    except KinorrtError as exc:
        if debug:
            traceback.print_exc()
        print(f"kinorrt {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:     # noqa: BLE001 - the one place that reports internal errors
        if debug:
            traceback.print_exc()
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        print(f"kinorrt {args.command}: internal error: {type(exc).__name__}"
              + (f": {first}" if first else "")
              + ("" if debug else f" (run with --debug or {DEBUG_ENV}=1 for the traceback)"),
              file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
