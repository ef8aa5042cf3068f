"""Session 8 diagnostic: seconds per training step by kind (IF teacher-forced, IF sampled, IG), d = 128, one
thread; the mean of steps 3-8 from a fresh model. Run two checkouts in turns to compare code side by side:

    git worktree add /work/oldtree 0ad2d8e
    for i in 1 2 3 4 5; do for t in /work/oldtree /work/main; do
        (cd $t && OMP_NUM_THREADS=1 PYTHONPATH=$t /work/main/.venv/bin/python /work/main/notes/diag_step_times.py)
    done; done

Session 8 (0ad2d8e vs the code of 08b474c: instruction K/V once per rollout, panorama geometry cached, one
masked_fill skipped): medians of 5 pairs, IF teacher-forced 1.92 -> 1.71 s,
IF sampled 1.76 -> 1.40 s, IG 0.62 -> 0.64 s (single runs of the same code varied by up to 35%).
"""
import sys, time, json, numpy as np, torch
from lana_explain.agent.train import TrainConfig, _build_model, if_loss, ig_loss
from lana_explain.data.vocab import Vocabulary
from lana_explain.world import load_world
torch.set_num_threads(1)
world = load_world("toy"); world.features.cache_all()
eps = world.episodes("train"); vocab = Vocabulary.build(e.instruction for e in eps)
cfg = TrainConfig(recipe="mt"); torch.manual_seed(0)
model = _build_model(cfg, vocab, world.features.dim).train()
opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
out = {}
for kind in ("if_tf", "if_sf", "ig"):
    ts = []
    for step in range(8):
        rng = np.random.default_rng([0, step, 0])
        batch = [eps[i] for i in rng.choice(len(eps), size=32, replace=False)]
        t0 = time.perf_counter()
        if kind == "ig": loss, _ = ig_loss(model, vocab, world, batch, 0.1, 0.5, np.random.default_rng([0, step, 2]))
        else: loss, _ = if_loss(model, vocab, world, batch, kind == "if_tf", torch.Generator().manual_seed(step), 15, 4)
        opt.zero_grad(set_to_none=True); loss.backward(); opt.step()
        ts.append(time.perf_counter() - t0)
    out[kind] = round(sum(ts[2:]) / 6, 4)
print(json.dumps(out))
