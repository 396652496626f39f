"""`kinorrt codegen SPEC [--out DIR] [--no-compile]`: generate a model's steering."""
from __future__ import annotations

import time

from codegen.pipeline import generate
from kinorrt.errors import SpecError
from kinorrt.steering.model import load_model


def add_arguments(parser) -> None:
    parser.add_argument("spec", nargs="+", help="model spec TOML file(s)")
    parser.add_argument("--out", help="output folder (default generated/<name>/; one spec only)")
    parser.add_argument("--no-compile", action="store_true",
                        help="do not compile the C now (it is compiled on first load)")


def run(args) -> int:
    if args.out and len(args.spec) > 1:
        raise SpecError("--out", "give one spec when --out is set")
    for spec in args.spec:
        t0 = time.perf_counter()
        model, folder = generate(spec, args.out)
        msg = f"{model.name}: n={model.n} m={model.m} -> {folder}/ ({time.perf_counter() - t0:.2f} s)"
        if not args.no_compile:
            loaded = load_model(folder)
            msg += f", backend {loaded.backend}"
        print(msg)
    return 0
