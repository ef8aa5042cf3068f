"""Session 3 diagnostic: why did instruction following on toy2 stay at the blind agent's level?

Trains IF only, teacher-forced, `STEPS` mini-batches (batch 32, lr 1e-3 after a 50-step warm-up) from a
fresh `tiny` model on `--world toy`, with the embedding initialisation of session 2 (`--init old`:
word, step, type, navigable embeddings and STOP at std 0.02, no LayerNorm on words) or the current one
(`--init new`), then prints `instruction_use` on 200 train episodes (real vs blind vs shuffled
instructions, E^l's word-state cosine). `--blind` trains with every instruction replaced by "walk".

    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_if_grounding.py --init old --steps 300 --out /tmp/old
    OMP_NUM_THREADS=1 .venv/bin/python notes/diag_if_grounding.py --init new --steps 300 --out /tmp/new
"""
import argparse
import dataclasses
import json

import torch

from lana_explain.agent import train as T
from lana_explain.agent.evaluate import instruction_use
from lana_explain.agent.train import Stage, TrainConfig, train
from lana_explain.world import load_world

p = argparse.ArgumentParser()
p.add_argument("--init", choices=("old", "new"), default="new")
p.add_argument("--steps", type=int, default=300)
p.add_argument("--blind", action="store_true")
p.add_argument("--out", required=True)
a = p.parse_args()
torch.set_num_threads(1)
_build = T._build_model


def build(cfg, vocab, view_dim):
    m = _build(cfg, vocab, view_dim)
    if a.init == "old":
        m.word_norm = torch.nn.Identity()
        with torch.no_grad():
            for e in (m.step_embedding, m.type_embedding, m.navigable_embedding):
                torch.nn.init.normal_(e.weight, std=0.02)
            torch.nn.init.normal_(m.stop_token, std=0.02)
    return m


T._build_model = build
world = load_world("toy")
if a.blind:
    _episodes = world.episodes
    world.episodes = lambda split: [dataclasses.replace(e, instruction="walk") for e in _episodes(split)]
cfg = TrainConfig(recipe="scratch-follower", world="toy", stages=[Stage("if", a.steps, (0, 1), 1.0, "constant")],
                  eval_every=a.steps // 2, eval_episodes=100, checkpoint_every=10**6, log_every=25, warmup_steps=50)
agent = train(cfg, a.out, world=world, progress=False, log=lambda r: print(json.dumps(r), flush=True))
print(json.dumps(instruction_use(agent, world, load_world("toy").episodes("train")[:200])))
