"""Session 9 diagnostic: a second mixed refine stage on top of a refined checkpoint (does CIDEr keep rising?).

    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_refine2.py --init /tmp/exp/mix11/final --ratio 1,1 --out /tmp/exp/mix11b

The stages are DEFAULT_STAGES + `--prior` 1,200-step 1:1 refines (the checkpoint's own history, so the global
step continues after them) + this stage; Adam restarts, cosine from the config's lr. A third stage:

    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_refine2.py --init /tmp/exp/mix11b/final --prior 2 --out /tmp/exp/mix11c"""
import argparse, json
import torch
from lana_explain.agent.train import Stage, TrainConfig, train, DEFAULT_STAGES, DEFAULT_AUGMENT_PATHS
p = argparse.ArgumentParser()
p.add_argument("--init", required=True)
p.add_argument("--steps", type=int, default=1200)
p.add_argument("--ratio", default="1,1")
p.add_argument("--tf", type=float, default=0.75)
p.add_argument("--prior", type=int, default=1, help="1:1 refine stages of 1,200 steps already in --init")
p.add_argument("--out", required=True)
a = p.parse_args()
torch.set_num_threads(1)
ratio = tuple(int(x) for x in a.ratio.split(","))
names = ["refine"] + [f"refine{i}" for i in range(2, a.prior + 2)]
stages = list(DEFAULT_STAGES) + [Stage(n, 1200, (1, 1), 0.75) for n in names[:-1]] + [Stage(names[-1], a.steps, ratio, a.tf)]
cfg = TrainConfig(recipe="mt", world="toy", stages=stages, pretrained=a.init, augment_paths=DEFAULT_AUGMENT_PATHS,
                  eval_every=a.steps // 2, eval_episodes=200, checkpoint_every=10**6, log_every=50)
train(cfg, a.out, progress=False, log=lambda r: print(json.dumps(r), flush=True))
