"""One pilot of the truth stage: continue the shipped LANA_mt (or st-speaker) by a truth stage with the
reward weights given, then measure what docs/reports.md tabulates.

    .venv/bin/python benchmarks/truth_stage_pilot.py --out /tmp/p --steps 600 [--lr 5e-05] [--threads 2] \\
        [--recipe mt|st-speaker] [--set XE_WEIGHT=0.15 --set NEWEST_WEIGHT=2.0 ...]
    .venv/bin/python benchmarks/truth_stage_pilot.py --evaluate DIR [--follower st-follower]

Training: `lana-explain train --recipe R --continue-from shipped|DIR` with the source's schedule and one more
stage `truth:STEPS:1:0:1.0:constant:truth:LR` (or, with `--objective cider`, a polish stage of CIDEr-D alone), the `agent.self_critical` constants set as given (the
stage's weights live there). Evaluation (one JSON line): the report truth of 30 toy val_unseen episodes
drawn across the 10 houses (`--sample 30 --seed 0`, the Explainer's own words, `report_truth`) and the
whole-route BLEU-4 / CIDEr of all 1,200 val_unseen instructions (`evaluate_describe`, as the README table).
"""
from __future__ import annotations

import argparse
import json
import sys
import time


def train_pilot(out: str, steps: int, lr: str, threads: int, recipe: str, settings: list[str],
                continue_from: str = "shipped", objective: str = "truth") -> int:
    import lana_explain.agent.self_critical as sc
    from lana_explain.agent.train import DEFAULT_STAGES
    from lana_explain.cli import main

    for item in settings:
        key, _, value = item.partition("=")
        if not hasattr(sc, key):
            raise SystemExit(f"--set {item}: agent.self_critical has no {key}")
        kind = type(getattr(sc, key))
        if kind is bool and value not in ("True", "False"):
            raise SystemExit(f"--set {item}: {key} is True or False")
        setattr(sc, key, value == "True" if kind is bool else kind(value))
    args = ["train", "--recipe", recipe, "--continue-from", continue_from, "--out", out, "--threads", str(threads),
            "--no-progress"]
    stages = [s.spec() for s in DEFAULT_STAGES]
    if recipe == "mt":          # mt's stages are the recipe's own: continue after all of the source's
        from lana_explain.agent import load_agent
        from lana_explain.agent.train import TrainConfig, continued_agent_dir

        source = load_agent(continued_agent_dir(continue_from, "mt"))
        stages = [s.spec() for s in TrainConfig.from_dict(source.metadata["train_config"]).stages]
    for s in stages:
        args += ["--stage", s]
    names = {s.split(":")[0] for s in stages}
    base = "truth" if objective == "truth" else "polish"
    name = next(n for n in (base, *(f"{base}{i}" for i in range(2, 99))) if n not in names)
    args += ["--stage", f"{name}:{steps}:1:0:1.0:constant:{objective}:{lr}"]
    code = main(args)
    if code == 0:
        record_stage_settings(f"{out}/{recipe}/final", name, settings)
    return code


def record_stage_settings(agent_dir: str, stage: str, settings: list[str]) -> None:
    """The `agent.self_critical` constants a stage ran with (they live outside the train config) and the
    commit of its code, into the agent's metadata.json under ``stage_settings``: how it was trained travels
    with it."""
    import subprocess
    from pathlib import Path

    import lana_explain.agent.self_critical as sc
    from lana_explain.files import atomic_write_json

    meta_path = Path(agent_dir) / "metadata.json"
    meta = json.loads(meta_path.read_text())
    code = Path(sc.__file__).resolve().parents[2]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=code, capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "lana_explain"], cwd=code, capture_output=True,
                                text=True).stdout.strip())
    meta.setdefault("stage_settings", {})[stage] = {
        "settings": {k: getattr(sc, k) for k in (item.partition("=")[0] for item in settings)},
        "code": commit + ("+changes" if dirty else ""), "date": time.strftime("%Y-%m-%d")}
    atomic_write_json(meta_path, meta, indent=2)


def evaluate(speaker_dir: str, follower: str | None, samples: tuple[int, ...] = (30, 100)) -> dict:
    """The report truth of `samples` episodes each (`--sample N --seed 0`; 30 is the issue's floor sample, 100
    steadies the stale rate), and the whole-route BLEU-4 / CIDEr."""
    from lana_explain.agent import load_agent
    from lana_explain.agent.evaluate import evaluate_describe
    from lana_explain.data.selection import sample_episodes
    from lana_explain.explain import Explainer
    from lana_explain.explain.report_truth import report_truth
    from lana_explain.world import load_world

    t0 = time.time()
    world = load_world("toy")
    speaker = load_agent(speaker_dir)
    agent = load_agent(follower) if follower else speaker
    out: dict = {"speaker": speaker_dir}
    keys = ("true_rate", "claim_precision", "claims_per_report", "stale_rate", "disfluent_rate")
    for n in samples:
        rt = report_truth(Explainer(agent, world, speaker=speaker, attention=False).run_batch(
            sample_episodes(world.episodes("val_unseen"), n, 0)))
        out.update({(k if n == 30 else f"{k}@{n}"): round(rt[k], 3) for k in keys})
    scores, _ = evaluate_describe(speaker, world, world.episodes("val_unseen"), metrics=("bleu_4", "cider"))
    return {**out, "bleu_4": round(scores["bleu_4"], 4), "cider": round(scores["cider"], 4),
            "seconds": round(time.time() - t0)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out")
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--lr", default="5e-05")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--recipe", default="mt", choices=("mt", "st-speaker"))
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--continue-from", default="shipped",
                   help="the finished agents to continue (shipped, or DIR with DIR/RECIPE/final); the new truth stage follows "
                        "all of the source's stages (the shipped LANA_mt already holds one)")
    p.add_argument("--objective", default="truth", choices=("truth", "cider"),
                   help="the new stage's objective: the truth stage, or self-critical CIDEr-D on whole routes (a polish)")
    p.add_argument("--evaluate", metavar="AGENT_DIR", help="measure an agent instead of training one")
    p.add_argument("--follower", default=None, help="with --evaluate: the follower whose rollouts it reports on")
    a = p.parse_args(argv)
    if a.evaluate:
        print(json.dumps(evaluate(a.evaluate, a.follower)))
        return 0
    if not a.out:
        p.error("--out DIR (or --evaluate AGENT_DIR)")
    code = train_pilot(a.out, a.steps, a.lr, a.threads, a.recipe, a.set, a.continue_from, a.objective)
    if code == 0:
        print(json.dumps(evaluate(f"{a.out}/{a.recipe}/final", "st-follower" if a.recipe == "st-speaker" else None)))
    return code


if __name__ == "__main__":
    sys.exit(main())
