"""Self-critical training of the speaker (Rennie et al. 2017): CIDEr-D, and the claim checker's verdicts,
as the reward of sampled descriptions.

A training stage with ``objective="cider"`` (see `train.Stage`) replaces IG's teacher-forced
cross-entropy by REINFORCE on whole descriptions: for each of a batch of training paths, `SAMPLES`
descriptions are sampled from softmax(q_l / `TEMPERATURE`) given r̄ of the whole route; each is rewarded
with its CIDEr-D against the path's references (`metrics.cider.CiderD`, document frequencies of the
training references), and the baseline of a sample is the mean reward of the path's other samples. Only
the speaker's own modules (`SPEAKER_MODULES`: D^l and F^l) are updated, so the follower (E^l, E^r, D^r,
F^r) and every route state r_t are untouched: SR cannot move. It is the decoding-time objective itself:
greedy decoding of the shipped LANA_mt had CIDEr 0.334 on the first 900 toy val_unseen episodes, and
neither beam search, n-gram blocking, MBR nor re-ranking by the agent's own follower lifted it by more
than 1.5 points (docs/history/reship.md).

A stage with ``objective="truth"`` (`TruthRoutes`, `truth_loss`) rewards what a description claims about
the route it describes, on the routes the Explainer reports on: whole reference routes (ended, with their
instructions as CIDEr-D references), every proper prefix of a reference route (not ended), and the routes a
follower makes: the model's own greedy rollouts where it follows (computed once: a speaker-only stage leaves
the follower as it is), and reference prefixes that go astray for 1-4 random moves. The reward of a sampled
description is the claim reward

    C = TRUTH_WEIGHT * [no false claim] + INFO_WEIGHT * min(true claims, 4) / 4
        + NEWEST_WEIGHT * [a true claim is about the newest step]
        - STALE_WEIGHT * [the route's last move enters another room and the words are the greedy
                          description of the route without that move, word for word]

on routes without references, and FULL_ROUTE_TRUTH * C + CIDER_WEIGHT * CIDEr-D on whole reference routes
(so that descriptions of whole routes stay good by the paper's metric). The checker (`metrics.claims`)
judges the words against the world's ground truth; the speaker still sees only its inputs: the checker is a
reward, never an input. The informativeness term keeps "a speaker that names nothing is never wrong" from
paying; the newest-step term (a true claim matched at the route's last move or viewpoint: a turn there,
entering or passing the room it ends in, the stop of an ended route), the stale penalty and an unlikelihood
term on ending where the shorter route's greedy description ended (`STALE_UNLIKELIHOOD`) work against stale
reports, which repeat the previous step's words while the route enters a new room. The previous description
is the model's own greedy one, decoded without gradients.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Hashable, Sequence

import numpy as np
import torch

from ..data.episodes import Episode
from ..metrics.cider import CiderD, cider_tokens
from ..world.world import World
from .describe import _pad_routes, _word_log_probs, describe_states, path_observations, routes_states

__all__ = ["SPEAKER_MODULES", "follower_sha256", "SAMPLES", "TEMPERATURE", "WARMUP", "TrainingPaths", "speaker_only",
           "self_critical_loss", "TruthRoutes", "truth_loss", "truth_reward", "TRUTH_WEIGHT", "INFO_WEIGHT",
           "NEWEST_WEIGHT", "STALE_WEIGHT", "CIDER_WEIGHT", "XE_WEIGHT", "ENV_DROP", "newest_step_claim", "enters_a_room",
           "generated_description", "STALE_MARGIN", "divergence"]

#: the modules a self-critical step updates: D^l (language_decoder) and F^l (word_head)
SPEAKER_MODULES = ("language_decoder", "word_head")
#: sampled descriptions per route
SAMPLES = 5
#: sampling temperature (the policy is softmax(q_l / T); at T = 1 the label-smoothed q_l samples poorly)
TEMPERATURE = 0.5
#: linear learning-rate warm-up over a self-critical stage's first steps (its optimizer state starts fresh)
WARMUP = 20
#: weights of the truth stage's reward terms (module docstring)
CIDER_WEIGHT, TRUTH_WEIGHT, INFO_WEIGHT, NEWEST_WEIGHT, STALE_WEIGHT = 1.0, 1.0, 0.25, 1.0, 1.0
#: whole reference routes: the claim terms at this share beside CIDEr-D
FULL_ROUTE_TRUTH = 0.0
#: weight of the unlikelihood of ending a stale description (-log(1 - q(EOS)) after the previous words);
#: 0.2 and 0.05 both taught the speaker never to stop (sampled lengths 20 -> 45 words in 100 steps)
STALE_UNLIKELIHOOD = 0.0
#: weight of the teacher-forced cross-entropy mixed into a truth step (Paulus et al. 2018's mixed
#: objective), on the same routes: a whole reference route's own instruction, and for every other route
#: the toy generator's description of it (`generated_description`: measured on the house, no stop clause
#: where the route has not ended), true of it and up to its newest step. Measured on LANA_mt (600-900
#: steps, docs/reports.md): 0 lost a third of BLEU-4; whole-route references alone at 0.25 kept it but
#: brought back the false "walk out of X"; 0.5 on both held BLEU-4 and moved the truth least; 0.15 between
XE_WEIGHT = 0.15
#: environmental dropout of the truth stage (Tan et al. 2019): each step, every house of the batch gets one
#: mask of its view-feature channels, each dropped with this probability (the rest scaled by 1/(1-p)), on all
#: its routes, so a training house reads like one the speaker has not seen; 0 = off
ENV_DROP = 0.0
#: the truth stage's REINFORCE baseline: "others" (the mean reward of the route's other samples) or
#: "greedy" (the reward of the model's own greedy words for the route, which reports show: a sample is
#: credited for beating them, so a stale or false greedy report is what the update moves away from)
TRUTH_BASELINE = "others"
#: the model's own greedy words join each truth update as one more row per route (`_reinforce`'s
#: extra_words): what reports show is then what the reward moves, a stale greedy report included
GREEDY_IN_UPDATE = False
#: the truth stage's batch mix, of every 8 routes: whole reference routes, reference prefixes, own rollouts,
#: detours (`TruthRoutes.draw`; their sum must be 8)
ROUTE_MIX = "3,2,2,1"
#: the most random moves of a detour (back and forth allowed): longer ones wander and loop as a failing
#: follower does in an unseen house
DETOUR_MOVES = 4
#: weight of the divergence margin against stale greedy words (`_divergence_margin`): where the greedy words
#: of a route entering another room are its greedy words one move shorter and a sample of the route earned
#: more, a hinge on the one word where the two part, max(0, m - (log q(fresh word) - log q(stale word))),
#: with m = STALE_MARGIN_NATS; 0 = off
STALE_MARGIN = 0.0
STALE_MARGIN_NATS = 1.0
#: the other side of that margin, at this share of its weight: given the route one move shorter, the stale
#: word keeps its lead, max(0, m - (log q(stale word) - log q(fresh word))); the decision is then made to
#: depend on the newest step (a hinge on the longer route alone moves both routes' words together)
STALE_MARGIN_SHORTER = 0.0
#: a truth stage's first step gives D^l a route-end embedding ε of this many positions where it has none
#: (`LanaModel.add_route_end_embedding`: each route state's distance from the newest: the newest, the one
#: before, ..., the rest sharing the last); 0 = none. ε starts at zero, so in every stage after it exists its
#: learning rate is the stage's times ROUTE_END_LR_SCALE (at 5e-5 alone a zero embedding stays negligible
#: for thousands of steps)
ROUTE_END_POSITIONS = 0
ROUTE_END_LR_SCALE = 100.0
#: where no sample beat a stale greedy description, the toy generator's description of the route (true
#: of it up to its newest step, `generated_description`) is the fresh words, if it earns more
STALE_MARGIN_GENERATED = False


class TrainingPaths:
    """The distinct paths of a split with all their reference instructions, and their CIDEr-D reward."""

    def __init__(self, world: World, episodes: Sequence[Episode]) -> None:
        self.world = world
        self.episodes: dict[Hashable, Episode] = {}
        refs: dict[Hashable, list[list[str]]] = {}
        for e in episodes:
            key = (e.scan, e.path_id)
            self.episodes.setdefault(key, e)
            refs.setdefault(key, []).append(cider_tokens(e.instruction))
        self.keys = list(self.episodes)
        self.reward = CiderD(refs)
        self._routes: dict[Hashable, tuple] = {}

    def __len__(self) -> int:
        return len(self.keys)

    def route(self, key: Hashable) -> tuple:
        """(O_t, action tokens) of the whole path, STOP last (`path_observations`), computed once."""
        if key not in self._routes:
            e = self.episodes[key]
            self._routes[key] = path_observations(self.world, e.scan, e.path, e.heading)
        return self._routes[key]


def follower_sha256(weights_file) -> str:
    """sha256 of every tensor of a weights file outside `SPEAKER_MODULES` (name, dtype, shape, bytes; sorted by
    name): equal for an agent and its speaker-only continuation (`continued_from.follower_sha256`)."""
    import hashlib

    from safetensors.torch import load_file

    tensors = load_file(str(weights_file))
    h = hashlib.sha256()
    for k in sorted(tensors):
        if k.split(".")[0] in SPEAKER_MODULES:
            continue
        t = tensors[k]
        h.update(k.encode()); h.update(str(t.dtype).encode()); h.update(str(tuple(t.shape)).encode())
        h.update(t.contiguous().numpy().tobytes())
    return h.hexdigest()


@contextmanager
def speaker_only(model):
    """Within the block only D^l and F^l require gradients (the graph built there reaches no other parameter)."""
    saved = {n: p.requires_grad for n, p in model.named_parameters()}
    try:
        for n, p in model.named_parameters():
            p.requires_grad_(saved[n] and n.startswith(SPEAKER_MODULES))
        yield
    finally:
        for n, p in model.named_parameters():
            p.requires_grad_(saved[n])


@torch.no_grad()
def _sample(model, hidden: torch.Tensor, mask: torch.Tensor, temperature: float,
            generator: torch.Generator) -> list[list[int]]:
    """One sampled word sequence per row of r̄ (EOS included where it was drawn), with the key/value cache."""
    cfg = model.config
    n = hidden.shape[0]
    inp = torch.full((n, 1), cfg.bos_id, dtype=torch.long, device=hidden.device)
    cache, seqs, done = None, [[] for _ in range(n)], [False] * n
    for _ in range(cfg.max_words - 1):
        out = model.decode_words(inp, hidden, mask, cache=cache)
        cache = out.cache
        probs = torch.softmax(_word_log_probs(out.logits[:, -1] / temperature, cfg), -1)
        nxt = torch.multinomial(probs.cpu(), 1, generator=generator)[:, 0]
        for i, t in enumerate(nxt.tolist()):
            if not done[i]:
                seqs[i].append(t)
                done[i] = t == cfg.eos_id
        if all(done):
            break
        inp = nxt[:, None].to(hidden.device)
    return seqs


def _reinforce(model, vocab, states: Sequence[torch.Tensor], reward, generator: torch.Generator, samples: int,
               temperature: float, baseline_words: Sequence[Sequence[str]] | None = None,
               extra_words: Sequence[Sequence[str]] | None = None
               ) -> tuple[torch.Tensor, np.ndarray, list[list[str]]]:
    """REINFORCE over `samples` descriptions sampled per route (r_1..r_T in `states`), the baseline of a
    sample the mean reward of its route's other samples, or with `baseline_words` the reward of those
    words (Rennie et al.'s greedy baseline); `reward(route index, words)`. With `extra_words` (one per
    route: the model's own greedy words) those words join the update as one more row per route, their
    baseline the mean reward of the route's samples, so a greedy description that earns less than the
    samples (stale, false) is made less likely. Returns the loss (D^l and F^l only inside
    `speaker_only`), the rewards (routes, samples) and the sampled words."""
    if samples < 2:
        raise ValueError(f"self-critical training needs >= 2 samples per route (got {samples})")
    cfg = model.config
    with torch.no_grad():
        route, mask = _pad_routes([s for s in states for _ in range(samples)])
        enc = model.encode_route(route, mask)
    seqs = _sample(model, enc.hidden, enc.mask, temperature, generator)
    words = [[vocab.itos[t] for t in s if t != cfg.eos_id] for s in seqs]
    rewards = np.array([reward(i // samples, w) for i, w in enumerate(words)], np.float64).reshape(len(states), samples)
    if baseline_words is None:
        baseline = (rewards.sum(1, keepdims=True) - rewards) / (samples - 1)
    else:
        baseline = np.array([[reward(i, list(w))] for i, w in enumerate(baseline_words)], np.float64)
    adv = list((rewards - baseline).reshape(-1))
    hidden, hmask = enc.hidden, enc.mask
    if extra_words is not None:
        extra = [[vocab.stoi.get(w, vocab.unk_id) for w in ws][: cfg.max_words - 2] + [cfg.eos_id] for ws in extra_words]
        adv += [reward(i, list(w)) - rewards[i].mean() for i, w in enumerate(extra_words)]
        seqs = list(seqs) + extra
        hidden = torch.cat([hidden, hidden[::samples]])
        hmask = torch.cat([hmask, hmask[::samples]])
    advantage = torch.tensor(adv, dtype=torch.float32, device=route.device)
    length = max(len(s) for s in seqs)
    inp = torch.full((len(seqs), length), cfg.pad_id, dtype=torch.long)
    tgt = torch.full((len(seqs), length), cfg.pad_id, dtype=torch.long)
    for i, s in enumerate(seqs):
        inp[i, 0] = cfg.bos_id
        inp[i, 1:len(s)] = torch.tensor(s[:-1], dtype=torch.long)
        tgt[i, :len(s)] = torch.tensor(s, dtype=torch.long)
    inp, tgt = inp.to(route.device), tgt.to(route.device)
    out = model.decode_words(inp, hidden, hmask)
    valid = tgt != cfg.pad_id
    logp = _word_log_probs(out.logits / temperature, cfg).gather(2, tgt[..., None])[..., 0].masked_fill(~valid, 0.0)
    loss = -(advantage[:, None] * logp).sum() / valid.sum()
    return loss, rewards, words


def self_critical_loss(model, vocab, paths: TrainingPaths, keys: Sequence[Hashable], generator: torch.Generator,
                       samples: int | None = None, temperature: float | None = None) -> tuple[torch.Tensor, dict]:
    """REINFORCE loss of `samples` descriptions per path in `keys`, mean-of-the-others baseline.

    Returns (loss over D^l and F^l only — call inside `speaker_only`, or the graph reaches E^l —, stats:
    the mean sample reward `scst_reward` and the mean sampled length `scst_words`). `samples` and
    `temperature` default to SAMPLES and TEMPERATURE as they are when called (a pilot may set them).
    """
    samples, temperature = SAMPLES if samples is None else samples, TEMPERATURE if temperature is None else temperature
    with torch.no_grad():
        states = routes_states(model, [paths.route(k) for k in keys])
    loss, rewards, words = _reinforce(model, vocab, states,
                                      lambda i, w: paths.reward.score(keys[i], cider_tokens(" ".join(w))),
                                      generator, samples, temperature)
    return loss, {"scst_reward": float(rewards.mean()), "scst_words": float(np.mean([len(w) for w in words]))}


@dataclass(frozen=True)
class TruthRoute:
    """A route the truth stage describes: scan, viewpoints, start heading, ended (with STOP), and the key
    of its references (None: no references, the claims alone reward it)."""

    scan: str
    path: tuple
    heading: float
    ended: bool
    refs: Hashable | None = None
    source: str = "reference"


class TruthRoutes:
    """The routes of a split for the truth stage (module docstring) and their reward."""

    def __init__(self, world: World, episodes: Sequence[Episode], follower=None, vocab=None, rollouts: int = 600,
                 seed: int = 0) -> None:
        from ..metrics.claims import scene_truth

        self.world = world
        self.truth = lambda scan: scene_truth(world, scan)
        refs: dict[Hashable, list[list[str]]] = {}
        self.full: list[TruthRoute] = []
        self.prefixes: list[TruthRoute] = []
        by_path: dict[Hashable, list[Episode]] = {}
        for e in episodes:
            by_path.setdefault((e.scan, e.path_id), []).append(e)
        for key, eps in by_path.items():
            e = eps[0]
            refs[("full",) + key] = [cider_tokens(x.instruction) for x in eps]
            self.full.append(TruthRoute(e.scan, tuple(e.path), float(e.heading), True, ("full",) + key))
            for t in range(1, len(e.path) - 1):      # every proper prefix: the claims alone reward it
                self.prefixes.append(TruthRoute(e.scan, tuple(e.path[: t + 1]), float(e.heading), False))
        self.reward_cider = CiderD(refs)
        self.instructions = {k: [x.instruction for x in eps] for k, eps in by_path.items()}
        self.rollouts: list[TruthRoute] = []
        if follower is not None and rollouts:
            rng = np.random.default_rng([seed, 77])
            chosen = [episodes[i] for i in rng.choice(len(episodes), size=min(rollouts, len(episodes)), replace=False)]
            self.rollouts = _own_rollouts(follower, vocab, world, chosen)
        self._rng_seed = seed

    def draw(self, rng: np.random.Generator, n: int) -> list[TruthRoute]:
        """n routes, of every 8 (`ROUTE_MIX`, default 3, 2, 2, 1): whole reference routes, reference prefixes
        (any length), own rollouts' prefixes and ends (detours where there are no rollouts), detours."""
        mix = [int(x) for x in ROUTE_MIX.split(",")]
        if len(mix) != 4 or sum(mix) != 8 or min(mix) < 0:
            raise ValueError(f"ROUTE_MIX must be four counts summing to 8, not {ROUTE_MIX!r}")
        edges = np.cumsum(mix)
        out = []
        for k in range(n):
            r = k % 8
            if r < edges[0]:
                out.append(self.full[int(rng.integers(len(self.full)))])
            elif r < edges[1] and self.prefixes:
                out.append(self.prefixes[int(rng.integers(len(self.prefixes)))])
            elif edges[1] <= r < edges[2] and self.rollouts:
                out.append(self.rollouts[int(rng.integers(len(self.rollouts)))])
            else:
                out.append(self._detour(rng))
        return out

    def _detour(self, rng: np.random.Generator) -> TruthRoute:
        """A reference prefix that goes astray: 1 to DETOUR_MOVES random moves (back and forth allowed), not
        ended."""
        base = self.full[int(rng.integers(len(self.full)))]
        g = self.world.graph(base.scan)
        path = list(base.path[: int(rng.integers(1, len(base.path)))])
        for _ in range(int(rng.integers(1, DETOUR_MOVES + 1))):
            nbrs = g.neighbors(path[-1])
            path.append(nbrs[int(rng.integers(len(nbrs)))])
        return TruthRoute(base.scan, tuple(path), base.heading, False, None, "detour")

    def reference(self, route: TruthRoute, rng) -> str:
        """One of a whole reference route's instructions."""
        texts = self.instructions[route.refs[1:]]
        return texts[rng.randrange(len(texts))]

    def reward(self, route: TruthRoute, words: Sequence[str], previous: Sequence[str] | None = None) -> float:
        return truth_reward(self, route, words, previous)


def _own_rollouts(model, vocab, world: World, episodes: Sequence[Episode]) -> list[TruthRoute]:
    """Every route so far of the follower's greedy rollouts (the explainer's reports describe these)."""
    from .follow import FollowRollout

    was = model.training
    model.eval()
    out = []
    try:
        with torch.no_grad():
            for i in range(0, len(episodes), 64):
                chunk = list(episodes[i:i + 64])
                for res in FollowRollout(model, vocab, world, chunk, keep_steps=False).run():
                    path, h = res.path, float(res.trajectory[0][1])
                    for t in range(1, len(path)):
                        out.append(TruthRoute(res.episode.scan, tuple(path[: t + 1]), h, False, None, "own"))
                    if res.stopped:
                        out.append(TruthRoute(res.episode.scan, tuple(path), h, True, None, "own"))
    finally:
        model.train(was)
    return out


def truth_reward(routes: TruthRoutes, route: TruthRoute, words: Sequence[str],
                 previous: Sequence[str] | None = None) -> float:
    """The truth stage's reward of one description (module docstring); `previous`: the greedy words of
    the route without its last move, where that move enters another room (else None)."""
    from ..metrics.claims import check_words

    truth = routes.truth(route.scan)
    claims = check_words(words, truth, route.path, route.heading, route.ended)
    verdicts = [c.verdict for c in claims]
    r = TRUTH_WEIGHT * ("false" not in verdicts) + INFO_WEIGHT * min(verdicts.count("true"), 4) / 4
    if newest_step_claim(claims, route.path, route.ended):
        r += NEWEST_WEIGHT
    if route.refs is not None:
        r = FULL_ROUTE_TRUTH * r + CIDER_WEIGHT * routes.reward_cider.score(route.refs, cider_tokens(" ".join(words)))
    if previous is not None and list(words) == list(previous):
        r -= STALE_WEIGHT
    return float(r)


def enters_a_room(truth, path: Sequence[str]) -> bool:
    """Whether the route's last move ends in a room type it was not in just before."""
    return len(path) >= 3 and bool(truth.types_at(path[-1]) - truth.types_at(path[-2]))


def newest_step_claim(claims, path: Sequence[str], ended: bool) -> bool:
    """Whether a true claim is about the route's newest step: matched at its last move (a turn at the
    viewpoint before the last) or last viewpoint, or, on an ended route, its stop."""
    last = len(path) - 1
    for c in claims:
        if c.verdict != "true":
            continue
        if ended and c.kind == "stop":
            return True
        i = c.evidence.get("index")
        if i is not None and (i >= last or (c.kind == "turn" and i >= last - 1)):
            return True
    return False


#: generated targets name rooms other than corridors only by their content ("the room with the piano")
#: or as "the room", without their floors and walls: what the route states let the speaker tell apart
GENERIC_ROOMS = 0.0


def generated_description(world: World, route: TruthRoute, rng, generic_rooms: float | None = None) -> str | None:
    """The toy generator's description of a route (None outside toy worlds): analysed on the house
    (`world.toy2.language`), with a stop clause only where the route has ended; with probability
    `generic_rooms` (default GENERIC_ROOMS) its rooms other than corridors go unnamed by type, floor and
    walls (and the goal's doorway or room with them)."""
    from ..errors import ConfigError, DataError
    from ..world.toy2 import toy2_house
    from ..world.toy2.houses import CORRIDORS
    from ..world.toy2.language import analyse_route, describe_route

    try:
        house = toy2_house(world, route.scan)
        facts = analyse_route(house, list(route.path), route.heading)
    except (ConfigError, DataError):
        return None
    p = GENERIC_ROOMS if generic_rooms is None else generic_rooms
    if p and rng.random() < p:
        for leg in facts.legs:
            if leg.kind == "room" and leg.room_type not in CORRIDORS:
                leg.room_type, leg.flooring, leg.walls = None, None, None
        facts.goal_door_to = facts.goal_entered = None
    return describe_route(facts, rng, stop=route.ended)[0]


def truth_loss(model, vocab, routes: TruthRoutes, batch: Sequence[TruthRoute], generator: torch.Generator,
               samples: int | None = None, temperature: float | None = None, label_smoothing: float = 0.0,
               seed=0) -> tuple[torch.Tensor, dict]:
    """The truth stage's loss over `batch` (call inside `speaker_only`): REINFORCE with the claim reward,
    plus XE_WEIGHT x the teacher-forced cross-entropy of each route's target (its reference instruction,
    else its generated description; a target longer than D^l's positions is left out, not cut). Stats: the mean reward `truth_reward`, the mean sampled length
    `truth_words`, the share of stale samples `truth_stale`, the cross-entropy `truth_xe`. `samples` and
    `temperature` default to SAMPLES and TEMPERATURE as they are when called."""
    import random

    from ..data.vocab import tokenize

    from .train import teacher_forced_loss

    samples, temperature = SAMPLES if samples is None else samples, TEMPERATURE if temperature is None else temperature

    with torch.no_grad():
        scale = None
        if ENV_DROP:
            masks = {scan: (torch.rand(model.config.view_dim, generator=generator) >= ENV_DROP).float()
                     / (1 - ENV_DROP) for scan in sorted({r.scan for r in batch})}
            scale = [masks[r.scan] for r in batch]
        states = routes_states(model, [path_observations(routes.world, r.scan, list(r.path), r.heading, stop=r.ended)
                                       for r in batch], scale)
        entering = [i for i, r in enumerate(batch) if not r.ended and enters_a_room(routes.truth(r.scan), r.path)]
        previous: list = [None] * len(batch)
        if entering:            # the model's own greedy words for the route one move shorter
            was = model.training
            model.eval()
            before = describe_states(model, vocab, [states[i][:-1] for i in entering])
            model.train(was)
            for i, d in zip(entering, before):
                previous[i] = d.words
        greedy = None
        if TRUTH_BASELINE == "greedy" or GREEDY_IN_UPDATE or STALE_MARGIN:
            was = model.training
            model.eval()
            greedy = [d.words for d in describe_states(model, vocab, states)]
            model.train(was)
    loss, rewards, words = _reinforce(model, vocab, states, lambda i, w: routes.reward(batch[i], w, previous[i]),
                                      generator, samples, temperature,
                                      greedy if TRUTH_BASELINE == "greedy" else None,
                                      greedy if GREEDY_IN_UPDATE else None)
    stale = [w == previous[i // samples] for i, w in enumerate(words) if previous[i // samples] is not None]
    stats = {"truth_reward": float(rewards.mean()), "truth_words": float(np.mean([len(w) for w in words])),
             "truth_stale": float(np.mean(stale)) if stale else 0.0}
    if greedy is not None and entering:       # what reports show: the greedy words of the routes that enter a room
        stats["truth_greedy_stale"] = float(np.mean([list(greedy[i]) == list(previous[i]) for i in entering]))
    if entering and STALE_MARGIN and greedy is not None:
        pairs = []
        gen_rng = random.Random(f"truth-margin/{seed}")
        for i in entering:
            if list(greedy[i]) != list(previous[i]):
                continue
            fresh = [(rewards[i, j], words[i * samples + j]) for j in range(samples)
                     if list(words[i * samples + j]) != list(previous[i])]
            if STALE_MARGIN_GENERATED:
                text = generated_description(routes.world, batch[i], gen_rng)
                w = tokenize(text) if text else None
                if w and w != list(previous[i]):
                    fresh.append((routes.reward(batch[i], w, previous[i]), w))
            if fresh:
                r, w = max(fresh, key=lambda c: c[0])
                if r > routes.reward(batch[i], greedy[i], previous[i]):
                    pairs.append((i, w))
        stats["truth_margin_pairs"] = len(pairs)
        if pairs:
            hinge, stats["truth_margin_gap"] = _divergence_margin(
                model, vocab, [states[i] for i, _ in pairs], [previous[i] for i, _ in pairs], [w for _, w in pairs],
                STALE_MARGIN_NATS)
            loss = loss + STALE_MARGIN * hinge
            if STALE_MARGIN_SHORTER:       # the shorter route keeps the stale word: the newest step decides
                keep, stats["truth_margin_gap_shorter"] = _divergence_margin(
                    model, vocab, [states[i][:-1] for i, _ in pairs], [w for _, w in pairs],
                    [previous[i] for i, _ in pairs], STALE_MARGIN_NATS)
                loss = loss + STALE_MARGIN * STALE_MARGIN_SHORTER * keep
    if entering and STALE_UNLIKELIHOOD:
        ul, stats["truth_stale_eos"] = _stale_unlikelihood(model, vocab, [states[i] for i in entering],
                                                           [previous[i] for i in entering])
        loss = loss + STALE_UNLIKELIHOOD * ul
    if XE_WEIGHT:
        rng = random.Random(f"truth-xe/{seed}")
        targets = [(i, routes.reference(r, rng) if r.refs is not None else generated_description(routes.world, r, rng))
                   for i, r in enumerate(batch)]
        cut = model.config.max_words - 1      # a longer target would be cut: the same words for a longer route
        targets = [(i, t) for i, t in targets if t and len(vocab.encode(t)) <= cut]
        if targets:
            xe, _ = teacher_forced_loss(model, vocab, [states[i] for i, _ in targets], [t for _, t in targets],
                                        label_smoothing)
            loss = loss + XE_WEIGHT * xe
            stats["truth_xe"] = float(xe.detach())
    return loss, stats


def _stale_unlikelihood(model, vocab, states: Sequence[torch.Tensor], previous: Sequence[Sequence[str]]
                        ) -> tuple[torch.Tensor, float]:
    """-log(1 - q(EOS)) after the previous route's words, given the longer route (Welleck et al. 2020's
    unlikelihood, on the one token that makes a description stale: ending where the shorter route's ended),
    averaged; and the mean q(EOS) there."""
    cfg = model.config
    with torch.no_grad():
        route, mask = _pad_routes(list(states))
        enc = model.encode_route(route, mask)
    n = max(len(w) for w in previous) + 1
    inp = torch.full((len(previous), n), cfg.pad_id, dtype=torch.long)
    last = torch.zeros(len(previous), dtype=torch.long)
    for i, w in enumerate(previous):
        ids = [cfg.bos_id] + [vocab.stoi.get(x, vocab.unk_id) for x in w]
        inp[i, :len(ids)] = torch.tensor(ids, dtype=torch.long)
        last[i] = len(ids) - 1
    out = model.decode_words(inp.to(route.device), enc.hidden, enc.mask)
    logp = _word_log_probs(out.logits[torch.arange(len(previous)), last.to(route.device)], cfg)
    p_eos = logp[:, cfg.eos_id].exp().clamp(max=1 - 1e-6)
    return -torch.log1p(-p_eos).mean(), float(p_eos.detach().mean())


def divergence(stale: Sequence[int], fresh: Sequence[int]) -> int:
    """The first position where two word-id sequences (EOS last) differ."""
    k = 0
    while k < min(len(stale), len(fresh)) and stale[k] == fresh[k]:
        k += 1
    return k


def _divergence_margin(model, vocab, states: Sequence[torch.Tensor], stale: Sequence[Sequence[str]],
                       fresh: Sequence[Sequence[str]], margin: float) -> tuple[torch.Tensor, float]:
    """The hinge max(0, m - (log q(f_k) - log q(s_k))) at k, the first word where the stale words s and the
    fresh words f (EOS appended to both) part, after their shared words s_<k, given the longer route:
    the one decision that makes a greedy description stale, pushed until the fresh word leads it by m nats.
    Returns the mean hinge and the mean log-probability gap (fresh minus stale) before the update."""
    cfg = model.config
    ids = lambda ws: [vocab.stoi.get(x, vocab.unk_id) for x in ws][: cfg.max_words - 2] + [cfg.eos_id]
    s_ids, f_ids = [ids(w) for w in stale], [ids(w) for w in fresh]
    ks = [divergence(a, b) for a, b in zip(s_ids, f_ids)]
    with torch.no_grad():
        route, mask = _pad_routes(list(states))
        enc = model.encode_route(route, mask)
    n = max(ks) + 1
    inp = torch.full((len(ks), n), cfg.pad_id, dtype=torch.long)
    for i, (a, k) in enumerate(zip(s_ids, ks)):
        inp[i, : k + 1] = torch.tensor([cfg.bos_id] + a[:k], dtype=torch.long)
    out = model.decode_words(inp.to(route.device), enc.hidden, enc.mask)
    rows = torch.arange(len(ks))
    logp = _word_log_probs(out.logits[rows, torch.tensor(ks)], cfg)
    gap = logp[rows, torch.tensor([b[k] for b, k in zip(f_ids, ks)])] - logp[rows, torch.tensor([a[k] for a, k in zip(s_ids, ks)])]
    return torch.relu(margin - gap).mean(), float(gap.detach().mean())
