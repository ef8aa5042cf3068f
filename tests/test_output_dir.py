"""The output-directory layer: nothing is written through a symlink or outside --out, one writer at a time,
records never adopted without the run that made them."""
from __future__ import annotations

import json
import os

import pytest

from lana_explain.errors import ConfigError
from lana_explain.explain import Explainer
from lana_explain.explain.batch import EPISODES_FILE, RUN_FILE, explain_split
from lana_explain.outdir import OutputDir, safe_name


@pytest.fixture(scope="module")
def explainers(world, mt):
    return {"LANA_mt": Explainer(mt, world, attention=False, report_mode="none")}


@pytest.fixture(scope="module")
def episodes(world):
    return world.episodes("val_unseen")[:2]


def test_safe_names():
    assert safe_name("x/../../../victim/pwned") == "x_.._.._.._victim_pwned"
    assert safe_name("../etc") == "_etc" and safe_name("..") == "_" and safe_name("") == "_"
    assert safe_name("30060000_1") == "30060000_1" and safe_name("a\x00b") == "a_b"
    assert "/" not in safe_name("a/b") and not safe_name(".hidden").startswith(".")
    with pytest.raises(ConfigError, match="not a safe file name"):
        OutputDir("/tmp").file("../x")


def test_a_symlinked_record_file_is_refused_and_its_target_untouched(tmp_path, explainers, episodes):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"one line without a final newline")
    out = tmp_path / "run"
    out.mkdir()
    (out / EPISODES_FILE).symlink_to(victim)
    with pytest.raises(ConfigError, match="is a symlink"):
        explain_split(explainers, episodes, out, progress=False)
    assert victim.read_bytes() == b"one line without a final newline"
    assert sorted(p.name for p in out.iterdir()) == [".lock", EPISODES_FILE, RUN_FILE] or \
        sorted(p.name for p in out.iterdir()) == [".lock", EPISODES_FILE]
    od = OutputDir(out)
    with pytest.raises(ConfigError, match="is a symlink"):
        od.open_append(EPISODES_FILE)
    with pytest.raises(ConfigError, match="is a symlink"):
        od.truncate(EPISODES_FILE, 0)
    assert victim.read_bytes() == b"one line without a final newline"


def test_a_second_writer_is_refused_with_the_holder_named(tmp_path, explainers, episodes):
    od = OutputDir(tmp_path / "run").create()
    with od.lock():
        with pytest.raises(ConfigError, match=rf"another run is writing here \(pid {os.getpid()} on "):
            explain_split(explainers, episodes, od.path, progress=False)
    assert not (od.path / EPISODES_FILE).exists()
    summary = explain_split(explainers, episodes, od.path, progress=False)      # the lock was released
    assert summary["episodes"] == 2
    lines = (od.path / EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 2 and (od.path / ".lock").read_text() == ""


def test_records_without_their_run_record_are_refused(tmp_path, explainers, episodes):
    out = tmp_path / "run"
    explain_split(explainers, episodes[:1], out, progress=False)
    (out / RUN_FILE).unlink()
    with pytest.raises(ConfigError, match="holds explained episodes but no run.json"):
        explain_split(explainers, episodes[:1], out, progress=False)
    (out / RUN_FILE).write_text('{"agents": {"LANA_mt"')                    # truncated
    with pytest.raises(ConfigError, match="run.json: malformed JSON"):
        explain_split(explainers, episodes[:1], out, progress=False)


def test_an_out_that_is_a_file_or_a_dangling_link_is_refused(tmp_path, explainers, episodes):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ConfigError, match="must be a directory"):
        explain_split(explainers, episodes, f, progress=False)
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match="is a symlink to nothing"):
        explain_split(explainers, episodes, link, progress=False)
    assert not (tmp_path / "nowhere").exists()


@pytest.mark.outcome("accepted")
def test_trajectory_files_have_safe_names(tmp_path):
    from lana_explain.explain.batch import trajectories_file

    assert trajectories_file(0, "x") == "trajectories.json"
    assert trajectories_file(1, "../../evil") == "trajectories._.._evil.json"
    assert json.dumps(trajectories_file(2, "LANA_st-follower")) == '"trajectories.LANA_st-follower.json"'


