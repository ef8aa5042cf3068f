"""File helpers: atomic writes (a file appears complete or not at all, with the user's umask) and JSON
reads with named errors."""
from __future__ import annotations

import errno
import gc
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

__all__ = ["as_path", "write_error", "WRITE_ERRNOS", "atomic_file", "atomic_dir", "atomic_write_json", "apply_umask", "read_json", "read_text", "umask",
           "gc_paused"]


def as_path(path: object, what: str, error: type[Exception]) -> Path:
    """`path` as a Path, or `error` naming `what` when it is not a str or os.PathLike (e.g. None, 3, bytes)."""
    if isinstance(path, (str, os.PathLike)) and not isinstance(path, bytes):
        try:
            return Path(path)
        except TypeError:  # an os.PathLike whose __fspath__ returns bytes
            pass
    raise error(f"{what}: expected a file path (str or os.PathLike), got {type(path).__name__} {path!r:.60}")


def umask() -> int:
    """The process's umask, read without changing it where the OS allows (Linux: /proc/self/status)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)  # no /proc: set and restore (not thread-safe, but only where /proc is missing)
    os.umask(old)
    return old


def apply_umask(path: str | os.PathLike, directory: bool = False) -> None:
    """Give `path` the mode open()/mkdir() would (0666/0777 less the umask): mkstemp/mkdtemp (and some
    writers, e.g. safetensors) create 0600/0700 whatever the umask."""
    os.chmod(path, (0o777 if directory else 0o666) & ~umask())


#: the OSErrors of a file system that cannot take a write (the command line says them in one line)
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.ELOOP})


def write_error(path: str | os.PathLike, exc: OSError):
    """The package's error for an OSError met writing `path`: a full disk, a read-only file system, no
    permission or a symlink each say what to do."""
    from .errors import ConfigError

    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return ConfigError(f"{path}: the disk is full; free space and rerun (a run resumes where it stopped)")
    if exc.errno == errno.EROFS:
        return ConfigError(f"{path}: read-only file system; choose another output directory")
    if exc.errno in (errno.EACCES, errno.EPERM):
        return ConfigError(f"{path}: permission denied; choose another output directory")
    if exc.errno == errno.ELOOP:
        return ConfigError(f"{path}: is a symlink; output files are never written through a link")
    return ConfigError(f"{path}: cannot write ({exc.strerror or exc})")


@contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is renamed to `path`, on failure removed (the
    old file, if any, is left as it was). An OSError while writing (a full disk, a read-only file system)
    becomes the package's error naming `path`.

    The file gets the permissions a plain ``open(path, "w")`` would give (0666 less the umask).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    except OSError as exc:
        raise write_error(path, exc) from None
    try:
        apply_umask(tmp, directory=False)
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise write_error(path, exc) from None
        raise


@contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary directory beside `path` (0777 less the umask); on failure it is removed.

    The caller renames it into place (checkpoints and exports replace an old directory their own way).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    try:
        apply_umask(tmp, directory=True)
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = None) -> Path:
    """Write JSON to `path` atomically: a failure leaves nothing half-written."""
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=indent))
    return Path(path)


@contextmanager
def gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while a reader builds many objects (none of them cyclic).

    Without it, the collector's passes over the growing heap dominate: a 200 MB annotation file took
    ~13 s to load instead of ~3.5 s (benchmarks/bench_readers.py).
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def read_text(path: str | os.PathLike, what: str, error: type[Exception]) -> str:
    """A UTF-8 text file's contents; a missing or unreadable file or non-UTF-8 text raises `error`."""
    path = as_path(path, what, error)
    if not path.is_file():
        raise error(f"{path}: {what} not found")
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise error(f"{path}: {what} cannot be read ({exc.strerror or exc})") from None


def read_json(path: str | os.PathLike, what: str, error: type[Exception]) -> Any:
    """Parse a JSON file; a missing file, malformed JSON, non-UTF-8 text or nesting too deep for the
    parser raises `error` naming the file."""
    path = as_path(path, what, error)
    text = read_text(path, what, error)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise error(f"{path}: {what} is nested too deeply to parse") from None
    except ValueError as exc:  # e.g. an integer literal longer than Python's int digit limit
        raise error(f"{path}: malformed JSON: {exc}") from None
