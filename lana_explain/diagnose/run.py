"""`diagnose`: the four diagnostics of a split for one or more agents, into DIR/diagnostics.json (resumable).

Each (section, agent) is one part, written as DIR/part.SECTION.AGENT.json when it ends, with a key (the
world, the episodes' fingerprint, the agent's identity, the seed, `DIAGNOSE_VERSION`); a rerun with the
same key reuses the part, so a run stopped half-way resumes where it was. DIR/diagnostics.json holds
{"run": ..., "token_ablations": {agent: ...}, "skill_probes": {agent: ..., "random-init": ...},
"skill_success": {agent: ...}, "cycle_consistency": {...}}; one figure per section is written beside it
as PDF, SVG and PNG (DIR/figures/SECTION.*).
"""
from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import Callable, Mapping, Sequence

from ..data.episodes import Episode
from ..errors import ConfigError
from ..files import atomic_write_json, read_json
from ..outdir import OutputDir

__all__ = ["SECTIONS", "DIAGNOSE_VERSION", "diagnose_split", "diagnostics_table", "load_diagnostics"]

SECTIONS = ("token_ablations", "skill_probes", "skill_success", "cycle_consistency")
DIAGNOSE_VERSION = 1


def _identity(agent) -> dict:
    return {"name": agent.name, "recipe": agent.recipe, "digest": agent.digest}


def _task_list(agents: Mapping[str, tuple], sections: Sequence[str]) -> list[tuple[str, str]]:
    tasks = []
    for s in sections:
        if s == "cycle_consistency":
            tasks.append((s, "all"))
            continue
        tasks += [(s, name) for name in agents]
        if s == "skill_probes":
            tasks.append((s, "random-init"))
    return tasks