def test_a_resume_checks_every_record_and_the_inputs(tmp_path, explainers, episodes, world):
    """Records of another agent or episode, duplicates and stubs are refused naming the line; a resume
    with other episodes' contents (the same ids) is refused naming what changed."""
    from dataclasses import replace

    from lana_explain.errors import DataError

    out = tmp_path / "run"
    explain_split(explainers, episodes, out, progress=False)
    path = out / EPISODES_FILE
    good = path.read_text()
    first = json.loads(good.splitlines()[0])
    cases = {"repeats LANA_mt on": good.splitlines()[0],
             "is of agent 'LANA_other'": json.dumps({**first, "agent": {**first["agent"], "name": "LANA_other"}}),
             "is of episode 'nope_0'": json.dumps({**first, "instr_id": "nope_0"}),
             "missing field": json.dumps({"instr_id": first["instr_id"], "agent": first["agent"],
                                          "schema": first["schema"], "schema_version": first["schema_version"]}),
             "metric 'spl' must be a finite number": json.dumps({**first, "metrics": {**first["metrics"], "spl": "NaN"}})}
    for message, line in cases.items():
        lines = good.splitlines()
        path.write_text("\n".join(lines[1:] + [line]) + "\n" if "repeats" not in message else good + line + "\n")
        with pytest.raises(DataError, match=message):
            explain_split(explainers, episodes, out, progress=False)
    path.write_text(good)
    edited = [replace(episodes[0], instruction=episodes[0].instruction + " then stop"), episodes[1]]
    with pytest.raises(ConfigError, match="holds a run with other episodes_sha256"):
        explain_split(explainers, edited, out, progress=False)
    run = json.loads((out / RUN_FILE).read_text())
    assert run["features"]["LANA_mt"] == world.features.provenance()
    assert explain_split(explainers, episodes, out, progress=False)["episodes"] == 2     # as it was: resumes


@pytest.mark.outcome("accepted")
def test_a_summary_streams_its_records(tmp_path, world, mt):
    """summarize holds one full record at a time: its peak memory over 10x the records (with attention,
    the heavy case) stays within 1.2x of its peak over 1x (tracemalloc, Python allocations)."""
    import tracemalloc

    from lana_explain.explain.batch import summarize

    rec = json.loads(Explainer(mt, world, full_attention=True).run(world.episodes("val_unseen")[0]).to_json())
    line_bytes = len(json.dumps(rec))
    peaks = {}
    for n in (2, 20):
        out = tmp_path / f"n{n}"
        out.mkdir()
        with open(out / EPISODES_FILE, "w") as f:
            for i in range(n):
                f.write(json.dumps({**rec, "instr_id": f"{rec['instr_id']}x{i}"}) + "\n")
        tracemalloc.start()
        s = summarize(out)
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert s["episodes"] == n
    assert line_bytes > 500_000 and peaks[20] <= 1.2 * peaks[2], (line_bytes, peaks)


class _DiskFullAfter:
    """A binary file on a disk with `room[0]` bytes left (shared by every handle): it writes what fits of
    the next write and then fails as a full disk."""

    def __init__(self, f, room: list) -> None:
        self.f, self.room = f, room

    def write(self, data: bytes) -> int:
        import errno

        if len(data) > self.room[0]:
            self.f.write(data[: self.room[0]])
            self.room[0] = 0
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room[0] -= len(data)
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


def test_a_full_disk_mid_run_is_the_package_error_and_a_rerun_recovers(tmp_path, explainers, world, monkeypatch):
    eps = world.episodes("val_unseen")[:3]
    ref = explain_split(explainers, eps, tmp_path / "ref", progress=False, batch_size=1)
    expected = (tmp_path / "ref" / EPISODES_FILE).read_bytes()
    first_line = len(expected.splitlines()[0]) + 1
    plain, room = OutputDir.open_append, [first_line + 100]
    monkeypatch.setattr(OutputDir, "open_append", lambda self, name: _DiskFullAfter(plain(self, name), room))
    with pytest.raises(ConfigError, match="the disk is full; free space and rerun"):
        explain_split(explainers, eps, tmp_path / "cut", progress=False, batch_size=1)
    torn = (tmp_path / "cut" / EPISODES_FILE).read_bytes()
    assert torn.startswith(expected[:first_line]) and len(torn) == first_line + 100    # one record and a torn line
    monkeypatch.setattr(OutputDir, "open_append", plain)
    again = explain_split(explainers, eps, tmp_path / "cut", progress=False, batch_size=1)
    assert (tmp_path / "cut" / EPISODES_FILE).read_bytes() == expected
    assert again == ref


