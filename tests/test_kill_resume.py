"""Batch explanation killed with SIGKILL at random points, rerun each time: the final files equal an
uninterrupted run's, byte for byte (nothing lost, nothing duplicated, no torn line kept)."""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from conftest import REPO

ARGS = ["explain", "--agent", "mt", "--split", "val_unseen", "--limit", "8", "--batch-size", "1", "--no-attention",
        "--json"]


def _env():
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


_STDERR: list = []


def _start(out):
    """A run of `explain`; its stderr goes to a file of its own (counted for tracebacks at the end)."""
    err = open(out.parent / f"stderr.{len(_STDERR)}", "wb")
    _STDERR.append(Path(err.name))
    p = subprocess.Popen([sys.executable, "-m", "lana_explain.cli", *ARGS, "--out", str(out)], cwd=REPO,
                         env=_env(), stdout=subprocess.PIPE, stderr=err)
    err.close()
    return p


def _lines(path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _wait_for_new_record(p, path, total: float) -> None:
    """Until `path` has a line more than when `p` started (or `p` ends, or twice the reference run)."""
    before, t0 = _lines(path), time.monotonic()
    while p.poll() is None and _lines(path) <= before and time.monotonic() - t0 < 2 * total:
        time.sleep(0.02)


def test_sigkill_at_ten_points_then_resume(tmp_path):
    t0 = time.monotonic()
    ref = _start(tmp_path / "ref")
    ref_out, _ = ref.communicate(timeout=600)
    total = time.monotonic() - t0
    assert ref.returncode == 0
    expected = (tmp_path / "ref" / "episodes.jsonl").read_bytes()
    assert len(expected.splitlines()) == 8

    rng = random.Random(7)
    kills, sizes, runs = 0, [], 0
    out = tmp_path / "cut"
    while kills < 10:
        runs += 1
        assert runs < 40, f"could not land 10 kills ({kills} in {runs} runs)"
        p = _start(out)
        if kills % 2:       # a random moment of the run (often start-up, on a slow machine)
            time.sleep(rng.uniform(0.15, 0.9) * total)
        else:               # just after a new record lands, so some kills cut the writer mid-run
            _wait_for_new_record(p, out / "episodes.jsonl", total)
            time.sleep(rng.uniform(0.0, 0.05) * total)
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
            p.wait()
            kills += 1
            f = out / "episodes.jsonl"
            sizes.append(f.stat().st_size if f.exists() else 0)
        else:
            p.wait()
            if p.returncode == 0:          # finished before the kill: start over to keep killing
                for f in out.iterdir():
                    f.unlink()
    final = _start(out)
    final_out, _ = final.communicate(timeout=600)
    # what the table reports is counted here, before any assertion
    got = (out / "episodes.jsonl").read_bytes() if (out / "episodes.jsonl").exists() else b""
    ids, torn = [], 0
    for x in got.splitlines():
        try:
            ids.append(json.loads(x)["instr_id"])
        except (ValueError, KeyError, TypeError):
            torn += 1
    expected_ids = [json.loads(x)["instr_id"] for x in expected.splitlines()]
    summary_identical = (out / "summary.json").exists() and \
        (out / "summary.json").read_text() == (tmp_path / "ref" / "summary.json").read_text()
    summary = {"kills": kills, "runs": runs + 2, "expected": len(expected_ids), "records": len(set(ids)),
               "lost": len(set(expected_ids) - set(ids)), "duplicated": len(ids) - len(set(ids)),
               "torn": torn, "identical": got == expected, "summary_identical": summary_identical,
               "other": sum(b"Traceback (most recent call last)" in f.read_bytes() for f in _STDERR)}
    (REPO / "tests" / "out").mkdir(exist_ok=True)
    (REPO / "tests" / "out" / "kill_resume.json").write_text(json.dumps(summary))
    assert final.returncode == 0
    assert got == expected
    assert json.loads(final_out) == json.loads(ref_out)
    assert summary_identical
    assert kills >= 10 and max(sizes) > 0          # some kills landed after records had been written
    assert summary["other"] == 0, "a run ended in a traceback"
