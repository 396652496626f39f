"""`kinorrt codegen SPEC [--out DIR] [--no-compile]`: generate a model's steering."""
from __future__ import annotations

import time

from kinorrt.codegen.pipeline import generate
from kinorrt.errors import OutputError, UsageError
from kinorrt.io.paths import check_output_dir
from kinorrt.steering.model import load_model


def add_arguments(parser) -> None:
    parser.add_argument("spec", nargs="+", help="model spec TOML file(s)")
    parser.add_argument("--out", help="output folder (default generated/<name>/; one spec only)")
    parser.add_argument("--no-compile", action="store_true",
                        help="do not compile the C now (it is compiled on first load)")


def run(args) -> int:
    if args.out and len(args.spec) > 1:
        raise UsageError("--out", "give one spec when --out is set")
    if args.out:
        check_output_dir(args.out, "--out")      # before the (possibly long) derivation
    for spec in args.spec:
        t0 = time.perf_counter()
        try:
            model, folder = generate(spec, args.out)
        except OSError as exc:
            raise OutputError("--out" if args.out else "generated/",
                              f"cannot write the artifact: {exc.strerror or exc} "
                              f"({exc.filename or ''})") from None
        msg = f"{model.name}: n={model.n} m={model.m} -> {folder}/ " \
              f"({time.perf_counter() - t0:.2f} s)"
        if not args.no_compile:
            loaded = load_model(folder)
            msg += f", backend {loaded.backend}"
        print(msg)
    return 0
