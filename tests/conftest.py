"""Shared fixtures: the real R2R reference copy in ../shared (skipped with a message only outside CI)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: the real R2R reference copy (LANA_SHARED_R2R overrides it); where it is missing, the tests that read it
#: skip with a banner at the end of the run, and fail instead under CI or LANA_REQUIRE_SHARED_DATA=1
SHARED_R2R = Path(os.environ.get("LANA_SHARED_R2R") or REPO.parent / "shared" / "data" / "r2r")
REQUIRE_SHARED = bool(os.environ.get("CI") or os.environ.get("LANA_REQUIRE_SHARED_DATA"))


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
        if REQUIRE_SHARED:
            pytest.fail(f"real R2R data expected at {SHARED_R2R} (CI or LANA_REQUIRE_SHARED_DATA is set)")
        pytest.skip(f"real R2R data not found at {SHARED_R2R} (the ../shared reference copy)")
    return SHARED_R2R


# ------------------------------------------------------------------ nothing written into the checkout
# Every test writes under its tmp_path (or tests/out/, the suite's own record): the checkout's files, tracked,
# untracked and ignored alike, are the same after the run as before it (LANA_WRITE_TABLES=1 may rewrite the
# robustness block of docs/reliability.md).
_TREE_BEFORE: list[set[str]] = []
_TREE_SKIP = ("tests/out/", ".pytest_cache/", ".hypothesis/", "mutants/")


def _tree_state() -> set[str] | None:
    import subprocess

    try:
        out = subprocess.run(["git", "status", "--porcelain", "--ignored=matching", "--untracked-files=all"], cwd=REPO,
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode != 0:
        return None
    lines = set()
    for line in out.stdout.splitlines():
        path = line[3:]
        if path.startswith(_TREE_SKIP) or "__pycache__/" in path or path.endswith(".pyc") or path.startswith(".venv/"):
            continue
        if os.environ.get("LANA_WRITE_TABLES") == "1" and path == "docs/reliability.md":
            continue
        lines.add(f"{line[:2]} {path}" + (f" {(REPO / path).stat().st_mtime_ns}" if (REPO / path).is_file() else ""))
    return lines


def pytest_sessionstart(session):
    if _worker(session.config):
        return
    state = _tree_state()
    if state is not None:
        _TREE_BEFORE.append(state)


def _tree_changes() -> list[str]:
    if not _TREE_BEFORE:
        return []
    after = _tree_state()
    if after is None:
        return []
    return sorted((after - _TREE_BEFORE[0]) | (_TREE_BEFORE[0] - after))


def pytest_terminal_summary(terminalreporter):
    """Missing real data is said loudly, never only as an 's' among the dots."""
    if (SHARED_R2R / "connectivity").is_dir():
        return
    n = sum("real R2R data not found" in str(r.longrepr) for r in terminalreporter.stats.get("skipped", []))
    terminalreporter.write_sep("!", f"REAL R2R DATA MISSING at {SHARED_R2R}", red=True, bold=True)
    terminalreporter.write_line(f"The tests of the real-data path did not run ({n} skipped that needed it). "
                                "Under CI or LANA_REQUIRE_SHARED_DATA=1 they fail instead.", red=True)


@pytest.fixture(scope="session")
def r2r(r2r_dir):
    from lana_explain.world import r2r_world

    return r2r_world(r2r_dir)


# ------------------------------------------------------------------ the robustness table of docs/reliability.md
# Produced by the suite: after a full, green run of the files below, the table is written to
# tests/out/robustness.md, and with LANA_WRITE_TABLES=1 into docs/reliability.md's block; a run whose table
# differs from the block fails. Each test of the hand-built files says what it asserts with
# `@pytest.mark.outcome(KIND)` (default "refused"): "refused" is checked while it runs (a LanaExplainError or an
# argparse error must be raised, else the test fails), "accepted" (the correct result) and "warned" are
# counted apart, and a test that ends in an exception other than an assertion is counted as "other".
ROBUSTNESS_FILES = {
    "tests/test_bad_input.py": "malformed files and values built by hand (annotations, connectivity, regions, scenes, "
                               "features, checkpoints, results)",
    "tests/test_features_and_errors.py": "missing scans/viewpoints, wrong feature shapes, named errors",
    "tests/test_cli_arguments.py": "out-of-range and misplaced command-line values",
    "tests/test_resources.py": "work beyond the memory budget (attribution chunks, batches, feature caches)",
    "tests/test_output_dir.py": "output directories: symlinked or special files, a second writer, records "
                                "without their run, changed inputs, unsafe names",
    "tests/test_record_validation.py": "tampered explained-episode records and their arrays",
    "tests/test_html_payloads.py": "HTML payloads in every field of a record",
    "tests/test_fuzz_readers.py": "property-based fuzzing (hypothesis, derandomized)",
    "tests/test_kill_resume.py": "SIGKILL during batch explanation, then resume",
}
HAND_BUILT = [f for f in ROBUSTNESS_FILES if f not in ("tests/test_fuzz_readers.py", "tests/test_kill_resume.py")]
OUTCOMES = ("refused", "accepted", "warned")
OUT_DIR = Path(__file__).resolve().parent / "out"
_collected: dict[str, int] = {}
_passed: dict[str, int] = {}
_outcomes: dict[str, dict[str, int]] = {}


def _hypothesis_without_local_constants() -> None:
    """Hypothesis (6.131+) also draws, 5% of the time, constants it parses out of the source of every
    "local" module imported so far (lana_explain's and the tests'), so a derandomized test's examples
    depended on which tests ran before it in the process: the tokenizer fuzz refused 136, 139 or 145 of its
    cases by test order. With no local constants its examples are a function of the test alone (the global
    pool of nasty values stays)."""
    from hypothesis.internal.conjecture import providers

    empty = providers.Constants()
    providers._get_local_constants = lambda: empty
    providers.CONSTANTS_CACHE.cache.clear()


def _worker(config) -> bool:
    """This process is a pytest-xdist worker (`pytest -n 2`): the controller keeps the run's records."""
    return hasattr(config, "workerinput")


