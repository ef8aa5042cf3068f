"""OutputDir and safe_name (outdir.py) by hand: nested creation, the names it refuses and the ones it takes,
appends and truncations through it, the space check's message in MB, and every error naming the path."""
from __future__ import annotations

import errno
import os

import pytest

from lana_explain.errors import ConfigError
from lana_explain.outdir import OutputDir, safe_name


def test_create_makes_every_missing_parent(tmp_path):
    out = OutputDir(tmp_path / "a" / "b" / "c").create()
    assert out.path.is_dir() and out.what == "--out"
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match=r"/f/d: cannot write"):
        OutputDir(tmp_path / "f" / "d").create()


def test_a_file_or_a_dangling_link_names_the_option(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match=r"/f: --out must be a directory, and this is a file"):
        OutputDir(tmp_path / "f")
    with pytest.raises(ConfigError, match=r"/f: --figures must be a directory"):
        OutputDir(tmp_path / "f", what="--figures")
    (tmp_path / "l").symlink_to(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match=r"/l: --out is a symlink to nothing \(.*/nowhere\)"):
        OutputDir(tmp_path / "l")


@pytest.mark.parametrize("name", ["", ".", "..", "a/b", "a\\b", "a\x1fb", "\n"])
def test_file_refuses_unsafe_names(tmp_path, name):
    with pytest.raises(ConfigError, match="is not a safe file name"):
        OutputDir(tmp_path).file(name)


def test_file_takes_plain_names_with_spaces_and_refuses_directories_and_links(tmp_path):
    out = OutputDir(tmp_path)
    assert out.file("a b.json") == tmp_path / "a b.json" and out.file("x") == tmp_path / "x"
    (tmp_path / "d").mkdir()
    with pytest.raises(ConfigError, match=r"/d: exists and is not a regular file"):
        out.file("d")
    (tmp_path / "t").write_text("target")
    (tmp_path / "l").symlink_to(tmp_path / "t")
    with pytest.raises(ConfigError, match=r"/l: is a symlink \(.*/t\); --out files are written in place"):
        out.file("l")


def test_safe_name_by_hand():
    assert safe_name("30060013_0") == "30060013_0"
    assert safe_name("a/b c") == "a_b_c" and safe_name("..//x") == "_x" and safe_name("...") == "_"
    assert safe_name("") == "_" and safe_name(".hidden") == "hidden" and safe_name(7) == "7"


def test_appends_accumulate_with_the_umask_mode_and_truncate_cuts(tmp_path):
    out = OutputDir(tmp_path)
    old = os.umask(0o027)
    try:
        with out.open_append("r.jsonl") as f:
            f.write(b"one\n")
        with out.open_append("r.jsonl") as f:
            f.write(b"two\n")
    finally:
        os.umask(old)
    p = tmp_path / "r.jsonl"
    assert p.read_bytes() == b"one\ntwo\n" and p.stat().st_mode & 0o777 == 0o640
    out.truncate("r.jsonl", 4)
    assert p.read_bytes() == b"one\n"
    with pytest.raises(ConfigError, match=r"/absent: cannot write"):
        out.truncate("absent", 0)


def test_a_refused_open_names_the_file(tmp_path, monkeypatch):
    out = OutputDir(tmp_path)
    real = os.open

    def full(path, *a, **k):
        if str(path).endswith("r.jsonl"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, *a, **k)

    monkeypatch.setattr(os, "open", full)
    with pytest.raises(ConfigError, match=r"/r.jsonl: the disk is full"):
        out.open_append("r.jsonl")


def test_check_writable_says_the_space_in_mb(tmp_path, monkeypatch):
    import shutil

    out = OutputDir(tmp_path)
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage._replace(free=5_000_000))
    out.check_writable(4_999_999)
    out.check_writable(5_000_000)
    with pytest.raises(ConfigError, match=r": 5 MB free, the run needs about 7 MB$"):
        out.check_writable(7_000_001)
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage._replace(free=0))
    out.check_writable()                      # no estimate: only the probe file
    assert list(tmp_path.iterdir()) == []     # the probe is gone


def test_check_writable_refuses_a_directory_that_takes_no_file(tmp_path, monkeypatch):
    import builtins

    real = builtins.open

    def refused(path, *a, **k):
        if ".write-test-" in str(path):
            raise OSError(errno.EROFS, "Read-only file system")
        return real(path, *a, **k)

    monkeypatch.setattr(builtins, "open", refused)
    with pytest.raises(ConfigError, match=r": --out is not writable \(Read-only file system\)"):
        OutputDir(tmp_path).check_writable()


def test_a_second_lock_names_the_holder_and_the_lock_is_released(tmp_path):
    import socket

    out = OutputDir(tmp_path)
    with out.lock():
        with pytest.raises(ConfigError, match=rf"another run is writing here \(pid {os.getpid()} on "
                                              rf"{socket.gethostname()} since 20\d\d-.*use another --dir"):
            with OutputDir(tmp_path, what="--dir").lock():  # noqa: SIM117
                pass
    assert (tmp_path / ".lock").read_bytes() == b""
    with out.lock():                       # free again
        pass
