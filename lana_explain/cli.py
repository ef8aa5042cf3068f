"""`lana-explain` command line: parse, call the library, print or write. Nothing else lives here."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .errors import ConfigError, LanaExplainError

__all__ = ["main", "build_parser"]


def _int_in(lo: int, hi: int | None = None):
    """argparse type: an integer in [lo, hi] (a clear message names the bound)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{v} is outside {lo}..{hi if hi is not None else 'any'}")
        return v
    parse.__name__ = "integer"
    return parse


def _share(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"{v} is outside 0..1")
    return v


def _out_file(path: str) -> Path:
    """An output figure path: not a directory, a known suffix."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p}: --out names a directory; give a file such as {p / 'map.png'}")
    return p


def _print_record(out: dict, as_json: bool, width: int) -> None:
    """One JSON object, or `key value` lines (floats to 4 places, None as n/a)."""
    if as_json:
        print(json.dumps(out))
        return
    for k, v in out.items():
        print(f"  {k:{width}s} {'n/a' if v is None else (round(v, 4) if isinstance(v, float) else v)}")


def _world_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", default="toy",
                   help="'toy' (embedded default: toy houses v2), 'toy:SEED', or "
                        "'r2r:DIR' (a directory laid out like ../shared/data/r2r)")
    p.add_argument("--features", default=None, help="HDF5 view-feature file for an r2r world")


def cmd_world(args) -> int:
    from .world import load_world, world_stats

    from .data.language_stats import language_stats

    world = load_world(args.world, features=args.features)
    texts = [e.instruction for e in world.episodes(args.split)]
    train = [e.instruction for e in world.episodes("train")] if "train" in world.splits else []
    stats = {**world_stats(world, args.split).to_dict(), **language_stats(texts, train)}
    if args.json:
        print(json.dumps(stats))
    else:
        print(f"world {world.name}, split {args.split}")
        for k, v in stats.items():
            print(f"  {k:22s} {v}")
    return 0


def cmd_map(args) -> int:
    from .viz.topdown import draw_topdown
    from .world import load_world

    world = load_world(args.world, features=args.features)
    graph = world.graph(args.scan)
    path = None
    title = args.scan
    if args.episode:
        ep = _find_episode(world, args.episode, args.split, scan=args.scan)
        path = ep.path
        title = f"{args.scan} — {ep.instr_id}"
    out = _out_file(args.out)
    fig = draw_topdown(graph, world.scene(args.scan), path=path, title=title)
    from .viz.style import save_figure

    print(f"wrote {save_figure(fig, out, dpi=args.dpi)}")
    return 0


def _find_episode(world, instr_id: str, split: str | None, scan: str | None = None):
    from .errors import DataError

    for s in [split] if split else [s for s in world.splits if not s.startswith("r4r_")]:
        for e in world.episodes(s):
            if e.instr_id == instr_id and (scan is None or e.scan == scan):
                return e
    where = f" in scan {scan}" if scan else ""
    raise DataError(f"world {world.name}: no episode {instr_id!r}{where} (split {split or 'any'})")


def _loading(what: str, quiet: bool = False):
    """A status line with its elapsed time while the world and the agents load (they take seconds)."""
    from .progress import progress_bar

    return progress_bar(desc=f"loading {what}", bar_format="{desc} {elapsed}", leave=False, disable=quiet)


def cmd_demo(args) -> int:
    """The main job: LANA_mt explains one toy episode step by step (actions, reports, attributions, tags)."""
    import math

    with _loading(f"the {args.world} world"):
        from .agent import load_agent
        from .explain import Explainer
        from .viz.topdown import draw_topdown
        from .world import load_world

        world = load_world(args.world)
    eps = world.episodes(args.split)
    if args.episode:
        ep = _find_episode(world, args.episode, args.split)
    elif not 0 <= args.index < len(eps):
        raise ConfigError(f"--index {args.index} is outside split {args.split} (0..{len(eps) - 1})")
    else:
        ep = eps[args.index]
    regions = world.regions(ep.scan) or {}
    graph = world.graph(ep.scan)
    from .outdir import OutputDir, safe_name

    od = OutputDir(args.out)
    out_dir = od.path
    stem = f"demo_{safe_name(ep.instr_id)}"         # ids from an annotation file are never path parts
    print(f"world {world.name} · split {args.split} · episode {ep.instr_id} · scan {ep.scan}")
    print(f"instruction: {ep.instruction}")
    print(f"reference path ({len(ep.path)} viewpoints, {graph.path_length(ep.path):.2f} m): "
          + " → ".join(f"{vp} ({regions.get(vp, '?')})" for vp in ep.path))
    for sub in ep.sub_instructions or []:
        print(f"  steps {sub.start}-{sub.end}: {sub.text}")
    with _loading(f"agent {args.agent}"):
        agent = load_agent(args.agent)
    explainer = Explainer(agent, world, attributions=("integrated_gradients",))
    for w in explainer.provenance["warnings"]:
        print(f"WARNING: {w}")
    print(f"\n{agent.name} follows it (checkpoint {agent.digest[:12]}), explaining every step; each report is its "
          "own words, its claims checked against the house:")
    from .progress import progress_bar

    run = explainer.start(ep)
    while not run.finished:
        with progress_bar(desc=f"  step {run.t}: acting, attributing (IG), reporting", leave=False,
                          bar_format="{desc} {elapsed}"):
            s = run.step()
        where = f"{s.viewpoint} ({s.region or '?'})"
        if s.stopped:
            act = f"STOP (p = {s.stop_prob:.2f})"
        else:
            c = s.candidates[s.chosen]
            act = (f"→ {c.viewpoint} ({c.region or '?'}, {math.degrees(c.rel_heading):+.0f}°, p = {c.prob:.2f}; "
                   f"STOP p = {s.stop_prob:.2f})")
        print(f"  step {s.t}: at {where} {act}; entropy {s.entropy:.2f} nats, margin {s.margin:.2f}")
        ig = s.attributions.get("integrated_gradients:words")
        if ig is not None:
            top = sorted(range(len(ig.scores)), key=lambda i: -ig.scores[i])[:4]
            print("           words behind it (IG): " + ", ".join(f"{ig.labels[i]!r} {ig.scores[i]:+.2f}" for i in top))
        if s.report is not None:
            r = s.report
            v = [c.verdict for c in r.claims]
            print(f"           route so far, in its own words: \"{r.text}\" ({v.count('true')} claims true, "
                  f"{v.count('false')} false, {v.count('unverifiable')} unverifiable)")
            for c in r.false_claims:
                reason = c.evidence.get("reason") or ", ".join(f"{k} {x}" for k, x in c.evidence.items())
                print(f"             false: \"{' '.join(r.words[c.words[0]:c.words[1]])}\" ({c.kind}: {reason})")
    result = run.result()
    print(f"\nstopped {result.metrics['nav_error']:.2f} m from the goal: "
          f"{'success' if result.success else 'failure'} (success is < 3 m)")
    print("failure tags: " + ("; ".join(f"{t.kind} — {t.message}" for t in result.failure_tags) or "none"))
    od.create().check_writable()
    saved = result.save(od.file(f"{stem}.json"))
    from .files import atomic_file

    fig = draw_topdown(graph, world.scene(ep.scan), path=ep.path, trajectory=result.path,
                       title=f"{ep.scan} — {ep.instr_id}")
    png = od.file(f"{stem}_map.png")
    with atomic_file(png) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    from .viz import draw_step_strip, save_figure, scene3d

    strip = save_figure(draw_step_strip(result), od.file(f"{stem}_strip.png"), dpi=150)
    page = scene3d(graph, world.scene(ep.scan), result).save(od.file(f"{stem}_3d.html"))
    print(f"wrote {saved} (the ExplainedEpisode), {png}, {strip} (step strip) and {page} "
          f"(3D scene, opens in a browser with no server) in {out_dir}/")
    return 0


def cmd_figures(args) -> int:
    """The committed paper-figure set from the shipped agents on the toy world (PDF, SVG, PNG)."""
    from .paper_figures import make_figures

    make_figures(args.out, world_spec=args.world, split=args.split, batch=args.batch, faith=args.faith)
    return 0


def _overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--model {item!r}: expected KEY=VALUE, e.g. d_model=192")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            raise ConfigError(f"--model {item!r}: VALUE must be a number") from None
    return out


def _device(args) -> str:
    """--device checked before any work (ConfigError naming it)."""
    from .arguments import check_device

    try:
        return check_device(args.device)
    except ConfigError as exc:
        raise ConfigError(f"--device: {exc}") from None


def cmd_train(args) -> int:
    with _loading("torch and the training code", quiet=args.no_progress):
        from .agent.train import expand_recipes, parse_stages, train_recipes

    _device(args)
    results = train_recipes(expand_recipes(args.recipe), world=args.world, out_dir=args.out, seed=args.seed,
                            steps=args.steps, jobs=args.jobs, threads=args.threads, ship=args.ship,
                            restart=args.restart, progress=not args.no_progress, echo=print, device=args.device,
                            features=args.features, preset=args.preset, pretrained=args.pretrained,
                            model_overrides=_overrides(args.model), prefix_share=args.prefix_share,
                            augment_paths=args.augment_paths, stages=parse_stages(args.stage) if args.stage else None,
                            continue_from=args.continue_from)
    return 0 if all(results.values()) else 1


def cmd_evaluate(args) -> int:
    from .world import load_world

    world = load_world(args.world, features=args.features)
    if args.trajectories:
        from .metrics.results import score_results

        out = score_results(args.trajectories, world.episodes(args.split), world.graph,
                            r4r=args.split.startswith("r4r_"), allow_missing=args.allow_missing)
    else:
        if not args.agent:
            raise ConfigError("give --agent NAME_OR_PATH or --trajectories FILE")
        from .agent import load_agent
        from .agent.evaluate import evaluate_agent

        device = _device(args)
        agent = load_agent(args.agent).to(device)
        out = evaluate_agent(agent, world, args.split, task=args.task, limit=args.limit, beam_size=args.beam,
                             progress=not args.json)
    _print_record(out, args.json, 22)
    return 0


def cmd_table(args) -> int:
    from .agent import load_agent
    from .agent.tables import format_tables, results_tables
    from .world import load_world

    import re

    from .files import atomic_file, read_text

    pattern = re.compile(r"(<!-- results-table:begin -->\n).*?(<!-- results-table:end -->)", re.S)
    if args.readme:                      # refuse a missing file or block before minutes of work
        path = Path(args.readme)
        if not pattern.search(read_text(path, "README", ConfigError)):
            raise ConfigError(f"{path}: no <!-- results-table:begin --> ... <!-- results-table:end --> block")
    ablations = None
    if args.ablations:                   # rows of the from-scratch single-task agents of a training run
        d = Path(args.ablations)
        ablations = {"scratch (ablation)": (load_agent(d / "scratch-follower" / "final"),
                                            load_agent(d / "scratch-speaker" / "final"))}
    world = load_world(args.world)
    t = results_tables(load_agent("mt"), load_agent("st-follower"), load_agent("st-speaker"), world,
                       progress=args.progress, ablations=ablations)
    text = format_tables(t)
    if args.json:
        print(json.dumps(t))
    else:
        print(text, end="")
    if args.readme:
        old = read_text(path, "README", ConfigError)
        with atomic_file(path) as tmp:
            tmp.write_text(pattern.sub(lambda m: m.group(1) + text + m.group(2), old))
        print(f"updated the results table in {path}", file=sys.stderr)
    return 0


def _agent_pair(agent_spec: str, speaker_spec: str | None = None) -> tuple[str, str | None]:
    """'st' is LANA_st: st-follower walking, st-speaker reporting."""
    if agent_spec == "st":
        return "st-follower", speaker_spec or "st-speaker"
    return agent_spec, speaker_spec


def _explainer(agent_spec: str, world, args, speaker_spec: str | None = None):
    """An Explainer for 'mt', 'st' (st-follower with st-speaker's reports), a shipped name or a checkpoint."""
    from .agent import load_agent
    from .explain import ExplainSettings, Explainer

    agent_spec, speaker_spec = _agent_pair(agent_spec, speaker_spec)
    device = getattr(args, "device", "cpu")
    agent = load_agent(agent_spec).to(device)
    speaker = load_agent(speaker_spec).to(device) if speaker_spec else None
    settings = ExplainSettings(report_mode=getattr(args, "report", "cumulative"),
                               segment_every=getattr(args, "segment_every", 3),
                               attention=getattr(args, "attention", True),
                               full_attention=getattr(args, "full_attention", False),
                               attributions=tuple(getattr(args, "attribution", None) or ()),
                               attribution_target=getattr(args, "target", None) or "logit",
                               max_actions=getattr(args, "max_actions", 15),
                               report_guard=getattr(args, "guard", False))
    return Explainer(agent, world, speaker=speaker, settings=settings)


def _episodes(world, split: str, args):
    """The episodes --limit N, --sample N [--seed S] or --episodes IDS|FILE ask for (all by default)."""
    from .data.selection import parse_episode_ids, select_episodes

    ids = parse_episode_ids(args.episodes) if getattr(args, "episodes", None) else None
    return select_episodes(world.episodes(split), limit=getattr(args, "limit", None), sample=getattr(args, "sample", None),
                           seed=getattr(args, "sample_seed", 0), ids=ids, source=f"world {world.name} split {split}")


def _target_arg(p, default: str, help: str) -> None:
    from .explain.objectives import OBJECTIVES

    p.add_argument("--target", default=default, choices=OBJECTIVES, help=help)


def _selection_args(p, limit_default: int | None = None) -> None:
    p.add_argument("--limit", type=_int_in(1), default=limit_default, help="the first N episodes")
    p.add_argument("--sample", type=_int_in(1), default=None,
                   help="N episodes drawn across the split's scans (stratified, reproducible with --seed)")
    p.add_argument("--seed", dest="sample_seed", type=_int_in(0), default=0, help="the seed of --sample")
    p.add_argument("--episodes", default=None, metavar="ID[,ID...]|FILE", help="these episodes, in this order")


def cmd_explain(args) -> int:
    """Explain a split into DIR/episodes.jsonl + DIR/summary.json (resumable)."""
    with _loading("the explainer", quiet=args.json):
        from .explain.batch import explain_split, explainer_spec
        from .world import load_world

    _device(args)
    client = cluster = None
    if args.scheduler:                  # before any loading: an unreachable cluster is said at once
        client = _scheduler_client(args.scheduler)
    if args.workers and not args.scheduler:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        if args.workers > cores:
            print(f"--workers {args.workers} is more than the {cores} cores here: using {cores} "
                  "(a cluster named by --scheduler takes any number)", file=sys.stderr)
            args.workers = cores
    with _loading("the world and the agents", quiet=args.json):
        world = load_world(args.world, features=args.features)
        explainers, specs = {}, {}
        for spec in [args.agent] + ([c for c in args.compare.split(",") if c] if args.compare else []):
            agent, speaker = _agent_pair(spec, args.speaker if spec == args.agent else None)
            ex = _explainer(agent, world, args, speaker)
            explainers[ex.agent.name] = ex
            specs[ex.agent.name] = explainer_spec(ex, agent, args.world, speaker, args.features)
        episodes = _episodes(world, args.split, args)
    if args.workers and not args.scheduler:
        from dask.distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        summary = explain_split(explainers, episodes, args.out, batch_size=args.batch_size, progress=not args.json,
                                run_info={"world": world.name, "split": args.split}, client=client, specs=specs,
                                split=args.split, references=world.episodes(args.split))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    if args.json:
        print(json.dumps(summary))
    else:
        for name, a in summary["agents"].items():
            m = a["metrics"]
            print(f"{name}: {a['episodes']} episodes, SR {m['success_rate']:.3f}, SPL {m['spl']:.3f}, "
                  f"nDTW {m['ndtw']:.3f}; tags " + ", ".join(f"{k} {v}" for k, v in a["failure_modes"].items() if v))
            rt = a.get("report_truth")
            if rt and rt.get("reports"):
                f = lambda x: "n/a" if x is None else f"{x:.3f}"  # noqa: E731
                print(f"  reports (its own words): {rt['reports']}, no false claim {f(rt['true_rate'])}, claim precision "
                      f"{f(rt['claim_precision'])}, stale {f(rt['stale_rate'])}, disfluent {f(rt['disfluent_rate'])}")
            for w in a.get("warnings", []):
                print(f"  WARNING: {w}")
        for pair, st in (summary.get("comparison") or {}).get("paired", {}).items():
            print(paired_text(pair, st))
        print(f"wrote {Path(args.out) / 'episodes.jsonl'} and {Path(args.out) / 'summary.json'}")
    return 0


def paired_text(pair: str, st: dict) -> str:
    """The paired comparison of `split_comparison` in lines: A - B per metric with its 95% interval, McNemar."""
    a, b = pair.split(" vs ")
    lines = [f"{pair}, paired over {st['episodes']} episodes ({st['paths']} paths, {st['scans']} scans), "
             f"{a} - {b} [95% bootstrap interval by path]:"]
    for k, m in st["metrics"].items():
        scale, unit = (1, " m") if k == "nav_error" else (100, " points")
        lines.append(f"  {k:13s} {m['a'] * scale:7.2f} vs {m['b'] * scale:7.2f}: {m['diff'] * scale:+.2f}{unit} "
                     f"[{m['ci'][0] * scale:+.2f}, {m['ci'][1] * scale:+.2f}]")
    mc, only = st["mcnemar"], st["only"]
    lines.append(f"  McNemar (SR): {mc['a_only']} solved by {a} only, {mc['b_only']} by {b} only, exact p = "
                 f"{mc['p_value']:.3g}; borderline (a stop within 0.5 m of 3 m): {only['a_borderline']} and "
                 f"{only['b_borderline']}")
    lines += [f"  CAVEAT: {c}" for c in st["caveats"]]
    return "\n".join(lines)


#: seconds to reach a --scheduler before giving up
SCHEDULER_TIMEOUT = 10


def _scheduler_client(address: str):
    """A Dask client of the cluster at `address`, or the package's error within SCHEDULER_TIMEOUT seconds."""
    from dask.distributed import Client

    try:
        return Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {address!r}: no Dask scheduler reached within {SCHEDULER_TIMEOUT} s "
                          f"({type(exc).__name__}: {exc})") from None


