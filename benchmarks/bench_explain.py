"""Benchmark the explanation engine (issue "Performance and scale"): one run, every ratio side by side.

Usage: .venv/bin/python benchmarks/bench_explain.py [--quick]
Writes benchmarks/results/explain.json and the table in benchmarks/README.md (between its markers);
the same numbers are printed by `lana-explain bench --json`.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from lana_explain.bench import format_table, run_benchmarks
from lana_explain.files import atomic_file, atomic_write_json

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a smoke run (small sizes), not for the table")
    args = ap.parse_args()
    r = run_benchmarks(quick=args.quick, progress=lambda m: print(m, file=sys.stderr))
    print(json.dumps(r, indent=1))
    if args.quick:
        return
    atomic_write_json(HERE / "results" / "explain.json", r, indent=1)
    readme = HERE / "README.md"
    text = readme.read_text() if readme.exists() else "# Benchmarks\n\n<!-- explain-bench:begin -->\n<!-- explain-bench:end -->\n"
    block = re.compile(r"(<!-- explain-bench:begin -->\n).*?(<!-- explain-bench:end -->)", re.S)
    with atomic_file(readme) as tmp:
        tmp.write_text(block.sub(lambda m: m.group(1) + format_table(r) + m.group(2), text))


if __name__ == "__main__":
    main()
