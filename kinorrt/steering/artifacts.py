"""Generated artifacts: locating, verifying (manifest hashes, staleness) and compiling.

The C of a model is compiled on first load with the system compiler (``$CC``, else ``cc`` or
``gcc``) into a per-user cache keyed by the content hash of the C text and the flags
(``$KINORRT_CACHE``, else ``$XDG_CACHE_HOME/kinorrt``, else ``~/.cache/kinorrt``). The shared
object is written under a temporary name and moved into place atomically, so two processes
may build at once.
"""
from __future__ import annotations

import hashlib
import json
import os
import logging
import shutil
import subprocess
import tempfile
import time
import tomllib
from pathlib import Path

from kinorrt.errors import ArtifactError, BuildError

BUILD_LOG = logging.getLogger("kinorrt.build")   # first-use compile messages (kinorrt CLI shows them)

REPO = Path(__file__).resolve().parents[2]
GENERATED = REPO / "generated"
MODELS = REPO / "models"
CFLAGS = ("-O3", "-shared", "-fPIC")
FORMAT_VERSION = 1


def normalized_hash(raw: dict) -> str:
    """Hash of a spec table with sorted keys (formatting and comments do not matter)."""
    text = json.dumps(raw, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def locate(name_or_path: str | os.PathLike) -> Path:
    """A generated model folder: an existing path, or a bundled/generated model name."""
    p = Path(name_or_path)
    if (p / "manifest.json").is_file():
        return p
    for base in (Path.cwd() / "generated", GENERATED):
        if (base / str(name_or_path) / "manifest.json").is_file():
            return base / str(name_or_path)
    known = sorted(d.name for d in GENERATED.iterdir() if (d / "manifest.json").is_file()) \
        if GENERATED.is_dir() else []
    raise ArtifactError(f"model {str(name_or_path)!r} not found: expected a folder with "
                        f"manifest.json or one of the generated models {known}; generate one "
                        "with `kinorrt codegen path/to/model.toml`")


def verify(folder: Path) -> dict:
    """Read the manifest and refuse an altered or stale artifact."""
    try:
        doc = json.loads((folder / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{folder}/manifest.json is unreadable ({exc}); regenerate the "
                            "model with `kinorrt codegen`") from None
    regen = doc.get("regenerate", "kinorrt codegen <spec>")
    if doc.get("format") != FORMAT_VERSION:
        raise ArtifactError(f"{folder}: artifact format {doc.get('format')} is not "
                            f"{FORMAT_VERSION}; regenerate with `{regen}`")
    for fname, digest in doc["files"].items():
        path = folder / fname
        if not path.is_file():
            raise ArtifactError(f"{path} is missing; regenerate with `{regen}`")
        if hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            raise ArtifactError(f"{path} was altered since generation (hash mismatch); "
                                f"regenerate with `{regen}`")
    spec_hash = normalized_hash(tomllib.loads((folder / "spec.toml").read_text()))
    if spec_hash != doc["spec_hash"]:
        raise ArtifactError(f"{folder}/spec.toml does not match the manifest; regenerate "
                            f"with `{regen}`")
    source = MODELS / f"{doc['model']['name']}.toml"
    if folder.resolve().parent == GENERATED.resolve() and source.is_file():
        if normalized_hash(tomllib.loads(source.read_text())) != spec_hash:
            raise ArtifactError(f"{folder} is stale: {source} changed since generation; "
                                f"regenerate with `{regen}`")
    return doc


def compiler() -> str | None:
    for cand in (os.environ.get("CC"), "cc", "gcc"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


def cache_dir() -> Path:
    if os.environ.get("KINORRT_CACHE"):
        return Path(os.environ["KINORRT_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "kinorrt"


def build(c_file: Path, cc: str, extra: tuple = ()) -> Path:
    """Compile c_file into the cache (once per content hash, with CFLAGS + ``extra``);
    return the shared object."""
    return build_text(c_file.stem, c_file.read_bytes(), cc, extra, source=c_file)


def build_text(name: str, text: bytes, cc: str, extra: tuple = (),
               source: Path | None = None) -> Path:
    """Compile the C ``text`` (read from ``source``, else written to the cache as
    ``<name>.c``) into ``<cache>/<hash of text and flags>/<name>.so``, once; atomically, so
    two processes may build at once. Returns the shared object."""
    flags = (*CFLAGS, *extra)
    key = hashlib.sha256(text + " ".join(flags).encode()).hexdigest()[:24]
    out_dir = cache_dir() / key
    lib = out_dir / (name + ".so")
    if lib.is_file():
        return lib
    out_dir.mkdir(parents=True, exist_ok=True)
    if source is None:
        source = out_dir / (name + ".c")
        fd, tmp_c = tempfile.mkstemp(dir=out_dir, prefix=".src-", suffix=".c")
        with os.fdopen(fd, "wb") as f:
            f.write(text)
        os.replace(tmp_c, source)
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".build-", suffix=".so")
    os.close(fd)
    try:
        BUILD_LOG.info("compiling %s (first use, cached in %s) ...", name, out_dir)
        t0 = time.perf_counter()
        proc = subprocess.run([cc, *flags, "-o", tmp, str(source), "-lm"],
                              capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise BuildError(f"compiling {source} failed (exit {proc.returncode}):\n"
                             f"{proc.stderr.strip()}")
        os.replace(tmp, lib)
        BUILD_LOG.info("compiled %s in %.1f s", name, time.perf_counter() - t0)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return lib
