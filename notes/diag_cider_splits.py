"""Session 7 diagnostic: BLEU-4 / CIDEr of an agent's descriptions on the first 900 episodes of each split.

    .venv/bin/python notes/diag_cider_splits.py mt                      # train 0.340, val_seen 0.395, val_unseen 0.334
    .venv/bin/python notes/diag_cider_splits.py /tmp/ig800/final val_unseen
"""
import sys

from lana_explain.agent.agent import load_agent
from lana_explain.agent.evaluate import evaluate_describe
from lana_explain.world import load_world

world = load_world("toy")
agent = load_agent(sys.argv[1] if len(sys.argv) > 1 else "mt")
splits = sys.argv[2].split(",") if len(sys.argv) > 2 else ["train", "val_seen", "val_unseen"]
for split in splits:
    eps = world.episodes(split)[:900]
    m, _ = evaluate_describe(agent, world, eps)
    print(split, len(eps), round(m["bleu_4"], 4), round(m["cider"], 4), flush=True)
