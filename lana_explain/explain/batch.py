"""Batch explanation of a split, append-only and resumable.

`explain_split` writes one ExplainedEpisode per line to ``DIR/episodes.jsonl`` (arrays inline) as each
batch of episodes finishes, then ``DIR/summary.json``. Episodes are processed in fixed chunks of the
episode list, so a rerun after Ctrl-C or a crash recomputes an unfinished chunk exactly as the
uninterrupted run would have, skips every (agent, instr_id) already on disk, drops a torn last line,
and ends with the same files: nothing lost, nothing duplicated. ``DIR/run.json`` records the settings;
a rerun with other settings into the same DIR is refused.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from dataclasses import replace
from typing import Iterator, Mapping, Sequence


from ..data.episodes import Episode
from ..errors import ConfigError, DataError
from ..files import atomic_write_json, read_json, write_error
from ..outdir import OutputDir, safe_name
from ..progress import progress_bar, status
from ..metrics.navigation import aggregate_navigation
from .compare import split_comparison
from .episode import ExplainedEpisode
from .failures import histogram
from .report_truth import truth_of_rows, truth_rows

__all__ = ["explain_split", "explainer_spec", "read_episodes", "summarize", "write_trajectories", "trajectories_file",
           "EPISODES_FILE", "SUMMARY_FILE", "TRAJECTORIES_FILE"]

EPISODES_FILE = "episodes.jsonl"
SUMMARY_FILE = "summary.json"
RUN_FILE = "run.json"
#: the first agent's trajectories in the R2R results format (`tags`, `evaluate --trajectories` read it)
TRAJECTORIES_FILE = "trajectories.json"


def iter_records(out_dir: str | os.PathLike) -> Iterator[tuple[int, dict]]:
    """(line number, record) of DIR/episodes.jsonl, one line in memory at a time; a torn last line
    (interrupted write: no newline after it) is left out; any other malformed line is an error naming
    its line number."""
    path = Path(out_dir) / EPISODES_FILE
    if not path.exists():
        return
    with open(path, "rb") as f:
        for n, line in enumerate(f, 1):
            if not line.endswith(b"\n"):
                return                      # the write was interrupted
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
                raise DataError(f"{path}: line {n} is not a JSON record") from None
            if not isinstance(rec, dict) or "instr_id" not in rec or "agent" not in rec:
                raise DataError(f"{path}: line {n} is not an explained-episode record (no instr_id/agent)")
            yield n, rec


def read_episodes(out_dir: str | os.PathLike, repair: bool = False) -> list[dict]:
    """The records of DIR/episodes.jsonl (`iter_records`); with `repair=True` a torn last line is cut off
    the file."""
    records = [r for _, r in iter_records(out_dir)]
    path = Path(out_dir) / EPISODES_FILE
    if repair and path.exists():
        with open(path, "rb") as f:
            good = 0
            for line in f:
                if line.endswith(b"\n"):
                    good += len(line)
        if good < path.stat().st_size:
            OutputDir(out_dir).truncate(EPISODES_FILE, good)
    return records


def episodes_fingerprint(episodes: Sequence[Episode]) -> str:
    """sha256 of the episodes' contents (ids, paths, headings, instructions, in order): a resume after the
    annotations changed is refused."""
    import hashlib

    h = hashlib.sha256()
    for e in episodes:
        h.update(json.dumps([e.instr_id, e.scan, list(e.path), float(e.heading), e.instruction]).encode())
    return h.hexdigest()


def features_fingerprint(world) -> dict:
    """Where a world's view features come from (`FeatureStore.provenance`), and for a file its resolved
    path, size and modification time: a resume with another features file is refused."""
    store = getattr(world, "features", None)
    if store is None:
        return {"kind": None}
    prov = store.provenance()
    if prov.get("kind") != "file":
        return prov
    p = Path(prov["source"])
    try:
        st = p.stat()
    except OSError:
        return {**prov, "path": str(p.resolve()), "missing": True}
    return {**prov, "path": str(p.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def check_records(records: Sequence[dict], agents: set, instr_ids: set, source) -> None:
    """Every record a complete ExplainedEpisode of this run: one of these agents, one of these instr_ids,
    at most once per (agent, instr_id), of the right types and ranges (finite metrics included); else the
    package's error naming the line and what to do."""
    seen: set = set()
    for n, r in enumerate(records, 1):
        what = f"{source}: record {n}"
        agent = r.get("agent", {}).get("name") if isinstance(r.get("agent"), dict) else r.get("agent")
        if agent not in agents:
            raise DataError(f"{what} is of agent {agent!r}, not of this run ({', '.join(sorted(agents))}); "
                            "it does not belong in this directory: use another --out")
        if r.get("instr_id") not in instr_ids:
            raise DataError(f"{what} is of episode {r.get('instr_id')!r}, not one this run explains; use another --out")
        key = (agent, r["instr_id"])
        if key in seen:
            raise DataError(f"{what} repeats {agent} on {r['instr_id']}; remove the duplicate line or use another --out")
        seen.add(key)
        ExplainedEpisode.from_dict(r, source=what)


