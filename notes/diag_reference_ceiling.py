"""Session 4 diagnostic: the reference ceiling of BLEU-4 / CIDEr: one reference of each val_unseen path
scored against its other two (leave-one-out), on toy or on R2R.

    .venv/bin/python notes/diag_reference_ceiling.py toy
    .venv/bin/python notes/diag_reference_ceiling.py r2r:../shared/data/r2r
"""
import collections, sys
from lana_explain.world import load_world
from lana_explain.metrics.language import language_metrics
world = load_world(sys.argv[1] if len(sys.argv) > 1 else "toy")
eps = world.episodes("val_unseen")
by = collections.defaultdict(list)
for e in eps:
    by[e.path_id].append(e.instruction)
for k in range(3):
    cand = {p: v[k] for p, v in by.items() if len(v) >= 3}
    refs = {p: [x for j, x in enumerate(v) if j != k] for p, v in by.items() if len(v) >= 3}
    m = language_metrics(cand, refs, spice=False)
    print(k, len(cand), {a: round(b, 4) for a, b in m.items() if a in ("bleu_4", "cider")})