def test_an_atomic_write_that_fails_midway_leaves_the_old_file(tmp_path, monkeypatch):
    import errno
    from pathlib import Path

    from lana_explain.files import atomic_write_json

    f = tmp_path / "summary.json"
    atomic_write_json(f, {"old": 1})
    plain = Path.write_text

    def half_then_full(self, text, *a, **k):
        plain(self, text[: len(text) // 2], *a, **k)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", half_then_full)
    with pytest.raises(ConfigError, match=r"summary.json: the disk is full"):
        atomic_write_json(f, {"new": list(range(100))})
    monkeypatch.setattr(Path, "write_text", plain)
    assert json.loads(f.read_text()) == {"old": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]      # no temporary left


@pytest.mark.parametrize("code, needle", [("EROFS", "read-only file system"), ("EACCES", "permission denied")])
def test_an_unwritable_output_is_the_package_error(tmp_path, monkeypatch, code, needle):
    import errno

    import lana_explain.files as files

    def refuse(*a, **k):
        raise OSError(getattr(errno, code), os.strerror(getattr(errno, code)))

    monkeypatch.setattr(files.tempfile, "mkstemp", refuse)
    with pytest.raises(ConfigError, match=needle):
        files.atomic_write_json(tmp_path / "x.json", {})
    assert list(tmp_path.iterdir()) == []


def test_the_command_line_says_a_refused_write_in_one_line(tmp_path, monkeypatch, capsys):
    """An OSError of a full disk from a writer with no handler of its own (here matplotlib's savefig)."""
    import errno

    import matplotlib.figure

    from lana_explain.cli import main

    def full(self, fname, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(fname))

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    assert main(["map", "--scan", "toyhouse000", "--out", str(tmp_path / "m.png")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lana-explain map: error: ") and "m.png: the disk is full" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_training_and_figure_directories_refuse_links_and_files(tmp_path, capsys):
    from lana_explain.agent.train import _append_log
    from lana_explain.cli import main

    victim = tmp_path / "victim.jsonl"
    victim.write_text("keep\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / "train_log.jsonl").symlink_to(victim)
    with pytest.raises(ConfigError, match="is a symlink"):
        _append_log(run / "train_log.jsonl", {"step": 1}, None)
    assert victim.read_text() == "keep\n"
    (tmp_path / "gone").symlink_to(tmp_path / "nowhere")
    for argv in (["figures", "--out", str(tmp_path / "gone")], ["train", "--recipe", "mt", "--out", str(victim)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "error:" in err and ("symlink to nothing" in err or "must be a directory" in err), err
    assert victim.read_text() == "keep\n" and not (tmp_path / "nowhere").exists()


def test_a_summary_that_is_a_directory_is_refused_by_name(tmp_path, explainers, episodes):
    out = tmp_path / "run"
    explain_split(explainers, episodes, out, progress=False)
    (out / "summary.json").unlink()
    (out / "summary.json").mkdir()
    with pytest.raises(ConfigError, match=r"summary.json: exists and is not a regular file"):
        explain_split(explainers, episodes, out, progress=False)
    assert (out / "summary.json").is_dir()


@pytest.mark.outcome("accepted")
def test_two_concurrent_runs_on_one_directory_leave_each_record_once(tmp_path):
    """Two `explain` processes started together on one --out: one is refused while the other holds the
    lock (or, if the first has finished, resumes and adds nothing); every record is there once."""
    import subprocess
    import sys

    from conftest import REPO

    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    args = [sys.executable, "-m", "lana_explain.cli", "explain", "--agent", "mt", "--split", "val_unseen", "--limit", "3",
            "--batch-size", "1", "--no-attention", "--report", "none", "--json", "--out", str(tmp_path / "run")]
    procs = [subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [p.communicate(timeout=600) + (p.returncode,) for p in procs]
    codes = sorted(r[2] for r in results)
    assert codes in ([0, 0], [0, 2]), results
    for out, err, code in results:
        if code == 2:
            assert "another run is writing here (pid " in err and "Traceback" not in err
    ids = [json.loads(x)["instr_id"] for x in (tmp_path / "run" / EPISODES_FILE).read_text().splitlines()]
    assert len(ids) == 3 == len(set(ids))
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["episodes"] == 3


def test_a_finished_run_on_a_read_only_file_system_is_the_package_error(tmp_path, explainers, episodes, monkeypatch):
    """Even with nothing left to do, a run takes its lock; on a read-only file system that is one line."""
    import errno

    out = tmp_path / "run"
    explain_split(explainers, episodes, out, progress=False)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    plain_open = os.open

    def read_only(path, flags, *a, **k):
        if str(path).startswith(str(out)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return plain_open(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", read_only)
    with pytest.raises(ConfigError, match="read-only file system; choose another output directory"):
        explain_split(explainers, episodes, out, progress=False)
    monkeypatch.setattr(os, "open", plain_open)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_a_run_the_disk_cannot_hold_is_refused_before_any_work(tmp_path, explainers, episodes, monkeypatch):
    """The estimate bounds what a run writes, and a disk with less free is refused before the first record."""
    import shutil
    from collections import namedtuple

    out = tmp_path / "run"
    explain_split(explainers, episodes, out, progress=False)
    need = sum(ex.record_bytes() for ex in explainers.values()) * len(episodes)
    written = (out / EPISODES_FILE).stat().st_size
    assert written <= need <= 10 * written
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(need, need - 1000, 1000))
    with pytest.raises(ConfigError, match=r"MB free, the run needs about"):
        explain_split(explainers, episodes, tmp_path / "small", progress=False)
    assert not (tmp_path / "small" / EPISODES_FILE).exists()
