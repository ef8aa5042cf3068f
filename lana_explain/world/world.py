"""One World API over two sources: toy houses and real R2R / Matterport3D files.

A World holds, per scan, a navigation graph (loaded lazily and cached), optional view features,
optional regions (room label per viewpoint) and optional geometry (Scene); and, per split, episodes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from ..data.episodes import Episode
from ..errors import DataError, UnknownScanError, WorldError
from .features import FeatureStore
from .graph import NavGraph
from .panorama import Panorama, panorama
from .scene import Scene

__all__ = ["World", "WorldStats", "world_stats"]


class World:
    """Scans, their graphs / features / regions / scenes, and episodes by split.

    `graph_loader(scan)` builds a scan's NavGraph on first request; `episode_loader(split)` reads a
    split's episodes on first request. Regions and scenes are None where the world has none (real R2R).
    """

    def __init__(
        self,
        name: str,
        scans: Sequence[str],
        graph_loader: Callable[[str], NavGraph],
        splits: Mapping[str, Callable[[], list[Episode]]],
        features: FeatureStore | None = None,
        region_loader: Callable[[str], dict[str, str] | None] | None = None,
        scene_loader: Callable[[str], Scene | None] | None = None,
        split_scans: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        self.name = name
        self._scans = list(scans)
        self._scan_set = set(self._scans)
        self._graph_loader = graph_loader
        self._graphs: dict[str, NavGraph] = {}
        self._split_loaders = dict(splits)
        self._episodes: dict[str, list[Episode]] = {}
        self.features = features
        self._region_loader = region_loader
        self._regions: dict[str, dict[str, str] | None] = {}
        self._scene_loader = scene_loader
        self._scenes: dict[str, Scene | None] = {}
        self._split_scans = {k: list(v) for k, v in (split_scans or {}).items()}

    # ----------------------------------------------------------------- scans
    @property
    def scans(self) -> list[str]:
        return list(self._scans)

    def _check_scan(self, scan: str) -> None:
        if not isinstance(scan, str) or scan not in self._scan_set:
            raise UnknownScanError(f"world {self.name}: unknown scan {scan!r}")

    def graph(self, scan: str) -> NavGraph:
        from ..arguments import require_str

        self._check_scan(require_str(scan, "scan", f"world {self.name}.graph"))
        g = self._graphs.get(scan)
        if g is None:
            g = self._graphs[scan] = self._graph_loader(scan)
        return g

    def regions(self, scan: str) -> dict[str, str] | None:
        """Room label per viewpoint of `scan`, or None where the world has no regions."""
        self._check_scan(scan)
        if self._region_loader is None:
            return None
        if scan not in self._regions:
            self._regions[scan] = self._region_loader(scan)
        return self._regions[scan]

    def region(self, scan: str, viewpoint: str) -> str | None:
        regions = self.regions(scan)
        if regions is None:
            return None
        self.graph(scan)._idx(viewpoint)
        return regions.get(viewpoint)

    def scene(self, scan: str) -> Scene | None:
        """Rooms, doors and objects of `scan`, or None where the world has no geometry."""
        self._check_scan(scan)
        if self._scene_loader is None:
            return None
        if scan not in self._scenes:
            self._scenes[scan] = self._scene_loader(scan)
        return self._scenes[scan]

    def panorama(self, scan: str, viewpoint: str, heading: float, elevation: float = 0.0) -> Panorama:
        return panorama(self.graph(scan), viewpoint, heading, elevation)

    def view_features(self, scan: str, viewpoint: str) -> np.ndarray:
        if self.features is None:
            raise WorldError(f"world {self.name} has no view features")
        self.graph(scan)._idx(viewpoint)
        return self.features.get(scan, viewpoint)

    # -------------------------------------------------------------- episodes
    @property
    def splits(self) -> list[str]:
        return list(self._split_loaders)

    def episodes(self, split: str) -> list[Episode]:
        from ..arguments import require_str

        if require_str(split, "split", f"world {self.name}.episodes") not in self._split_loaders:
            raise DataError(f"world {self.name}: unknown split {split!r} (has {', '.join(self.splits) or 'none'})")
        if split not in self._episodes:
            eps = self._split_loaders[split]()
            for e in eps:
                if e.scan not in self._scan_set:
                    raise UnknownScanError(f"world {self.name} split {split}: episode {e.instr_id} "
                                           f"names unknown scan {e.scan!r}")
                self.graph(e.scan).check_path(e.path, f"path of episode {e.instr_id}")
            self._episodes[split] = eps
        return self._episodes[split]

    def episode(self, split: str, instr_id: str) -> Episode:
        for e in self.episodes(split):
            if e.instr_id == instr_id:
                return e
        raise DataError(f"world {self.name} split {split}: no episode {instr_id!r}")

    def split_scans(self, split: str) -> list[str]:
        """Scans of a split: those declared for it, else those its episodes visit."""
        if split in self._split_scans:
            return list(self._split_scans[split])
        return sorted({e.scan for e in self.episodes(split)})

    def __repr__(self) -> str:
        return f"World({self.name!r}, scans={len(self._scans)}, splits={self.splits})"


@dataclass(frozen=True)
class WorldStats:
    scans: int
    viewpoints: int
    edges: int
    mean_degree: float
    episodes: int
    instructions: int
    mean_path_length_m: float
    mean_path_viewpoints: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def world_stats(world: World, split: str) -> WorldStats:
    """Counts over a split's scans and episodes (episodes = paths, instructions = episodes' texts)."""
    eps = world.episodes(split)
    scans = world.split_scans(split)
    graphs = [world.graph(s) for s in scans]
    n_vp = sum(len(g) for g in graphs)
    degrees = sum(2 * g.n_edges for g in graphs)
    paths: dict = {}
    for e in eps:
        paths.setdefault((e.scan, e.path_id), e)
    lengths = [world.graph(e.scan).path_length(e.path) for e in paths.values()]
    return WorldStats(
        scans=len(scans),
        viewpoints=n_vp,
        edges=sum(g.n_edges for g in graphs),
        mean_degree=round(degrees / n_vp, 4) if n_vp else 0.0,
        episodes=len(paths),
        instructions=len(eps),
        mean_path_length_m=round(float(np.mean(lengths)), 4) if lengths else 0.0,
        mean_path_viewpoints=round(float(np.mean([len(e.path) for e in paths.values()])), 4) if paths else 0.0,
    )
