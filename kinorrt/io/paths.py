"""Output paths: checked before the work (so a bad ``--out`` fails in a second, not after the
plan), and written atomically (a temporary file beside the target, fsync, ``os.replace``;
the temporary file is removed on any failure, including KeyboardInterrupt and the SystemExit
that `kinorrt.cli.main` raises on SIGTERM)."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from kinorrt.errors import OutputError


def _existing_ancestor(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe(folder: Path, field: str, what: str) -> None:
    """Create and remove a temporary file in folder (as root, permission bits say nothing)."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".kinorrt-probe-")
    except OSError as exc:
        raise OutputError(field, f"cannot write {what}: {folder} is not writable "
                                 f"({exc.strerror or exc})") from None
    os.close(fd)
    Path(tmp).unlink(missing_ok=True)


def check_output_dir(path, field: str, target=None) -> Path:
    """An output folder that exists or can be created: not a file, not under a file, writable.
    Nothing is created. `target`: the file to be written there (for the message)."""
    path = Path(path)
    what = str(target if target is not None else path)
    if path.exists() and not path.is_dir():
        raise OutputError(field, f"cannot write {what}: {path} is a file, not a folder")
    base = _existing_ancestor(path.absolute())
    if not base.is_dir():
        raise OutputError(field, f"cannot write {what}: {base} is a file, not a folder")
    _probe(base, field, what)
    return path


def check_output_file(path, field: str, suffixes: tuple[str, ...] | None = None) -> Path:
    """An output file path that can be written: an allowed extension, not a folder, its
    folder creatable and writable. Nothing is created."""
    if not Path(path).name or os.fspath(path).endswith(os.sep):
        raise OutputError(field, f"expected a file path, got the folder {os.fspath(path)!r}")
    path = Path(path)
    if suffixes is not None and path.suffix.lower().lstrip(".") not in suffixes:
        raise OutputError(field, f"unsupported file extension {path.suffix or '(none)'!r} in "
                                 f"{str(path)!r}; expected one of "
                                 f"{', '.join('.' + s for s in suffixes)}")
    if path.is_dir():
        raise OutputError(field, f"expected a file, but {path} is a folder")
    check_output_dir(path.parent, field, path)
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path, mode: str = "w"):
    """Yield a file object writing a temporary file beside path; on success it is fsynced and
    moved onto path (a reader sees the old file or the whole new one, never a part), on any
    exception removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())     # mkstemp makes 0600; a plain file gets 0666 & ~umask
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