def diagnose_split(agents: Mapping[str, tuple], world, episodes: Sequence[Episode], out_dir: str | None = None,
                   sections: Sequence[str] = SECTIONS, seed: int = 0, batch_size: int = 128, progress: bool = True,
                   run_info: Mapping | None = None, figures: bool = True, client=None,
                   spec: Mapping | None = None, parts: Sequence[tuple[str, str]] | None = None,
                   references: Sequence[Episode] | None = None) -> dict:
    """`agents`: name -> (follower, speaker) (LANA_mt: its own model twice; LANA_st: st-follower, st-speaker).
    Returns the diagnostics (module docstring); with `out_dir`, writes and resumes them there.

    With a Dask `client`, the parts still to compute run on its workers, which load the world and the
    agents from `spec` = {"world": NAME, "features": PATH | None, "split": SPLIT, "agents": {name:
    [follower, speaker]}} (names `load_agent` takes); a part is written as soon as it comes back.
    `parts`: only these (section, agent) parts (default: every part of `sections`). `references`: the
    split's episodes, whose instructions BLEU-4 / CIDEr of cycle consistency score against."""
    from ..explain.batch import episodes_fingerprint
    from ..progress import progress_bar, status
    from .ablations import token_ablations
    from .cycle import cycle_consistency
    from .probes import build_probes, probe_scores, random_init_agent, skill_probes
    from .skills import skill_success

    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        raise ConfigError(f"unknown diagnostics section {bad[0]!r}: one of {', '.join(SECTIONS)}")
    if not episodes:
        raise ConfigError("diagnose needs at least one episode")
    if not agents:
        raise ConfigError("diagnose needs at least one agent")
    episodes = list(episodes)
    fingerprint = episodes_fingerprint(episodes)
    od = OutputDir(out_dir).create() if out_dir is not None else None
    probes = build_probes(world, episodes) if "skill_probes" in sections else []
    control_scores: list | None = None
    result: dict = {"run": {**dict(run_info or {}), "world": world.name, "episodes": len(episodes),
                            "scans": len({e.scan for e in episodes}), "seed": seed, "version": DIAGNOSE_VERSION,
                            "agents": {n: {"follower": _identity(f), "speaker": _identity(s)}
                                       for n, (f, s) in agents.items()}}}
    tasks = _task_list(agents, sections) if parts is None else list(parts)

    def key(section: str, name: str) -> dict:
        who = ({n: [_identity(f), _identity(s)] for n, (f, s) in agents.items()} if name == "all" else
               [_identity(agents[name][0]), _identity(agents[name][1])] if name in agents else
               [_identity(next(iter(agents.values()))[0]), name])
        return {"section": section, "agent": who, "world": world.name, "episodes": fingerprint, "seed": seed,
                "version": DIAGNOSE_VERSION,
                **({"references": episodes_fingerprint(references)} if section == "cycle_consistency" and references
                   else {})}

    def compute(section: str, name: str, say: Callable[[str], None]) -> dict:
        nonlocal control_scores
        if section == "cycle_consistency":
            return cycle_consistency(agents, world, episodes, batch_size=batch_size, tick=say, references=references)
        if section == "skill_probes" and name == "random-init":
            control = random_init_agent(next(iter(agents.values()))[0], seed=seed)
            return skill_probes(control, world, episodes, probes=probes, seed=seed, batch_size=batch_size, tick=say)
        follower = agents[name][0]
        if section == "token_ablations":
            return token_ablations(follower, world, episodes, seed=seed, batch_size=batch_size, tick=say)
        if section == "skill_success":
            return skill_success(follower, world, episodes, seed=seed, batch_size=batch_size, tick=say)
        if control_scores is None:          # the control's per-probe scores, once, for every agent's comparison
            control_scores = probe_scores(random_init_agent(follower, seed=seed), world, probes, episodes, batch_size)
        return skill_probes(follower, world, episodes, probes=probes, control=control_scores, seed=seed,
                            batch_size=batch_size, tick=say)

    def keep(section: str, name: str, data: dict) -> None:
        if section == "cycle_consistency":
            result[section] = data
        else:
            result.setdefault(section, {})[name] = data

    if client is not None and spec is None:
        raise ConfigError("diagnose on a Dask cluster needs the spec its workers load the world and agents from")
    with (od.lock() if od is not None else nullcontext()), \
            progress_bar(total=len(tasks), desc="diagnose", disable=not progress, unit="part") as bar:
        todo = []
        for section, name in tasks:
            k = key(section, name)
            part = od.file(f"part.{section}.{name}.json") if od is not None else None
            if part is not None and part.exists():
                old = read_json(part, f"diagnostics part {part.name}", ConfigError)
                if isinstance(old, dict) and old.get("key") == k:
                    keep(section, name, old["data"])
                    bar.update(1)
                    continue
            todo.append((section, name, k, part))
        if client is not None and todo:
            from dask.distributed import as_completed

            ids = [e.instr_id for e in episodes]
            futures = {client.submit(_remote_part, dict(spec), section, name, ids, seed, batch_size, pure=False):
                       (section, name, k, part) for section, name, k, part in todo}
            status(bar)(f"{len(futures)} parts on the cluster")
            for fut in as_completed(futures):
                section, name, k, part = futures[fut]
                data = fut.result()
                if part is not None:
                    atomic_write_json(part, {"key": k, "data": data})
                keep(section, name, data)
                bar.update(1)
            todo = []
        for section, name, k, part in todo:
            say = status(bar, f"{section} {name}: ")
            say("starting")
            data = compute(section, name, say)
            if part is not None:
                atomic_write_json(part, {"key": k, "data": data})
            keep(section, name, data)
            bar.update(1)
        result = {"run": result["run"], **{s: result[s] for s in SECTIONS if s in result}}
        say = status(bar)
        if od is not None:
            atomic_write_json(od.file("diagnostics.json"), result, indent=1)
            if figures:
                from ..viz.diagnostics import save_diagnostic_figures

                say("figures")
                save_diagnostic_figures(result, od.path)
    return result


