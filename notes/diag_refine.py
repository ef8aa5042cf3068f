"""Session 4 diagnostic: continue the shipped LANA_mt with one extra stage (is it under-trained on IF or IG?).

    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_refine.py --ratio 0,1 --tf 1.0 --out /tmp/if_tf   # IF only, teacher-forced
    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_refine.py --ratio 1,0 --out /tmp/ig               # IG only

The optimizer state is not shipped, so Adam restarts (no warm-up: the global step is past it)."""
import argparse, json, sys
import torch
from lana_explain.agent.train import Stage, TrainConfig, train, DEFAULT_STAGES, DEFAULT_AUGMENT_PATHS
p = argparse.ArgumentParser()
p.add_argument("--steps", type=int, default=300)
p.add_argument("--ratio", default="0,1")
p.add_argument("--tf", type=float, default=1.0)
p.add_argument("--sched", default="cosine")
p.add_argument("--out", required=True)
a = p.parse_args()
torch.set_num_threads(1)
ratio = tuple(int(x) for x in a.ratio.split(","))
stages = list(DEFAULT_STAGES) + [Stage("refine", a.steps, ratio, a.tf, a.sched)]
cfg = TrainConfig(recipe="mt", world="toy", stages=stages, pretrained="lana_explain/agents/mt",
                  augment_paths=DEFAULT_AUGMENT_PATHS,
                  eval_every=a.steps // 2, eval_episodes=200, checkpoint_every=10**6, log_every=25)
train(cfg, a.out, progress=False, log=lambda r: print(json.dumps(r), flush=True))
