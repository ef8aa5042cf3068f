"""Benchmark: the cost of a route description (the explainer's per-step report), cache vs recompute.

Greedy generation of a fixed number of words for a 7-step route, with LANA's key/value cache (one
token's work per word) and with a full recompute of the prefix at every word, for the `tiny` and the
`paper` presets (random weights: the cost does not depend on them). Ratios are measured in one run.

Usage: .venv/bin/python benchmarks/bench_describe.py [--words 30] [--repeats 3] [--out ...]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from lana_explain.model import LanaConfig, LanaModel

REPO = Path(__file__).resolve().parents[1]


@torch.no_grad()
def _time_generation(model: LanaModel, steps: int, words: int, use_cache: bool, repeats: int) -> float:
    g = torch.Generator().manual_seed(0)
    route = torch.randn(1, steps, model.config.d_model, generator=g)
    mask = torch.ones(1, steps, dtype=torch.bool)
    enc = model.encode_route(route, mask)
    best = float("inf")
    for _ in range(repeats):
        inp = torch.full((1, 1), model.config.bos_id, dtype=torch.long)
        cache = None
        t0 = time.perf_counter()
        for _ in range(words):
            if use_cache:
                out = model.decode_words(inp[:, -1:] if cache is not None else inp, enc.hidden, enc.mask, cache=cache)
                cache = out.cache
            else:
                out = model.decode_words(inp, enc.hidden, enc.mask)
            nxt = out.logits[:, -1].argmax(-1, keepdim=True)
            inp = torch.cat([inp, nxt], dim=1)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--words", type=int, default=30)
    ap.add_argument("--steps", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "describe.json"))
    args = ap.parse_args()
    results = {"words": args.words, "route_steps": args.steps, "threads": torch.get_num_threads()}
    for preset in ("tiny", "paper"):
        torch.manual_seed(0)
        cfg = getattr(LanaConfig, preset)(3000, view_dim=512, dropout=0.0)
        model = LanaModel(cfg).eval()
        cached = _time_generation(model, args.steps, args.words, True, args.repeats)
        full = _time_generation(model, args.steps, args.words, False, args.repeats)
        results[preset] = {"cached_s": round(cached, 4), "recompute_s": round(full, 4),
                           "ratio_recompute_over_cached": round(full / cached, 2),
                           "cached_ms_per_word": round(1000 * cached / args.words, 2)}
        print(preset, results[preset], flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
