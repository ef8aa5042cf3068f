"""Benchmark the explanation engine (issue "Performance and scale"): one run, every ratio side by side.

Usage: .venv/bin/python benchmarks/bench_explain.py [--quick | --step-cost | --profile-ig]
Writes benchmarks/results/explain.json and the table in benchmarks/README.md (between its markers);
the same numbers are printed by `lana-explain bench --json`. `--profile-ig [paper|tiny]`: the IG case under
torch.profiler, and the bound a perfect batch could reach (results/ig_profile.json, ig_profile_tiny.json).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from lana_explain.bench import bench_step_cost, format_table, profile_ig, random_agent, run_benchmarks
from lana_explain.files import atomic_file, atomic_write_json

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a smoke run (small sizes), not for the table")
    ap.add_argument("--step-cost", action="store_true", help="only the per-step cost vs t and instruction length "
                                                              "(results/step_cost.json and step_cost.png)")
    ap.add_argument("--profile-ig", nargs="?", const="paper", choices=("paper", "tiny"),
                    help="only the profile of IG batched vs one point: paper size, random weights (default; "
                         "results/ig_profile.json) or tiny, the shipped LANA_mt (results/ig_profile_tiny.json)")
    args = ap.parse_args()
    if args.step_cost:
        step_cost()
        return
    if args.profile_ig:
        from lana_explain.agent import load_agent
        from lana_explain.world import load_world

        mt = load_agent("mt")
        r = profile_ig(load_world("toy"), mt if args.profile_ig == "tiny" else random_agent("paper", mt.vocab))
        name = "ig_profile.json" if args.profile_ig == "paper" else "ig_profile_tiny.json"
        atomic_write_json(HERE / "results" / name, r, indent=1)
        print(json.dumps(r, indent=1))
        return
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


def step_cost() -> None:
    """Per-step cost against t (1..15) and instruction length (20..200 words): JSON and a plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lana_explain.agent import load_agent
    from lana_explain.viz.style import save_figure
    from lana_explain.world import load_world

    r = bench_step_cost(load_world("toy"), load_agent("mt").vocab)
    atomic_write_json(HERE / "results" / "step_cost.json", r, indent=1)
    fig, (a, b) = plt.subplots(1, 2, figsize=(6.9, 2.4))
    a.plot(range(1, len(r["per_step_s"]) + 1), r["per_step_s"], marker="o")
    a.set_xlabel("step t")
    a.set_ylabel("seconds (action + report)")
    a.set_title("explained step vs t (tiny)")
    n = sorted(int(k) for k in r["episode_s_by_words"])
    b.plot(n, [r["episode_s_by_words"][k] for k in n], marker="o")
    b.set_xlabel("instruction words")
    b.set_ylabel("seconds (6-step episode)")
    b.set_title("episode vs instruction length")
    a.set_ylim(bottom=0)
    b.set_ylim(bottom=0)
    fig.tight_layout()
    save_figure(fig, HERE / "results" / "step_cost.png")
    print(json.dumps(r))


if __name__ == "__main__":
    main()
