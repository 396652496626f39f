"""Generated artifacts: locating, verifying (manifest hashes, staleness) and compiling.

The C of a model is compiled on first load with the system compiler (``$CC``, else ``cc`` or
``gcc``) into a per-user cache keyed by the content hash of the C text and the flags
(``$KINORRT_CACHE``, else ``$XDG_CACHE_HOME/kinorrt``, else ``~/.cache/kinorrt``). The shared
object is built under the cache folder's file lock (concurrent first loads compile once),
written under a temporary name and moved into place atomically, and its sha256 is recorded
beside it; a library is verified against that hash before every load.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.util
import json
import os
import logging
import re
import shutil
import subprocess
import tempfile
import time
import tomllib
import warnings
from fractions import Fraction
from pathlib import Path

from kinorrt.errors import ArtifactError, BuildError, CacheError, KinorrtError
from kinorrt.steering import specvalues

BUILD_LOG = logging.getLogger("kinorrt.build")   # first-use compile messages (kinorrt CLI shows them)

REPO = Path(__file__).resolve().parents[2]


def _generated_dir() -> Path:
    """The bundled artifacts: the installed package ``kinorrt.generated`` (the repository's
    ``generated/``, mapped by pyproject's package-dir), else ``generated/`` beside the source."""
    spec = importlib.util.find_spec("kinorrt.generated")
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    return REPO / "generated"


GENERATED = _generated_dir()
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
    """Read the manifest and refuse an altered or stale artifact (ArtifactError, also for a
    manifest whose structure is not the generator's)."""
    try:
        return _verify(folder)
    except KinorrtError:
        raise
    except (KeyError, TypeError, AttributeError, ValueError, OSError) as exc:
        raise ArtifactError(f"{folder}/manifest.json is malformed ({type(exc).__name__}: "
                            f"{exc}); regenerate the model with `kinorrt codegen`") from None


def regenerate_hint(folder: Path, bundled: str | None = None,
                    spec_hash: str | None = None) -> str:
    """The command that regenerates ``folder``: the manifest's (``bundled``) for a folder of
    generated/; elsewhere (a user's folder, or a copy) one that writes that folder, from
    models/<name>.toml when the repository has it (and, given ``spec_hash``, it is the spec
    the folder was generated from), else from the user's own spec."""
    folder = Path(folder)
    spec = MODELS / f"{folder.name}.toml"
    if folder.resolve().parent == GENERATED.resolve():
        return bundled or f"kinorrt codegen models/{folder.name}.toml"
    if spec.is_file() and (spec_hash is None or
                           normalized_hash(tomllib.loads(spec.read_text())) == spec_hash):
        return f"kinorrt codegen models/{folder.name}.toml --out {folder}"
    return f"kinorrt codegen <the model's spec>.toml --out {folder}"


def _verify(folder: Path) -> dict:
    try:
        doc = json.loads((folder / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{folder}/manifest.json is unreadable ({exc}); regenerate the "
                            "model with `kinorrt codegen`") from None
    regen = regenerate_hint(folder, doc.get("regenerate", "kinorrt codegen <spec>"),
                            doc.get("spec_hash"))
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
    spec = tomllib.loads((folder / "spec.toml").read_text())
    spec_hash = normalized_hash(spec)
    if spec_hash != doc["spec_hash"]:
        raise ArtifactError(f"{folder}/spec.toml does not match the manifest; regenerate "
                            f"with `{regen}`")
    _verify_model_entry(folder, doc, spec, regen)
    _verify_signatures(folder, doc, regen)
    source = MODELS / f"{doc['model']['name']}.toml"
    if folder.resolve().parent == GENERATED.resolve() and source.is_file():
        if normalized_hash(tomllib.loads(source.read_text())) != spec_hash:
            raise ArtifactError(f"{folder} is stale: {source} changed since generation; "
                                f"regenerate with `{regen}`")
    return doc


def _verify_model_entry(folder: Path, doc: dict, spec: dict, regen: str) -> None:
    """The manifest's ``model`` entry is not covered by the file hashes, so check what the
    runtime uses against its hashed sources: the spec.toml (A, B, c, R, S, bounds, names,
    sampled/free, nilpotent; `kinorrt.steering.specvalues`), nlp.json for the A, B, c of a
    nonlinear spec, and the manifest's own function table for ``kinds``."""
    model = doc.get("model")
    if not isinstance(model, dict):
        raise ArtifactError(f"{folder}/manifest.json has no model entry; regenerate with "
                            f"`{regen}`")
    try:
        facts = specvalues.model_facts(spec)
        if "nonlinear" in spec and "nlp.json" in doc["files"]:
            nlp = json.loads((folder / "nlp.json").read_text())
            facts.update({k: nlp[k] for k in ("A", "B", "c")})
    except (specvalues.SpecValueError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ArtifactError(f"{folder}/spec.toml cannot be checked against the manifest "
                            f"({exc}); regenerate with `{regen}`") from None
    facts["kinds"] = [k[:-4] for k in doc.get("functions", {}) if k.endswith("_opt")]
    A = facts.get("A")
    exact = A is not None and (all(isinstance(v, (int, Fraction)) for row in A for v in row)
                               or "nonlinear" in spec)
    nilpotent = specvalues.nilpotent(A) if exact else None
    if nilpotent is not None:
        facts["nilpotent"] = nilpotent
    for key, want in facts.items():
        if key not in model or not specvalues.same(model[key], want) and \
                not (key == "kinds" and sorted(model[key]) == sorted(want)):
            raise ArtifactError(f"{folder}/manifest.json: model.{key} does not follow from "
                                f"the hashed spec.toml (altered manifest); regenerate with "
                                f"`{regen}`")


_BATCH = re.compile(r"int kr_batch_(\w+)\(casadi_int K, const casadi_real\*\* in, "
                    r"casadi_real\*\* out\) \{(.*?)\n\}", re.S)
_STRIDE = re.compile(r"(arg|res)\[(\d+)\] = (?:in|out)\[\d+\] \+ k \* (\d+);")


def _verify_signatures(folder: Path, doc: dict, regen: str) -> None:
    """The manifest's function table sizes the buffers handed to the compiled batch loops, so
    it must match the strides of the (hashed) C: else the C would write past a buffer."""
    c_file = folder / f"{doc['model']['name']}.c"
    if f"{c_file.name}" not in doc.get("files", {}):
        return
    strides = {}
    text = c_file.read_text()
    head = text.rfind("/* kinorrt batch loops")     # the loops follow the CasADi code
    for name, body in _BATCH.findall(text[head:] if head >= 0 else text):
        got = {"arg": {}, "res": {}}
        for kind, i, w in _STRIDE.findall(body):
            got[kind][int(i)] = int(w)
        strides[name] = ([got["arg"][i] for i in sorted(got["arg"])],
                         [got["res"][i] for i in sorted(got["res"])])
    try:
        table = {name: ([r * c for _, r, c in sig["inputs"]], [r * c for _, r, c in
                                                               sig["outputs"]])
                 for name, sig in doc["functions"].items()}
    except (KeyError, TypeError, ValueError, AttributeError):
        table = None
    if table != strides:
        raise ArtifactError(f"{folder}/manifest.json: the function table does not match the "
                            f"batch loops of {c_file.name} (altered manifest); regenerate with "
                            f"`{regen}`")


def find_tool(env: str, *names: str) -> str | None:
    """The path of the program named by environment variable ``env``, else of the first of
    ``names`` on PATH (None when there is none)."""
    for cand in (os.environ.get(env), *names):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


def compiler() -> str | None:
    """The C compiler: $CC, cc or gcc."""
    return find_tool("CC", "cc", "gcc")


def cache_dir() -> Path:
    if os.environ.get("KINORRT_CACHE"):
        return Path(os.environ["KINORRT_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "kinorrt"


def _file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def library_ok(lib: Path) -> bool:
    """Whether a cached shared object is intact: its sha256 equals the one recorded beside it
    (``<name>.so.sha256``) when it was built. A truncated or overwritten library would crash
    the process in ctypes.CDLL (SIGBUS, SIGSEGV), so it is never loaded unverified."""
    try:
        recorded = lib.with_name(lib.name + ".sha256").read_text().strip()
        return lib.is_file() and _file_hash(lib) == recorded
    except OSError:
        return False


def _cache_folder(key: str) -> Path:
    """``<cache>/<key>``, created; CacheError (naming KINORRT_CACHE) if it cannot be."""
    root = cache_dir()
    out_dir = root / key
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out_dir, prefix=".probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise CacheError(f"KINORRT_CACHE: the compile cache {root} is not a writable folder "
                         f"({exc.strerror or exc}); set KINORRT_CACHE to a writable folder") \
            from None
    return out_dir


@contextlib.contextmanager
def _locked(folder: Path):
    """An exclusive fcntl lock of ``folder/.lock``: concurrent first loads compile once."""
    with open(folder / ".lock", "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def build(c_file: Path, cc: str, extra: tuple = ()) -> Path:
    """Compile c_file into the cache (once per content hash, with CFLAGS + ``extra``);
    return the shared object."""
    return build_text(c_file.stem, c_file.read_bytes(), cc, extra, source=c_file)


def build_text(name: str, text: bytes, cc: str, extra: tuple = (),
               source: Path | None = None) -> Path:
    """Compile the C ``text`` (read from ``source``, else written to the cache as
    ``<name>.c``) into ``<cache>/<hash of text and flags>/<name>.so``, once, and return it
    verified (`library_ok`). The build holds the cache folder's lock (a second process waits,
    then finds the library built) and writes through a temporary name and os.replace, then
    records the hash. A cached library that fails its hash is rebuilt, with one warning."""
    flags = (*CFLAGS, *extra)
    key = hashlib.sha256(text + " ".join(flags).encode()).hexdigest()[:24]
    lib = cache_dir() / key / (name + ".so")
    if library_ok(lib):
        return lib
    out_dir = _cache_folder(key)
    with _locked(out_dir):
        if library_ok(lib):                    # built by another process meanwhile
            return lib
        if lib.with_name(lib.name + ".sha256").exists() and lib not in _WARNED_CORRUPT:
            _WARNED_CORRUPT.add(lib)
            warnings.warn(f"cached library {lib} does not match its recorded hash (corrupted "
                          "or altered); rebuilding it", RuntimeWarning, stacklevel=3)
        if source is None:
            source = out_dir / (name + ".c")
            _write_atomic(source, text)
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
            digest = _file_hash(Path(tmp))
            os.replace(tmp, lib)
            _write_atomic(lib.with_name(lib.name + ".sha256"), (digest + "\n").encode())
            BUILD_LOG.info("compiled %s in %.1f s", name, time.perf_counter() - t0)
        finally:
            Path(tmp).unlink(missing_ok=True)
    if not library_ok(lib):
        raise BuildError(f"{lib} changed while it was being built; check the cache folder")
    return lib


_WARNED_CORRUPT: set = set()


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
