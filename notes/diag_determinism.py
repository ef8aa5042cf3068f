"""Session 7 diagnostic: the first 50 pre-training steps (the default data, augment_paths 250), one thread; compare the
step-50 line across machines or commits.  OMP_NUM_THREADS=1 .venv/bin/python notes/diag_determinism.py /tmp/det
(session 6 machine, commit 8018091: ig_loss 6.9738; session 7 machine: 6.9959 for 8018091 and later code)"""
import json, sys, torch
torch.set_num_threads(1)
from lana_explain.agent.train import Stage, TrainConfig, train
cfg = TrainConfig(recipe="pretrain", world="toy", stages=[Stage("pretrain", 50, (4, 1), 1.0, "constant")],
                  augment_paths=250, eval_every=10**6, checkpoint_every=10**6, log_every=50)
train(cfg, sys.argv[1], progress=False, log=lambda r: print(json.dumps(r), flush=True))