def record_line(record: dict) -> bytes:
    """One line of episodes.jsonl: the record's JSON, compact, no NaN."""
    return (json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n").encode()


def _append(out: OutputDir, records: Sequence[dict]) -> None:
    """Append records, synced; a full disk is the package's error, and the torn line it may leave is cut
    by the rerun that resumes the run."""
    try:
        with out.open_append(EPISODES_FILE) as f:
            for rec in records:
                f.write(record_line(rec))
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise write_error(out.path / EPISODES_FILE, exc) from None


# ------------------------------------------------------------------ running chunks on a Dask cluster
_WORKER_EXPLAINERS: dict[str, object] = {}


def _worker_explainer(spec: dict):
    """The Explainer a spec names, built once per worker process."""
    key = json.dumps(spec, sort_keys=True)
    if key not in _WORKER_EXPLAINERS:
        import torch

        from ..agent import load_agent
        from ..world import load_world
        from .explainer import ExplainSettings, Explainer

        torch.set_num_threads(spec["threads"])
        world = load_world(spec["world"], features=spec.get("features"))
        device = spec.get("device", "cpu")
        speaker = load_agent(spec["speaker"]).to(device) if spec.get("speaker") else None
        _WORKER_EXPLAINERS[key] = Explainer(load_agent(spec["agent"]).to(device), world, speaker=speaker,
                                            settings=ExplainSettings(**spec["settings"]))
    return _WORKER_EXPLAINERS[key]


def warm_worker(spec: dict) -> None:
    """Build a spec's Explainer on a worker ahead of time (`client.run(warm_worker, spec)`)."""
    _worker_explainer(spec)


def _explain_chunk(spec: dict, split: str, instr_ids: list[str]) -> list[dict]:
    """Worker task: explain one chunk (the episodes of `split` with these ids, in this order)."""
    ex = _worker_explainer(spec)
    by_id = {e.instr_id: e for e in ex.world.episodes(split)}
    chunk = [by_id[i] for i in instr_ids]
    return [r.to_dict() for r in ex.run_batch(chunk, batch_size=len(chunk))]


def explainer_spec(ex, agent: str, world: str, speaker: str | None = None, features: str | None = None) -> dict:
    """What a worker needs to rebuild `ex`: agent/speaker names or paths, world spec, settings, threads."""
    import torch

    s = ex.settings.to_dict()
    s = {k: (tuple(v) if isinstance(v, list) else v) for k, v in s.items()}
    return {"agent": agent, "speaker": speaker, "world": world, "features": features, "settings": s,
            "threads": torch.get_num_threads(), "device": str(ex.agent.device)}


def explain_split(explainers: Mapping[str, object], episodes: Sequence[Episode], out_dir: str | os.PathLike, *,
                  batch_size: int = 16, progress: bool = True, run_info: dict | None = None,
                  client=None, specs: Mapping[str, dict] | None = None, split: str | None = None,
                  references: Sequence[Episode] | None = None) -> dict:
    """Explain `episodes` with each named Explainer into `out_dir`; returns the summary.

    `references`: the split's episodes, so that a comparison's BLEU-4 / CIDEr of a path are scored against
    all of its instructions, not only the sampled ones (`describe_scores`).

    With a Dask `client` (and `specs`: name -> `explainer_spec(...)`, `split`: the episodes' split), the
    chunks run on the cluster's workers; records are still appended in chunk order, so the files are
    those of a single-process run (with the same torch thread count)."""
    if client is not None and (specs is None or split is None or set(specs) != set(explainers)):
        raise ConfigError("a Dask run needs specs for every explainer and the split name")
    out = Path(out_dir)
    od = OutputDir(out)
    for ex in explainers.values():         # before anything is written
        ex.check_batch_memory(min(batch_size, len(episodes)))
    od.create().check_writable(sum(ex.record_bytes() for ex in explainers.values()) * len(episodes))
    with od.lock():
        return _explain_locked(explainers, episodes, od, batch_size, progress, run_info, client, specs, split,
                               references)


def _explain_locked(explainers, episodes, od: OutputDir, batch_size, progress, run_info, client, specs, split,
                    references) -> dict:
    out = od.path
    info = {"agents": {n: ex.agent.identity() | {"speaker": ex.speaker.name if ex.speaker else None}
                       for n, ex in explainers.items()},
            "episodes": [e.instr_id for e in episodes], "episodes_sha256": episodes_fingerprint(episodes),
            "batch_size": batch_size, "features": {n: features_fingerprint(ex.world) for n, ex in explainers.items()},
            "settings": {n: ex.settings.to_dict() for n, ex in explainers.items()}, **(run_info or {})}
    run_path = od.file(RUN_FILE)
    if not run_path.exists() and od.file(EPISODES_FILE).exists() and od.file(EPISODES_FILE).stat().st_size:
        raise ConfigError(f"{out}: holds explained episodes but no {RUN_FILE}, so what run made them is unknown; "
                          "use another --out directory (or delete the records)")
    if run_path.exists():
        old = read_json(run_path, "run record", ConfigError)
        new = json.loads(json.dumps(info))
        if old != new:
            keys = (set(old) if isinstance(old, dict) else set()) | set(new)     # a run.json not an object: all
            differ = sorted(k for k in keys if not isinstance(old, dict) or old.get(k) != new.get(k))
            raise ConfigError(f"{out}: holds a run with other {', '.join(differ)} ({run_path}; a run started by "
                              "another lana_explain version may record other settings); use another --out directory")
    else:
        atomic_write_json(run_path, info, indent=1)
    recs = read_episodes(out, repair=True)
    check_records(recs, {ex.agent.name for ex in explainers.values()}, {e.instr_id for e in episodes},
                  out / EPISODES_FILE)
    done = {(r["agent"]["name"], r["instr_id"]) for r in recs}
    total = len(episodes) * len(explainers)
    with progress_bar(total=total, initial=len(done), desc="explain", unit="episode", disable=not progress) as bar:
        _explain_jobs(explainers, episodes, od, done, bar, batch_size, client, specs, split)
    generation = describe_scores(explainers, episodes, progress=progress, references=references) \
        if len(explainers) > 1 else None
    summary = summarize(out, list(explainers), generation=generation)
    summary["trajectories"] = write_trajectories(out, [ex.agent.name for ex in explainers.values()],
                                                 [e.instr_id for e in episodes])
    atomic_write_json(od.file(SUMMARY_FILE), summary, indent=1)
    return summary


def _explain_jobs(explainers, episodes, od: OutputDir, done: set, bar, batch_size: int, client, specs, split) -> None:
    """Explain what is not `done` yet, chunk by chunk, appending each chunk's records as it ends."""
    jobs = []                        # (chunk, name): chunks with something left to explain, in order
    for i in range(0, len(episodes), batch_size):
        chunk = list(episodes[i:i + batch_size])
        for name, ex in explainers.items():
            if any((ex.agent.name, e.instr_id) not in done for e in chunk):
                jobs.append((chunk, name))
    futures = None
    if client is not None:
        futures = [client.submit(_explain_chunk, specs[name], split, [e.instr_id for e in chunk], pure=False)
                   for chunk, name in jobs]
    try:
        for k, (chunk, name) in enumerate(jobs):
            ex = explainers[name]
            if futures is not None:
                recs = futures[k].result()
            else:                   # the whole chunk: the same batch, the same numbers, after a resume too
                recs = [r.to_dict() for r in ex.run_batch(chunk, batch_size=len(chunk), progress=status(bar))]
            recs = [r for r in recs if (ex.agent.name, r["instr_id"]) not in done]
            _append(od, recs)
            done.update((ex.agent.name, r["instr_id"]) for r in recs)
            bar.update(len(recs))
    finally:
        if futures is not None:
            client.cancel(futures)


def trajectories_file(index: int, name: str) -> str:
    """The results file of the index-th agent of a run: trajectories.json, then trajectories.NAME.json."""
    if index == 0:
        return TRAJECTORIES_FILE
    return f"trajectories.{safe_name(name)}.json"


def write_trajectories(out_dir: str | os.PathLike, agents: Sequence[str], order: Sequence[str]) -> dict:
    """Each agent's trajectories from the records, in the R2R results format ([{instr_id, trajectory}], in
    `order`); returns agent name -> file name."""
    out = Path(out_dir)
    by_agent: dict[str, dict] = {n: {} for n in agents}
    for r in read_episodes(out):
        if r["agent"]["name"] in by_agent:
            by_agent[r["agent"]["name"]][r["instr_id"]] = r["trajectory"]
    files = {}
    for i, name in enumerate(agents):
        files[name] = trajectories_file(i, name)
        got = by_agent[name]
        atomic_write_json(OutputDir(out).file(files[name]),
                          [{"instr_id": iid, "trajectory": got[iid]} for iid in order if iid in got])
    return files


def describe_scores(explainers: Mapping[str, object], episodes: Sequence[Episode], progress: bool = False,
                    references: Sequence[Episode] | None = None) -> dict:
    """name -> BLEU-4 / CIDEr of the Explainer's speaker describing these episodes' reference paths (one
    description per path against all its instructions, as `evaluate_describe` and the README table): the
    instructions of `references` (the split's episodes) on those paths, else only those of `episodes`."""
    from ..agent.evaluate import evaluate_describe

    if references is not None:
        paths = {(e.scan, e.path_id) for e in episodes}
        episodes = [e for e in references if (e.scan, e.path_id) in paths]
    out = {}
    for name, ex in explainers.items():
        if ex.speaker is None:
            continue
        scores, texts = evaluate_describe(ex.speaker, ex.world, episodes, progress=progress,
                                          metrics=("bleu_4", "cider"))
        out[name] = {"speaker": ex.speaker.name, "paths": len(texts), "references": len(episodes),
                     "bleu_4": scores["bleu_4"], "cider": scores["cider"]}
    return out


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return round(sum(xs) / len(xs), 4) if xs else None


def summarize(out_dir: str | os.PathLike, agent_order: Sequence[str] | None = None,
              generation: Mapping[str, Mapping] | None = None) -> dict:
    """summary.json's content from the records on disk, read one record at a time: each is validated as an
    ExplainedEpisode, its report-truth rows and a light copy (no steps) kept, so memory grows with the
    number of records by far less than their size; `generation` (name -> bleu_4, cider, ...:
    `describe_scores`) goes into the comparison table."""
    source = Path(out_dir) / EPISODES_FILE
    by_agent: dict[str, dict] = {}
    for n, r in iter_records(out_dir):
        ep = ExplainedEpisode.from_dict(r, source=f"{source}: record {n}")
        a = by_agent.setdefault(ep.agent.name, {"light": [], "rows": [], "crows": [], "prov": None,
                                                "warnings": set(), "oov": []})
        a["rows"] += truth_rows(ep)
        a["crows"] += truth_rows(ep, constrained=True)
        a["prov"] = a["prov"] if a["prov"] is not None else (ep.provenance or {})
        a["warnings"] |= set(ep.provenance.get("warnings", []))
        a["oov"].append(ep.provenance.get("oov_share"))
        a["light"].append(replace(ep, steps=[], final_report=None))
        del ep, r
    if not by_agent:
        raise DataError(f"{out_dir}: no explained episodes")
    agents, explained = {}, {}
    for name, a in by_agent.items():
        eps = explained[name] = a["light"]
        prov = a["prov"]
        agents[name] = {"episodes": len(eps), "metrics": aggregate_navigation([e.metrics for e in eps]),
                        "failure_modes": histogram([e.failure_tags for e in eps]),
                        "report_truth": truth_of_rows(a["rows"], a["crows"], len(eps)),
                        "provenance": {k: prov.get(k) for k in ("features", "world", "trained_on")}
                        | {"oov_share": _mean(a["oov"])},
                        "warnings": sorted(a["warnings"])}
    first = next(iter(by_agent))
    summary = {"episodes": agents[first]["episodes"], "agent": first, "metrics": agents[first]["metrics"],
               "failure_modes": agents[first]["failure_modes"], "report_truth": agents[first]["report_truth"],
               "warnings": agents[first]["warnings"], "agents": agents}
    if len(by_agent) > 1:
        summary["comparison"] = split_comparison(explained, generation=generation)
    return summary
