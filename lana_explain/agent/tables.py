"""The README's results table, in the layout of the paper's Tables 1-5: LANA_st vs LANA_mt.

LANA_st is the pair of single-task agents: st-follower for navigation, st-speaker for generation
(recipe `all` fine-tunes both from the shared joint pre-training, as the paper's §4). Optional ablation
rows (e.g. the scratch-* agents, one task from a fresh model) follow them. Every number is measured by
running the agents (greedy decoding) when the table is built.
"""
from __future__ import annotations

from ..world.world import World
from .agent import LanaAgent
from .evaluate import LANG_KEYS, NAV_KEYS, evaluate_agent, evaluate_follow

__all__ = ["results_tables", "format_tables", "task_parameters", "paper_preset_parameters"]


# parameters a single-task model does not use (the other task's decoder and head)
_UNUSED = {"follow": ("language_decoder.", "word_head."),
           "describe": ("route_decoder.", "action_head.", "stop_token")}


def task_parameters(model, tasks) -> int:
    """Parameters a model uses for `tasks`: all of them for both, less the other decoder + head for one."""
    skip = () if len(tasks) > 1 else _UNUSED[tasks[0]]
    return sum(p.numel() for n, p in model.named_parameters() if not n.startswith(skip))


def _count(agent: LanaAgent) -> int:
    return task_parameters(agent.model, agent.tasks)


def paper_preset_parameters(vocab_size: int = 3000, view_dim: int = 768) -> dict:
    """LANA_mt vs LANA_st parameter counts of the paper-sized preset (built on the meta device)."""
    import torch

    from ..model.lana import LanaConfig, LanaModel

    with torch.device("meta"):
        model = LanaModel(LanaConfig.paper(vocab_size, view_dim=view_dim))
    follower = task_parameters(model, ("follow",))
    speaker = task_parameters(model, ("describe",))
    return {"LANA_mt": task_parameters(model, ("follow", "describe")), "LANA_st": follower + speaker,
            "st-follower": follower, "st-speaker": speaker, "vocab_size": vocab_size, "view_dim": view_dim}


def results_tables(mt: LanaAgent, st_follower: LanaAgent, st_speaker: LanaAgent, world: World,
                   r4r_split: str = "r4r_val_unseen", progress: bool = False,
                   ablations: dict[str, tuple[LanaAgent, LanaAgent]] | None = None) -> dict:
    """Run every evaluation of the table; returns plain numbers (fractions, metres, counts).

    `ablations`: more rows, {row name: (follower, speaker)}, after LANA_st and LANA_mt.
    """
    pairs = [("LANA_st", st_follower, st_speaker), ("LANA_mt", mt, mt)]
    pairs += [(name, f, s) for name, (f, s) in (ablations or {}).items()]
    rows: dict = {name: {} for name, _, _ in pairs}
    per_episode: dict = {}
    for name, follower, speaker in pairs:
        rows[name]["val_seen"] = evaluate_agent(follower, world, "val_seen", task="follow", progress=progress)
        unseen = world.episodes("val_unseen")
        nav, results = evaluate_follow(follower, world, unseen, progress=progress)
        rows[name]["val_unseen"] = {**{k: None for k in LANG_KEYS}, **{k: nav[k] for k in NAV_KEYS},
                                    "episodes": len(unseen)}
        per_episode[name] = results
        rows[name]["r4r"] = evaluate_agent(follower, world, r4r_split, task="follow", progress=progress)
        rows[name]["generation"] = {s: evaluate_agent(speaker, world, s, task="describe", progress=progress)
                                    for s in ("val_seen", "val_unseen")}
    params = {"LANA_mt": _count(mt), "LANA_st": _count(st_follower) + _count(st_speaker),
              "st-follower": _count(st_follower), "st-speaker": _count(st_speaker)}
    episodes = {s: len(world.episodes(s)) for s in ("val_seen", "val_unseen", r4r_split)}
    return {"rows": rows, "parameters": params, "paper_parameters": paper_preset_parameters(),
            "episodes": episodes, "world": world.name,
            "paired": paired_navigation(per_episode["LANA_mt"], per_episode["LANA_st"], world)}


def paired_navigation(a_results, b_results, world: World) -> dict:
    """A against B on the same val_unseen episodes (FollowResults in the same order): each navigation
    metric's paired difference with its 95% bootstrap interval by path, and McNemar's exact test of SR."""
    from ..metrics.navigation import navigation_metrics
    from ..metrics.paired import mcnemar_exact, paired_bootstrap

    def scores(results):
        return [navigation_metrics(r.path, r.episode.path, world.graph(r.episode.scan)).to_dict() for r in results]

    a, b = scores(a_results), scores(b_results)
    paths = [f"{r.episode.scan}/{r.episode.path_id}" for r in a_results]
    out = {k: paired_bootstrap([x[f] for x in a], [y[f] for y in b], paths)
           for k, f in (("success_rate", "success"), ("spl", "spl"), ("ndtw", "ndtw"), ("nav_error", "nav_error"))}
    a_only = sum(x["success"] and not y["success"] for x, y in zip(a, b))
    b_only = sum(y["success"] and not x["success"] for x, y in zip(a, b))
    return {"metrics": out, "mcnemar": mcnemar_exact(int(a_only), int(b_only)), "episodes": len(a),
            "paths": len(set(paths))}


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}"


