"""Where the agent walks: navigation graphs, the 36-view panorama, view features, regions and geometry.

Two sources behind one API: procedural toy houses (`toy_world`, the embedded default: toy houses v2,
world/toy2/) and real R2R / Matterport3D files (`r2r_world`).
`load_world("toy" | "toy:SEED" | "r2r:DIR")` picks one ("toy2" is an alias of "toy").
"""
from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from .features import FeatureStore, HDF5FeatureStore, InMemoryFeatureStore, write_hdf5_features
from .graph import NavGraph
from .panorama import N_VIEWS, Candidate, Panorama, angle_feature, panorama
from .r2r import export_world, load_connectivity, r2r_world, write_connectivity
from .scene import Door, Room, Scene, SceneObject
from .world import World, WorldStats, world_stats

__all__ = ["load_world", "World", "WorldStats", "world_stats", "NavGraph", "Panorama", "Candidate", "panorama",
           "angle_feature", "N_VIEWS", "FeatureStore", "InMemoryFeatureStore", "HDF5FeatureStore",
           "write_hdf5_features", "Scene", "Room", "Door", "SceneObject", "r2r_world", "export_world",
           "load_connectivity", "write_connectivity", "toy_world", "toy2_world"]

_TOY_CACHE: dict[tuple[str, int], World] = {}


def toy2_world(seed: int = 0, **kwargs) -> World:
    """Toy houses v2 (see `world/toy2/`) under the world name `kind` (default "toy2")."""
    from .toy2.world import toy2_world as _toy2_world

    return _toy2_world(seed, **kwargs)


def toy_world(seed: int = 0, **kwargs) -> World:
    """The embedded default world: toy houses v2 named "toy" (seed 0) or "toy:SEED"."""
    return toy2_world(seed, **{"kind": "toy", **kwargs})


# world kind -> builder of its seeded World ("toy2" names the same houses as "toy")
TOY_KINDS = {"toy": toy_world, "toy2": toy_world}


def load_world(spec: str = "toy", features: str | None = None) -> World:
    """`"toy"`, `"toy:SEED"`, `"toy2"`, `"toy2:SEED"` or `"r2r:DIR"` (a directory laid out like
    ../shared/data/r2r)."""
    kind, _, arg = str(spec).partition(":")
    if kind in TOY_KINDS:
        if features is not None:
            raise ConfigError(f"world {spec!r}: --features {features} applies to r2r:DIR worlds only "
                              "(toy houses generate their own view features)")
        try:
            seed = int(arg) if arg else 0
        except ValueError:
            raise ConfigError(f"world {spec!r}: the toy seed must be an integer") from None
        if (kind, seed) not in _TOY_CACHE:
            _TOY_CACHE[kind, seed] = TOY_KINDS[kind](seed)
        return _TOY_CACHE[kind, seed]
    if kind == "r2r":
        if not arg:
            raise ConfigError(f"world {spec!r}: give a directory, e.g. r2r:../shared/data/r2r")
        return r2r_world(Path(arg), features=features)
    raise ConfigError(f"unknown world {spec!r}: use 'toy', 'toy:SEED', 'toy2', 'toy2:SEED' or 'r2r:DIR'")
