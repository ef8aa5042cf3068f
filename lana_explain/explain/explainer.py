"""The Explainer: drives a LANA rollout one action at a time and, at every step, collects what the agent
did and why (candidates, STOP, entropy, attention views, attributions) and what it says about the route
so far (a report by its own language decoder D^l, or by another describing agent).

    explainer = Explainer(load_agent("mt"), world)
    ep = explainer.run(episode)                  # -> ExplainedEpisode
    run = explainer.start(episode); run.step()   # one action at a time (notebooks)
    explainer.run_batch(episodes)                # batched rollouts and reports over many episodes
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch

from ..agent.agent import LanaAgent
from ..agent.describe import describe_states, path_observations, routes_states
from ..agent.follow import FollowRollout
from ..data.episodes import Episode
from ..data.vocab import tokenize
from ..errors import ConfigError, DataError
from ..metrics.claims import scene_truth
from ..metrics.navigation import navigation_metrics
from ..world.world import World
from .attention import compact_view, instruction_self_view, step_attention_views
from .attribution import OBJECTIVES, SUBJECTS, attribute, get_method, route_problem, views_problem, words_problem
from .context import candidate_token, step_context
from .episode import (AgentInfo, Attribution, Candidate, EpisodeInfo, ExplainedEpisode, Report, StepRecord)
from .failures import decisive_steps, failure_tags
from .reports import constrained_words, guard_bans, judge, segment_starts, to_report

__all__ = ["Explainer", "ExplanationRun", "ExplainSettings", "agent_info", "episode_info", "provenance"]

#: an instruction with more of its words outside the agent's vocabulary than this gets a warning
OOV_WARNING = 0.10

REPORT_MODES = ("cumulative", "segment", "none")


@dataclass
class ExplainSettings:
    """What the Explainer computes at every step."""

    report_mode: str = "cumulative"           # cumulative | segment | none
    segment_every: int | None = 3             # segment mode: close a segment after this many steps
    attention: bool = True                    # record the attention views
    full_attention: bool = False              # ... every head and every query row; by default the head mean
                                              # and the action tokens' rows (attention.compact_view)
    attributions: tuple[str, ...] = ()        # method ids computed at every step for the chosen action
    subjects: tuple[str, ...] = ("words",)    # ... over these (words, views)
    attribution_target: str = "logit"         # ... explaining this (attribution.OBJECTIVES); a failed episode's
                                              # wrong turn also gets contrast:reference
    n_steps: int = 32                         # IG interpolation points (first try)
    ig_tolerance: float | None = 0.05         # double the points while |delta| > tol * |F(x) - F(x')| + 0.01
    max_n_steps: int = 1024                   # ... up to this many
    internal_batch_size: int = 64             # Captum's memory knob
    max_actions: int = 15
    beam_size: int = 1
    max_report_words: int | None = None
    report_guard: bool = False                # also the constrained decoding, stored beside the model's words
    check_claims: bool = True                 # judge every report's claims against the world (claims.py)
    decode: str = "cached"                    # cached: reuse r_t and the K/V cache; full: recompute both (reference)
    policy: str = "greedy"
    seed: int = 0

    def __post_init__(self) -> None:
        from ..arguments import require_names

        self.attributions = require_names(self.attributions, "attributions", "ExplainSettings")
        self.subjects = require_names(self.subjects, "subjects", "ExplainSettings")
        for name in ("decode", "report_mode", "policy"):
            if not isinstance(getattr(self, name), str):
                raise ConfigError(f"ExplainSettings field {name!r} must be a str, not {getattr(self, name)!r}")
        if self.decode not in ("cached", "full"):
            raise ConfigError(f"decode must be 'cached' or 'full', not {self.decode!r}")
        if self.report_mode not in REPORT_MODES:
            raise ConfigError(f"report_mode must be one of {', '.join(REPORT_MODES)}, not {self.report_mode!r}")
        if self.segment_every is not None and (not isinstance(self.segment_every, int) or self.segment_every < 1):
            raise ConfigError(f"segment_every must be a positive integer or None, not {self.segment_every!r}")
        for m in self.attributions:
            get_method(m)
        if self.attribution_target not in OBJECTIVES:
            raise ConfigError(f"attribution_target must be one of {', '.join(OBJECTIVES)}, not "
                              f"{self.attribution_target!r}")
        for s in self.subjects:
            if s not in ("words", "views"):
                raise ConfigError(f"per-step attribution subjects are 'words' and 'views', not {s!r}")
        if self.ig_tolerance is not None and (not isinstance(self.ig_tolerance, (int, float))
                                              or isinstance(self.ig_tolerance, bool) or not self.ig_tolerance > 0):
            raise ConfigError(f"ig_tolerance must be a positive number or None, not {self.ig_tolerance!r}")
        for name in ("n_steps", "internal_batch_size", "max_actions", "beam_size", "max_n_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"{name} must be a positive integer, not {v!r}")
        self.attributions = tuple(self.attributions)
        self.subjects = tuple(self.subjects)

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def agent_info(agent: LanaAgent) -> AgentInfo:
    i = agent.identity()
    return AgentInfo(name=i["name"], recipe=i["recipe"], checkpoint_digest=i["checkpoint_digest"], world=i["world"],
                     seed=i["seed"], training_steps=i["training_steps"], hesitation=i["hesitation"])


def episode_info(world: World, episode: Episode, max_words: int, extra_viewpoints: Sequence[str] = ()) -> EpisodeInfo:
    words = tokenize(episode.instruction)[:max_words] or ["<unk>"]
    subs = []
    pos = 0
    for s in episode.sub_instructions or []:
        n = len(tokenize(s.text))
        subs.append({"text": s.text, "steps": [s.start, s.end], "words": [min(pos, len(words)), min(pos + n, len(words))]})
        pos += n
    regions = {}
    for vp in list(episode.path) + list(extra_viewpoints):
        r = world.region(episode.scan, vp)
        if r is not None:
            regions[vp] = r
    return EpisodeInfo(instr_id=episode.instr_id, scan=episode.scan, path=list(episode.path),
                       heading=float(episode.heading), instruction=episode.instruction, words=words,
                       sub_instructions=subs, regions=regions)


def provenance(world: World, agent: LanaAgent, speaker: LanaAgent | None = None) -> dict:
    """Where an explanation's inputs came from: the view features (a named file, the toy generator, in
    memory; synthetic or not), the world each agent was trained on against the world explained, and
    the warnings that follow (synthetic features, another world)."""
    feats = world.features.provenance() if world.features is not None else {"kind": "none", "source": None,
                                                                            "synthetic": False}
    trained = {a.name: a.identity()["world"] for a in (agent, speaker) if a is not None}
    warnings = []
    if feats["synthetic"]:
        warnings.append(f"the view features are synthetic ({feats['source']}): the agent sees no real views, "
                        "its actions and words say nothing of this world's scenes")
    for name, w in trained.items():
        if w != world.name:
            warnings.append(f"{name} was trained on world {w or 'unknown'}, explained on world {world.name}")
    return {"features": feats, "world": world.name, "trained_on": trained, "warnings": warnings}


class Explainer:
    """Explains an agent's episodes; `speaker` (default: the agent, if it describes) writes the reports."""

    def __init__(self, agent: LanaAgent, world: World, *, speaker: LanaAgent | None = None,
                 settings: ExplainSettings | None = None, **options) -> None:
        if not isinstance(agent, LanaAgent):
            raise ConfigError(f"agent must be a LanaAgent (load_agent(...)), not {type(agent).__name__}")
        if not isinstance(world, World):
            raise ConfigError(f"world must be a World (load_world(...)), not {type(world).__name__}")
        if "follow" not in agent.tasks:
            raise ConfigError(f"{agent.name} (recipe {agent.recipe}) does not follow instructions; "
                              "explain a following agent and pass a describing one as speaker=")
        self.agent = agent
        self.world = world
        self.settings = settings or ExplainSettings(**options)
        if settings is not None and options:
            raise ConfigError("pass either settings= or keyword options, not both")
        if speaker is None and "describe" in agent.tasks:
            speaker = agent
        if speaker is not None and "describe" not in speaker.tasks:
            raise ConfigError(f"{speaker.name} (recipe {speaker.recipe}) does not describe routes")
        if self.settings.report_mode != "none" and speaker is None:
            raise ConfigError(f"{agent.name} does not describe routes: pass speaker= (e.g. load_agent('st-speaker')) "
                              "or report_mode='none'")
        self.speaker = speaker
        if speaker is not None and speaker is not agent:
            from ..world.features import check_feature_dim

            check_feature_dim(world.features, speaker.model.config.view_dim, f"speaker {speaker.name}")
        self.provenance = provenance(world, agent, speaker)

    # ------------------------------------------------------------------ runs
    def start(self, episodes: Episode | Sequence[Episode]) -> "ExplanationRun":
        """A run advanced by `.step()`; one episode or several (batched)."""
        from ..arguments import require_episodes

        single = isinstance(episodes, Episode)
        eps = [episodes] if single else require_episodes(episodes, "episodes", "Explainer.start")
        if not eps:
            raise DataError("no episodes to explain")
        return ExplanationRun(self, eps, single)

    def run(self, episode: Episode) -> ExplainedEpisode:
        """The whole episode; its step reports are decoded together once the agent has stopped."""
        r = self._start(episode, defer_reports=True)
        while not r.finished:
            r.step()
        return r.result()

    def run_batch(self, episodes: Sequence[Episode], batch_size: int = 16,
                  progress: Callable[[str], None] | None = None) -> list[ExplainedEpisode]:
        """Episodes `batch_size` at a time: rollouts batched, then every step report of the batch decoded
        in batches of `REPORT_BATCH`. `progress(message)` hears each step and each batch of reports
        (`lana_explain.progress.status` shows them on a bar)."""
        self.check_batch_memory(min(batch_size, len(episodes)))
        out: list[ExplainedEpisode] = []
        for i in range(0, len(episodes), batch_size):
            r = self._start(list(episodes[i:i + batch_size]), defer_reports=True)
            r.progress = progress
            while not r.finished:
                r.step()
                if progress is not None:
                    progress(f"{self.agent.name} step {r.t}")
            out.extend(r.results())
        return out

    def check_batch_memory(self, batch_size: int) -> None:
        """ResourceError (before any work) when `batch_size` explained episodes would not fit the memory
        budget (`lana_explain.resources`): their attention maps and reports, at most max_actions steps."""
        from ..resources import check_fits, explained_episode_bytes

        s, cfg = self.settings, self.agent.model.config
        words = s.max_report_words or cfg.max_words - 1
        need = batch_size * explained_episode_bytes(cfg, s.max_actions, cfg.max_words, s.attention,
                                                    words if s.report_mode != "none" else 0)
        check_fits(f"explaining {batch_size} episodes at a time ({self.agent.name}, attention "
                   f"{'on' if s.attention else 'off'})", need,
                   "use a smaller batch size (explain --batch-size) or no attention (--no-attention)")

    def record_bytes(self) -> int:
        """Upper estimate of one explained episode's line in episodes.jsonl (`resources.record_file_bytes`)."""
        from ..resources import record_file_bytes

        s, cfg = self.settings, self.agent.model.config
        words = s.max_report_words or cfg.max_words - 1
        return record_file_bytes(cfg, s.max_actions, cfg.max_words, s.attention, words if s.report_mode != "none" else 0,
                                 s.full_attention)

    def _start(self, episodes, defer_reports: bool) -> "ExplanationRun":
        r = self.start(episodes)
        # the naive reference (decode="full") stays one decoding per step, as LANA's code does
        r.defer_reports = defer_reports and self.settings.decode == "cached"
        return r

    # --------------------------------------------------------- on demand
    def attribute(self, ep: ExplainedEpisode, t: int, method: str = "integrated_gradients", subject: str = "words",
                  target: int | str | None = None, word: int | None = None, store: bool = True,
                  objective: str | None = None) -> Attribution:
        """Attribution at step t of an explained episode (recomputed from its trajectory).

        subject "words"/"views": `target` is a candidate index, a candidate viewpoint, "STOP", or None
        (the chosen action); `objective` (`attribution.OBJECTIVES`) what of it is explained: by default
        contrast:reference at a failed episode's wrong turn (why this move and not the one on a shortest
        path), else the logit. subject "route": the report of step t, word index `word` (default 0)."""
        if subject not in SUBJECTS:
            raise ConfigError(f"subject must be one of {', '.join(SUBJECTS)}, not {subject!r}")
        if not 0 <= t < len(ep.steps):
            raise DataError(f"{ep.instr_id}: no step {t} (the episode has {len(ep.steps)})")
        episode = self._episode(ep)
        if subject == "route":
            a = self._route_attribution(ep, episode, t, method, word or 0)
        else:
            step = ep.steps[t]
            chosen = self._target_index(step, target)
            if objective is None:
                objective = "contrast:reference" if target is None and t in decisive_steps(ep) else "logit"
            ctx = step_context(self.agent.model, self.agent.vocab, self.world, episode, ep.trajectory, t)
            a = self._step_attribution(ctx, ep.episode.words, chosen, step, method, subject, objective, episode)
        if store:
            key = f"{method}:{subject}" + (f":{a.target_label}" if target is not None else "") + \
                (f":{a.objective}" if a.objective != "logit" else "") + (f":w{a.word}" if subject == "route" else "")
            ep.steps[t].attributions[key] = a
        return a

    def _target_index(self, step: StepRecord, target) -> int:
        n = len(step.candidates)
        if target is None:
            return step.chosen
        if isinstance(target, str):
            if target.upper() == "STOP":
                return n
            for i, c in enumerate(step.candidates):
                if c.viewpoint == target:
                    return i
            raise DataError(f"step {step.t}: {target!r} is not a candidate of {step.viewpoint}")
        if isinstance(target, (int, np.integer)) and 0 <= int(target) <= n:
            return int(target)
        raise DataError(f"step {step.t}: target {target!r} is neither a candidate index 0..{n - 1}, STOP ({n}) "
                        "nor a candidate viewpoint")

    def reference_option(self, step: StepRecord, episode: Episode) -> int:
        """The reference action at a step (candidate index, len(candidates) = STOP): STOP at the goal, else
        the candidate on a shortest way to it (least detour |uv| + d(v, g) - d(u, g); ties to the likelier)."""
        n = len(step.candidates)
        graph, goal, here = self.world.graph(episode.scan), episode.path[-1], step.viewpoint
        if here == goal or not n:
            return n
        d0 = graph.distance(here, goal)
        cost = [graph.edge_length(here, c.viewpoint) + graph.distance(c.viewpoint, goal) - d0 for c in step.candidates]
        return min(range(n), key=lambda i: (round(cost[i], 6), -step.candidates[i].prob))

    def contrast_index(self, step: StepRecord, chosen: int, objective: str, episode: Episode) -> int | None:
        """The option an objective contrasts `chosen` with: the most probable other option (runner_up), or
        the reference action (`reference_option`); None for logit and prob."""
        if not objective.startswith("contrast:"):
            return None
        n = len(step.candidates)
        if objective == "contrast:runner_up":
            probs = [c.prob for c in step.candidates] + [step.stop_prob]
            return max((i for i in range(n + 1) if i != chosen), key=lambda i: probs[i])
        ref = self.reference_option(step, episode)
        if ref == chosen:
            raise DataError(f"{episode.instr_id} step {step.t}: the chosen action is already the reference action "
                            f"(a shortest way to the goal); contrast:reference needs them to differ")
        return ref

    def _step_attribution(self, ctx, words, chosen: int, step: StepRecord, method: str, subject: str,
                          objective: str = "logit", episode: Episode | None = None) -> Attribution:
        s = self.settings
        model = self.agent.model
        problem = words_problem(model, ctx, words) if subject == "words" else views_problem(model, ctx)
        n = len(step.candidates)

        def label(i):
            return "STOP" if i == n else step.candidates[i].viewpoint

        other = self.contrast_index(step, chosen, objective, episode) if objective != "logit" else None
        with _eval(model):
            return attribute(problem, candidate_token(ctx, chosen), method, target_label=label(chosen), n_steps=s.n_steps,
                             internal_batch_size=s.internal_batch_size, tolerance=s.ig_tolerance,
                             max_n_steps=max(s.max_n_steps, s.n_steps), objective=objective,
                             contrast=None if other is None else candidate_token(ctx, other),
                             contrast_label=None if other is None else label(other))

    def _route_attribution(self, ep: ExplainedEpisode, episode: Episode, t: int, method: str, word: int) -> Attribution:
        step = ep.steps[t]
        r = step.report
        if r is None or not r.words:
            raise DataError(f"{ep.instr_id}: step {t} has no report to attribute")
        if not 0 <= word < len(r.words):
            raise DataError(f"{ep.instr_id}: step {t}'s report has {len(r.words)} words, no word {word}")
        speaker = self.speaker
        a, b = r.steps
        path = ep.path[a: b + 2] if not step.stopped else ep.path[a: b + 1]
        heading = float(ep.trajectory[a][1])
        states = routes_states(speaker.model, [path_observations(self.world, episode.scan, path, heading,
                                                                 stop=step.stopped)])[0]
        ids = [speaker.vocab.stoi.get(w, speaker.vocab.unk_id) for w in r.words]
        labels = [f"step {a + j}: {path[j]}" + (f" → {path[j + 1]}" if j + 1 < len(path) else " STOP")
                  for j in range(states.shape[0])]
        problem = route_problem(speaker.model, states, ids, word, labels)
        with _eval(speaker.model):
            s = self.settings
            return attribute(problem, ids[word], method, target_label=r.words[word], n_steps=s.n_steps,
                             internal_batch_size=s.internal_batch_size, tolerance=s.ig_tolerance,
                             max_n_steps=max(s.max_n_steps, s.n_steps))

    def _episode(self, ep: ExplainedEpisode) -> Episode:
        e = ep.episode
        return Episode(instr_id=e.instr_id, path_id=e.instr_id.rsplit("_", 1)[0], scan=e.scan, path=list(e.path),
                       heading=e.heading, instruction=e.instruction)


