"""The generator as one call: spec file -> validated model -> derivation -> functions ->
file texts -> atomic write. Each stage is a pure function of the previous one.

BLAS runs on one thread while a spec is generated: OpenBLAS splits its sums by thread, so
the tables' last bits (the 6-state Clohessy-Wiltshire model's) depended on the machine's
core count, and an artifact generated on one machine was not byte for byte what another
regenerated."""
from __future__ import annotations

import tomllib
from pathlib import Path

from threadpoolctl import threadpool_limits

from kinorrt.codegen.conditioning import check
from kinorrt.codegen.derive import derive
from kinorrt.codegen.emit import Emitted, emit_polynomial
from kinorrt.codegen.expo import emit_modal
from kinorrt.codegen.ktable import ktable_files
from kinorrt.codegen.nonlinear import nlp_artifacts
from kinorrt.codegen.spec import LinearModel, load_spec
from kinorrt.codegen.write import render, write_atomic


def emit(model: LinearModel) -> Emitted:
    return emit_polynomial(derive(model)) if model.nilpotent else emit_modal(model)


def generate_files(spec_path: str | Path, ktables: bool = True
                   ) -> tuple[LinearModel, dict[str, str]]:
    """The artifact's files; `ktables=False` leaves out the K(t) tables of a spec with
    [ktable] (and their manifest entries): the default test run checks a sample of their
    cells (`ktable.ktable_sample`) instead of the minutes of the whole tables."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _generate_files(Path(spec_path), ktables)


def _generate_files(spec_path: Path, ktables: bool = True
                    ) -> tuple[LinearModel, dict[str, str]]:
    model = load_spec(spec_path)
    check(model)
    extra = {}
    if model.nonlinear is not None:
        extra.update(nlp_artifacts(tomllib.loads(spec_path.read_text()), model))
    emitted = emit(model)
    if ktables and model.ktable is not None and emitted.searches:
        extra.update(ktable_files(model, sorted(emitted.searches)))
    return model, render(model, emitted, spec_path.read_text(), extra or None)


def generate(spec_path: str | Path, out: str | Path | None = None) -> tuple[LinearModel, Path]:
    """Generate the artifact of a spec into `out` (default generated/<name>/)."""
    model, files = generate_files(spec_path)
    folder = Path(out) if out is not None else Path("generated") / model.name
    write_atomic(folder, files)
    return model, folder
