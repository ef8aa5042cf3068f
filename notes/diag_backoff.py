"""Guarded greedy reports with and without backing off from a banned phrase they have begun.

Usage: .venv/bin/python notes/diag_backoff.py [N_EPISODES] [OUT.json]
For LANA_mt on the first N toy val_unseen episodes: `report_quality` under the guard of sessions 3-11
(stop words and unvisited rooms mid-route, nothing on ended routes; the object bans are dropped) with `describe.MAX_BACKOFFS` 0 (mask
the phrase's last word only, as then) and the default, plus how often a guarded mid-route report
repeats a word right after itself ("the dining dining table").
"""
import json
import sys
import time

import lana_explain.agent.describe as describe
import lana_explain.explain.explainer as explainer_mod
import lana_explain.explain.reports as reports_mod
from lana_explain.agent import load_agent
from lana_explain.explain.reports import report_quality
from lana_explain.world import load_world

n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
out_path = sys.argv[2] if len(sys.argv) > 2 else None
world, agent = load_world("toy"), load_agent("mt")
eps = world.episodes("val_unseen")[:n]
captured: list = []
real = describe.describe_states


def recording(model, vocab, states, **kw):
    ds = real(model, vocab, states, **kw)
    if kw.get("bans") is not None:
        captured.extend((d.words, b) for d, b in zip(ds, kw["bans"]) if b)
    return ds


explainer_mod.describe_states = reports_mod.describe_states = recording
real_bans = reports_mod.guard_bans


def rooms_only(vocab, lexicon, visited, ended, objects=None, route=()):
    """Sessions 3-11: stop words and unvisited rooms mid-route, nothing on a route that has ended."""
    return real_bans(vocab, lexicon, visited, ended) if not ended else []


explainer_mod.guard_bans = reports_mod.guard_bans = rooms_only
result = {}
for backoffs in (0, describe.MAX_BACKOFFS):
    describe.MAX_BACKOFFS, captured[:] = backoffs, []
    t0 = time.perf_counter()
    q = report_quality(agent, world, eps, guard=True)
    secs = time.perf_counter() - t0
    repeats = sum(any(a == b for a, b in zip(w, w[1:])) for w, _ in captured)
    result[f"backoffs_{backoffs}"] = {**{k: q[k] for k in ("reports", "prefix_bleu_4", "prefix_cider", "unvisited_region_rate",
                                                           "stop_claim_rate", "unreached_object_rate")},
                                      "guarded_reports": len(captured), "immediate_repeat_rate": repeats / max(len(captured), 1),
                                      "seconds": round(secs, 1),
                                      "examples": [" ".join(w) for w, _ in captured[:12]]}
    print(json.dumps(result[f"backoffs_{backoffs}"], indent=1), flush=True)
if out_path:
    json.dump(result, open(out_path, "w"), indent=1)
