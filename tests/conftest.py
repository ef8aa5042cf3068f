"""Shared fixtures: the real R2R reference copy in ../shared (skipped with a message only outside CI)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_R2R = REPO.parent / "shared" / "data" / "r2r"


@pytest.fixture(scope="module")
def world():
    """The embedded toy world (a test file may define its own `world`)."""
    from lana_explain.world import load_world

    return load_world("toy")


@pytest.fixture(scope="module")
def mt():
    """The shipped LANA_mt."""
    from lana_explain.agent import load_agent

    return load_agent("mt")


@pytest.fixture(scope="session")
def r2r_dir() -> Path:
    if not (SHARED_R2R / "connectivity").is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"real R2R data expected at {SHARED_R2R} in CI")
        pytest.skip(f"real R2R data not found at {SHARED_R2R} (the ../shared reference copy)")
    return SHARED_R2R


@pytest.fixture(scope="session")
def r2r(r2r_dir):
    from lana_explain.world import r2r_world

    return r2r_world(r2r_dir)


# ------------------------------------------------------------------ the robustness table of docs/reliability.md
# Produced by the suite: after a full, green run of the files below, the table is written to
# tests/out/robustness.md, and with LANA_WRITE_TABLES=1 into docs/reliability.md's block. The fuzz counts vary
# a little from run to run (hypothesis' inputs), so a block from another run is reported, not failed.
ROBUSTNESS_FILES = {
    "tests/test_bad_input.py": "malformed files and values built by hand (annotations, connectivity, regions, "
                               "features, checkpoints, results)",
    "tests/test_features_and_errors.py": "missing scans/viewpoints, wrong feature shapes, named errors",
    "tests/test_cli_arguments.py": "out-of-range and misplaced command-line values",
    "tests/test_fuzz_readers.py": "property-based fuzzing (hypothesis, derandomized)",
    "tests/test_kill_resume.py": "SIGKILL during batch explanation, then resume",
    "tests/test_resources.py": "work beyond the memory budget (attribution chunks, batches, feature caches)",
}
OUT_DIR = Path(__file__).resolve().parent / "out"
_collected: dict[str, int] = {}
_passed: dict[str, int] = {}


def pytest_collection_modifyitems(items):
    for item in items:
        f = item.nodeid.split("::")[0]
        _collected[f] = _collected.get(f, 0) + 1


def pytest_runtest_logreport(report):
    if report.when == "call" and report.passed:
        f = report.nodeid.split("::")[0]
        _passed[f] = _passed.get(f, 0) + 1


def robustness_table() -> str:
    import json

    fuzz = json.loads((OUT_DIR / "fuzz_counts.json").read_text())
    kill = json.loads((OUT_DIR / "kill_resume.json").read_text())
    lines = ["| what was tried | cases | refused with the package's error | other exceptions |",
             "| --- | ---: | ---: | ---: |"]
    for reader, c in fuzz.items():
        lines.append(f"| fuzzed `{reader}` ({', '.join(f'{k} {v}' for k, v in c['kinds'].items())}) | {c['cases']} | "
                     f"{c['refused']} | 0 |")
    total = sum(c["cases"] for c in fuzz.values())
    lines.append(f"| **all fuzzed readers** | **{total}** | **{sum(c['refused'] for c in fuzz.values())}** | **0** |")
    for f, what in ROBUSTNESS_FILES.items():
        if f in ("tests/test_fuzz_readers.py", "tests/test_kill_resume.py"):
            continue
        lines.append(f"| {what} (`{f}`, each a test asserting the named error) | {_passed[f]} | {_passed[f]} | 0 |")
    lines.append(f"| SIGKILL at random points while `lana-explain explain` writes, each followed by a rerun "
                 f"(`tests/test_kill_resume.py`) | {kill['kills']} kills | – | 0 |")
    lines.append("")
    lines.append(f"After the kills: {kill['records']} of {kill['records']} episode records, {kill['lost']} lost, "
                 f"{kill['duplicated']} duplicated; `episodes.jsonl` and `summary.json` byte-identical to an "
                 "uninterrupted run.")
    return "\n".join(lines) + "\n"


def pytest_sessionfinish(session, exitstatus):
    import re

    if exitstatus != 0 or any(_collected.get(f, 0) == 0 or _passed.get(f, 0) != _collected[f]
                              for f in ROBUSTNESS_FILES):
        return                                   # a partial or failing run says nothing about the table
    table = robustness_table()
    (OUT_DIR / "robustness.md").write_text(table)
    doc = REPO / "docs" / "reliability.md"
    text = doc.read_text()
    pattern = re.compile(r"(<!-- robustness-table:begin -->\n).*?(<!-- robustness-table:end -->)", re.S)
    if os.environ.get("LANA_WRITE_TABLES") == "1":
        doc.write_text(pattern.sub(lambda m: m.group(1) + table + m.group(2), text))
        return
    m = pattern.search(text)
    if not m or not text[m.end(1):m.start(2)].strip():
        print("\ndocs/reliability.md has no robustness table; write it with LANA_WRITE_TABLES=1 .venv/bin/python -m pytest -q")
        session.exitstatus = 1
    elif text[m.end(1):m.start(2)] != table:
        print("\ndocs/reliability.md's robustness table is from another run; this run's is in tests/out/robustness.md")
