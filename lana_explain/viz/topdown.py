"""Top-down maps: rooms, doors, objects, viewpoints, navigable edges and paths.

matplotlib's object-oriented API only: functions take an optional `ax`, return the Figure and never
call `plt.show()`. Input is plain data (a NavGraph, an optional Scene, viewpoint lists): no model here.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..world.graph import NavGraph
from ..world.scene import FLOOR_HEIGHT, Scene

__all__ = ["ROOM_COLORS", "room_color", "draw_topdown", "floor_of", "viewpoint_floors"]

ROOM_COLORS = {
    "bedroom": "#c6dbef", "bathroom": "#b3e2cd", "kitchen": "#fdcdac", "dining room": "#f4cae4",
    "living room": "#e6f5c9", "hallway": "#eeeeee", "office": "#fff2ae", "laundry room": "#cbd5e8",
    "closet": "#d9d9d9", "storeroom": "#e5d8bd", "garage": "#cccccc", "stairs": "#bdbdbd",
}


def room_color(kind: str) -> str:
    return ROOM_COLORS.get(kind, "#f0f0f0")


def floor_of(z: float) -> int:
    return int(np.floor(z / FLOOR_HEIGHT + 1e-6))


def viewpoint_floors(graph: NavGraph, scene: Scene | None = None) -> dict[str, int]:
    """Floor index per viewpoint: from the scene's convention, else by clustering heights (gaps > 2 m)."""
    z = {vp: float(graph.position(vp)[2]) for vp in graph.viewpoints}
    if scene is not None:
        return {vp: floor_of(h) for vp, h in z.items()}
    levels, current, last = sorted(set(z.values())), 0, None
    level_of = {}
    for h in levels:
        if last is not None and h - last > 2.0:
            current += 1
        level_of[h] = current
        last = h
    return {vp: level_of[h] for vp, h in z.items()}


def _new_axes(n: int, size: float = 6.0):
    fig = Figure(figsize=(size * n, size), constrained_layout=True)
    axes = [fig.add_subplot(1, n, i + 1) for i in range(n)]
    return fig, axes


def draw_topdown(graph: NavGraph, scene: Scene | None = None, path: Sequence[str] | None = None,
                 trajectory: Sequence[str] | None = None, floor: int | None = None, ax=None,
                 title: str | None = None, label_objects: bool = True, highlight: str | None = None) -> Figure:
    """Draw a scan from above; one panel per floor unless `floor` or `ax` picks one.

    `path` (reference, green) and `trajectory` (agent, orange) are viewpoint lists; `highlight`
    marks one viewpoint (e.g. the agent's current position).
    """
    pos = {vp: graph.position(vp) for vp in graph.viewpoints}
    vp_floor = viewpoint_floors(graph, scene)
    floors = sorted(set(vp_floor.values()) | (set(scene.floors) if scene else set()))
    if floor is not None:
        floors = [floor]
    if ax is not None:
        fig, axes = ax.figure, [ax]
        floors = floors[:1] if floor is None and path is None else (
            [vp_floor[path[0]]] if floor is None else [floor])
    else:
        fig, axes = _new_axes(len(floors))
    for a, fl in zip(axes, floors):
        if scene is not None:
            for r in scene.rooms:
                if r.floor != fl:
                    continue
                a.add_patch(Rectangle((r.x0, r.y0), r.x1 - r.x0, r.y1 - r.y0, facecolor=room_color(r.type),
                                      edgecolor="#555555", lw=1.2, zorder=0))
                a.text((r.x0 + r.x1) / 2, r.y1 - 0.25, r.type, ha="center", va="top", fontsize=7, color="#333333")
            for d in scene.doors:
                if floor_of(d.position[2]) != fl:
                    continue
                a.plot(d.position[0], d.position[1], marker="s" if d.kind != "stairs" else "^", ms=7,
                       color="#8c510a", zorder=2)
            for o in scene.objects:
                if floor_of(o.position[2]) != fl:
                    continue
                a.plot(o.position[0], o.position[1], marker="o", ms=4, color="#6a51a3", zorder=2)
                if label_objects:
                    a.annotate(o.type, (o.position[0], o.position[1]), fontsize=6, color="#54278f",
                               xytext=(2, 2), textcoords="offset points")
        on_floor = {vp for vp in pos if vp_floor[vp] == fl}
        for u, v in graph.edges():
            if u in on_floor or v in on_floor:
                a.plot([pos[u][0], pos[v][0]], [pos[u][1], pos[v][1]], color="#9e9e9e", lw=0.7, zorder=1)
        xs = np.array([pos[v][:2] for v in on_floor]) if on_floor else np.zeros((0, 2))
        if len(xs):
            a.scatter(xs[:, 0], xs[:, 1], s=12, color="#424242", zorder=3)
        for seq, color, lw, lab in ((path, "#1b9e77", 3.0, "reference"), (trajectory, "#d95f02", 2.0, "agent")):
            if not seq:
                continue
            labelled = False
            for u, v in zip(seq[:-1], seq[1:]):
                if u in on_floor or v in on_floor:
                    a.plot([pos[u][0], pos[v][0]], [pos[u][1], pos[v][1]], color=color, lw=lw, zorder=4,
                           alpha=0.9, label=None if labelled else lab)
                    labelled = True
            for vp, marker, size in ((seq[0], "o", 60), (seq[-1], "*", 90)):
                if vp in on_floor:
                    a.scatter([pos[vp][0]], [pos[vp][1]], s=size, marker=marker, color=color, zorder=5,
                              edgecolor="k", label=None if labelled else lab)
                    labelled = True
        if highlight is not None and highlight in pos:
            a.scatter([pos[highlight][0]], [pos[highlight][1]], s=140, facecolor="none", edgecolor="red",
                      lw=2, zorder=6)
        a.set_aspect("equal")
        a.set_xlabel("x (m)")
        a.set_ylabel("y (m)")
        a.set_title((title or graph.scan) + (f" — floor {fl}" if len(floors) > 1 else ""), fontsize=9)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="lower right", fontsize=7)
    return fig
