"""Mutation testing (mutmut 3) of the modules whose numbers the toolkit reports, each against its fast tests.

    .venv/bin/pip install mutmut==3.10.0        # not in environment.txt: only this script needs it
    .venv/bin/python benchmarks/mutation.py [--group metrics ...] [--work /tmp/lana_mutation] [--max-children 2]

Each group is run in a scratch copy of the committed tree (`git archive HEAD`, so the repository is never
touched) with its own mutmut configuration: the group's modules are mutated and only the group's test files
run. The scores per module (killed / (killed + survived); timeouts count as killed, mutants no test reaches
as survived) and every survivor's name go to benchmarks/results/mutation.json; `mutmut show NAME` in the
scratch copy prints a survivor's diff.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: group -> (modules mutated, test files run)
GROUPS = {
    "metrics": (["lana_explain/metrics/navigation.py", "lana_explain/metrics/paired.py"],
                ["tests/test_metrics_navigation.py", "tests/test_compare_stats.py"]),
    "cider": (["lana_explain/metrics/cider.py"], ["tests/test_cider.py"]),
    "claims": (["lana_explain/metrics/claims.py"], ["tests/test_claims.py", "tests/test_claims_evidence.py"]),
    "report_truth": (["lana_explain/explain/report_truth.py"], ["tests/test_report_truth.py"]),
    "failures": (["lana_explain/explain/failures.py"], ["tests/test_failures.py"]),
    "faithfulness": (["lana_explain/explain/faithfulness.py"], ["tests/test_faithfulness.py"]),
    "compare": (["lana_explain/explain/compare.py"], ["tests/test_compare_stats.py"]),
    "files": (["lana_explain/files.py", "lana_explain/schema.py", "lana_explain/outdir.py"],
              ["tests/test_files.py", "tests/test_schema.py", "tests/test_outdir.py", "tests/test_bad_input.py",
               "tests/test_output_dir.py", "tests/test_record_validation.py"]),
    "batch": (["lana_explain/explain/batch.py"], ["tests/test_batch.py"]),
    "results": (["lana_explain/metrics/results.py"], ["tests/test_results_file.py"]),
    "language": (["lana_explain/metrics/language.py"], ["tests/test_language.py"]),
}

KILLED = {"killed", "timeout", "segfault", "suspicious"}
SURVIVED = {"survived", "no tests"}


def scratch_copy(work: Path) -> None:
    """The committed tree (tracked files at HEAD) in `work`, fresh."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=REPO, check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(work)], input=archive, check=True)


def write_config(work: Path, modules: list[str], tests: list[str], max_children: int) -> None:
    text = (work / "pyproject.toml").read_text()
    if "[tool.mutmut]" in text:
        raise SystemExit("pyproject.toml has its own [tool.mutmut]: this script writes the configuration")
    lines = ["", "[tool.mutmut]", 'source_paths = ["lana_explain"]',
             f"only_mutate = {json.dumps(modules)}",
             f"pytest_add_cli_args_test_selection = {json.dumps(tests)}",
             'pytest_add_cli_args = ["-p", "no:cacheprovider", "-x", "-q"]',
             f"max_children = {max_children}"]
    (work / "pyproject.toml").write_text(text + "\n".join(lines) + "\n")


def results(work: Path) -> dict[str, str]:
    """mutant name -> status, from `mutmut results --all true`."""
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work,
                         capture_output=True, text=True, check=True).stdout
    status = {}
    for line in out.splitlines():
        name, _, st = line.strip().rpartition(": ")
        if name:
            status[name] = st.strip()
    return status


def module_of(mutant: str, modules: list[str]) -> str:
    """`lana_explain.metrics.navigation.x_spl__mutmut_3` -> lana_explain/metrics/navigation.py."""
    for m in modules:
        if mutant.startswith(m[:-3].replace("/", ".") + "."):
            return m
    return "?"


def run_group(name: str, work_root: Path, max_children: int) -> dict:
    modules, tests = GROUPS[name]
    work = work_root / name
    scratch_copy(work)
    write_config(work, modules, tests, max_children)
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    env.pop("CI", None)
    t0 = time.time()
    run = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children)], cwd=work,
                         env=env, capture_output=True, text=True)
    seconds = time.time() - t0
    if run.returncode not in (0, 1):
        sys.stderr.write(run.stdout[-4000:] + run.stderr[-4000:])
        raise SystemExit(f"mutmut run of group {name} failed ({run.returncode})")
    by_module: dict[str, dict] = {m: {"killed": 0, "survived": 0, "other": 0, "survivors": []} for m in modules}
    for mutant, st in sorted(results(work).items()):
        m = by_module.setdefault(module_of(mutant, modules), {"killed": 0, "survived": 0, "other": 0, "survivors": []})
        if st in KILLED:
            m["killed"] += 1
        elif st in SURVIVED:
            m["survived"] += 1
            m["survivors"].append(f"{mutant} ({st})")
        else:
            m["other"] += 1
    for m in by_module.values():
        n = m["killed"] + m["survived"]
        m["score"] = round(m["killed"] / n, 3) if n else None
    return {"group": name, "tests": tests, "seconds": round(seconds), "modules": by_module}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--group", action="append", choices=sorted(GROUPS), help="default: every group")
    p.add_argument("--work", default="/tmp/lana_mutation", help="scratch copies (one per group), replaced")
    p.add_argument("--max-children", type=int, default=2)
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "mutation.json"))
    args = p.parse_args(argv)
    out = Path(args.out)
    done = json.loads(out.read_text()) if out.is_file() else {}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    for name in args.group or sorted(GROUPS):
        r = run_group(name, Path(args.work), args.max_children)
        r.update(commit=commit, date=time.strftime("%Y-%m-%d"))
        done[name] = r
        out.write_text(json.dumps(done, indent=1) + "\n")
        for m, s in r["modules"].items():
            print(f"{name:13s} {m:45s} killed {s['killed']:4d} survived {s['survived']:4d} score {s['score']}"
                  f"  ({r['seconds']} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
