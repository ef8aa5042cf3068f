"""The committed paper-figure set (`lana-explain figures --out figures/`): the shipped agents on the toy
world, explained, then drawn by `viz` — this module runs the Explainer, viz only draws.

Episodes are picked by rule from a batch of `batch` toy val_unseen episodes drawn across the split's
houses (`sample_episodes`, seed 0), so a rerun picks the same ones:
- the *main* episode: the first where LANA_mt succeeds, LANA_st fails and they part at step >= 2
  (else the first LANA_mt success): step strip, map, step panel, attention, attribution, mt vs st;
- the *failure* episode: the first where LANA_mt makes a wrong turn: a map with the failure markers;
- the batch for the failure-tag histogram and the paired mt-vs-st intervals (both agents), and the
  first `faith` episodes of the split (the first 4 steps of each) for the faithfulness chart.

Every figure is written as PDF, SVG and PNG; `manifest.json` lists the files and what they show.
"""
from __future__ import annotations

import os
import time
from typing import Callable

from .errors import ConfigError
from .files import atomic_write_json
from .outdir import OutputDir

__all__ = ["FIGURES", "make_figures"]

#: stem -> what it shows
FIGURES = {
    "step_strip": "LANA_mt's route in steps with its segment reports (behavioural explanation)",
    "map_trajectory": "top-down map: reference path, LANA_mt's trajectory with step numbers, position and heading",
    "map_failure": "top-down map of a failed episode with its wrong-turn, loop and stop markers",
    "step_panel": "one step: map, candidate probabilities (polar), instruction shaded by IG, report so far",
    "attention_matrix": "D^r cross-attention of O_t's tokens over the instruction words (mean of layers, heads)",
    "report_attention": "D^l attention of the report's words over the route steps",
    "attribution": "integrated gradients over the instruction words for the chosen action",
    "mt_vs_st": "LANA_mt and LANA_st on one episode: both trajectories, divergence step, reports",
    "mt_vs_st_paired": "LANA_mt minus LANA_st over the batch: paired differences with bootstrap intervals by path, McNemar",
    "failure_histogram": "failure tags over a batch of val_unseen episodes, LANA_mt and LANA_st side by side",
    "faithfulness": "deletion AOPC, aligned mass and pointing game of attention and attribution methods",
    "deletion_curves": "p(chosen action) as the top-ranked instruction words are removed, per method",
}
FAITH_METHODS = ("attention", "integrated_gradients", "saliency", "occlusion", "random")


def _pick(mt_eps, st_eps):
    from .explain.compare import divergence_step

    for a, b in zip(mt_eps, st_eps):
        d = divergence_step([a.path, b.path])
        if a.success and not b.success and d is not None and d >= 2:
            return a.instr_id
    return next((a.instr_id for a in mt_eps if a.success), mt_eps[0].instr_id)


