"""The report guard with and without its object part (objects in none of the rooms reached so far).

Usage: .venv/bin/python notes/diag_object_guard.py [N_EPISODES] [OUT.json]
`report_quality` of LANA_mt (guarded) on the first N toy val_unseen episodes, twice: the guard as
shipped (stop words, unvisited rooms, unreached objects) and with its object bans dropped; the
object check (`unreached_object_rate`) is measured in both.
"""
import json
import sys
import time

import lana_explain.explain.explainer as explainer_mod
import lana_explain.explain.reports as reports_mod
from lana_explain.agent import load_agent
from lana_explain.explain.reports import report_quality
from lana_explain.world import load_world

n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
world, agent = load_world("toy"), load_agent("mt")
eps = world.episodes("val_unseen")[:n]
real = reports_mod.guard_bans


def rooms_only(vocab, lexicon, visited, ended, objects=None, route=()):
    return real(vocab, lexicon, visited, ended)


keys = ("reports", "prefix_bleu_4", "prefix_cider", "unvisited_region_rate", "stop_claim_rate", "unreached_object_rate",
        "own_unreached_object_rate", "reference_unreached_object_rate")
out = {}
for name, guard in (("rooms_and_objects", real), ("rooms_only", rooms_only)):
    reports_mod.guard_bans = explainer_mod.guard_bans = guard
    t0 = time.perf_counter()
    q = report_quality(agent, world, eps, guard=True)
    out[name] = {k: q[k] for k in keys} | {"seconds": round(time.perf_counter() - t0, 1)}
    print(name, json.dumps(out[name]), flush=True)
reports_mod.guard_bans = explainer_mod.guard_bans = real
q = report_quality(agent, world, eps, guard=False)
out["unconstrained"] = {k: q[k] for k in keys}
print("unconstrained", json.dumps(out["unconstrained"]), flush=True)
if len(sys.argv) > 2:
    json.dump(out, open(sys.argv[2], "w"), indent=1)
