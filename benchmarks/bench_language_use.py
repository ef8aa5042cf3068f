"""Benchmark: does a follower read the instruction? (`lana_explain.agent.evaluate.instruction_use`)

Teacher-forced next-action accuracy along the reference paths of the first `--limit` episodes of a
split with the real instructions, with none ("blind") and with another episode's ("shuffled"), and the
mean pairwise cosine of E^l's word states (1.0 = collapsed). An agent that ignores language scores
the same on all three.

Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_language_use.py [AGENT ...] [--world toy]
       [--split val_unseen] [--limit 300] [--out benchmarks/results/language_use.json]
AGENT: a shipped agent's name (mt, st-follower) or an agent directory.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from lana_explain.agent import load_agent
from lana_explain.agent.evaluate import instruction_use
from lana_explain.world import load_world


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("agents", nargs="*", default=["mt", "st-follower"])
    p.add_argument("--world", default="toy")
    p.add_argument("--split", default="val_unseen")
    p.add_argument("--limit", type=int, default=300)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    world = load_world(a.world)
    eps = world.episodes(a.split)[:a.limit]
    rows = {}
    for name in a.agents:
        t0 = time.perf_counter()
        agent = load_agent(name)
        rows[name] = {**instruction_use(agent, world, eps), "agent": agent.name,
                      "checkpoint_digest": agent.digest, "seconds": round(time.perf_counter() - t0, 2)}
        print(name, json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in rows[name].items()}))
    res = {"world": a.world, "split": a.split, "limit": a.limit, "agents": rows}
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