def _m(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def _p(p: float) -> str:
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def mt_vs_st_sentence(t: dict) -> str:
    """Which way LANA_mt vs LANA_st falls on val_unseen, in words, from the numbers themselves."""
    r = t["rows"]

    def side(metric_of, label, unit=" points"):
        d = 100 * (metric_of(r["LANA_mt"]) - metric_of(r["LANA_st"]))
        word = "higher" if d > 0 else "lower" if d < 0 else "equal"
        return f"{label} {abs(d):.1f}{unit} {word}" if word != "equal" else f"{label} equal"
    nav = side(lambda x: x["val_unseen"]["success_rate"], "SR")
    gen = side(lambda x: x["generation"]["val_unseen"]["bleu_4"], "BLEU-4")
    cid = side(lambda x: x["generation"]["val_unseen"]["cider"], "CIDEr")
    out = f"On val_unseen LANA_mt vs LANA_st: {nav}, {gen}, {cid} (LANA_mt minus LANA_st)."
    p = t.get("paired")
    if p:
        sr, spl = p["metrics"]["success_rate"], p["metrics"]["spl"]
        mc = p["mcnemar"]
        out += (f" Paired over the {p['episodes']} episodes, 95% bootstrap intervals by path ({p['paths']} paths): "
                f"SR {100 * sr['diff']:+.1f} [{100 * sr['ci'][0]:+.1f}, {100 * sr['ci'][1]:+.1f}], SPL "
                f"{100 * spl['diff']:+.1f} [{100 * spl['ci'][0]:+.1f}, {100 * spl['ci'][1]:+.1f}] points; McNemar's "
                f"exact test: {mc['a_only']} episodes solved by LANA_mt only, {mc['b_only']} by LANA_st only, "
                f"{_p(mc['p_value'])}.")
    return out


def format_tables(t: dict) -> str:
    """Markdown tables of `results_tables` output."""
    r, eps = t["rows"], t["episodes"]
    lines = [f"Navigation (R2R-style), toy world `{t['world']}`: val_seen {eps['val_seen']} and val_unseen "
             f"{eps['val_unseen']} instructions. SR, SPL, OR, nDTW in %, TL and NE in metres.", "",
             "| agent | val_seen SR | SPL | OR | TL | NE | nDTW | val_unseen SR | SPL | OR | TL | NE | nDTW |",
             "| --- |" + " ---: |" * 12]
    for name in r:
        cells = []
        for s in ("val_seen", "val_unseen"):
            x = r[name][s]
            cells += [_pct(x["success_rate"]), _pct(x["spl"]), _pct(x["oracle_success_rate"]),
                      _m(x["trajectory_length"]), _m(x["nav_error"]), _pct(x["ndtw"])]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    r4r_n = [k for k in eps if k.startswith("r4r_")][0]
    lines += ["", f"R4R-style ({r4r_n}, {eps[r4r_n]} instructions): CLS, nDTW, SDTW, SR in %, TL in metres.", "",
              "| agent | CLS | nDTW | SDTW | SR | TL |", "| --- |" + " ---: |" * 5]
    for name in r:
        x = r[name]["r4r"]
        lines.append(f"| {name} | {_pct(x['cls'])} | {_pct(x['ndtw'])} | {_pct(x['sdtw'])} | "
                     f"{_pct(x['success_rate'])} | {_m(x['trajectory_length'])} |")
    lines += ["", "Instruction generation (one description per path, greedy, against its 3 references; "
              "coco-caption scores in %; SPICE needs Stanford CoreNLP jars, n/a when absent).", "",
              "| agent | split | BLEU-1 | BLEU-4 | CIDEr | METEOR | ROUGE-L | SPICE |", "| --- | --- |" + " ---: |" * 6]
    for name in r:
        for s in ("val_seen", "val_unseen"):
            x = r[name]["generation"][s]
            lines.append(f"| {name} | {s} | {_pct(x['bleu_1'])} | {_pct(x['bleu_4'])} | {_pct(x['cider'])} | "
                         f"{_pct(x['meteor'])} | {_pct(x['rouge_l'])} | {_pct(x['spice'])} |")
    lines += ["", mt_vs_st_sentence(t)]
    p, q = t["parameters"], t["paper_parameters"]
    lines += ["", f"Parameters: LANA_mt {p['LANA_mt']:,} (one model, both tasks) vs LANA_st {p['LANA_st']:,} "
              f"(st-follower {p['st-follower']:,} + st-speaker {p['st-speaker']:,}), counting what each uses.",
              f"Paper-sized preset (d = 768, vocabulary {q['vocab_size']:,}): LANA_mt {q['LANA_mt'] / 1e6:.1f} M vs "
              f"LANA_st {q['LANA_st'] / 1e6:.1f} M (paper: 143 M vs 220 M)."]
    return "\n".join(lines) + "\n"