def make_figures(out_dir: str | os.PathLike = "figures", world_spec: str = "toy", split: str = "val_unseen",
                 batch: int = 30, faith: int = 10, formats=("pdf", "svg", "png"),
                 echo: Callable[[str], None] = print, progress: bool = True) -> dict:
    """Regenerate the figure set into `out_dir`; returns the manifest. `progress`: bars while it works."""
    from .progress import progress_bar, status

    if batch < 1 or faith < 1:
        raise ConfigError("--batch and --faith must be positive numbers of episodes")
    t0 = time.time()
    od = OutputDir(out_dir).create()       # a file, a dangling link or an unwritable place: refused before the work
    od.check_writable()
    out = od.path
    with progress_bar(desc="loading the world and the agents", bar_format="{desc} {elapsed}", leave=False,
                      disable=not progress):
        from . import viz
        from .agent import load_agent
        from .data.selection import sample_episodes
        from .explain import Explainer, ExplainSettings
        from .explain.compare import AgentComparison, divergence_step, split_comparison
        from .explain.faithfulness import faithfulness_table
        from .world import load_world

        world = load_world(world_spec)
        episodes = world.episodes(split)
        mt, st_f, st_s = load_agent("mt"), load_agent("st-follower"), load_agent("st-speaker")
    ex_mt = Explainer(mt, world)
    ex_st = Explainer(st_f, world, speaker=st_s)
    pool = sample_episodes(episodes, min(batch, len(episodes)), seed=0)     # across the split's houses
    echo(f"explaining {len(pool)} {split} episodes with {mt.name} and {st_f.name} (+ {st_s.name})")
    with progress_bar(total=2 * len(pool), desc="explain", unit="episode", leave=False, disable=not progress) as bar:
        mt_eps = ex_mt.run_batch(pool, progress=status(bar))
        bar.update(len(pool))
        st_eps = ex_st.run_batch(pool, progress=status(bar))
        bar.update(len(pool))
    main_id = _pick(mt_eps, st_eps)
    main = world.episode(split, main_id)
    with progress_bar(desc=f"explaining {main_id} with IG at every step, and in segments", bar_format="{desc} {elapsed}",
                      leave=False, disable=not progress):
        ep = Explainer(mt, world, attributions=("integrated_gradients",)).run(main)
        seg = Explainer(mt, world, settings=ExplainSettings(report_mode="segment", segment_every=3)).run(main)
    st_ep = next(e for e in st_eps if e.instr_id == main_id)
    fail_id = next((e.instr_id for e in mt_eps if e.tags("wrong_turn")), None)
    graph, scene = world.graph(main.scan), world.scene(main.scan)
    t = min(max(1, len(ep.steps) // 2), len(ep.steps) - 1)
    step = ep.steps[t]
    written: dict[str, list[str]] = {}

    def save(stem: str, fig) -> None:
        paths = viz.save_all(fig, out / stem, formats, dpi=150)
        written[stem] = [p.name for p in paths]
        echo(f"  {stem}: {', '.join(p.name for p in paths)}")

    save("step_strip", viz.draw_step_strip(seg))
    save("map_trajectory", viz.draw_episode_map(ep, graph, scene, t))
    if fail_id is not None:
        fe = next(e for e in mt_eps if e.instr_id == fail_id)
        fscan = world.episode(split, fail_id).scan
        save("map_failure", viz.draw_episode_map(fe, world.graph(fscan), world.scene(fscan)))
    save("step_panel", viz.draw_step_panel(ep, t, "integrated_gradients:words", graph=graph, scene=scene))
    save("attention_matrix", viz.draw_attention(step.attention["instruction"]))
    if step.report is not None:
        a = step.report.steps[0]
        cols = [f"step {a + j} ({ep.episode.regions.get(v, '?')})"
                for j, v in enumerate(ep.path[a: a + step.report.route_attention.shape[1]])]
        save("report_attention", viz.draw_report_attention(step.report, step_labels=cols))
    save("attribution", viz.draw_attribution(step.attributions["integrated_gradients:words"]))
    cmp = AgentComparison(main_id, {e.agent.name: e for e in (ep, st_ep)}, divergence_step([ep.path, st_ep.path]))
    save("mt_vs_st", viz.draw_comparison(cmp, graph, scene))
    split_cmp = split_comparison({mt.name: mt_eps, st_f.name: st_eps})
    pair, paired = next(iter(split_cmp["paired"].items()))
    save("mt_vs_st_paired", viz.draw_paired(pair, paired))
    save("failure_histogram", viz.draw_failure_histogram(split_cmp["failure_modes"],
                                                         episodes=split_cmp["episodes"]))
    echo(f"faithfulness over {faith} episodes (first 4 steps each)")
    table = faithfulness_table(ex_mt, episodes[:faith], FAITH_METHODS, steps_per_episode=4, progress=progress)
    save("faithfulness", viz.draw_faithfulness(table))
    curves = {m: v["deletion_curve"] for m, v in table.items() if v.get("deletion_curve")}
    if curves:
        save("deletion_curves", viz.draw_deletion_curves(curves))
    manifest = {"world": world.name, "split": split,
                "agents": {a.name: a.digest for a in (mt, st_f, st_s)},
                "main_episode": main_id, "step": t, "failure_episode": fail_id, "batch_episodes": len(pool),
                "faithfulness_episodes": faith, "faithfulness": table,
                "figures": {k: {"files": written[k], "shows": FIGURES[k]} for k in FIGURES if k in written}}
    atomic_write_json(out / "manifest.json", manifest, indent=1)
    echo(f"wrote {sum(len(v) for v in written.values())} files and manifest.json in {out}/ "
         f"({time.time() - t0:.0f} s)")
    return manifest

