"""View features of toy houses v2: what a view sees, never which room type it is in.

Each of the 36 views (the panorama convention of world/panorama.py) gets a D-dim L2-normalised vector,
a weighted sum of appearance vectors of what lies in its angular sector:

- objects of the rooms the viewpoint stands in (weighted by salience, size, distance and overlap with
  the view), and objects of the next room seen through a door or an opening, inside the portal's angle;
  an object's appearance mixes concept vectors of its type, colour and material; each (viewpoint,
  object) pair is partially occluded with probability `occlusion` (its weight scaled by 0.1-0.6);
- surfaces by elevation: the room's flooring (down), wall colour (level), ceiling (up);
- door / opening cues in the directions of the room's portals; the staircase on the stairs.

There is no room-type concept: a kitchen is recognisable from a fridge, a stove and a tiled floor, not
from a "kitchen" direction. Concept vectors are global (`CONCEPT_SEED`), then every house applies its
own appearance: a linear transform of the concept space I + `house_transform` x G / sqrt(D) (G Gaussian,
per house), a lighting vector, a tint per room, and noise. Unseen houses therefore look different.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..panorama import N_VIEWS, view_angles
from ..scene import SceneObject
from .catalog import CLUTTER, COLOURS, MATERIALS, OBJECTS
from .houses import House

__all__ = ["CONCEPTS", "CONCEPT_SEED", "concept_vectors", "compute_view_features", "DEFAULT_FEATURE_DIM"]

CONCEPT_SEED = 20231114
DEFAULT_FEATURE_DIM = 512
CONCEPTS = tuple(OBJECTS) + CLUTTER + COLOURS + tuple(m for m in MATERIALS if m not in COLOURS) + (
    "floor", "wall", "ceiling", "door", "opening")
_CI = {c: i for i, c in enumerate(CONCEPTS)}
_HALF_VIEW = math.radians(15.0)
_PAD = math.radians(10.0)


@lru_cache(maxsize=4)
def concept_vectors(dim: int = DEFAULT_FEATURE_DIM, seed: int = CONCEPT_SEED) -> np.ndarray:
    """(len(CONCEPTS), dim) unit vectors, shared by every house."""
    v = np.random.default_rng([int(seed), int(dim)]).standard_normal((len(CONCEPTS), dim))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v.setflags(write=False)
    return v


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def object_appearance(o: SceneObject, C: np.ndarray) -> np.ndarray:
    """Global-space appearance of an object: its type, plus colour and material where it has them."""
    v = C[_CI[o.type]].copy()
    if o.colour:
        v += 0.5 * C[_CI[o.colour]]
    if o.material:
        v += 0.35 * C[_CI[o.material]]
    return _unit(v)


def compute_view_features(house: House, dim: int = DEFAULT_FEATURE_DIM, concept_seed: int = CONCEPT_SEED,
                          noise: float = 0.3, house_transform: float = 0.6, lighting: float = 0.35,
                          tint: float = 0.25, occlusion: float = 0.25) -> np.ndarray:
    """(N, 36, dim) float32 features of every viewpoint of `house`, in `graph.viewpoints` order."""
    C = concept_vectors(dim, concept_seed)
    rng = np.random.default_rng([int(house.seed), int(dim), int(concept_seed), 7])
    scene, g = house.scene, house.graph
    rooms = {r.id: r for r in scene.rooms}
    objs = scene.objects
    n_obj = len(objs)
    room_ids = [r.id for r in scene.rooms]
    ri = {r: i for i, r in enumerate(room_ids)}
    # items: objects, then per room floor / wall, then ceiling, door, opening
    items = [object_appearance(o, C) for o in objs]
    items += [_unit(C[_CI["floor"]] + C[_CI[house.flooring[r]]]) for r in room_ids]
    items += [_unit(C[_CI["wall"]] + 0.6 * C[_CI[house.wall_colour[r]]]) for r in room_ids]
    items += [C[_CI["ceiling"]], C[_CI["door"]], C[_CI["opening"]]]
    A = np.stack(items)
    i_floor, i_wall = n_obj, n_obj + len(room_ids)
    i_ceil, i_door, i_open = len(items) - 3, len(items) - 2, len(items) - 1

    heads, elevs = view_angles()
    level = np.round(elevs / math.radians(30)).astype(int) + 1
    vps = g.viewpoints
    W = np.zeros((len(vps), N_VIEWS, len(items)))
    R = np.zeros((len(vps), N_VIEWS, len(room_ids)))
    opos = np.array([o.position for o in objs], dtype=float).reshape(-1, 3)
    oext = np.array([max(o.size[0], o.size[1]) for o in objs]).reshape(-1)
    ohgt = np.array([o.size[2] for o in objs]).reshape(-1)
    osal = np.array([OBJECTS[o.type][4] if o.type in OBJECTS else 0.3 for o in objs]).reshape(-1)
    by_room: dict[str, np.ndarray] = {r: np.array([j for j, o in enumerate(objs) if o.room == r], dtype=int)
                                      for r in room_ids}
    portals: dict[str, list] = {r: [] for r in room_ids}
    for d in scene.doors:
        if d.kind != "stairs":
            portals[d.rooms[0]].append((d, d.rooms[1]))
            portals[d.rooms[1]].append((d, d.rooms[0]))
    occ = np.ones((len(vps), n_obj))
    for j, o in enumerate(objs):          # drawn per object, so removing one object changes only its views
        orng = np.random.default_rng([int(house.seed), int(concept_seed), 8, int(o.id[1:])])
        occ[:, j] = np.where(orng.random(len(vps)) < occlusion, orng.uniform(0.1, 0.6, len(vps)), 1.0)

    def see(i: int, p: np.ndarray, idx: np.ndarray, gain: float, lo: float | None = None, hi: float | None = None):
        if idx.size == 0:
            return
        d = opos[idx, :2] - p[None, :2]
        dist = np.maximum(np.linalg.norm(d, axis=1), 0.3)
        phi = np.arctan2(d[:, 0], d[:, 1])
        alpha = np.arctan2(oext[idx] / 2, dist)
        eps = np.arctan2(opos[idx, 2] - p[2], dist)
        beta = np.arctan2(np.maximum(ohgt[idx], 0.3) / 2, dist)
        ang = np.clip((_HALF_VIEW + alpha[None] + _PAD - np.abs(_wrap(phi[None] - heads[:, None]))) / (2 * _PAD), 0, 1)
        el = np.clip((math.radians(30) + beta[None] - np.abs(eps[None] - elevs[:, None])) / math.radians(30), 0, 1)
        w = gain * 1.3 * osal[idx][None] / (1 + (dist[None] / 2.5) ** 2) * ang * el * occ[i, idx][None]
        if lo is not None:
            w = w * (np.abs(_wrap(phi - (lo + hi) / 2)) <= (hi - lo) / 2)[None]
        W[i][:, idx] += w

    for i, vp in enumerate(vps):
        vi = house.info[vp]
        p = g.position(vp)
        own = [r for r in vi.rooms if r in rooms]
        for k, r in enumerate(own):
            share = 1.0 / len(own)
            W[i, level == 0, i_floor + ri[r]] += 0.5 * share
            W[i, level == 1, i_wall + ri[r]] += 0.35 * share
            R[i, :, ri[r]] += share
            see(i, p, by_room[r], 1.0)
        W[i, level == 2, i_ceil] += 0.45
        if vi.kind == "stairs":
            continue
        for r in own:
            for d, other in portals[r]:
                if other in own:
                    continue
                dx, dy = d.position[0] - p[0], d.position[1] - p[1]
                dd = max(math.hypot(dx, dy), 0.3)
                phi, omega = math.atan2(dx, dy), math.atan2(d.width / 2, dd)
                f = np.clip((np.minimum(_HALF_VIEW, _wrap(phi - heads) + omega)
                             - np.maximum(-_HALF_VIEW, _wrap(phi - heads) - omega)) / (2 * _HALF_VIEW), 0, 1)
                f = f * np.array([0.6, 1.0, 0.4])[level]
                W[i, :, i_door if d.kind == "door" else i_open] += 0.6 * f
                R[i, :, ri[other]] += 0.3 * f
                see(i, p, by_room[other], 0.6 if d.kind == "opening" else 0.4, phi - omega, phi + omega)
    G = rng.standard_normal((dim, dim)) / math.sqrt(dim)
    A_house = _unit(A + house_transform * (A @ G))
    light = _unit(rng.standard_normal(dim))
    tints = _unit(rng.standard_normal((len(room_ids), dim)))
    feats = W.reshape(-1, len(items)) @ A_house
    feats += tint * (R.reshape(-1, len(room_ids)) @ tints) + lighting * light[None]
    feats += (noise / math.sqrt(dim)) * rng.standard_normal(feats.shape)
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    return feats.reshape(len(vps), N_VIEWS, dim).astype(np.float32)
