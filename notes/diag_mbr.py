"""Session 7 diagnostic: minimum-Bayes-risk decoding. Greedy plus N sampled descriptions per path (first 900
val_unseen episodes); keep the one with the highest mean CIDEr-like similarity (TF-IDF n-grams, IDF from the train
instructions) to the others.  .venv/bin/python notes/diag_mbr.py 16 0.7   ->  greedy 0.334, MBR 0.327 (CIDEr)"""
import collections, sys, json, time
import torch, numpy as np
from lana_explain.agent.agent import load_agent
from lana_explain.world import load_world
from lana_explain.agent.describe import path_observations, routes_states, describe_states, _pad_routes, _word_log_probs
from lana_explain.metrics.language import language_metrics
from lana_explain.data.vocab import detokenize
torch.set_num_threads(1)
N = int(sys.argv[1]) if len(sys.argv) > 1 else 16
temp = float(sys.argv[2]) if len(sys.argv) > 2 else 0.7
w = load_world("toy"); a = load_agent("mt"); m = a.model.eval(); cfg = m.config
eps = w.episodes("val_unseen")[:900]
paths, refs = {}, collections.defaultdict(list)
for e in eps:
    k = f"{e.scan}/{e.path_id}"; paths.setdefault(k, e); refs[k].append(e.instruction)
keys = list(paths)
routes = [path_observations(w, paths[k].scan, paths[k].path, paths[k].heading) for k in keys]
with torch.no_grad():
    states = routes_states(m, routes)
greedy = describe_states(m, a.vocab, states)
g = torch.Generator().manual_seed(0)
@torch.no_grad()
def sample(st, n):
    route, mask = _pad_routes([st] * n)
    enc = m.encode_route(route, mask)
    inp = torch.full((n, 1), cfg.bos_id, dtype=torch.long); cache = None
    seqs = [[] for _ in range(n)]; done = [False] * n
    for _ in range(cfg.max_words - 1):
        out = m.decode_words(inp, enc.hidden, enc.mask, cache=cache); cache = out.cache
        logp = _word_log_probs(out.logits[:, -1], cfg)
        nxt = torch.multinomial(torch.softmax(logp / temp, -1), 1, generator=g).squeeze(1)
        for i in range(n):
            if done[i]: continue
            t = int(nxt[i])
            if t == cfg.eos_id: done[i] = True
            else: seqs[i].append(t)
        if all(done): break
        inp = nxt[:, None]
    return [detokenize([a.vocab.itos[j] for j in s]) for s in seqs]

def grams(text):
    t = text.lower().replace(".", " .").replace(",", " ,").split()
    return t, [collections.Counter(tuple(t[i:i+n]) for i in range(len(t)-n+1)) for n in range(1,5)]
tr = collections.defaultdict(list)
for e in w.episodes("train"): tr[(e.scan, e.path_id)].append(e.instruction)
df = collections.Counter()
for v in tr.values():
    seen = set()
    for x in v:
        for c in grams(x)[1]: seen.update(c)
    df.update(seen)
ND = len(tr)
import math
def vec(text):
    t, cs = grams(text)
    out = []
    for c in cs:
        v = {g: f * math.log(ND / max(df.get(g, 0), 1)) for g, f in c.items()}
        out.append((v, math.sqrt(sum(x*x for x in v.values())) or 1.0))
    return len(t), out
def sim(a, b):
    la, va = a; lb, vb = b
    s = 0.0
    for (x, nx), (y, ny) in zip(va, vb):
        s += sum(min(x[g], y.get(g, 0)) * y.get(g,0) for g in x if g in y) / (nx * ny)
    return s / 4 * math.exp(-((la - lb) ** 2) / 72)
t0 = time.time()
chosen = {}
for k, st, gd in zip(keys, states, greedy):
    cands = [gd.text] + sample(st, N)
    # consensus: each candidate scored by CIDEr-D against the others (lowercase, simple tokens)
    vecs = [vec(c) for c in cands]
    scores = [np.mean([sim(vecs[i], vecs[j]) for j in range(len(cands)) if j != i]) for i in range(len(cands))]
    chosen[k] = cands[int(np.argmax(scores))]
print("sample+mbr s", round(time.time() - t0, 1))
gm = language_metrics({k: d.text or "." for k, d in zip(keys, greedy)}, refs, spice=False)
mm = language_metrics(chosen, refs, spice=False)
print("greedy", round(gm["bleu_4"], 4), round(gm["cider"], 4))
print("mbr N", N, "T", temp, round(mm["bleu_4"], 4), round(mm["cider"], 4))
