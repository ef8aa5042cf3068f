"""The toy-house world: the embedded default (nothing to download), with R2R-like splits.

    train       `n_train` houses, `train_paths` paths per house, 3 instructions each
    val_seen    the train houses, `val_seen_paths` new paths per house (start/goal pairs unseen in train)
    val_unseen  `n_val_unseen` new houses, `eval_paths` paths per house
    test        `n_test` new houses, `eval_paths` paths per house

Everything follows from `seed`: house i's seed is SeedSequence([seed, i]); episodes of house i are
seeded by (seed, i) too, so a split gives the same episodes whatever is loaded first. Scan ids are
"toyhouse000", "toyhouse001", ... (seed 0) or "toy{seed}house000", ... (no "_": feature keys are
"{scan}_{viewpoint}"). Path ids are integers `10_000_000 * (split number + 1) + 1000 * house + j`,
instruction ids `f"{path_id}_{k}"`. Graphs, regions, scenes and view features all load lazily
through the World's loaders; features are computed per house on first use and at most
`max_cached_houses` houses' features are kept (None keeps all).
"""
from __future__ import annotations

import weakref
from typing import Callable

import numpy as np

from ..data.episodes import Episode
from ..data.r4r import build_r4r
from ..data.toy_instructions import make_episodes, sample_paths
from ..errors import ConfigError, UnknownScanError
from .toyhouse import CONCEPT_SEED, DEFAULT_FEATURE_DIM, ToyFeatureStore, ToyHouse, generate_house
from .world import World

__all__ = ["toy_world", "toy_house", "ToyHouses", "TOY_SPLITS"]

TOY_SPLITS = ("train", "val_seen", "val_unseen", "test")
_SPLIT_NO = {s: i for i, s in enumerate(TOY_SPLITS)}
R4R_TOY_PATHS = 100   # joined paths per R4R-style split (9 instructions each)


def _house_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


class ToyHouses:
    """The houses of one toy world, generated on first request and kept (geometry and graph only;
    features live in the `ToyFeatureStore`)."""

    def __init__(self, seed: int, n_train: int, n_val_unseen: int, n_test: int) -> None:
        self.seed = int(seed)
        prefix = "toyhouse" if self.seed == 0 else f"toy{self.seed}house"
        n = n_train + n_val_unseen + n_test
        self.scans = [f"{prefix}{i:03d}" for i in range(n)]
        self.index = {s: i for i, s in enumerate(self.scans)}
        self.split_scans = {
            "train": self.scans[:n_train],
            "val_seen": self.scans[:n_train],
            "val_unseen": self.scans[n_train:n_train + n_val_unseen],
            "test": self.scans[n_train + n_val_unseen:],
        }
        self.source = "toy" if self.seed == 0 else f"toy:{self.seed}"
        self._houses: dict[str, ToyHouse] = {}

    def __call__(self, scan: str) -> ToyHouse:
        h = self._houses.get(scan)
        if h is None:
            if scan not in self.index:
                raise UnknownScanError(f"world {self.source}: unknown toy scan {scan!r}")
            h = self._houses[scan] = generate_house(scan, _house_seed(self.seed, self.index[scan]),
                                                    source=self.source)
        return h


_REGISTRY: "weakref.WeakKeyDictionary[World, ToyHouses]" = weakref.WeakKeyDictionary()


def toy_house(world: World, scan: str) -> ToyHouse:
    """The `ToyHouse` (scene, graph, regions, viewpoint info) behind a scan of a toy world."""
    houses = _REGISTRY.get(world)
    if houses is None:
        raise ConfigError(f"world {world.name} is not a toy world")
    return houses(scan)


def toy_world(seed: int = 0, n_train: int = 60, n_val_unseen: int = 10, n_test: int = 10,
              train_paths: int = 58, val_seen_paths: int = 6, eval_paths: int = 40,
              instructions_per_path: int = 3, feature_dim: int = DEFAULT_FEATURE_DIM,
              concept_seed: int = CONCEPT_SEED, max_cached_houses: int | None = 16) -> World:
    """The toy-house World named "toy" (seed 0) or "toy:SEED", with splits train / val_seen /
    val_unseen / test (defaults: 60 + 10 + 10 houses, 3,480 train paths = 10,440 instructions,
    360 val_seen, 400 val_unseen and 400 test paths)."""
    if int(seed) != seed or seed < 0:
        raise ConfigError(f"toy world seed must be a non-negative integer, got {seed!r}")
    for name, v in (("n_train", n_train), ("n_val_unseen", n_val_unseen), ("n_test", n_test)):
        if v < 1:
            raise ConfigError(f"toy world {name} must be at least 1, got {v}")
    if train_paths + val_seen_paths > 999 or eval_paths > 999:
        raise ConfigError("toy world: at most 999 paths per house and split")
    seed = int(seed)
    houses = ToyHouses(seed, n_train, n_val_unseen, n_test)
    name = "toy" if seed == 0 else f"toy:{seed}"
    per_house: dict[str, dict[str, list[Episode]]] = {}

    def house_episodes(scan: str) -> dict[str, list[Episode]]:
        if scan not in per_house:
            h = houses(scan)
            i = houses.index[scan]
            rng = f"{seed}/paths/{i}"
            out: dict[str, list[Episode]] = {}
            if scan in set(houses.split_scans["train"]):
                paths = sample_paths(h, train_paths + val_seen_paths, rng)
                parts = (("train", paths[:train_paths]), ("val_seen", paths[train_paths:]))
            else:
                split = "val_unseen" if scan in set(houses.split_scans["val_unseen"]) else "test"
                parts = ((split, sample_paths(h, eval_paths, rng)),)
            for split, ps in parts:
                base = 10_000_000 * (_SPLIT_NO[split] + 1) + 1000 * i
                out[split] = make_episodes(h, ps, [base + j for j in range(len(ps))], seed=seed,
                                           n_instructions=instructions_per_path)
            per_house[scan] = out
        return per_house[scan]

    def split_loader(split: str) -> Callable[[], list[Episode]]:
        def load() -> list[Episode]:
            eps: list[Episode] = []
            for scan in houses.split_scans[split]:
                eps.extend(house_episodes(scan).get(split, []))
            return eps
        return load

    world_ref: list[World] = []

    def r4r_loader(split: str) -> Callable[[], list[Episode]]:
        # R4R-style: join this split's paths (Jain et al. 2019), a seeded subset of R4R_TOY_PATHS paths
        return lambda: build_r4r(world_ref[0].episodes(split), world_ref[0].graph, max_paths=R4R_TOY_PATHS,
                                 seed=seed)

    splits = {s: split_loader(s) for s in TOY_SPLITS}
    splits.update({f"r4r_{s}": r4r_loader(s) for s in TOY_SPLITS})
    features = ToyFeatureStore(houses.scans, houses, dim=feature_dim, concept_seed=concept_seed,
                               max_cached_houses=max_cached_houses, source=f"world {name} features")
    features.houses = houses
    world = World(
        name=name,
        scans=houses.scans,
        graph_loader=lambda scan: houses(scan).graph,
        splits=splits,
        features=features,
        region_loader=lambda scan: dict(houses(scan).regions),
        scene_loader=lambda scan: houses(scan).scene,
        split_scans=houses.split_scans,
    )
    _REGISTRY[world] = houses
    world_ref.append(world)
    return world