@contextmanager
def _eval(model):
    """Eval mode (no dropout) for the duration; restores the previous mode."""
    was = model.training
    if not was:                 # already in eval mode: no walk over the modules (a few ms at paper size)
        yield
        return
    model.eval()
    try:
        yield
    finally:
        model.train(was)


REPORT_BATCH = 32       # routes decoded together when reports are deferred (run, run_batch)


@dataclass
class _ReportRequest:
    """One step's report to decode: the record it goes to, its span, the route it describes (scan,
    viewpoints, start heading, ended), the constrained decoding's bans (None: not asked for) and its
    route states (T, d)."""

    record: StepRecord
    span: tuple[int, int]
    ended: bool
    bans: list | None
    states: torch.Tensor
    scan: str
    path: list
    heading: float


class ExplanationRun:
    """B episodes explained one action at a time: `.step()` advances every unfinished agent."""

    def __init__(self, explainer: Explainer, episodes: list[Episode], single: bool) -> None:
        self.explainer = ex = explainer
        s = ex.settings
        self.episodes = episodes
        self.single = single
        self.rollout: FollowRollout = ex.agent.start(ex.world, episodes, policy=s.policy, seed=s.seed,
                                                     max_actions=s.max_actions, return_attention=s.attention)
        mw = ex.agent.model.config.max_words
        self.infos = [episode_info(ex.world, e, mw) for e in episodes]
        self.records: list[list[StepRecord]] = [[] for _ in episodes]
        self._results: list[ExplainedEpisode] | None = None
        self.defer_reports = False        # True: queue each step's report, decode all when the run ends
        self._pending: list[_ReportRequest] = []
        self.progress: Callable[[str], None] | None = None     # hears each batch of reports decoded

    @property
    def finished(self) -> bool:
        return self.rollout.finished

    @property
    def t(self) -> int:
        return self.rollout.t

    def step(self):
        """Advance one action; returns the new StepRecord (one episode) or a list (None where finished)."""
        if self.finished:
            raise DataError("this explanation run has finished: every agent has stopped")
        ex, s, ro = self.explainer, self.explainer.settings, self.rollout
        with _eval(ex.agent.model), torch.no_grad():
            ro.step()
        active = list(ro.active)
        new: list[StepRecord | None] = [None] * len(self.episodes)
        for j, i in enumerate(active):
            rec = self._record(i, ro.steps[i][-1], ro.current_observations[j])
            self.records[i].append(rec)
            new[i] = rec
        if s.report_mode != "none":
            self._pending.extend(self._report_requests(active))
            if not self.defer_reports or self.finished:
                self._decode_reports()
        if s.attributions:
            for i in active:
                self._attributions(i)
        self._results = None
        return new[0] if self.single else new

    # --------------------------------------------------------------- pieces
    def _record(self, i: int, so, obs) -> StepRecord:
        ex = self.explainer
        world, scan = ex.world, self.episodes[i].scan
        cands = [Candidate(viewpoint=c.viewpoint, rel_heading=float(c.rel_heading),
                           rel_elevation=float(c.rel_elevation), view_index=int(c.view_index),
                           prob=float(so.probs[k]), logit=float(so.logits[k]), distance=float(c.distance),
                           region=world.region(scan, c.viewpoint))
                 for k, c in enumerate(obs.candidates)]
        p = np.sort(np.asarray(so.probs, np.float64))[::-1]
        margin = float(p[0] - p[1]) if len(p) > 1 else 1.0
        info = self.infos[i]
        for c in cands:
            if c.region is not None:
                info.regions.setdefault(c.viewpoint, c.region)
        region = world.region(scan, so.viewpoint)
        if region is not None:
            info.regions.setdefault(so.viewpoint, region)
        views = step_attention_views(so.attentions, so.t, [c.viewpoint for c in cands], info.words,
                                     float(so.heading)) if so.attentions else {}
        enc = self.rollout.instruction_attentions
        if so.t == 0 and enc:          # E^l's self-attention over the words: once per episode, at step 0
            views.update(instruction_self_view(enc, i, info.words))
        views = {k: compact_view(v, full=self.explainer.settings.full_attention) for k, v in views.items()}
        return StepRecord(t=so.t, viewpoint=so.viewpoint, heading=float(so.heading), elevation=float(so.elevation),
                          region=region, candidates=cands, stop_prob=float(so.stop_prob), chosen=int(so.chosen),
                          entropy=float(so.entropy), margin=margin, on_reference=so.viewpoint in set(info.path),
                          action="STOP" if so.chosen == len(cands) else cands[so.chosen].viewpoint,
                          forced=bool(so.forced), attention=views)

    def _report_span(self, i: int) -> tuple[int, int, list[str], float, bool]:
        """(first step, last step, viewpoints, heading at the first, ended) of agent i's current report."""
        ro, s = self.rollout, self.explainer.settings
        traj = ro.trajectories[i]
        t = len(self.records[i]) - 1
        stopped = self.records[i][-1].stopped
        first = 0
        if s.report_mode == "segment":
            vps = [p[0] for p in traj]
            regions = [self.explainer.world.region(self.episodes[i].scan, v) for v in vps]
            first = segment_starts(regions, t + 1, s.segment_every)[t]
        vps = [p[0] for p in traj[first:]]
        return first, t, vps, float(traj[first][1]), stopped

    def _report_requests(self, active: list[int]) -> list["_ReportRequest"]:
        """What the report of each active agent's latest step needs, taken now (the route so far)."""
        ex, s, ro = self.explainer, self.explainer.settings, self.rollout
        reuse = ex.speaker is ex.agent and s.report_mode == "cumulative" and s.decode == "cached"
        spans = [self._report_span(i) for i in active]
        if reuse:
            states = [ro.route_so_far(i) for i in active]          # r_1..r_t reused from the rollout
        else:           # another speaker, a segment, or the reference: E^r over the span's observations
            routes = [path_observations(ex.world, self.episodes[i].scan, vps, h, stop=ended)
                      for i, (_, _, vps, h, ended) in zip(active, spans)]
            with _eval(ex.speaker.model), torch.no_grad():
                states = routes_states(ex.speaker.model, routes)
        out = []
        for i, (first, last, vps, heading, ended), st in zip(active, spans, states):
            bans = None
            scan = self.episodes[i].scan
            if s.report_guard:
                route = [p[0] for p in ro.trajectories[i]]
                bans = guard_bans(ex.speaker.vocab, scene_truth(ex.world, scan), route, ended)
            out.append(_ReportRequest(self.records[i][-1], (first, last), ended, bans, st, scan, list(vps), heading))
        return out

    def _decode_reports(self) -> None:
        """Decode the queued reports, `REPORT_BATCH` routes per call (padded, masked)."""
        ex, s = self.explainer, self.explainer.settings
        speaker, name = ex.speaker, (None if ex.speaker is ex.agent else ex.speaker.name)
        queue, self._pending = self._pending, []
        for k in range(0, len(queue), REPORT_BATCH):
            if self.progress is not None and len(queue) > REPORT_BATCH:
                self.progress(f"{ex.agent.name} reports {k}/{len(queue)}")
            chunk = queue[k:k + REPORT_BATCH]
            states = [q.states for q in chunk]
            with _eval(speaker.model), torch.no_grad():
                descs = describe_states(speaker.model, speaker.vocab, states, beam_size=s.beam_size,
                                        max_len=s.max_report_words, decode=s.decode)
                guarded = describe_states(speaker.model, speaker.vocab, states, beam_size=s.beam_size,
                                          max_len=s.max_report_words, bans=[q.bans for q in chunk], decode=s.decode) \
                    if s.report_guard else [None] * len(chunk)
            for q, d, g in zip(chunk, descs, guarded):
                mode = "final" if q.ended and q.span[0] == 0 else s.report_mode
                claims, constrained = [], None
                if s.check_claims:
                    claims = judge(ex.world, q.scan, d.words, q.path, q.heading, q.ended)
                if g is not None:
                    constrained = constrained_words(d.words, g, judge(ex.world, q.scan, g.words, q.path, q.heading,
                                                                      q.ended) if s.check_claims else None)
                q.record.report = to_report(d, q.span, mode, name, heads=s.attention and s.full_attention, claims=claims,
                                            constrained=constrained)
        self._results = None

    def _attributions(self, i: int) -> None:
        ex, s = self.explainer, self.explainer.settings
        rec = self.records[i][-1]
        ctx = step_context(ex.agent.model, ex.agent.vocab, ex.world, self.episodes[i], self.rollout.trajectories[i],
                           rec.t)
        objective = s.attribution_target
        if objective == "contrast:reference" and rec.chosen == ex.reference_option(rec, self.episodes[i]):
            objective = "contrast:runner_up"      # the chosen action is the reference one: nothing to contrast
        for method in s.attributions:
            for subject in s.subjects:
                rec.attributions[f"{method}:{subject}"] = ex._step_attribution(
                    ctx, self.infos[i].words, rec.chosen, rec, method, subject, objective, self.episodes[i])

    def _contrast_at_wrong_turns(self, i: int, ep: ExplainedEpisode) -> bool:
        """A failed episode's wrong turn also gets its attributions for contrast:reference (stored under
        METHOD:SUBJECT:contrast:reference); True where one was added."""
        ex, s = self.explainer, self.explainer.settings
        added = False
        for t in sorted(decisive_steps(ep)):
            if t >= len(ep.steps) or ep.steps[t].stopped:
                continue
            rec = ep.steps[t]
            ctx = step_context(ex.agent.model, ex.agent.vocab, ex.world, self.episodes[i], ep.trajectory, t)
            for method in s.attributions:
                for subject in s.subjects:
                    rec.attributions[f"{method}:{subject}:contrast:reference"] = ex._step_attribution(
                        ctx, ep.episode.words, rec.chosen, rec, method, subject, "contrast:reference", self.episodes[i])
                    added = True
        return added

    # -------------------------------------------------------------- results
    def results(self) -> list[ExplainedEpisode]:
        if self._pending:             # a deferred run read before its agents stopped
            self._decode_reports()
        if self._results is None:
            self._results = [self._result(i) for i in range(len(self.episodes))]
        return self._results

    def result(self, i: int = 0) -> ExplainedEpisode:
        return self.results()[i]

    def _result(self, i: int) -> ExplainedEpisode:
        ex, ro = self.explainer, self.rollout
        e = self.episodes[i]
        traj = [list(p) for p in ro.trajectories[i]]
        graph = ex.world.graph(e.scan)
        metrics = navigation_metrics([p[0] for p in traj], e.path, graph).to_dict()
        info = self.infos[i]
        for p in traj:
            r = ex.world.region(e.scan, p[0])
            if r is not None:
                info.regions.setdefault(p[0], r)
        steps = self.records[i]
        final = None
        if ro.done[i] and steps and steps[-1].report is not None and steps[-1].report.mode == "final":
            final = steps[-1].report
        words = tokenize(e.instruction)
        oov = sum(w not in ex.agent.vocab.stoi for w in words) / max(len(words), 1)
        prov = {**ex.provenance, "oov_share": round(oov, 4), "warnings": list(ex.provenance["warnings"])}
        if oov > OOV_WARNING:
            prov["warnings"].append(f"{oov:.0%} of the instruction's words are outside {ex.agent.name}'s vocabulary "
                                    "(it reads them as <unk>)")
        ep = ExplainedEpisode(episode=info, agent=agent_info(ex.agent), steps=steps, trajectory=traj,
                              stopped=bool(ro.stopped[i]), metrics=metrics, final_report=final,
                              world=ex.world.name,
                              settings={**ex.settings.to_dict(),
                                        "speaker": None if ex.speaker is None else agent_info(ex.speaker).name},
                              provenance=prov)
        if ro.done[i]:
            truth = scene_truth(ex.world, e.scan)
            rooms = truth.rooms if truth.has_rooms else None
            ep.failure_tags = failure_tags(ep, graph, max_actions=ex.settings.max_actions, rooms=rooms)
            if ex.settings.attributions and ex.settings.attribution_target != "contrast:reference" and \
                    self._contrast_at_wrong_turns(i, ep):
                ep.failure_tags = failure_tags(ep, graph, max_actions=ex.settings.max_actions, rooms=rooms)
        return ep
