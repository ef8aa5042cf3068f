"""How many IG points words, views and route steps need (README "Explaining an episode").

Usage: .venv/bin/python notes/diag_ig_points.py
1. LANA_mt on the first 6 toy val_unseen episodes, every step, 32 points, no doubling: the share of
   word / view / route (first report word) attributions whose |delta| > 0.05 |F(x) - F(x')| + 0.01.
2. Episode 0's middle step, its first 4 report words, LANA_mt and LANA_st (st-speaker on the
   st-follower's route): (F(x) - F(x'), delta) at 16, 64, 256 and 1024 points.
"""
import numpy as np

from lana_explain.agent import load_agent
from lana_explain.explain import Explainer
from lana_explain.world import load_world

world, mt = load_world("toy"), load_agent("mt")
ex = Explainer(mt, world, n_steps=32, ig_tolerance=None, attention=False)
missed = {"words": [], "views": [], "route": []}
for e in world.episodes("val_unseen")[:6]:
    ep = ex.run(e)
    for t in range(len(ep.steps)):
        for subject in missed:
            a = ex.attribute(ep, t, "integrated_gradients", subject, store=False, word=0 if subject == "route" else None)
            missed[subject].append(abs(a.delta) > 0.05 * abs(a.target_value - a.baseline_value) + 0.01)
for k, v in missed.items():
    print(f"{k}: {len(v)} attributions at 32 points, share past the tolerance {np.mean(v):.2f}")
pairs = (("LANA_mt", mt, None), ("LANA_st", load_agent("st-follower"), load_agent("st-speaker")))
for name, agent, speaker in pairs:
    for n in (16, 64, 256, 1024):
        ex = Explainer(agent, world, speaker=speaker, n_steps=n, ig_tolerance=None, attention=False)
        ep = ex.run(world.episodes("val_unseen")[0])
        t = len(ep.steps) // 2
        out = []
        for w in range(min(4, len(ep.steps[t].report.words))):
            a = ex.attribute(ep, t, "integrated_gradients", "route", word=w, store=False)
            out.append((round(a.target_value - a.baseline_value, 4), round(a.delta, 4)))
        print(name, n, "points: (gap, delta) per word", out, flush=True)