def cmd_tags(args) -> int:
    """Trajectory-level failure tags of any agent's R2R results file (`explain` writes DIR/trajectories.json)."""
    from .explain.failures import tag_results
    from .metrics.claims import scene_truth
    from .world import load_world

    world = load_world(args.world, features=args.features)

    def rooms(scan):
        truth = scene_truth(world, scan)
        return truth.rooms if truth.has_rooms else None

    out = tag_results(args.trajectories, world.episodes(args.split), world.graph, max_actions=args.max_actions,
                      rooms_for_scan=rooms)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{len(out['episodes'])} episodes tagged (tags that need a model's steps: n/a)")
    for iid, tags in out["episodes"].items():
        print(f"{iid}: " + ("; ".join(f"{t['kind']}@{t['step']}" + (f" ({t['message']})" if t["kind"] != "success" else "")
                                      for t in tags) or "no tag"))
    print("histogram (episodes with the tag):")
    for k, v in out["histogram"].items():
        print(f"  {k:18s} {'n/a' if v is None else v}")
    return 0


def cmd_faithfulness(args) -> int:
    """The faithfulness / plausibility table (method x metric) on a split, with the report quality of the
    same episodes beside it (`report_quality`, the code of `lana-explain reports`)."""
    with _loading("the world and the agent", quiet=args.json):
        from .explain.faithfulness import FAITHFULNESS_METHODS, faithfulness_table
        from .explain.report_quality import report_quality
        from .world import load_world

        world = load_world(args.world, features=args.features)
        ex = _explainer(args.agent, world, args)
    methods = args.methods.split(",") if args.methods else FAITHFULNESS_METHODS
    if args.limit is None and args.sample is None and args.episodes is None:
        args.limit = 20
    episodes = _episodes(world, args.split, args)
    table = faithfulness_table(ex, episodes, methods, k_max=args.k, seed=args.sample_seed, progress=not args.json,
                               subject=args.subject, objective=args.target)
    with_reports = (not args.json) if args.reports is None else args.reports
    reports = report_quality(ex.agent, world, episodes, speaker=ex.speaker, progress=not args.json) if with_reports else None
    if args.json:
        print(json.dumps({**table, "reports": reports} if reports else table))
        return 0
    print(f"target: {args.target} of the chosen action (attributions and deletion alike)")
    print(f"{'method (' + args.subject + ')':22s} {'AOPC':>7s} {'aligned mass':>13s} {'pointing game':>14s}  steps")
    f = lambda x: "n/a" if x is None else f"{x:.3f}"  # noqa: E731
    for m, v in table.items():
        print(f"{m:22s} {f(v['aopc']):>7s} {f(v['aligned_mass']):>13s} {f(v['pointing_game']):>14s}  {v['steps']}")
    if reports:
        print(f"reports of the same {len(episodes)} episodes ({reports['speaker']}, its own words, as "
              "`lana-explain reports`):")
        _print_record({k: reports[k] for k in ("reports", "true_rate", "claim_precision", "stale_rate", "prefix_bleu_4",
                                                "prefix_cider", "full_bleu_4", "full_cider")}, False, 22)
    return 0


def cmd_diagnose(args) -> int:
    """Diagnostics over a split: token-class ablations, skill probes, success per phenomenon, cycle
    consistency, into DIR/diagnostics.json and one figure per section (resumable)."""
    import re

    from .files import atomic_file, read_text

    pattern = re.compile(r"(<!-- diagnostics-table:begin -->\n).*?(<!-- diagnostics-table:end -->)", re.S)
    if args.readme and not pattern.search(read_text(args.readme, "README", ConfigError)):
        raise ConfigError(f"{args.readme}: no <!-- diagnostics-table:begin --> ... <!-- diagnostics-table:end --> block")
    with _loading("the diagnostics", quiet=args.json):
        from .agent import load_agent
        from .diagnose import SECTIONS, diagnose_split, diagnostics_table
        from .world import load_world
    sections = tuple(s for s in args.sections.split(",") if s) if args.sections else SECTIONS
    client = cluster = None
    if args.scheduler:
        client = _scheduler_client(args.scheduler)
    with _loading("the world and the agents", quiet=args.json):
        world = load_world(args.world, features=args.features)
        agents, spec = {}, {"world": args.world, "features": args.features, "split": args.split, "agents": {}}
        for name in [args.agent] + ([c for c in args.compare.split(",") if c] if args.compare else []):
            follower, speaker = _agent_pair(name)
            f = load_agent(follower)
            s = load_agent(speaker) if speaker else f
            label = "LANA_st" if name == "st" else f.name
            agents[label] = (f, s)
            spec["agents"][label] = [follower, speaker or follower]
        episodes = _episodes(world, args.split, args)
    if args.workers and not args.scheduler:
        from dask.distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        result = diagnose_split(agents, world, episodes, args.out, sections=sections, seed=args.sample_seed,
                                batch_size=args.batch_size, progress=not args.json,
                                run_info={"split": args.split, "sample": args.sample}, client=client, spec=spec,
                                references=world.episodes(args.split))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    table = diagnostics_table(result)
    if args.json:
        print(json.dumps(result))
    else:
        print(table, end="")
        print(f"wrote {Path(args.out) / 'diagnostics.json'} and its figures (diagnostics_SECTION.pdf/.svg/.png)")
    if args.readme:
        old = read_text(args.readme, "README", ConfigError)
        with atomic_file(args.readme) as tmp:
            tmp.write_text(pattern.sub(lambda m: m.group(1) + table + m.group(2), old))
        print(f"updated the diagnostics table in {args.readme}", file=sys.stderr)
    return 0


def cmd_reports(args) -> int:
    """How true the route reports are (the claim checker's verdicts) and prefix / whole-route BLEU-4, CIDEr."""
    with _loading("the world and the agents", quiet=args.json):
        from .agent import load_agent
        from .explain.report_quality import report_quality
        from .world import load_world

        world = load_world(args.world, features=args.features)
        agent_spec, speaker_spec = _agent_pair(args.agent, args.speaker)
        agent = load_agent(agent_spec)
        speaker = load_agent(speaker_spec) if speaker_spec else None
    out = report_quality(agent, world, _episodes(world, args.split, args), speaker=speaker,
                         progress=not args.json, guard=args.guard)
    if args.json:
        print(json.dumps(out))
        return 0
    _print_record({k: v for k, v in out.items() if not isinstance(v, dict)}, False, 32)
    for part in ("reference",) + (("own",) if "own" in out else ()):
        r = out[part]
        print(f"  {part} routes: {r['reports']} reports, no false claim {r['true_rate']:.3f}, claim precision "
              f"{(r['claim_precision'] or 0):.3f}")
    if out.get("own", {}).get("constrained"):
        c = out["own"]["constrained"]
        print(f"  constrained decoding (the guard, beside the model's words): no false claim {c['true_rate']:.3f}, "
              f"changed {c['changed_reports']:.3f} of the reports")
    return 0


def cmd_bench(args) -> int:
    """The explanation engine's performance ratios (each measured side by side in this run)."""
    from .bench import format_table, run_benchmarks

    r = run_benchmarks(quick=args.quick, progress=lambda m: print(m, file=sys.stderr), device=_device(args))
    print(json.dumps(r) if args.json else format_table(r), end="\n" if args.json else "")
    return 0


def _device_arg(p) -> None:
    p.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N: where the model, rollouts, reports "
                                                   "and attributions run (default cpu)")


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults shown, except where the help names its own or there is none to show (None, off, empty)."""

    def _get_help_string(self, action):
        h = action.help or ""
        if "default" in h or action.default in (None, False, [], argparse.SUPPRESS):
            return h
        return super()._get_help_string(action)


def _described(add_parser):
    """Subcommands get their help as their description, and defaults in their option help."""
    def add(name, **kw):
        kw.setdefault("description", kw.get("help"))
        kw.setdefault("formatter_class", _Help)
        return add_parser(name, **kw)
    return add


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lana-explain", formatter_class=_Help,
        description="Explain a LANA agent (Wang et al., CVPR 2023) step by step: follow an instruction, report the "
                    "route so far in the agent's own words at every step, with attention, attributions, failure "
                    "tags and LANA_mt vs LANA_st comparisons. Runs on the embedded toy houses and shipped agents "
                    "(nothing to download), or on a real R2R directory (--world r2r:DIR).",
        epilog="Start with `lana-explain demo`; `lana-explain COMMAND --help` describes each command.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser = _described(sub.add_parser)

    p = sub.add_parser("world", help="statistics of a world split")
    _world_arg(p)
    p.add_argument("--split", default="val_unseen", help="the split to count")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_world)

    p = sub.add_parser("map", help="top-down map of a scan (rooms, objects, viewpoints, edges, a path)")
    _world_arg(p)
    p.add_argument("--scan", required=True, help="the scan (house) to draw")
    p.add_argument("--episode", default=None, help="instr_id whose reference path to draw")
    p.add_argument("--split", default=None, help="split holding the episode (default: search all)")
    p.add_argument("--out", required=True, help="output image (.png, .pdf, .svg)")
    p.add_argument("--dpi", type=_int_in(10, 1200), default=120, help="resolution of a .png")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("train", help="train LANA (the shared pre-training, then mt, st-follower, st-speaker) on a world")
    p.add_argument("--recipe", default="all",
                   help="all (pretrain, then mt, st-follower, st-speaker) | ablations (scratch-follower, "
                        "scratch-speaker) | pretrain | mt | st-follower | st-speaker | scratch-follower | "
                        "scratch-speaker, or a comma list")
    _world_arg(p)
    p.add_argument("--preset", default="tiny", choices=("tiny", "paper"), help="model size")
    p.add_argument("--model", action="append", default=[], metavar="KEY=VALUE",
                   help="LanaConfig override, e.g. --model d_model=192 --model d_ff=768 (repeatable)")
    _device_arg(p)
    p.add_argument("--pretrained", default=None,
                   help="the pre-trained checkpoint to fine-tune from (default: OUT/pretrain/final, trained first)")
    p.add_argument("--continue-from", default=None, metavar="shipped|DIR",
                   help="start mt / st-follower / st-speaker from finished agents (the shipped ones, or DIR of an "
                        "earlier --out) and run only the stages of the schedule they have not")
    p.add_argument("--prefix-share", type=_share, default=None,
                   help="share of IG routes that are prefixes (default 0.5; episodes with sub-instructions)")
    p.add_argument("--augment-paths", type=_int_in(0, 999), default=None, metavar="N",
                   help="toy worlds: N generated paths per train house added to the training data (default 250 "
                        "on toy, 0 on r2r)")
    p.add_argument("--out", default="out/train", help="directory for checkpoints and logs")
    p.add_argument("--seed", type=_int_in(0), default=0, help="the training seed (weights, batches)")
    p.add_argument("--steps", type=_int_in(1), default=None,
                   help="mt's total steps, pre-training included (default 6600); other recipes scale with it")
    p.add_argument("--stage", action="append", default=[], metavar="NAME:STEPS:IG:IF[:TF[:SCHEDULE[:OBJECTIVE[:LR]]]]",
                   help="mt's schedule, one stage per flag in order, the first the shared pre-training (default "
                        "pretrain:600:4:1:1:constant finetune:3000:1:4:0.75:cosine refine1:1200:1:1:0.75:cosine "
                        "refine2:1200:1:1:0.75:cosine polish:600:1:0:1.0:constant:cider:5e-05); "
                        "IG:IF is the task ratio of its mini-batches, TF the share of IF batches teacher-forced, "
                        "OBJECTIVE xe or cider (self-critical, the speaker alone), LR the stage's peak learning "
                        "rate; st-* recipes derive theirs")
    p.add_argument("--jobs", type=_int_in(1, 64), default=2, help="recipes fine-tuned in parallel processes")
    p.add_argument("--threads", type=_int_in(1, 512), default=None, help="torch threads per process")
    p.add_argument("--ship", action="store_true", help="copy the final agents into the package")
    p.add_argument("--restart", action="store_true", help="ignore checkpoints in --out")
    p.add_argument("--no-progress", action="store_true", help="JSON log lines instead of a progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="run an agent on a split and print its metrics, or score a results file")
    _world_arg(p)
    p.add_argument("--agent", default=None, help="mt | st-follower | st-speaker | checkpoint directory")
    p.add_argument("--split", default="val_unseen", help="the split to evaluate on")
    p.add_argument("--task", default="both", choices=("follow", "describe", "both"),
                   help="follow (SR, SPL, nDTW, ...), describe (BLEU, METEOR, ROUGE-L, CIDEr) or both")
    p.add_argument("--trajectories", default=None, help="an R2R results file to score instead of an agent")
    p.add_argument("--allow-missing", action="store_true",
                   help="with --trajectories: score only the episodes the file has (e.g. an explain run's sample); "
                        "without it every episode of the split must have a trajectory, as the official evaluator asks")
    p.add_argument("--limit", type=_int_in(1), default=None, help="first N episodes only")
    p.add_argument("--beam", type=_int_in(1, 50), default=1, help="beam size for describing")
    _device_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("table", help="the README's LANA_st vs LANA_mt results table, measured now")
    p.add_argument("--world", default="toy", help="the world to measure on")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--progress", action="store_true", help="progress bars while the agents run")
    p.add_argument("--readme", default=None, help="also replace the results-table block of this file")
    p.add_argument("--ablations", default=None, metavar="OUT_DIR",
                   help="add a row for OUT_DIR/scratch-follower and OUT_DIR/scratch-speaker (train --recipe ablations)")
    p.set_defaults(func=cmd_table)

    p = sub.add_parser("demo", help="the main job on the embedded default world: one episode explained, its "
                                    "reports, tags, figures and a page")
    p.add_argument("--world", default="toy", help="the world ('toy', 'toy:SEED' or 'r2r:DIR')")
    p.add_argument("--split", default="val_unseen", help="the split the episode comes from")
    p.add_argument("--index", type=_int_in(0), default=0, help="which episode of the split")
    p.add_argument("--episode", default=None, metavar="INSTR_ID", help="this episode instead of --index")
    p.add_argument("--agent", default="mt", help="mt | st-follower | st-speaker | checkpoint directory")
    p.add_argument("--out", default="out/demo", help="output directory")
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("figures", help="regenerate the paper-figure set (PDF, SVG, PNG) from the shipped agents")
    p.add_argument("--out", default="figures", help="output directory")
    p.add_argument("--world", default="toy", help="the world to draw from")
    p.add_argument("--split", default="val_unseen", help="the split the episodes come from")
    p.add_argument("--batch", type=_int_in(1), default=30, help="episodes for the failure-tag histogram")
    p.add_argument("--faith", type=_int_in(1), default=10, help="episodes for the faithfulness chart")
    p.set_defaults(func=cmd_figures)
    p = sub.add_parser("explain", help="explain a split: one ExplainedEpisode per line, a summary (resumable)")
    _world_arg(p)
    p.add_argument("--agent", default="mt", help="mt | st (st-follower, reported by st-speaker) | name | checkpoint")
    p.add_argument("--speaker", default=None, help="another describing agent for the reports")
    p.add_argument("--split", default="val_unseen", help="the split to explain")
    _selection_args(p)
    p.add_argument("--compare", default=None, help="further agents to run on the same episodes, e.g. st")
    p.add_argument("--guard", action="store_true",
                   help="also the constrained decoding of every report (no room the route has not visited, no object "
                        "it has not reached, no stop claim before it ends: it reads the world's region labels and "
                        "object positions), stored beside the model's own words, its changed words marked")
    p.add_argument("--report", default="cumulative", choices=("cumulative", "segment", "none"),
                   help="each step's report: the whole route so far, the route since the last segment start, or none")
    p.add_argument("--segment-every", type=_int_in(1, 100), default=3,
                   help="with --report segment: a new segment at every room change, or after this many steps")
    p.add_argument("--attribution", action="append", default=None, metavar="METHOD",
                   help="attribution computed at every step (repeatable), e.g. integrated_gradients")
    _target_arg(p, "logit", "what each --attribution explains: the chosen action's logit, its probability, or its "
                            "logit minus the runner-up's or the reference action's (a failed episode's wrong turn "
                            "also gets contrast:reference)")
    p.add_argument("--no-attention", dest="attention", action="store_false", help="do not record attention views")
    p.add_argument("--full-attention", action="store_true",
                   help="keep every head and every query row of the attention views (by default their head mean and "
                        "the action tokens' rows: a record is about 10x smaller)")
    p.add_argument("--max-actions", type=_int_in(1, 100), default=15,
                   help="the action budget of an episode (R2R's 15: the agent is stopped after it)")
    p.add_argument("--batch-size", type=_int_in(1, 1024), default=16,
                   help="episodes rolled out together (one record each, appended as each batch ends)")
    p.add_argument("--out", required=True, help="output directory (episodes.jsonl, summary.json)")
    p.add_argument("--workers", type=_int_in(1, 256), default=None,
                   help="run the chunks on a local Dask cluster of N worker processes")
    p.add_argument("--scheduler", default=None, help="run the chunks on an existing Dask cluster (tcp://HOST:PORT)")
    _device_arg(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_explain)

    p = sub.add_parser("diagnose", help="diagnostics over a split: token ablations, skill probes, success per "
                                        "phenomenon, cycle consistency (resumable)")
    _world_arg(p)
    p.add_argument("--agent", default="mt", help="mt | st (st-follower walking, st-speaker describing) | checkpoint")
    p.add_argument("--compare", default=None, help="further agents diagnosed on the same episodes, e.g. st")
    p.add_argument("--split", default="val_unseen", help="the split to diagnose")
    _selection_args(p)
    p.add_argument("--sections", default=None, metavar="S[,S...]",
                   help="token_ablations, skill_probes, skill_success, cycle_consistency (default: all four)")
    p.add_argument("--batch-size", type=_int_in(1, 1024), default=128, help="rows rolled out together")
    p.add_argument("--out", required=True, help="output directory (diagnostics.json, its parts and figures)")
    p.add_argument("--readme", default=None, help="also replace the diagnostics-table block of this file")
    p.add_argument("--workers", type=_int_in(1, 256), default=None,
                   help="run the parts on a local Dask cluster of N worker processes")
    p.add_argument("--scheduler", default=None, help="run the parts on an existing Dask cluster (tcp://HOST:PORT)")
    p.add_argument("--json", action="store_true", help="print the diagnostics as JSON")
    p.set_defaults(func=cmd_diagnose)

    p = sub.add_parser("bench", help="performance ratios of the explanation engine, measured side by side")
    p.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    _device_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("tags", help="failure tags of an R2R results file (any agent, no model needed)")
    _world_arg(p)
    p.add_argument("--trajectories", required=True,
                   help="R2R results file ([{instr_id, trajectory}], e.g. the DIR/trajectories.json of explain)")
    p.add_argument("--split", default="val_unseen", help="the split the results file answers")
    p.add_argument("--max-actions", type=_int_in(1, 100), default=15, help="the action budget (timeout)")
    p.add_argument("--json", action="store_true", help="one JSON object: the histogram and every episode's tags")
    p.set_defaults(func=cmd_tags)

    p = sub.add_parser("faithfulness", help="deletion AOPC and plausibility of attention and attributions")
    _world_arg(p)
    p.add_argument("--agent", default="mt", help="mt | st-follower | checkpoint directory")
    p.add_argument("--split", default="val_unseen", help="the split the episodes come from")
    _selection_args(p)          # default: the first 20; --seed also seeds the random ranking
    p.add_argument("--methods", default=None, help="comma list (default: attention, integrated_gradients, "
                                                    "saliency, input_x_gradient, occlusion, random)")
    p.add_argument("--subject", choices=("words", "views"), default="words",
                   help="what is ranked and deleted: instruction words (PAD) or the 36 panorama views (zero features)")
    p.add_argument("--k", type=_int_in(1, 500), default=10, help="words (views) removed in the deletion curve")
    _target_arg(p, "prob", "what the attributions explain and the deletion curve reads (the same for both)")
    p.add_argument("--reports", action=argparse.BooleanOptionalAction, default=None,
                   help="the report quality of the same episodes beside the table (default: on, off with --json; "
                        "--json --reports adds it under the key 'reports')")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_faithfulness)

    p = sub.add_parser("reports", help="quality of the route-so-far reports (prefix and full routes)")
    _world_arg(p)
    p.add_argument("--agent", default="mt", help="mt | st (st-follower, reported by st-speaker) | checkpoint")
    p.add_argument("--speaker", default=None, help="another describing agent for the reports")
    p.add_argument("--split", default="val_unseen", help="the split the episodes come from")
    _selection_args(p)
    p.add_argument("--guard", action="store_true",
                   help="also measure the constrained decoding (the guard: no unvisited room or unreached object, no "
                        "stop claim before the route ends), beside the model's own words")
    p.add_argument("--json", action="store_true", help="print one JSON object (the report_truth keys and more)")
    p.set_defaults(func=cmd_reports)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except LanaExplainError as exc:
        print(f"lana-explain {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:          # a write the file system refused where no reader named it: one line too
        from .files import WRITE_ERRNOS, write_error

        if exc.errno not in WRITE_ERRNOS:
            raise
        print(f"lana-explain {args.command}: error: {write_error(exc.filename or 'output', exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
