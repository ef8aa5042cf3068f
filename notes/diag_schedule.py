"""Session 4 experiment: LANA_mt with an IF-heavier fine-tuning (IG:IF 1:4, teacher forcing 0.75) from scratch
(its own pre-training stage, identical to the shared one), one core; its quick-eval curve against the
shipped schedule (IG:IF 2:5, teacher forcing 0.5: val_unseen SR 17.5 @1200, 22 @1800, 31.5 @2400, 36.5 @3000).

    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_schedule.py /tmp/sched 3300
"""
import json, sys
import torch
from lana_explain.agent.train import Stage, TrainConfig, train
torch.set_num_threads(1)
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 3300
stages = [Stage("pretrain", 600, (4, 1), 1.0, "constant"), Stage("finetune", steps - 600, (1, 4), 0.75)]
overrides = {"dropout": 0.0, **{k: int(v) for k, v in (a.split("=") for a in sys.argv[3:])}}   # e.g. d_model=160 d_ff=640
cfg = TrainConfig(recipe="mt", world="toy", stages=stages, eval_every=600, eval_episodes=200, checkpoint_every=600,
                  model_overrides=overrides)
train(cfg, sys.argv[1], progress=False, log=lambda r: print(json.dumps(r), flush=True))
