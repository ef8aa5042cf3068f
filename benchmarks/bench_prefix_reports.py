"""Benchmark: reports of a route so far vs whole-route descriptions, for agents trained with and without
route-prefix training of D^l (toy houses; reference paths only, greedy).

For each path of the split (the first `--paths`): the whole route (STOP state last) is described and
scored against the path's instructions (BLEU-4, CIDEr); every prefix of t = 1 .. n-1 moves is described
as a rollout's route so far (no STOP state) and scored against `prefix_reference` of the path's
instructions (where one is defined), and counted as a stop claim when it has the word "stop" or
"wait", and as naming an unvisited region when it names a room type (toy region labels, "hall" and
"corridor" for the hallway) that none of the prefix's viewpoints has. An approximation of the
explainer's `reports` measure, for comparing training recipes.

Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_prefix_reports.py AGENT_DIR [AGENT_DIR ...]
       [--split val_unseen] [--paths 150]
"""
from __future__ import annotations

import argparse
import json
import re

from lana_explain.agent import load_agent, path_observations, routes_states
from lana_explain.agent.describe import describe_states
from lana_explain.agent.train import prefix_reference
from lana_explain.metrics.language import language_metrics
from lana_explain.world import load_world

_SYNONYMS = {"hallway": ("hallway", "hall", "corridor")}


def _named_regions(text: str, labels) -> set[str]:
    return {lab for lab in labels for w in _SYNONYMS.get(lab, (lab,)) if re.search(rf"\b{w}\b", text)}


def measure(agent, world, split: str, n_paths: int) -> dict:
    paths: dict = {}
    for e in world.episodes(split):
        paths.setdefault((e.scan, e.path_id), []).append(e)
    keys = list(paths)[:n_paths]
    whole = agent.describe(world, [paths[k][0] for k in keys], batch_size=64)
    full = language_metrics({i: d.text or "." for i, d in enumerate(whole)},
                            {i: [e.instruction for e in paths[k]] for i, k in enumerate(keys)}, spice=False)
    items = []          # (key, t)
    for k in keys:
        e = paths[k][0]
        items += [(k, t) for t in range(1, len(e.path) - 1)]
    texts = []
    for i in range(0, len(items), 64):
        chunk = items[i:i + 64]
        routes = [path_observations(world, k[0], paths[k][0].path[: t + 1], paths[k][0].heading, stop=False)
                  for k, t in chunk]
        texts += [d.text for d in describe_states(agent.model, agent.vocab, routes_states(agent.model, routes))]
    cands, refs, stops, unvisited = {}, {}, 0, 0
    for j, ((k, t), text) in enumerate(zip(items, texts)):
        e = paths[k][0]
        low = text.lower()
        stops += bool(re.search(r"\b(stop|wait)\b", low))
        regions = world.regions(e.scan) or {}
        visited = {regions.get(vp) for vp in e.path[: t + 1]}
        unvisited += bool(_named_regions(low, set(regions.values())) - visited)
        r = [x for x in (prefix_reference(ep, t) for ep in paths[k]) if x]
        if r:
            cands[j], refs[j] = text or ".", r
    pre = language_metrics(cands, refs, spice=False)
    return {"paths": len(keys), "reports": len(items), "prefix_bleu_4": pre["bleu_4"], "prefix_cider": pre["cider"],
            "stop_claim_rate": stops / max(len(items), 1), "unvisited_region_rate": unvisited / max(len(items), 1),
            "full_bleu_4": full["bleu_4"], "full_cider": full["cider"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("agents", nargs="+")
    ap.add_argument("--world", default="toy")
    ap.add_argument("--split", default="val_unseen")
    ap.add_argument("--paths", type=int, default=150)
    args = ap.parse_args()
    world = load_world(args.world)
    for a in args.agents:
        out = measure(load_agent(a), world, args.split, args.paths)
        print(json.dumps({"agent": a, **{k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()}}),
              flush=True)


if __name__ == "__main__":
    main()