def pytest_configure(config):
    _hypothesis_without_local_constants()
    if _worker(config):
        # two workers on two cores: one thread each for torch and for the subprocesses the tests start
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        os.environ.setdefault("MKL_NUM_THREADS", "1")
    config.addinivalue_line("markers", "outcome(kind): what a robustness test asserts: refused (the package's "
                                       "error, checked), accepted (the correct result) or warned")


def _outcome(item) -> str:
    m = item.get_closest_marker("outcome")
    kind = m.args[0] if m else "refused"
    if kind not in OUTCOMES:
        raise pytest.UsageError(f"{item.nodeid}: outcome must be one of {OUTCOMES}, not {kind!r}")
    return kind


def pytest_collection_modifyitems(items):
    for item in items:
        f = item.nodeid.split("::")[0]
        _collected[f] = _collected.get(f, 0) + 1
        if f in HAND_BUILT:
            _outcome(item)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    """A test of the hand-built robustness files that says it asserts a refusal must see one."""
    f = item.nodeid.split("::")[0]
    if f not in HAND_BUILT:
        return (yield)
    import argparse

    from lana_explain.errors import LanaExplainError

    seen: list[str] = []
    init, error = LanaExplainError.__init__, argparse.ArgumentParser.error

    def counting_init(self, *a, **k):
        seen.append(type(self).__name__)
        init(self, *a, **k)

    def counting_error(self, message):
        seen.append("argparse")
        error(self, message)

    LanaExplainError.__init__, argparse.ArgumentParser.error = counting_init, counting_error
    try:
        result = yield
    except (AssertionError, pytest.fail.Exception, pytest.skip.Exception, pytest.xfail.Exception, KeyboardInterrupt):
        raise                       # a failed assertion or pytest's own outcome: not an exception of the code
    except BaseException:
        _outcomes.setdefault(f, {}).setdefault("other", 0)
        _outcomes[f]["other"] += 1
        raise
    finally:
        LanaExplainError.__init__, argparse.ArgumentParser.error = init, error
    kind = _outcome(item)
    if kind == "refused" and not seen:
        pytest.fail(f"{item.nodeid} is counted as refused, but no LanaExplainError or argparse error was raised: "
                    "mark it @pytest.mark.outcome('accepted') or ('warned') if that is what it asserts",
                    pytrace=False)
    _outcomes.setdefault(f, {}).setdefault(kind, 0)
    _outcomes[f][kind] += 1
    return result


