"""Skill probes (Yang, Majumdar & Lee, CVPR 2023): cut an instruction at a sub-instruction boundary, append
a templated command, and measure how much of the follower's probability moves to the right action.

The agent is teacher-forced along the reference path to the boundary's viewpoint; there its distribution
over the candidates and STOP is read twice, under the uncut instruction and under the cut one with the
command. The right action comes from the house alone (`probe_targets`):

- ``turn_left`` / ``turn_right``: the candidates 45-135 deg to that side of the heading; ``turn_around``:
  those more than 135 deg from it (R2R headings: clockwise, so right is positive);
- ``stairs_up`` / ``stairs_down``: the candidates at least `STAIRS_RISE` m higher / lower;
- ``stop``: STOP;
- ``enter_room``: the candidates in a room of another type than the agent's ("go into the kitchen");
- ``walk_to_object``: the one candidate within `OBJECT_CONE` deg of the bearing of an object that is the
  only one of its type within `OBJECT_RANGE` m on this floor ("walk to the piano").

A probe exists only where its right actions are a proper, non-empty part of the candidates. Its score is
the shift p_cut(right) - p_uncut(right); per skill, the mean shift with a 95% bootstrap interval by
path, beside the same probes scored by a randomly initialised LANA of the same configuration (the
random-agent control) and the chance mass |right| / (candidates + 1).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Callable, Sequence

import numpy as np
import torch

from ..data.episodes import Episode
from ..metrics.paired import bootstrap_mean, paired_bootstrap

__all__ = ["PROBE_SKILLS", "Probe", "probe_targets", "arrival_heading", "build_probes", "probe_scores",
           "skill_probes", "random_init_agent", "STAIRS_RISE", "OBJECT_RANGE", "OBJECT_CONE"]

PROBE_SKILLS = ("turn_left", "turn_right", "turn_around", "stairs_up", "stairs_down", "stop", "enter_room",
                "walk_to_object")
STOP = "STOP"
STAIRS_RISE = 0.25
OBJECT_RANGE = 5.0
OBJECT_CONE = 30.0


@dataclass(frozen=True)
class Probe:
    """One probe: episode `instr_id` cut at path index `cut` (its first `cut` moves taken), then `command`."""

    instr_id: str
    scan: str
    path: tuple[str, ...]          # the reference path up to the cut, inclusive
    heading: float                 # the episode's start heading
    cut: int
    prefix: str                    # the sub-instructions up to the boundary
    skill: str
    command: str
    correct: tuple[str, ...]       # the right candidate viewpoints, or ("STOP",)
    options: int                   # candidates + STOP at the cut

    @property
    def instruction(self) -> str:
        return f"{self.prefix} {self.command[0].upper()}{self.command[1:]}".strip()

    @property
    def path_key(self) -> str:
        return f"{self.scan}/{self.instr_id.rsplit('_', 1)[0]}"

    def episode(self) -> Episode:
        """The probe as an episode (its instruction, the path to the cut and one right move) to explain."""
        path = list(self.path) + ([] if self.correct == (STOP,) else [self.correct[0]])
        return Episode(instr_id=f"{self.instr_id}@{self.cut}:{self.skill}", path_id=self.instr_id.rsplit("_", 1)[0],
                       scan=self.scan, path=path, heading=self.heading, instruction=self.instruction,
                       extra={"probe": {"of": self.instr_id, "cut": self.cut, "skill": self.skill}})

    def to_dict(self) -> dict:
        return {**asdict(self), "path": list(self.path), "correct": list(self.correct), "instruction": self.instruction}

    @classmethod
    def from_dict(cls, d: dict) -> "Probe":
        """A probe back from `to_dict` (an entry of diagnostics.json's probe list; extra keys ignored)."""
        return cls(d["instr_id"], d["scan"], tuple(d["path"]), float(d["heading"]), int(d["cut"]), d["prefix"],
                   d["skill"], d["command"], tuple(d["correct"]), int(d["options"]))


def arrival_heading(world, scan: str, path: Sequence[str], start_heading: float, cut: int) -> float:
    """The heading after the first `cut` moves of `path` (each move faces its neighbour, as a rollout does)."""
    if cut == 0:
        return float(start_heading)
    for nb, h, _e, _view, _d in world.graph(scan).neighbor_directions(path[cut - 1]):
        if nb == path[cut]:
            return float(h)
    raise ValueError(f"scan {scan}: {path[cut]} is not a neighbour of {path[cut - 1]}")


def _room_type(world, scan: str, vp: str) -> str | None:
    """The room type at `vp` by the world's region labels (None where it has none: no room probes)."""
    from ..metrics.claims import room_type

    return room_type(world.region(scan, vp))


def probe_targets(world, scan: str, viewpoint: str, heading: float) -> dict[str, tuple[str, tuple[str, ...]]]:
    """skill -> (command, right actions) at `viewpoint` facing `heading`, for the skills that have a probe here."""
    pano = world.panorama(scan, viewpoint, heading)
    cands = [c.viewpoint for c in pano.candidates]
    if not cands:
        return {"stop": ("stop.", (STOP,))}
    rel = {c.viewpoint: math.degrees(c.rel_heading) for c in pano.candidates}
    graph = world.graph(scan)
    here = graph.position(viewpoint)
    out: dict[str, tuple[str, tuple[str, ...]]] = {}

    def put(skill: str, command: str, right: Sequence[str]) -> None:
        if right and len(right) < len(cands):
            out[skill] = (command, tuple(right))

    put("turn_left", "turn left.", [v for v in cands if -135.0 <= rel[v] <= -45.0])
    put("turn_right", "turn right.", [v for v in cands if 45.0 <= rel[v] <= 135.0])
    put("turn_around", "turn around.", [v for v in cands if abs(rel[v]) > 135.0])
    rise = {v: float(graph.position(v)[2] - here[2]) for v in cands}
    put("stairs_up", "go up the stairs.", [v for v in cands if rise[v] >= STAIRS_RISE])
    put("stairs_down", "go down the stairs.", [v for v in cands if rise[v] <= -STAIRS_RISE])
    out["stop"] = ("stop.", (STOP,))
    mine = _room_type(world, scan, viewpoint)
    types = {v: _room_type(world, scan, v) for v in cands}
    for t in sorted({t for t in types.values() if t and t != mine}):
        put("enter_room", f"go into the {t}.", [v for v in cands if types[v] == t])
        if "enter_room" in out:
            break
    scene = world.scene(scan)
    if scene is not None:
        near = []
        for o in scene.objects:
            p = np.asarray(o.position, float)
            if abs(p[2] - here[2]) < 1.5 and float(np.hypot(*(p[:2] - here[:2]))) <= OBJECT_RANGE:
                near.append((float(np.hypot(*(p[:2] - here[:2]))), o))
        counts: dict[str, int] = {}
        for _, o in near:
            counts[o.type] = counts.get(o.type, 0) + 1
        for _, o in sorted(near, key=lambda x: (x[0], x[1].id)):
            if counts[o.type] != 1:
                continue
            dx, dy = o.position[0] - here[0], o.position[1] - here[1]
            bearing = math.degrees(math.atan2(dx, dy)) - math.degrees(heading)
            off = {v: abs((rel[v] - bearing + 180.0) % 360.0 - 180.0) for v in cands}
            inside = [v for v in cands if off[v] <= OBJECT_CONE]
            if len(inside) == 1:
                put("walk_to_object", f"walk to the {o.type}.", inside)
                break
    return out


def build_probes(world, episodes: Sequence[Episode], skills: Sequence[str] = PROBE_SKILLS) -> list[Probe]:
    """Every probe at every inner sub-instruction boundary of `episodes` (none without an alignment)."""
    out: list[Probe] = []
    for e in episodes:
        subs = e.sub_instructions or []
        for i, s in enumerate(subs[:-1]):
            cut = int(s.end)
            if not 0 < cut < len(e.path) - 1:
                continue
            heading = arrival_heading(world, e.scan, e.path, e.heading, cut)
            n = len(world.panorama(e.scan, e.path[cut], heading).candidates) + 1
            prefix = " ".join(x.text for x in subs[:i + 1])
            for skill, (command, right) in probe_targets(world, e.scan, e.path[cut], heading).items():
                if skill in skills:
                    out.append(Probe(e.instr_id, e.scan, tuple(e.path[:cut + 1]), float(e.heading), cut, prefix, skill,
                                     command, right, n))
    return out


@torch.no_grad()
def cut_distributions(agent, world, episodes: Sequence[Episode], cuts: Sequence[int],
                      batch_size: int = 64) -> list[dict[str, float]]:
    """The follower's distribution (viewpoint or STOP -> probability) at path index `cuts[i]` of episode i,
    teacher-forced along its reference path to there."""
    from ..agent.follow import FollowRollout, action_targets, teacher_actions

    agent.model.eval()
    out: list[dict[str, float]] = [{} for _ in episodes]
    for s in range(0, len(episodes), batch_size):
        eps = list(episodes[s:s + batch_size])

        def policy(logits, rollout, s=s):
            k = logits.shape[-1] - 1
            tgt = action_targets(rollout.current_observations, teacher_actions(world, rollout), k).to(logits.device)
            probs = torch.softmax(logits.float(), -1)
            for j, i in enumerate(rollout.active):
                if rollout.t == cuts[s + i]:
                    obs = rollout.current_observations[j]
                    row = {c.viewpoint: float(probs[j, obs.candidate_token(n)]) for n, c in enumerate(obs.candidates)}
                    row[STOP] = float(probs[j, k])
                    out[s + i] = row
                    tgt[j] = k
            return tgt

        FollowRollout(agent.model, agent.vocab, world, eps, max_actions=max(cuts[s:s + batch_size]) + 1,
                      policy=policy, keep_steps=False).run()
    return out


def probe_scores(agent, world, probes: Sequence[Probe], episodes: Sequence[Episode], batch_size: int = 64
                 ) -> list[dict]:
    """Per probe: the mass on its right actions before (uncut instruction) and after (cut + command)."""
    by_id = {e.instr_id: e for e in episodes}
    uncut_keys = sorted({(p.instr_id, p.cut) for p in probes})
    uncut = cut_distributions(agent, world, [by_id[i] for i, _ in uncut_keys], [c for _, c in uncut_keys], batch_size)
    before = dict(zip(uncut_keys, uncut))
    after = cut_distributions(agent, world, [replace(by_id[p.instr_id], instruction=p.instruction) for p in probes],
                              [p.cut for p in probes], batch_size)
    return [{"p_before": sum(before[(p.instr_id, p.cut)].get(v, 0.0) for v in p.correct),
             "p_after": sum(a.get(v, 0.0) for v in p.correct)} for p, a in zip(probes, after)]


def random_init_agent(agent, seed: int = 0):
    """A LANA of `agent`'s configuration and vocabulary with freshly initialised weights (the control)."""
    from ..agent.agent import LanaAgent
    from ..model.lana import LanaModel

    torch.manual_seed(seed)
    return LanaAgent(LanaModel(agent.model.config), agent.vocab, name="random-init", recipe=agent.recipe)


def skill_probes(agent, world, episodes: Sequence[Episode], probes: Sequence[Probe] | None = None,
                 control: Sequence[dict] | None = None, seed: int = 0, batch_size: int = 64,
                 tick: Callable[[str], None] | None = None) -> dict:
    """One number per skill (the mean shift toward the right action, with its interval), the control's,
    and every probe with its scores."""
    probes = list(build_probes(world, episodes) if probes is None else probes)
    scores = probe_scores(agent, world, probes, episodes, batch_size)
    if tick:
        tick("probes")
    out: dict = {"probes": len(probes), "episodes": len({p.instr_id for p in probes}), "skills": {}, "list": []}
    for skill in PROBE_SKILLS:
        idx = [i for i, p in enumerate(probes) if p.skill == skill]
        if not idx:
            out["skills"][skill] = {"probes": 0}
            continue
        clusters = [probes[i].path_key for i in idx]
        after, before = [scores[i]["p_after"] for i in idx], [scores[i]["p_before"] for i in idx]
        row = {"probes": len(idx), "paths": len(set(clusters)),
               "shift": paired_bootstrap(after, before, clusters, seed=seed),
               "chance": float(np.mean([len(probes[i].correct) / probes[i].options for i in idx]))}
        if control is not None:
            row["control_shift"] = paired_bootstrap([control[i]["p_after"] for i in idx],
                                                    [control[i]["p_before"] for i in idx], clusters, seed=seed)
            row["shift_minus_control"] = bootstrap_mean(
                [(scores[i]["p_after"] - scores[i]["p_before"]) - (control[i]["p_after"] - control[i]["p_before"])
                 for i in idx], clusters, seed=seed)
        out["skills"][skill] = row
    out["list"] = [{**p.to_dict(), **s} for p, s in zip(probes, scores)]
    return out
