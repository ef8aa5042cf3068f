"""Session 10 diagnostic: how much CIDEr could re-ranking buy? Greedy + N sampled descriptions (T) per path of the
first 300 val_unseen paths; CIDEr-D of (a) greedy, (b) an oracle that keeps each path's candidate with the best
sentence CIDEr against its references (an upper bound of any re-ranker over this pool), (c) a pragmatic
re-ranker (Fried et al. 2018): speaker mean log-prob + lam * the follower's teacher-forced log-likelihood of the
route given the candidate, both from the same LANA_mt.
    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_oracle.py 16 0.7
"""
import collections, dataclasses, sys, time
import numpy as np, torch
from lana_explain.agent.agent import load_agent
from lana_explain.agent.describe import path_observations, routes_states, describe_states, _pad_routes, _word_log_probs
from lana_explain.agent.follow import FollowRollout, action_targets, teacher_actions
from lana_explain.data.vocab import detokenize
from lana_explain.metrics.language import ptb_tokenize
from lana_explain.world import load_world
from pycocoevalcap.cider.cider import Cider
torch.set_num_threads(1)
N = int(sys.argv[1]) if len(sys.argv) > 1 else 16
temp = float(sys.argv[2]) if len(sys.argv) > 2 else 0.7
P = int(sys.argv[3]) if len(sys.argv) > 3 else 300
w = load_world("toy"); a = load_agent("mt"); m = a.model.eval(); cfg = m.config
paths, refs = {}, collections.defaultdict(list)
for e in w.episodes("val_unseen"):
    k = f"{e.scan}/{e.path_id}"
    if k not in paths and len(paths) >= P: continue
    paths.setdefault(k, e); refs[k].append(e.instruction)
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
    seqs = [[] for _ in range(n)]; lps = [[] for _ in range(n)]; done = [False] * n
    for _ in range(cfg.max_words - 1):
        out = m.decode_words(inp, enc.hidden, enc.mask, cache=cache); cache = out.cache
        logp = _word_log_probs(out.logits[:, -1], cfg)
        nxt = torch.multinomial(torch.softmax(logp / temp, -1), 1, generator=g).squeeze(1)
        for i in range(n):
            if done[i]: continue
            t = int(nxt[i]); lps[i].append(float(logp[i, t]))
            if t == cfg.eos_id: done[i] = True
            else: seqs[i].append(t)
        if all(done): break
        inp = nxt[:, None]
    return [(detokenize([a.vocab.itos[j] for j in s]) or ".", float(np.mean(l))) for s, l in zip(seqs, lps)]

t0 = time.time()
pool = []   # per path: [(text, speaker mean logp)]
for st, gd in zip(states, greedy):
    lp = list(gd.log_probs) + ([gd.eos_log_prob] if gd.eos_log_prob is not None else [])
    pool.append([(gd.text or ".", float(np.mean(lp)))] + sample(st, N))
print("sampling s", round(time.time() - t0, 1), flush=True)

@torch.no_grad()
def follower_ll(pairs):
    """log P_follower(reference actions | candidate) for (path index, text) pairs, teacher-forced."""
    out = []
    for s in range(0, len(pairs), 64):
        chunk = pairs[s:s + 64]
        eps = [dataclasses.replace(paths[keys[p]], instruction=txt) for p, txt in chunk]
        tot = torch.zeros(len(eps))
        def policy(logits, r):
            tgt = action_targets(r.current_observations, teacher_actions(w, r), logits.shape[-1] - 1)
            lsm = torch.log_softmax(logits.float(), -1)
            tot.index_add_(0, torch.tensor(r.active), lsm.gather(1, tgt[:, None])[:, 0])
            return tgt
        FollowRollout(m, a.vocab, w, eps, max_actions=15, policy=policy, keep_steps=False).run()
        out.extend(tot.tolist())
    return out
t0 = time.time()
pairs = [(p, c[0]) for p, cs in enumerate(pool) for c in cs]
fl = follower_ll(pairs)
print("follower s", round(time.time() - t0, 1), flush=True)
fl_per = []; i = 0
for cs in pool:
    fl_per.append(fl[i:i + len(cs)]); i += len(cs)

# one PTB tokenisation of every candidate and reference, then sentence CIDEr-D per candidate column
flat = [c[0] for cs in pool for c in cs] + [r for k in keys for r in refs[k]]
toks = ptb_tokenize(flat)
cand_tok, j = [], 0
for cs in pool:
    cand_tok.append(toks[j:j + len(cs)]); j += len(cs)
gts = {}
for p, k in enumerate(keys):
    gts[p] = toks[j:j + len(refs[k])]; j += len(refs[k])
scores = np.zeros((len(keys), N + 1))
for col in range(N + 1):
    _, s = Cider().compute_score(gts, {p: [cand_tok[p][col]] for p in range(len(keys))})
    scores[:, col] = s
def corpus(pick):
    return float(Cider().compute_score(gts, {p: [cand_tok[p][pick[p]]] for p in range(len(keys))})[0])
print("paths", len(keys), "N", N, "T", temp)
print("greedy CIDEr", round(corpus([0] * len(keys)), 4))
print("mean sample CIDEr", round(float(scores[:, 1:].mean()), 4))
print("oracle CIDEr", round(corpus(list(scores.argmax(1))), 4))
sp = np.array([[c[1] for c in cs] for cs in pool]); fo = np.array(fl_per)
for lam in (0.0, 0.05, 0.1, 0.2, 0.5, 1.0, 1e6):
    pick = list((sp + lam * fo).argmax(1))
    print("rerank lam", lam, "CIDEr", round(corpus(pick), 4), "greedy kept", round(float(np.mean(np.array(pick) == 0)), 3))
