"""The `kinorrt` command: dispatches subcommands to their modules (imported lazily, so the
runtime never pulls in the generator or sympy unless `kinorrt codegen` runs).

Exit codes: 0 success, 1 planning found no solution, 2 bad input (with a message, no
traceback)."""
from __future__ import annotations

import argparse
import importlib
import sys

from kinorrt.errors import KinorrtError

# subcommand -> (module, help); each module has add_arguments(parser) and run(args) -> int
SUBCOMMANDS = {
    "codegen": ("codegen.cli", "generate closed-form steering for a model spec"),
    "plan": ("kinorrt.cli.plan", "plan a problem and write the trajectory / plot"),
    "bench": ("kinorrt.cli.bench", "benchmarks: 'steer', 'nlp', or a campaign file"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kinorrt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name, (module, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_)
        try:
            mod = importlib.import_module(module) if name == (argv or sys.argv[1:] + [""])[0] \
                else None
        except ModuleNotFoundError as exc:
            print(f"kinorrt {name}: unavailable ({exc})", file=sys.stderr)
            return 2
        if mod is not None:
            mod.add_arguments(p)
            modules[name] = mod
    args = parser.parse_args(argv)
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