def pytest_runtest_logreport(report):
    if report.when == "call" and report.passed:
        f = report.nodeid.split("::")[0]
        _passed[f] = _passed.get(f, 0) + 1


def robustness_table() -> str:
    import json

    fuzz = json.loads((OUT_DIR / "fuzz_counts.json").read_text())
    kill = json.loads((OUT_DIR / "kill_resume.json").read_text())
    lines = ["| what was tried | cases | refused with the package's error | accepted (the correct result asserted) "
             "| warned | other exceptions |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for reader, c in fuzz.items():
        lines.append(f"| fuzzed `{reader}` ({', '.join(f'{k} {v}' for k, v in c['kinds'].items())}) | {c['cases']} | "
                     f"{c['refused']} | {c['accepted']} | – | {c['other']} |")
    total = {k: sum(c[k] for c in fuzz.values()) for k in ("cases", "refused", "accepted", "other")}
    lines.append(f"| **all fuzzed readers** (every reader also has cases that must be refused) | **{total['cases']}** "
                 f"| **{total['refused']}** | **{total['accepted']}** | – | **{total['other']}** |")
    for f in HAND_BUILT:
        o = _outcomes.get(f, {})
        lines.append(f"| {ROBUSTNESS_FILES[f]} (`{f}`, one test each) | {_collected.get(f, 0)} | {o.get('refused', 0)} "
                     f"| {o.get('accepted', 0)} | {o.get('warned', 0)} | {o.get('other', 0)} |")
    lines.append(f"| SIGKILL at random points while `lana-explain explain` writes, each followed by a rerun "
                 f"(`tests/test_kill_resume.py`) | {kill['kills']} kills | – | – | – | {kill['other']} |")
    lines.append("")
    lines.append(f"After the kills (counted before the test's assertions): {kill['records']} of {kill['expected']} "
                 f"episode records, {kill['lost']} lost, {kill['duplicated']} duplicated, {kill['torn']} torn lines; "
                 f"`episodes.jsonl` "
                 f"{'byte-identical' if kill['identical'] else 'different from'} and `summary.json` "
                 f"{'byte-identical' if kill['summary_identical'] else 'different from'} to an uninterrupted run's.")
    return "\n".join(lines) + "\n"


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """Under xdist: a worker's counts of what it collected (every worker collects every test) and of what
    its robustness tests asserted (each test runs in one worker) join the controller's."""
    out = getattr(node, "workeroutput", {})
    for f, n in out.get("lana_collected", {}).items():
        _collected[f] = max(_collected.get(f, 0), n)
    for f, kinds in out.get("lana_outcomes", {}).items():
        for kind, n in kinds.items():
            _outcomes.setdefault(f, {}).setdefault(kind, 0)
            _outcomes[f][kind] += n


def pytest_sessionfinish(session, exitstatus):
    import re

    if _worker(session.config):
        session.config.workeroutput.update(lana_collected=_collected, lana_outcomes=_outcomes)
        return
    changed = _tree_changes()
    if changed:
        print("\nthe tests changed files in the checkout (a test must write under its tmp_path):\n  "
              + "\n  ".join(changed[:20]))
        session.exitstatus = 1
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
        print("\ndocs/reliability.md's robustness table differs from this run's (tests/out/robustness.md): refresh "
              "it with LANA_WRITE_TABLES=1 .venv/bin/python -m pytest -q")
        session.exitstatus = 1