def _remote_part(spec: dict, section: str, name: str, instr_ids: list, seed: int, batch_size: int) -> dict:
    """One part on a Dask worker: load the world and the agents from `spec`, compute it there."""
    from ..agent import load_agent
    from ..world import load_world

    world = load_world(spec["world"], features=spec.get("features"))
    by_id = {e.instr_id: e for e in world.episodes(spec["split"])}
    episodes = [by_id[i] for i in instr_ids]
    agents = {n: (load_agent(f), load_agent(s)) for n, (f, s) in spec["agents"].items()}
    out = diagnose_split(agents, world, episodes, None, sections=(section,), seed=seed, batch_size=batch_size,
                         progress=False, figures=False, parts=[(section, name)], references=world.episodes(spec["split"]))
    return out[section] if section == "cycle_consistency" else out[section][name]


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}"


def _ci(m: dict, key: str = "diff") -> str:
    if not m or m.get(key) is None:
        return "n/a"
    lo, hi = m["ci"]
    return f"{100 * m[key]:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"


def diagnostics_table(result: Mapping) -> str:
    """The README's short diagnostics table (Markdown) from a `diagnose_split` result, a column per agent:
    a few rows of each section (diagnostics.json and the figures hold every class, skill and phenomenon)."""
    names = list(result["run"]["agents"])
    lines = [f"Toy {result['run'].get('split', '')} ({result['run']['episodes']} episodes, "
             f"{result['run']['scans']} houses, seed {result['run']['seed']}); points, 95% bootstrap intervals by path.",
             "",
             "| | " + " | ".join(names) + " |", "| --- |" + " ---: |" * len(names)]

    def row(label: str, cell: Callable[[str], str]) -> None:
        lines.append(f"| {label} | " + " | ".join(cell(n) for n in names) + " |")

    ab = result.get("token_ablations", {})
    for c in ("direction", "landmark") if ab else ():
        row(f"SR change, {c.replace('_', ' ')}s masked, vs random mask",
            lambda n, c=c: _ci(ab.get(n, {}).get("classes", {}).get(c, {}).get("mask", {}).get("vs_control", {})
                               .get("success_rate", {})))
    sp = result.get("skill_probes", {})
    for s in ("turn_left", "stop", "enter_room", "walk_to_object") if sp else ():
        row(f"probe shift to the right action, {s.replace('_', ' ')}, minus random-init",
            lambda n, s=s: _ci(sp.get(n, {}).get("skills", {}).get(s, {}).get("shift_minus_control", {}), "mean"))
    ss = result.get("skill_success", {})
    for p in ("ordinal", "stairs") if ss else ():
        row(f"SR with / without {p.replace('_', ' ')} (episodes)", lambda n, p=p: (
            "{} ({}) / {} ({})".format(*(x for g in ("with", "without") for x in (
                _pct(ss[n]["phenomena"][p][g]["success_rate"]), ss[n]["phenomena"][p][g]["episodes"])))
            if ss.get(n, {}).get("available") else "n/a"))
    cc = result.get("cycle_consistency", {})
    if cc:
        row("SR walking its own whole-route words (own follower)",
            lambda n: _pct(cc["agents"][n]["whole_routes"]["followers"][n]["success_rate"]))
        row("SR on the human instructions (own follower)",
            lambda n: _pct(cc["human_references"][n]["success_rate"]))
        row("BLEU-4 / CIDEr of its whole-route words (all of a path's references)", lambda n: f"{cc['agents'][n]['whole_routes']['bleu_4']:.3f} / "
                                                       f"{cc['agents'][n]['whole_routes']['cider']:.3f}")
    return "\n".join(lines) + "\n"


def load_diagnostics(out_dir: str | Path) -> dict:
    """DIR/diagnostics.json, read back."""
    return read_json(Path(out_dir) / "diagnostics.json", "diagnostics", ConfigError)

