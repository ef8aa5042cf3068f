"""The output directory of a command: every file it writes goes through here.

`OutputDir(path)` is a directory the command may write into, and nothing outside it:
- `file(name)` builds a file name from ids made safe (`safe_name`: no separators, no "..", no control
  characters) and refuses a file that exists as a symlink or as anything but a regular file, naming it:
  a symlinked `episodes.jsonl` is never truncated or appended through;
- `lock()` takes an exclusive lock on the directory for the run (`.lock`, flock); a second writer is
  refused with the holder named (its pid, host and start time);
- `check_writable(estimate)` checks before any work that the directory takes a file and has space for the
  estimate.
Writes through `open_append` / `truncate` use O_NOFOLLOW as well, so a link swapped in later is refused
by the system too.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .errors import ConfigError
from .files import write_error

__all__ = ["OutputDir", "safe_name", "LOCK_FILE"]

LOCK_FILE = ".lock"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(text: str) -> str:
    """`text` as one path component: runs of anything but letters, digits, '.', '_' and '-' become '_',
    and leading dots go (no '..', no hidden file, no separator)."""
    out = _UNSAFE.sub("_", str(text)).lstrip(".")
    return out or "_"


class OutputDir:
    """A command's output directory (module docstring); `what` names it in errors (e.g. "--out")."""

    def __init__(self, path: str | os.PathLike, what: str = "--out") -> None:
        self.path = Path(path)
        self.what = what
        if self.path.is_symlink() and not self.path.exists():
            raise ConfigError(f"{self.path}: {what} is a symlink to nothing ({os.readlink(self.path)})")
        if self.path.exists() and not self.path.is_dir():
            raise ConfigError(f"{self.path}: {what} must be a directory, and this is a file")
        self._lock_fd: int | None = None

    def create(self) -> "OutputDir":
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise write_error(self.path, exc) from None
        return self

    def file(self, name: str) -> Path:
        """DIR/name, refused where it exists as a symlink or not as a regular file."""
        if name in ("", ".", "..") or "/" in name or "\\" in name or any(ord(c) < 32 for c in name):
            raise ConfigError(f"{self.path}: {name!r} is not a safe file name (use safe_name)")
        p = self.path / name
        if p.is_symlink():
            raise ConfigError(f"{p}: is a symlink ({os.readlink(p)}); {self.what} files are written in place, "
                              "never through a link: remove it or use another directory")
        if p.exists() and not p.is_file():
            raise ConfigError(f"{p}: exists and is not a regular file")
        return p

    def open_append(self, name: str):
        """DIR/name opened for appending (created if absent), never through a symlink."""
        p = self.file(name)
        try:
            fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        except OSError as exc:
            raise write_error(p, exc) from None
        return os.fdopen(fd, "ab")

    def truncate(self, name: str, size: int) -> None:
        p = self.file(name)
        try:
            fd = os.open(p, os.O_WRONLY | os.O_NOFOLLOW)
        except OSError as exc:
            raise write_error(p, exc) from None
        try:
            os.ftruncate(fd, size)
        finally:
            os.close(fd)

    def check_writable(self, estimate_bytes: int = 0) -> None:
        """A file can be created here, and `estimate_bytes` are free; else the package's error."""
        probe = self.path / f".write-test-{os.getpid()}"
        try:
            with open(probe, "wb") as f:
                f.write(b"ok")
            probe.unlink()
        except OSError as exc:
            raise ConfigError(f"{self.path}: {self.what} is not writable ({exc.strerror or exc})") from None
        free = shutil.disk_usage(self.path).free
        if estimate_bytes and free < estimate_bytes:
            raise ConfigError(f"{self.path}: {free / 1e6:.0f} MB free, the run needs about "
                              f"{estimate_bytes / 1e6:.0f} MB")

    @contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the directory's lock for the block; a second writer gets the package's error naming the holder."""
        import fcntl

        p = self.file(LOCK_FILE)
        try:
            fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        except OSError as exc:
            raise write_error(p, exc) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = ""
            for _ in range(40):        # the holder writes who it is just after taking the lock: give it 2 s
                holder = os.pread(fd, 4096, 0).decode(errors="replace").strip()
                if holder:
                    break
                time.sleep(0.05)
            os.close(fd)
            try:
                h = json.loads(holder)
                who = f"pid {h['pid']} on {h['host']} since {h['since']}"
            except (ValueError, KeyError, TypeError):
                who = "another process"
            raise ConfigError(f"{self.path}: another run is writing here ({who}); wait for it or use another "
                              f"{self.what}") from None
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                      "since": time.strftime("%Y-%m-%d %H:%M:%S")}).encode(), 0)
            yield
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
