"""Navigation graph of one scan with R2R semantics.

Viewpoints carry 3-D positions in metres (z up); navigable edges are undirected and weighted by the
Euclidean distance between their endpoints; geodesic distances and shortest paths are computed once per
scan (all pairs, Dijkstra) on first use and cached.
"""
from __future__ import annotations

from typing import Iterable, Mapping, Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path as _csgraph_shortest_path

from ..errors import UnknownViewpointError, WorldError

__all__ = ["NavGraph"]


class NavGraph:
    """Viewpoints, positions and navigable edges of one scan.

    `positions` maps viewpoint id → (x, y, z) in metres; `edges` lists navigable pairs (u, v), taken as
    undirected. `source` names where the graph came from (a file path or "toy:SEED"), used in errors.
    """

    def __init__(
        self,
        scan: str,
        positions: Mapping[str, Sequence[float]],
        edges: Iterable[tuple[str, str]],
        source: str | None = None,
        heights: Mapping[str, float] | None = None,
    ) -> None:
        self.scan = scan
        self.source = source or scan
        if not isinstance(positions, Mapping):
            raise WorldError(f"{self.source}: scan {scan}: positions must be a mapping viewpoint -> (x, y, z), "
                             f"got a {type(positions).__name__}")
        if isinstance(edges, (str, bytes, Mapping)) or not isinstance(edges, Iterable):
            raise WorldError(f"{self.source}: scan {scan}: edges must be a list of (u, v) pairs, "
                             f"got a {type(edges).__name__}")
        self._ids: list[str] = list(positions)
        self._index: dict[str, int] = {vp: i for i, vp in enumerate(self._ids)}
        if len(self._index) != len(self._ids):
            raise WorldError(f"{self.source}: scan {scan} lists a viewpoint twice")
        self._pos = self._check_positions(positions)
        self.heights = dict(heights) if heights else {}
        for vp, h in self.heights.items():
            self._idx(vp, "viewpoint in 'heights'")
            if isinstance(h, bool) or not isinstance(h, (int, float, np.floating, np.integer)) or not np.isfinite(h):
                raise WorldError(f"{self.source}: scan {scan} viewpoint {vp} has height {h!r}, expected a finite number")
        adj: list[set[int]] = [set() for _ in self._ids]
        for k, edge in enumerate(edges):
            if not isinstance(edge, (tuple, list)) or len(edge) != 2:
                raise WorldError(f"{self.source}: scan {scan} edge {k} is {edge!r}, expected a pair of viewpoint ids")
            u, v = edge
            iu, iv = self._idx(u, "edge endpoint"), self._idx(v, "edge endpoint")
            if iu == iv:
                continue
            adj[iu].add(iv)
            adj[iv].add(iu)
        self._adj = [sorted(a) for a in adj]
        self._dist: np.ndarray | None = None
        self._pred: np.ndarray | None = None
        self._directions: dict[str, tuple] = {}

    def _check_positions(self, positions: Mapping[str, Sequence[float]]) -> np.ndarray:
        """(N, 3) float64 array of the positions: each exactly 3 finite numbers, nothing reshaped."""
        pos = np.empty((len(self._ids), 3), dtype=np.float64)
        for i, vp in enumerate(self._ids):
            p = positions[vp]
            try:
                row = np.asarray(p, dtype=np.float64)
            except (TypeError, ValueError):
                row = None
            if row is None or row.shape != (3,) or isinstance(p, (str, bytes)):
                raise WorldError(f"{self.source}: scan {self.scan} viewpoint {vp} has position {p!r:.80}, "
                                 "expected 3 numbers (x, y, z)")
            if not np.isfinite(row).all():
                raise WorldError(f"{self.source}: scan {self.scan} viewpoint {vp} has a non-finite position")
            pos[i] = row
        return pos

    # ------------------------------------------------------------------ lookup
    def _idx(self, vp: str, what: str = "viewpoint") -> int:
        try:
            return self._index[vp]
        except (KeyError, TypeError):
            raise UnknownViewpointError(
                f"{self.source}: unknown {what} {vp!r} in scan {self.scan}"
            ) from None

    @property
    def viewpoints(self) -> list[str]:
        return list(self._ids)

    def __len__(self) -> int:
        return len(self._ids)

    def __contains__(self, vp: object) -> bool:
        return vp in self._index

    def has_viewpoint(self, vp: str) -> bool:
        return vp in self._index

    def position(self, vp: str) -> np.ndarray:
        """Position of `vp` as a (3,) array in metres."""
        return self._pos[self._idx(vp)].copy()

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) positions in the order of `viewpoints`."""
        return self._pos.copy()

    def neighbors(self, vp: str) -> list[str]:
        """Navigable neighbours of `vp`, sorted by viewpoint index."""
        return [self._ids[j] for j in self._adj[self._idx(vp)]]

    def neighbor_directions(self, vp: str) -> tuple[tuple[str, float, float, int, float], ...]:
        """(neighbour, absolute heading, absolute elevation, nearest view, distance) of each navigable
        neighbour of `vp`, in `neighbors` order: the heading-independent part of a panorama, computed
        once per viewpoint."""
        hit = self._directions.get(vp)
        if hit is None:
            from .panorama import heading_elevation_to, nearest_view

            here = self.position(vp)
            rows = []
            for nb in self.neighbors(vp):
                there = self.position(nb)
                h, e = heading_elevation_to(here, there)
                rows.append((nb, h, e, nearest_view(h, e), float(np.linalg.norm(there - here))))
            hit = self._directions[vp] = tuple(rows)
        return hit

    def has_edge(self, u: str, v: str) -> bool:
        return self._idx(v) in self._adj[self._idx(u)]

    def edges(self) -> list[tuple[str, str]]:
        """Each undirected edge once, as (u, v) with u listed before v."""
        return [(self._ids[i], self._ids[j]) for i, a in enumerate(self._adj) for j in a if i < j]

    @property
    def n_edges(self) -> int:
        return sum(len(a) for a in self._adj) // 2

    @property
    def mean_degree(self) -> float:
        return float(np.mean([len(a) for a in self._adj])) if self._adj else 0.0

    def edge_length(self, u: str, v: str) -> float:
        """Euclidean distance between two viewpoints (they need not be neighbours)."""
        return float(np.linalg.norm(self._pos[self._idx(u)] - self._pos[self._idx(v)]))

    # ----------------------------------------------------------- geodesics
    def _all_pairs(self) -> None:
        n = len(self._ids)
        rows, cols, w = [], [], []
        for i, a in enumerate(self._adj):
            for j in a:
                rows.append(i)
                cols.append(j)
                # tiny floor keeps coincident viewpoints connected in the sparse matrix
                w.append(max(float(np.linalg.norm(self._pos[i] - self._pos[j])), 1e-9))
        mat = csr_matrix((w, (rows, cols)), shape=(n, n))
        self._dist, self._pred = _csgraph_shortest_path(
            mat, method="D", directed=False, return_predecessors=True
        )

    def compute_shortest_paths(self) -> "NavGraph":
        """Compute and cache all-pairs geodesics now (otherwise done on first use)."""
        if self._dist is None:
            self._all_pairs()
        return self

    def distance(self, u: str, v: str) -> float:
        """Geodesic distance in metres along navigable edges (inf when disconnected)."""
        iu, iv = self._idx(u), self._idx(v)
        if self._dist is None:
            self._all_pairs()
        return float(self._dist[iu, iv])

    def distances_from(self, u: str) -> dict[str, float]:
        iu = self._idx(u)
        if self._dist is None:
            self._all_pairs()
        return dict(zip(self._ids, self._dist[iu].tolist()))

    def shortest_path(self, u: str, v: str) -> list[str]:
        """Shortest navigable path from u to v, both included."""
        iu, iv = self._idx(u), self._idx(v)
        if self._dist is None:
            self._all_pairs()
        if not np.isfinite(self._dist[iu, iv]):
            raise WorldError(f"{self.source}: scan {self.scan}: no navigable path from {u} to {v}")
        out = [iv]
        while out[-1] != iu:
            out.append(int(self._pred[iu, out[-1]]))
        return [self._ids[i] for i in reversed(out)]

    def path_length(self, path: Sequence[str]) -> float:
        """Sum of Euclidean distances between consecutive viewpoints of `path`."""
        idx = [self._idx(vp) for vp in path]
        if len(idx) < 2:
            return 0.0
        p = self._pos[idx]
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

    def check_path(self, path: Sequence[str], what: str = "path") -> None:
        """Raise WorldError naming the first pair of consecutive viewpoints that is not navigable.

        Consecutive repeats (in-place rotations) are allowed.
        """
        if len(path) == 0:
            raise WorldError(f"{self.source}: scan {self.scan}: {what} is empty")
        for vp in path:
            self._idx(vp, f"viewpoint in {what}")
        for a, b in zip(path[:-1], path[1:]):
            if a != b and not self.has_edge(a, b):
                raise WorldError(
                    f"{self.source}: scan {self.scan}: {what} jumps from {a} to {b}, "
                    "which are not navigable neighbours"
                )

    def connected_components(self) -> list[list[str]]:
        seen: set[int] = set()
        comps = []
        for s in range(len(self._ids)):
            if s in seen:
                continue
            stack, comp = [s], []
            seen.add(s)
            while stack:
                i = stack.pop()
                comp.append(self._ids[i])
                for j in self._adj[i]:
                    if j not in seen:
                        seen.add(j)
                        stack.append(j)
            comps.append(comp)
        return comps

    def to_networkx(self):
        """The graph as a `networkx.Graph` with `pos` node and `weight` edge attributes."""
        import networkx as nx

        g = nx.Graph(scan=self.scan)
        for vp, p in zip(self._ids, self._pos):
            g.add_node(vp, pos=tuple(p))
        for u, v in self.edges():
            g.add_edge(u, v, weight=self.edge_length(u, v))
        return g

    def __repr__(self) -> str:
        return f"NavGraph(scan={self.scan!r}, viewpoints={len(self)}, edges={self.n_edges})"
