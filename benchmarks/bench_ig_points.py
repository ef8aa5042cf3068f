"""How many IG points words, views and route steps need (docs/explaining.md, "Attributions").

    .venv/bin/python benchmarks/bench_ig_points.py [--episodes 6] [--points 16,64,256,1024] [--words 4]

1. LANA_mt on the first EPISODES toy val_unseen episodes, every step, 32 points, no doubling: the share of
   word / view / route (first report word) attributions whose |delta| > 0.05 |F(x) - F(x')| + 0.01
   (the Explainer's `ig_tolerance`).
2. Episode 0's middle step, its first WORDS report words, LANA_mt and LANA_st (st-speaker on the
   st-follower's route): (F(x) - F(x'), delta) at each of POINTS.

The output of the default run on the agents shipped at e33dc42 (2026-12-19) is
benchmarks/results/ig_points_2026-12-19_e33dc42.txt (it ran as notes/diag_ig_points.py then).
"""
from __future__ import annotations

import argparse

import numpy as np

from lana_explain.agent import load_agent
from lana_explain.explain import Explainer
from lana_explain.world import load_world


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--episodes", type=int, default=6, help="val_unseen episodes of part 1")
    ap.add_argument("--points", default="16,64,256,1024", help="IG points of part 2, comma-separated")
    ap.add_argument("--words", type=int, default=4, help="report words of part 2")
    a = ap.parse_args(argv)
    points = [int(x) for x in a.points.split(",")]
    world, mt = load_world("toy"), load_agent("mt")
    ex = Explainer(mt, world, n_steps=32, ig_tolerance=None, attention=False)
    missed: dict[str, list[bool]] = {"words": [], "views": [], "route": []}
    for e in world.episodes("val_unseen")[:a.episodes]:
        ep = ex.run(e)
        for t in range(len(ep.steps)):
            for subject in missed:
                at = ex.attribute(ep, t, "integrated_gradients", subject, store=False,
                                  word=0 if subject == "route" else None)
                missed[subject].append(abs(at.delta) > 0.05 * abs(at.target_value - at.baseline_value) + 0.01)
    for k, v in missed.items():
        print(f"{k}: {len(v)} attributions at 32 points, share past the tolerance {np.mean(v):.2f}", flush=True)
    pairs = (("LANA_mt", mt, None), ("LANA_st", load_agent("st-follower"), load_agent("st-speaker")))
    for name, agent, speaker in pairs:
        for n in points:
            ex = Explainer(agent, world, speaker=speaker, n_steps=n, ig_tolerance=None, attention=False)
            ep = ex.run(world.episodes("val_unseen")[0])
            t = len(ep.steps) // 2
            out = []
            for w in range(min(a.words, len(ep.steps[t].report.words))):
                at = ex.attribute(ep, t, "integrated_gradients", "route", word=w, store=False)
                out.append((round(at.target_value - at.baseline_value, 4), round(at.delta, 4)))
            print(name, n, "points: (gap, delta) per word", out, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
