"""The toy2 World: toy houses v2 and their instructions, with R2R-like and R4R-style splits.

    train       `n_train` houses, `train_paths` paths per house, 3 instructions each
    val_seen    the train houses, `val_seen_paths` new paths per house
    val_unseen  `n_val_unseen` new houses, `eval_paths` paths per house
    test        `n_test` new houses, `eval_paths` paths per house
    r4r_*       R4R-style joined paths of each split (data/r4r.py)

`toy2_augmented_episodes` adds training data on demand: further paths of the train houses with
instructions from the same generator (EnvDrop's speaker-augmented "aug" data; here the generator is the
ground truth), never a (start, goal) pair of train or val_seen.

Everything follows from `seed` (house i's seed is SeedSequence([seed, i])); scans are
"{kind}house000", ... (seed 0) or "{kind}s{seed}house000", ...; path ids
`10_000_000 * (split number + 1) + 1000 * house + j`. Houses, episodes and features are built lazily;
features are kept for at most `max_cached_houses` houses (None keeps all).
"""
from __future__ import annotations

import weakref
from typing import Callable

import numpy as np

from ...data.episodes import Episode
from ...data.r4r import build_r4r
from ...errors import ConfigError, DataError, UnknownScanError
from ..features import LazyScanFeatureStore
from ..world import World
from .houses import House, generate_house
from .language import make_episodes, sample_paths
from .views import CONCEPT_SEED, DEFAULT_FEATURE_DIM, compute_view_features

__all__ = ["toy2_world", "toy2_house", "toy2_augmented_episodes", "toy2_phenomena", "SPLITS", "AUG_PATH_ID_BASE"]

SPLITS = ("train", "val_seen", "val_unseen", "test")
R4R_PATHS = 100
AUG_PATH_ID_BASE = 90_000_000       # path ids of augmented episodes: AUG_PATH_ID_BASE + 1000 * house + j


class _Houses:
    def __init__(self, kind: str, seed: int, n_train: int, n_val_unseen: int, n_test: int,
                 instructions_per_path: int) -> None:
        self.instructions_per_path = instructions_per_path
        prefix = f"{kind}house" if seed == 0 else f"{kind}s{seed}house"
        self.kind, self.seed, self.source = kind, seed, kind if seed == 0 else f"{kind}:{seed}"
        self.scans = [f"{prefix}{i:03d}" for i in range(n_train + n_val_unseen + n_test)]
        self.index = {s: i for i, s in enumerate(self.scans)}
        self.split_scans = {"train": self.scans[:n_train], "val_seen": self.scans[:n_train],
                            "val_unseen": self.scans[n_train:n_train + n_val_unseen],
                            "test": self.scans[n_train + n_val_unseen:]}
        self._houses: dict[str, House] = {}

    def __call__(self, scan: str) -> House:
        if scan not in self._houses:
            if scan not in self.index:
                raise UnknownScanError(f"world {self.source}: unknown toy scan {scan!r}")
            seed = int(np.random.SeedSequence([self.seed, self.index[scan]]).generate_state(1)[0])
            self._houses[scan] = generate_house(scan, seed, source=self.source)
        return self._houses[scan]


_REGISTRY: "weakref.WeakKeyDictionary[World, _Houses]" = weakref.WeakKeyDictionary()


def toy2_house(world: World, scan: str) -> House:
    """The `House` (scene, graph, regions, viewpoint info, appearance) behind a scan of a toy2 world."""
    houses = _REGISTRY.get(world)
    if houses is None:
        raise ConfigError(f"world {world.name} is not a toy2 world")
    return houses(scan)


