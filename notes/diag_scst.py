"""Session 10 diagnostic: self-critical sequence training (Rennie et al. 2017) of the speaker's own modules
(D^l = language_decoder, F^l = word_head) on the shipped LANA_mt: the follower (E^l, E^r, D^r, F^r) is untouched
by construction, so SR stays exactly the shipped one. Reward: CIDEr-D of each sampled description against its
path's train references (document frequencies of the train reference sets, PTB-like tokens: lowercase,
punctuation dropped); baseline: the mean reward of the other samples of the same route.

    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_scst.py STEPS LR OUT [K] [B] [T]
Prints the mean sample reward every 25 steps, then BLEU-4 / CIDEr of the first 900 toy val_unseen episodes.
INIT=DIR starts from another agent (default: the shipped mt; the session-10 runs started from the one shipped
before it: `git worktree add /tmp/old 07893b2`, INIT=/tmp/old/lana_explain/agents/mt). EVAL_EVERY=N evaluates
every N steps too. The training code's own version is a 'cider' stage (agent/self_critical.py).
"""
import collections, math, os, re, sys, time
import numpy as np, torch
from lana_explain.agent.agent import load_agent
from lana_explain.agent.describe import path_observations, routes_states, _pad_routes, _word_log_probs
from lana_explain.agent.evaluate import evaluate_describe
from lana_explain.world import load_world
torch.set_num_threads(1)
steps, lr, out = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
K = int(sys.argv[4]) if len(sys.argv) > 4 else 5
B = int(sys.argv[5]) if len(sys.argv) > 5 else 16
EVAL_EVERY = int(os.environ.get("EVAL_EVERY", 0))
T = float(sys.argv[6]) if len(sys.argv) > 6 else 1.0   # sampling temperature (the policy is softmax(logits / T))
world = load_world("toy"); world.features.cache_all()
agent = load_agent(os.environ.get("INIT", "mt")); model = agent.model; cfg = model.config; vocab = agent.vocab

def tokens(text):
    return re.sub(r"[^\w\s]", " ", text.lower()).split()
def ngrams(toks):
    return [collections.Counter(tuple(toks[i:i + n]) for i in range(len(toks) - n + 1)) for n in range(1, 5)]

paths, refs = {}, collections.defaultdict(list)
for e in world.episodes("train"):
    k = (e.scan, e.path_id); paths.setdefault(k, e); refs[k].append(e.instruction)
keys = list(paths)
df = collections.Counter()
for k in keys:
    seen = set()
    for r in refs[k]:
        for c in ngrams(tokens(r)):
            seen.update(c)
    df.update(seen)
log_n = math.log(len(keys))
def vec(toks):
    cs = ngrams(toks)
    vs = [{g: f * (log_n - math.log(max(1.0, df.get(g, 0.0)))) for g, f in c.items()} for c in cs]
    return vs, [math.sqrt(sum(x * x for x in v.values())) for v in vs], len(toks)
ref_vecs = {k: [vec(tokens(r)) for r in refs[k]] for k in keys}
def cider_d(hyp_toks, k):
    vh, nh, lh = vec(hyp_toks)
    total = 0.0
    for vr, nr, lr_ in ref_vecs[k]:
        s = 0.0
        for n in range(4):
            val = sum(min(x, vr[n].get(g, 0.0)) * vr[n].get(g, 0.0) for g, x in vh[n].items())
            if nh[n] and nr[n]:
                val /= nh[n] * nr[n]
            s += val * math.exp(-((lh - lr_) ** 2) / (2 * 36.0))
        total += s / 4
    return total / len(ref_vecs[k]) * 10.0

routes = {}
def route(k):
    if k not in routes:
        e = paths[k]; routes[k] = path_observations(world, e.scan, e.path, e.heading)
    return routes[k]

params = []
for n, p in model.named_parameters():
    p.requires_grad_(n.startswith("language_decoder") or n.startswith("word_head"))
    if p.requires_grad: params.append(p)
print("trainable", sum(p.numel() for p in params), "train paths", len(keys), flush=True)
opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.0)
t0 = time.time(); run_r, run_g = [], []
for step in range(steps):
    rng = np.random.default_rng([10, step])
    batch = [keys[i] for i in rng.choice(len(keys), size=B, replace=False)]
    g = torch.Generator().manual_seed(step)
    with torch.no_grad():
        st = routes_states(model, [route(k) for k in batch])
        r, m = _pad_routes([s for s in st for _ in range(K)])
        enc = model.encode_route(r, m)
        model.eval()
        inp = torch.full((B * K, 1), cfg.bos_id, dtype=torch.long); cache = None
        seqs = [[] for _ in range(B * K)]; done = [False] * (B * K)
        for _ in range(cfg.max_words - 1):
            o = model.decode_words(inp, enc.hidden, enc.mask, cache=cache); cache = o.cache
            nxt = torch.multinomial(torch.softmax(_word_log_probs(o.logits[:, -1] / T, cfg), -1), 1, generator=g)[:, 0]
            for i in range(B * K):
                if not done[i]:
                    t = int(nxt[i]); seqs[i].append(t); done[i] = t == cfg.eos_id
            if all(done): break
            inp = nxt[:, None]
    rewards = np.array([cider_d(tokens(" ".join(vocab.itos[t] for t in s if t != cfg.eos_id)), batch[i // K])
                        for i, s in enumerate(seqs)]).reshape(B, K)
    adv = torch.tensor((rewards - (rewards.sum(1, keepdims=True) - rewards) / (K - 1)).reshape(-1), dtype=torch.float)
    L = max(len(s) for s in seqs)
    inp = torch.full((B * K, L), cfg.pad_id, dtype=torch.long); tgt = torch.full((B * K, L), cfg.pad_id, dtype=torch.long)
    for i, s in enumerate(seqs):
        inp[i, 0] = cfg.bos_id; inp[i, 1:len(s)] = torch.tensor(s[:-1]); tgt[i, :len(s)] = torch.tensor(s)
    model.train()
    o = model.decode_words(inp, enc.hidden, enc.mask)
    logp = _word_log_probs(o.logits / T, cfg).gather(2, tgt[..., None])[..., 0]
    valid = tgt != cfg.pad_id
    loss = -(adv[:, None] * logp * valid).sum() / valid.sum()
    for gr in opt.param_groups:
        gr["lr"] = lr * min(1.0, (step + 1) / 20)
    opt.zero_grad(set_to_none=True); loss.backward(); torch.nn.utils.clip_grad_norm_(params, 1.0); opt.step()
    run_r.append(rewards.mean()); run_g.append(np.mean([len(s) for s in seqs]))
    if EVAL_EVERY and (step + 1) % EVAL_EVERY == 0 and step + 1 < steps:
        model.eval(); mtr, _ = evaluate_describe(agent, world, world.episodes("val_unseen")[:900])
        print("step", step + 1, "val_unseen900", round(mtr["bleu_4"], 4), round(mtr["cider"], 4), flush=True)
    if (step + 1) % 25 == 0:
        print(step + 1, "reward", round(float(np.mean(run_r)), 4), "len", round(float(np.mean(run_g)), 1),
              round(time.time() - t0, 1), flush=True); run_r, run_g = [], []
model.eval()
for p in model.parameters(): p.requires_grad_(True)
agent.save(out, overwrite=True)
eps = world.episodes("val_unseen")[:900]
mtr, _ = evaluate_describe(agent, world, eps)
print("val_unseen900", round(mtr["bleu_4"], 4), round(mtr["cider"], 4), flush=True)
