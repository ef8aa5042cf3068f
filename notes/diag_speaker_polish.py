"""Session 8 diagnostic: IG-only steps on the shipped LANA_mt that update only the speaker's own modules
(D^l = language_decoder, F^l = word_head), so that the follower is untouched by construction. Does the
speaker's CIDEr rise without costing SR?

    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_speaker_polish.py 800 language_decoder,word_head 1e-3 /tmp/pol_dl
    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_speaker_polish.py 800 language_decoder,word_head 3e-3 /tmp/pol_dl3

Arguments: steps, comma-separated parameter-name prefixes to train, peak learning rate (50-step warm-up,
cosine to 5%), output directory. Prints the running IG loss every 50 steps and BLEU-4 / CIDEr of the
first 900 toy val_unseen episodes at the end (the shipped agent: 0.278 / 0.334).
"""
import sys, time, json, math
import numpy as np, torch
from lana_explain.agent.agent import load_agent, LanaAgent
from lana_explain.agent.train import ig_loss, DEFAULT_AUGMENT_PATHS
from lana_explain.agent.evaluate import evaluate_describe
from lana_explain.world import load_world
from lana_explain.world.toy2.world import toy2_augmented_episodes
torch.set_num_threads(1)
steps, prefixes, lr, out = int(sys.argv[1]), sys.argv[2].split(","), float(sys.argv[3]), sys.argv[4]
world = load_world("toy"); world.features.cache_all()
agent = load_agent("mt"); model = agent.model
train_eps = world.episodes("train") + toy2_augmented_episodes(world, DEFAULT_AUGMENT_PATHS)
params = []
for n, p in model.named_parameters():
    p.requires_grad_(any(n.startswith(x) for x in prefixes)) 
    if p.requires_grad: params.append(p)
print("trainable", sum(p.numel() for p in params), flush=True)
opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.01)
model.train(); t0 = time.time(); run = []
for step in range(steps):
    torch.manual_seed(step)
    rng = np.random.default_rng([0, 90000 + step, 0])
    batch = [train_eps[i] for i in rng.choice(len(train_eps), size=32, replace=False)]
    for g in opt.param_groups:
        g["lr"] = lr * min(1.0, (step + 1) / 50) * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * step / steps)))
    loss, st = ig_loss(model, agent.vocab, world, batch, 0.1, 0.5, np.random.default_rng([0, 90000 + step, 2]))
    opt.zero_grad(set_to_none=True); loss.backward(); torch.nn.utils.clip_grad_norm_(params, 1.0); opt.step()
    run.append(st["ig_loss"])
    if (step + 1) % 50 == 0:
        print(step + 1, round(np.mean(run), 4), round(time.time() - t0, 1), flush=True); run = []
model.eval()
for p in model.parameters(): p.requires_grad_(True)
agent.save(out, overwrite=True)
eps = world.episodes("val_unseen")[:900]
m, _ = evaluate_describe(agent, world, eps)
print("val_unseen900", round(m["bleu_4"], 4), round(m["cider"], 4), flush=True)