def toy2_world(seed: int = 0, kind: str = "toy2", n_train: int = 60, n_val_unseen: int = 10, n_test: int = 10,
               train_paths: int = 58, val_seen_paths: int = 6, eval_paths: int = 40, instructions_per_path: int = 3,
               feature_dim: int = DEFAULT_FEATURE_DIM, concept_seed: int = CONCEPT_SEED,
               max_cached_houses: int | None = 16) -> World:
    """The toy-houses-v2 World named `kind` (seed 0) or f"{kind}:{seed}" (defaults as the v1 toy world:
    60 + 10 + 10 houses, 3,480 train paths)."""
    if int(seed) != seed or seed < 0:
        raise ConfigError(f"{kind} world seed must be a non-negative integer, got {seed!r}")
    for name, v in (("n_train", n_train), ("n_val_unseen", n_val_unseen), ("n_test", n_test)):
        if v < 1:
            raise ConfigError(f"{kind} world {name} must be at least 1, got {v}")
    if train_paths + val_seen_paths > 999 or eval_paths > 999:
        raise ConfigError(f"{kind} world: at most 999 paths per house and split")
    seed = int(seed)
    houses = _Houses(kind, seed, n_train, n_val_unseen, n_test, instructions_per_path)
    name = houses.source
    per_house: dict[str, dict[str, list[Episode]]] = {}
    train_set, unseen_set = set(houses.split_scans["train"]), set(houses.split_scans["val_unseen"])

    def house_episodes(scan: str) -> dict[str, list[Episode]]:
        if scan not in per_house:
            h, i = houses(scan), houses.index[scan]
            rng = f"{kind}/{seed}/paths/{i}"
            if scan in train_set:
                paths = sample_paths(h, train_paths + val_seen_paths, rng)
                parts = (("train", paths[:train_paths]), ("val_seen", paths[train_paths:]))
            else:
                parts = (("val_unseen" if scan in unseen_set else "test", sample_paths(h, eval_paths, rng)),)
            per_house[scan] = {
                split: make_episodes(h, ps, [10_000_000 * (SPLITS.index(split) + 1) + 1000 * i + j
                                             for j in range(len(ps))], seed=f"{kind}/{seed}",
                                     n_instructions=instructions_per_path)
                for split, ps in parts}
        return per_house[scan]

    def split_loader(split: str) -> Callable[[], list[Episode]]:
        return lambda: [e for scan in houses.split_scans[split] for e in house_episodes(scan).get(split, [])]

    world_ref: list[World] = []

    def r4r_loader(split: str) -> Callable[[], list[Episode]]:
        return lambda: build_r4r(world_ref[0].episodes(split), world_ref[0].graph, max_paths=R4R_PATHS, seed=seed)

    splits: dict[str, Callable[[], list[Episode]]] = {s: split_loader(s) for s in SPLITS}
    splits.update({f"r4r_{s}": r4r_loader(s) for s in SPLITS})
    world = World(name=name, scans=houses.scans, graph_loader=lambda scan: houses(scan).graph, splits=splits,
                  features=LazyScanFeatureStore(
                      houses.scans, lambda scan: houses(scan).graph.viewpoints,
                      lambda scan: compute_view_features(houses(scan), dim=feature_dim, concept_seed=concept_seed),
                      dim=feature_dim, max_cached_houses=max_cached_houses, source=f"world {name} features"),
                  region_loader=lambda scan: dict(houses(scan).regions),
                  scene_loader=lambda scan: houses(scan).scene, split_scans=houses.split_scans)
    _REGISTRY[world] = houses
    world_ref.append(world)
    return world


def toy2_augmented_episodes(world: World, paths_per_house: int) -> list[Episode]:
    """Up to `paths_per_house` further paths of every train house of a toy2 world (3 instructions each,
    by the toy generator, with their alignment), none with the (start, goal) of a train or val_seen path;
    seeded by the world's seed alone, so a run that asks for the same number gets the same episodes."""
    houses = _REGISTRY.get(world)
    if houses is None:
        raise ConfigError(f"world {world.name} is not a toy2 world: augmented episodes exist for toy worlds only")
    if not 0 <= int(paths_per_house) <= 999:
        raise ConfigError(f"augmented paths per house must be in [0, 999], got {paths_per_house!r}")
    taken: dict[str, set] = {}
    for split in ("train", "val_seen"):
        for e in world.episodes(split):
            taken.setdefault(e.scan, set()).add((e.path[0], e.path[-1]))
    out: list[Episode] = []
    for scan in houses.split_scans["train"]:
        h, i = houses(scan), houses.index[scan]
        paths = sample_paths(h, int(paths_per_house), f"{houses.kind}/{houses.seed}/aug/{i}",
                             exclude=taken.get(scan, set()))
        out += make_episodes(h, paths, [AUG_PATH_ID_BASE + 1000 * i + j for j in range(len(paths))],
                             seed=f"{houses.kind}/{houses.seed}/aug", n_instructions=houses.instructions_per_path)
    return out


def _instruction_seed(houses: _Houses, episode: Episode) -> str:
    k = str(episode.instr_id).rsplit("_", 1)[-1]
    aug = "/aug" if int(episode.path_id) >= AUG_PATH_ID_BASE else ""
    return f"{houses.kind}/{houses.seed}{aug}/{episode.scan}/{episode.path_id}/{k}"


def toy2_phenomena(world: World, episode: Episode, without: str | None = None
                   ) -> tuple[frozenset, str]:
    """(the `PHENOMENA` the toy generator wrote into `episode`'s instruction, that instruction), by
    writing it again from the same facts and seed; `without` a phenomenon: the same path and seed with
    that phenomenon's facts stripped (`without_phenomenon`), a paired description. DataError if the
    episode's instruction is not the generator's (edited, or from another world)."""
    import random

    from .language import analyse_route, describe_route, without_phenomenon

    houses = _REGISTRY.get(world)
    if houses is None:
        raise ConfigError(f"world {world.name} is not a toy2 world: instruction phenomena are known for toy worlds only")
    try:
        facts = analyse_route(houses(episode.scan), episode.path, episode.heading)
        seed = _instruction_seed(houses, episode)
    except (ValueError, TypeError) as exc:
        raise DataError(f"episode {episode.instr_id} (scan {episode.scan}): not a toy generator episode ({exc})") from None
    tags: set = set()
    text, _ = describe_route(facts, random.Random(seed), phenomena=tags)
    if text != episode.instruction:
        raise DataError(f"episode {episode.instr_id} (scan {episode.scan}): its instruction is not the toy generator's "
                        f"(edited, or another world's): its phenomena are unknown")
    if without is None:
        return frozenset(tags), text
    tags = set()
    text, _ = describe_route(without_phenomenon(facts, without), random.Random(seed), phenomena=tags)
    return frozenset(tags), text
