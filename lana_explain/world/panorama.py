"""The 36-view panorama convention of the Matterport3D Simulator and R2R practice.

K = 36 views: 12 headings x 3 elevation levels (-30, 0, +30 degrees), 30 degrees apart;
view index = 12 x elevation_level + heading_index. Headings are radians, clockwise from the +y axis;
elevations are radians, positive up. View k of a panorama looks at absolute heading
(k mod 12) x 30 deg and absolute elevation (k div 12 - 1) x 30 deg. The angle feature
theta = (cos h, sin h, cos e, sin e) is taken relative to the agent's current heading and elevation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import WorldError

if TYPE_CHECKING:
    from .graph import NavGraph

__all__ = [
    "N_VIEWS", "N_HEADINGS", "N_ELEVATIONS", "VIEW_STEP", "ELEVATION_LEVELS",
    "view_index", "view_heading", "view_elevation", "view_angles", "normalize_angle",
    "heading_elevation_to", "angle_feature", "nearest_view", "Candidate", "Panorama", "panorama",
]

N_HEADINGS = 12
N_ELEVATIONS = 3
N_VIEWS = N_HEADINGS * N_ELEVATIONS
VIEW_STEP = math.radians(30.0)
ELEVATION_LEVELS = (-VIEW_STEP, 0.0, VIEW_STEP)


def view_index(elevation_level: int, heading_index: int) -> int:
    """12 x elevation_level + heading_index."""
    if not (0 <= elevation_level < N_ELEVATIONS and 0 <= heading_index < N_HEADINGS):
        raise WorldError(f"no panorama view at elevation level {elevation_level}, heading {heading_index}")
    return N_HEADINGS * elevation_level + heading_index


def view_heading(k: int) -> float:
    """Absolute heading (radians, in [0, 2 pi)) of view k."""
    return (k % N_HEADINGS) * VIEW_STEP


def view_elevation(k: int) -> float:
    """Absolute elevation (radians) of view k."""
    return ELEVATION_LEVELS[k // N_HEADINGS]


def view_angles() -> tuple[np.ndarray, np.ndarray]:
    """Absolute (headings, elevations) of the 36 views as two (36,) arrays."""
    k = np.arange(N_VIEWS)
    return (k % N_HEADINGS) * VIEW_STEP, np.asarray(ELEVATION_LEVELS)[k // N_HEADINGS]


def normalize_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def heading_elevation_to(src: np.ndarray, dst: np.ndarray) -> tuple[float, float]:
    """Absolute heading (clockwise from +y, in [0, 2 pi)) and elevation from `src` to `dst`."""
    d = np.asarray(dst, dtype=float) - np.asarray(src, dtype=float)
    heading = math.atan2(d[0], d[1]) % (2 * math.pi)
    elevation = math.atan2(d[2], math.hypot(d[0], d[1]))
    return heading, elevation


def angle_feature(rel_heading, rel_elevation) -> np.ndarray:
    """theta = (cos h, sin h, cos e, sin e), shape (..., 4), float32."""
    h = np.asarray(rel_heading, dtype=np.float64)
    e = np.asarray(rel_elevation, dtype=np.float64)
    return np.stack([np.cos(h), np.sin(h), np.cos(e), np.sin(e)], axis=-1).astype(np.float32)


def nearest_view(abs_heading: float, abs_elevation: float) -> int:
    """Index of the panorama view whose centre is nearest to an absolute direction."""
    h_idx = int(round((abs_heading % (2 * math.pi)) / VIEW_STEP)) % N_HEADINGS
    level = int(np.clip(round(abs_elevation / VIEW_STEP) + 1, 0, N_ELEVATIONS - 1))
    return view_index(level, h_idx)


@dataclass(frozen=True)
class Candidate:
    """A navigable neighbour as seen from the agent's pose."""

    viewpoint: str
    view_index: int          # nearest of the 36 views
    abs_heading: float
    abs_elevation: float
    rel_heading: float       # in [-pi, pi), relative to the agent's heading
    rel_elevation: float
    distance: float          # Euclidean, metres

    @property
    def angle_feature(self) -> np.ndarray:
        return angle_feature(self.rel_heading, self.rel_elevation)


@dataclass(frozen=True)
class Panorama:
    """What the agent at (scan, viewpoint) with a heading/elevation sees: 36 views + candidates."""

    scan: str
    viewpoint: str
    heading: float
    elevation: float
    abs_headings: np.ndarray     # (36,)
    abs_elevations: np.ndarray   # (36,)
    rel_headings: np.ndarray     # (36,) in [-pi, pi)
    rel_elevations: np.ndarray   # (36,)
    angle_features: np.ndarray   # (36, 4)
    candidates: tuple[Candidate, ...]

    def candidate(self, viewpoint: str) -> Candidate:
        for c in self.candidates:
            if c.viewpoint == viewpoint:
                return c
        raise WorldError(
            f"scan {self.scan}: {viewpoint} is not a navigable candidate from {self.viewpoint}"
        )


def panorama(graph: "NavGraph", viewpoint: str, heading: float, elevation: float = 0.0) -> Panorama:
    """Panorama of `viewpoint` in `graph` for an agent facing `heading` (radians)."""
    abs_h, abs_e = view_angles()
    rel_h = normalize_angle(abs_h - heading)
    rel_e = abs_e - elevation
    cands = tuple(Candidate(viewpoint=nb, view_index=view, abs_heading=h, abs_elevation=e,
                            rel_heading=float(normalize_angle(h - heading)), rel_elevation=e - elevation,
                            distance=dist)
                  for nb, h, e, view, dist in graph.neighbor_directions(viewpoint))
    return Panorama(
        scan=graph.scan,
        viewpoint=viewpoint,
        heading=float(heading),
        elevation=float(elevation),
        abs_headings=abs_h,
        abs_elevations=abs_e,
        rel_headings=np.asarray(rel_h, dtype=np.float64),
        rel_elevations=rel_e,
        angle_features=angle_feature(rel_h, rel_e),
        candidates=cands,
    )
