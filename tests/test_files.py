"""files.py by hand: the umask read from /proc and by the fallback, each OSError's message, the readers'
errors naming the file and what it is, paths that are not paths, and JSON written as asked."""
from __future__ import annotations

import builtins
import errno
import json
import os

import pytest

from lana_explain.errors import ConfigError, DataError
from lana_explain.files import as_path, atomic_write_json, read_json, read_text, umask, write_error


@pytest.fixture
def mask027():
    old = os.umask(0o027)
    yield 0o027
    os.umask(old)


def test_umask_is_read_from_proc_without_changing_it(mask027, monkeypatch):
    calls = []
    real = os.umask
    monkeypatch.setattr(os, "umask", lambda m: calls.append(m) or real(m))
    assert umask() == 0o027 and calls == []


def test_umask_without_proc_sets_and_restores_it(mask027, monkeypatch):
    real = builtins.open

    def no_proc(path, *a, **k):
        if str(path) == "/proc/self/status":
            raise FileNotFoundError(path)
        return real(path, *a, **k)

    monkeypatch.setattr(builtins, "open", no_proc)
    assert umask() == 0o027 and umask() == 0o027        # restored after the first read


@pytest.mark.parametrize("code, needle", [
    (errno.ENOSPC, "the disk is full; free space and rerun (a run resumes where it stopped)"), (errno.EDQUOT, "the disk is full; free space and rerun (a run resumes where it stopped)"),
    (errno.EROFS, "read-only file system; choose another output directory"),
    (errno.EACCES, "permission denied; choose another output directory"),
    (errno.EPERM, "permission denied; choose another output directory"),
    (errno.ELOOP, "is a symlink; output files are never written through a link"),
    (errno.EIO, "cannot write (Input/output error)"),
])
def test_write_error_says_what_to_do(code, needle):
    e = write_error("/x/y.json", OSError(code, os.strerror(code)))
    assert isinstance(e, ConfigError) and str(e) == f"/x/y.json: {needle}"


def test_as_path_takes_str_and_pathlike_only():
    assert str(as_path("a/b", "x", DataError)) == "a/b"
    assert as_path(as_path("c", "x", DataError), "x", DataError).name == "c"
    for bad, kind in ((None, "NoneType"), (b"a", "bytes"), (3, "int")):
        with pytest.raises(DataError, match=rf"^annotations: expected a file path \(str or os.PathLike\), got {kind}"):
            as_path(bad, "annotations", DataError)

    class BytesPath(os.PathLike):
        def __fspath__(self):
            return b"a"

    with pytest.raises(DataError, match="got BytesPath"):
        as_path(BytesPath(), "annotations", DataError)


def test_read_text_and_read_json_name_the_file_and_what_it_is(tmp_path):
    with pytest.raises(DataError, match=r"/absent.json: the scene file not found$"):
        read_json(tmp_path / "absent.json", "the scene file", DataError)
    with pytest.raises(ConfigError, match=r"^the config: expected a file path"):
        read_json(None, "the config", ConfigError)
    (tmp_path / "latin.txt").write_bytes("caf\xe9".encode("latin-1"))
    with pytest.raises(DataError, match=r"/latin.txt: notes is not UTF-8 text \(unexpected end of data at byte 3\)"):
        read_text(tmp_path / "latin.txt", "notes", DataError)
    (tmp_path / "u.txt").write_bytes("café".encode())
    assert read_text(tmp_path / "u.txt", "notes", DataError) == "café"
    (tmp_path / "bad.json").write_text('{"a": 1,\n "b": }')
    with pytest.raises(DataError, match=r"/bad.json: malformed JSON at line 2 column 7: Expecting value$"):
        read_json(tmp_path / "bad.json", "x", DataError)
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(DataError, match=r"/deep.json: the scene is nested too deeply to parse$"):
        read_json(tmp_path / "deep.json", "the scene", DataError)
    (tmp_path / "long.json").write_text("1" * 5000)
    with pytest.raises(DataError, match=r"/long.json: malformed JSON: Exceeds the limit"):
        read_json(tmp_path / "long.json", "x", DataError)
    (tmp_path / "ok.json").write_text('{"a": [1, 2]}')
    assert read_json(tmp_path / "ok.json", "x", DataError) == {"a": [1, 2]}


def test_read_text_of_an_unreadable_file_says_so(tmp_path, monkeypatch):
    from pathlib import Path

    (tmp_path / "t.txt").write_text("x")
    monkeypatch.setattr(Path, "read_bytes", lambda self: (_ for _ in ()).throw(OSError(errno.EIO, "Input/output error")))
    with pytest.raises(DataError, match=r"/t.txt: notes cannot be read \(Input/output error\)$"):
        read_text(tmp_path / "t.txt", "notes", DataError)


def test_atomic_write_json_writes_the_indent_asked_and_the_umask_mode(tmp_path, mask027):
    p = atomic_write_json(tmp_path / "sub" / "a.json", {"k": [1]}, indent=2)
    assert p == tmp_path / "sub" / "a.json" and p.read_text() == json.dumps({"k": [1]}, indent=2)
    assert p.stat().st_mode & 0o777 == 0o640 and sorted(x.name for x in p.parent.iterdir()) == ["a.json"]
    atomic_write_json(p, [1, 2])
    assert p.read_text() == "[1, 2]"
