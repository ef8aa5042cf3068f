"""Top-down maps: rooms, doors, objects, viewpoints, navigable edges and paths.

matplotlib's object-oriented API only: functions take an optional `ax`, return the Figure and never
call `plt.show()`. Input is plain data (a NavGraph, an optional Scene, viewpoint lists, an ExplainedEpisode): no model here.
"""
from __future__ import annotations

import math
import weakref
from typing import Callable, Sequence

import numpy as np
from matplotlib import patheffects
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..errors import DataError
from ..explain.episode import ExplainedEpisode
from ..world.graph import NavGraph
from ..world.scene import FLOOR_HEIGHT, Scene
from .style import ROLE, agent_color, figure_style, styled

__all__ = ["ROOM_COLORS", "room_color", "draw_topdown", "draw_episode_map", "EpisodeMapFrames", "floor_of",
           "viewpoint_floors"]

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
    fig = Figure(figsize=(size * n, size), layout="constrained")
    axes = [fig.add_subplot(1, n, i + 1) for i in range(n)]
    return fig, axes


def _panels(graph: NavGraph, scene: Scene | None, floor: int | None, ax, first: str | None,
            size: float = 6.0, visited: Sequence[str] = ()) -> tuple[Figure, list[tuple[object, int]], dict[str, int]]:
    """(figure, [(axes, floor)], viewpoint -> floor): one panel per floor (per floor of the `visited`
    viewpoints, where given), or the one `ax` with `floor` (default: the floor of viewpoint `first`,
    else the lowest)."""
    vp_floor = viewpoint_floors(graph, scene)
    floors = sorted(set(vp_floor.values()) | (set(scene.floors) if scene else set()))
    if visited:
        floors = sorted({vp_floor[v] for v in visited})
    if floor is not None:
        floors = [floor]
    if ax is not None:
        fl = floor if floor is not None else (vp_floor[first] if first in vp_floor else floors[0])
        return ax.figure, [(ax, fl)], vp_floor
    fig, axes = _new_axes(len(floors), size)
    return fig, list(zip(axes, floors)), vp_floor


def _draw_base(a, fl: int, graph: NavGraph, scene: Scene | None, pos, vp_floor, label_objects: bool) -> set[str]:
    """Rooms, doors, objects (where the scene exists), edges and viewpoints of floor `fl`; returns the
    viewpoints on it."""
    if scene is not None:
        for r in scene.rooms:
            if r.floor != fl:
                continue
            a.add_patch(Rectangle((r.x0, r.y0), r.x1 - r.x0, r.y1 - r.y0, facecolor=room_color(r.type),
                                  edgecolor="#555555", lw=1.0, zorder=0))
            name = a.text((r.x0 + r.x1) / 2, r.y1 - 0.25, r.type, ha="center", va="top", fontsize=6, color="#333333")
            name.set_gid("room-label")
            _ROOM_WIDTH[name] = r.x1 - r.x0
        for d in scene.doors:
            if floor_of(d.position[2]) != fl:
                continue
            a.plot(d.position[0], d.position[1], marker="s" if d.kind != "stairs" else "^", ms=5,
                   color="#8c510a", zorder=2)
        for o in scene.objects:
            if floor_of(o.position[2]) != fl:
                continue
            a.plot(o.position[0], o.position[1], marker="o", ms=3, color="#6a51a3", zorder=2)
            if label_objects:
                a.annotate(o.type, (o.position[0], o.position[1]), fontsize=5, color="#54278f",
                           xytext=(2, 2), textcoords="offset points", gid="object-label")
    on_floor = {vp for vp in pos if vp_floor[vp] == fl}
    edges = [[pos[u][:2], pos[v][:2]] for u, v in graph.edges() if u in on_floor or v in on_floor]
    if edges:                  # one artist for every edge: drawing (and placing a legend) stays fast
        a.add_collection(LineCollection(edges, colors=ROLE["graph"], linewidths=0.6, zorder=1, gid="graph-edges"))
    xs = np.array([pos[v][:2] for v in sorted(on_floor)]) if on_floor else np.zeros((0, 2))
    if len(xs):
        a.scatter(xs[:, 0], xs[:, 1], s=8, color=ROLE["viewpoint"], zorder=3)
    return on_floor


#: sideways shift (m) of a move over an edge the route has already crossed: the k-th repeat lies at
#: +1, -1, +2, -2, ... times this from the first crossing, so a loop's laps are drawn side by side
REPEAT_OFFSET = 0.22


def _repeat_shift(k: int) -> float:
    """The shift, in units of REPEAT_OFFSET, of the k-th repeat of an edge (k = 0: the first crossing)."""
    return 0.0 if k == 0 else (1 + (k - 1) // 2) * (1.0 if k % 2 else -1.0)


def _normal(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    d = q - p
    return np.array([-d[1], d[0]]) / (np.hypot(*d) or 1.0)


def _draw_route(a, seq: Sequence[str], on_floor: set[str], pos, color: str, lw: float, label: str,
                gid: str | None = None, offset: float = 0.0, upto: int | None = None, repeats: bool = False) -> None:
    """A viewpoint sequence as one line per move (gid `{gid}-move-{i}`), start dot and end star; moves
    after `upto` (exclusive) are drawn faint and dashed. `offset` shifts the line sideways (metres);
    with `repeats`, a move over an edge crossed before is shifted further (`REPEAT_OFFSET`) and drawn
    thinner, so the laps of a loop can be told apart."""
    labelled = False
    crossed: dict[tuple[str, str], int] = {}
    for i, (u, v) in enumerate(zip(seq[:-1], seq[1:])):
        edge = (u, v) if u <= v else (v, u)
        k = crossed.get(edge, 0) if repeats else 0
        crossed[edge] = k + 1
        if u not in on_floor and v not in on_floor:
            continue
        p, q = np.asarray(pos[u][:2], float), np.asarray(pos[v][:2], float)
        if offset:
            n = _normal(p, q)
            p, q = p + offset * n, q + offset * n
        if k:                                  # the same side for either direction of the edge
            n = _normal(*(np.asarray(pos[w][:2], float) for w in edge))
            p, q = p + REPEAT_OFFSET * _repeat_shift(k) * n, q + REPEAT_OFFSET * _repeat_shift(k) * n
        future = upto is not None and i >= upto
        (line,) = a.plot([p[0], q[0]], [p[1], q[1]], color=color, lw=lw * (0.7 if k else 1.0), zorder=4,
                         alpha=0.35 if future else 0.9, ls="--" if future else "-", label=None if labelled else label,
                         solid_capstyle="round")
        if gid:
            line.set_gid(f"{gid}-move-{i}")
        labelled = True
    for vp, marker, size in ((seq[0], "o", 40), (seq[-1], "*", 70)):
        if vp in on_floor:
            a.scatter([pos[vp][0]], [pos[vp][1]], s=size, marker=marker, color=color, zorder=5,
                      edgecolor="k", linewidths=0.5, label=None if labelled else label)
            labelled = True


#: room-name Text -> the room's width in metres, for `_fit_room_labels`
_ROOM_WIDTH: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _fit_room_labels(a) -> None:
    """A room's name wider than its room goes one word per line, then to smaller type (down to 4 pt),
    so that neighbouring names do not run into each other (measured at the axes' scale now)."""
    labels = [(t, _ROOM_WIDTH[t]) for t in a.texts if t in _ROOM_WIDTH]
    if not labels:
        return
    a.apply_aspect()
    per_metre = abs(a.transData.transform((1.0, 0.0))[0] - a.transData.transform((0.0, 0.0))[0])
    for t, width in labels:
        room = 0.92 * width * per_metre
        if t.get_window_extent().width > room and " " in t.get_text():
            t.set_text(t.get_text().replace(" ", "\n"))
        while t.get_window_extent().width > room and t.get_fontsize() > 4.0:
            t.set_fontsize(t.get_fontsize() - 0.5)


def _finish(a, title: str, fl: int, several: bool, legend: bool = True) -> None:
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.set_title(title + (f" — floor {fl}" if several else ""))
    if legend and a.get_legend_handles_labels()[0]:
        # below the map, never over it (and no "best" search over every artist at each draw)
        a.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=6, frameon=False)


#: where a point label may go, in points from its point, tried in this order: the eight compass
#: directions (north-east first) at each radius
_SPOTS = [(r * math.cos(math.radians(d)), r * math.sin(math.radians(d)))
          for r in (4.0, 8.0, 13.0, 19.0) for d in (45, 135, -45, -135, 0, 180, 90, -90)]


def _boxes_overlap(box, boxes: np.ndarray, pad: float) -> bool:
    return bool(len(boxes)) and bool(np.any((box[0] < boxes[:, 2] + pad) & (boxes[:, 0] < box[2] + pad)
                                            & (box[1] < boxes[:, 3] + pad) & (boxes[:, 1] < box[3] + pad)))


#: gids of marks drawn where the agent is at step t (labels are placed once for every t: not around these)
_MOVING = ("current", "heading-arrow")


def _place_labels(fig, axes) -> None:
    """Lay the figure out now (its layout engine), fit the room names in their rooms, then put each
    point label (step numbers, then object names) at the first of `_SPOTS` around its point where it
    overlaps no label placed before it (room names included) nor a mark of the route's ends and failures,
    and stays inside the axes. A step number
    with no free spot keeps the spot of least overlap; an object name with none is hidden."""
    engine = fig.get_layout_engine()
    renderer = fig._get_renderer()
    for a in axes:
        for t in a.texts:                         # labels stay inside the axes: the layout need not see them
            if t in _ROOM_WIDTH or t.get_gid() in ("step-label", "object-label"):
                t.set_in_layout(False)
    if engine is not None and hasattr(engine, "execute"):
        engine.execute(fig)
    for a in axes:
        a.autoscale_view()
        _fit_room_labels(a)
        pad = 1.0 * fig.dpi / 72                      # a point of air between labels
        frame = a.bbox
        placed = [t.get_window_extent(renderer).extents for t in a.texts if t in _ROOM_WIDTH]
        for c in a.collections:                   # the marks that do not move with t: route ends, failures
            if isinstance(c, PathCollection) and c.get_zorder() >= 5 and c.get_gid() not in _MOVING:
                r = np.sqrt(np.asarray(c.get_sizes(), float)).max(initial=0.0) / 2 * fig.dpi / 72
                for x, y in a.transData.transform(c.get_offsets()):
                    placed.append((x - r, y - r, x + r, y + r))
        steps = [t for t in a.texts if t.get_gid() == "step-label"]
        objects = [t for t in a.texts if t.get_gid() == "object-label"]
        for t in steps + objects:
            best = None
            for dx, dy in _SPOTS:
                t.set_position((dx, dy))
                t.set_horizontalalignment("left" if dx > 1e-6 else "right" if dx < -1e-6 else "center")
                t.set_verticalalignment("bottom" if dy > 1e-6 else "top" if dy < -1e-6 else "center_baseline")
                box = t.get_window_extent(renderer).extents
                inside = frame.x0 <= box[0] and box[2] <= frame.x1 and frame.y0 <= box[1] and box[3] <= frame.y1
                arr = np.array(placed).reshape(-1, 4)
                if inside and not _boxes_overlap(box, arr, pad):
                    best = None
                    break
                if inside:
                    ix = np.clip(np.minimum(box[2], arr[:, 2]) - np.maximum(box[0], arr[:, 0]), 0, None)
                    iy = np.clip(np.minimum(box[3], arr[:, 3]) - np.maximum(box[1], arr[:, 1]), 0, None)
                    cost = float((ix * iy).sum())
                    if best is None or cost < best[0]:
                        best = (cost, dx, dy, t.get_horizontalalignment(), t.get_verticalalignment())
            else:
                if t.get_gid() == "object-label" or best is None:
                    t.set_visible(t.get_gid() != "object-label")
                    continue
                _, dx, dy, ha, va = best
                t.set_position((dx, dy))
                t.set_horizontalalignment(ha)
                t.set_verticalalignment(va)
            placed.append(t.get_window_extent(renderer).extents)


@styled
def draw_topdown(graph: NavGraph, scene: Scene | None = None, path: Sequence[str] | None = None,
                 trajectory: Sequence[str] | None = None, floor: int | None = None, ax=None,
                 title: str | None = None, label_objects: bool = True, highlight: str | None = None) -> Figure:
    """Draw a scan from above; one panel per floor unless `floor` or `ax` picks one.

    `path` (reference) and `trajectory` (agent) are viewpoint lists; `highlight` marks one viewpoint
    (e.g. the agent's current position). A scan without a Scene (real R2R) is drawn as its graph alone.
    """
    pos = {vp: graph.position(vp) for vp in graph.viewpoints}
    fig, panels, vp_floor = _panels(graph, scene, floor, ax, path[0] if path else None)
    drawn = []
    for a, fl in panels:
        on_floor = _draw_base(a, fl, graph, scene, pos, vp_floor, label_objects)
        drawn.append((a, fl, on_floor))
        for seq, color, lw, lab in ((path, ROLE["reference"], 3.0, "reference"), (trajectory, ROLE["agent"], 2.0, "agent")):
            if seq:
                _draw_route(a, seq, on_floor, pos, color, lw, lab, repeats=lab == "agent")
        if highlight is not None and highlight in on_floor:
            a.scatter([pos[highlight][0]], [pos[highlight][1]], s=140, facecolor="none", edgecolor="red",
                      lw=2, zorder=6)
        _finish(a, title or graph.scan, fl, len(panels) > 1)
    _place_labels(fig, [a for a, _, _ in drawn])
    return fig


def _step_labels(a, traj: Sequence[str], on_floor: set[str], pos, color: str, dy: float = 0.0) -> None:
    """Step numbers at the trajectory's viewpoints ("1,4" where a viewpoint is visited twice)."""
    at: dict[str, list[int]] = {}
    for i, vp in enumerate(traj):
        at.setdefault(vp, []).append(i)
    for vp, idx in at.items():
        if vp in on_floor:
            txt = a.annotate(",".join(str(i) for i in idx), (pos[vp][0], pos[vp][1]), xytext=(4, 4 + dy),
                             textcoords="offset points", fontsize=6, color=color, fontweight="bold", zorder=7,
                             path_effects=[patheffects.withStroke(linewidth=1.8, foreground="white")])
            txt.set_gid("step-label")


def _failure_markers(a, ep: ExplainedEpisode, on_floor: set[str], pos) -> None:
    """Wrong-turn step, loop revisits, overshoot (where the goal area was reached) and the stop position."""
    traj = ep.path
    marks = []
    for tag in ep.failure_tags:
        if tag.kind == "wrong_turn" and tag.steps:
            k = tag.steps[0]
            marks.append((traj[k], "X", 70, f"wrong turn (step {k})", "failure-wrong_turn"))
            nxt = tag.evidence.get("reference_next")
            if nxt in pos and traj[k] in on_floor:
                a.annotate("", xy=pos[nxt][:2], xytext=pos[traj[k]][:2], zorder=6,
                           arrowprops=dict(arrowstyle="->", color=ROLE["reference"], lw=1.0, ls=":"))
        elif tag.kind == "loop":
            for r in tag.evidence.get("revisits", []):
                marks.append((r["viewpoint"], "o", 110, "loop revisit", "failure-loop"))
        elif tag.kind == "overshoot":
            i = tag.evidence.get("reached_at", tag.step)
            marks.append((traj[i], "D", 45, f"near the goal (step {i})", "failure-overshoot"))
    end = traj[-1]
    marks.append((end, "s", 55, "stop" if ep.stopped else "no STOP (budget)", "stop" if ep.stopped else "timeout"))
    seen = set()
    for vp, marker, size, label, gid in marks:
        if vp not in on_floor:
            continue
        hollow = marker == "o"
        sc = a.scatter([pos[vp][0]], [pos[vp][1]], s=size, marker=marker, zorder=8, linewidths=1.2,
                       facecolor="none" if hollow else ROLE["failure"], edgecolor=ROLE["failure"] if hollow else "white",
                       label=None if label in seen else label)
        sc.set_gid(gid)
        seen.add(label)


def _heading_arrow(a, xy, heading: float, color: str, length: float = 0.9) -> None:
    """The agent at `xy` facing `heading` (radians, clockwise from +y)."""
    dx, dy = length * math.sin(heading), length * math.cos(heading)
    arrow = a.annotate("", xy=(xy[0] + dx, xy[1] + dy), xytext=(xy[0], xy[1]), zorder=9,
                       arrowprops=dict(arrowstyle="-|>", color=color, lw=1.6, mutation_scale=9))
    arrow.set_gid("heading-arrow")
    sc = a.scatter([xy[0]], [xy[1]], s=90, facecolor="none", edgecolor=color, lw=1.6, zorder=9)
    sc.set_gid("current")


@styled
def draw_episode_map(ep: ExplainedEpisode, graph: NavGraph, scene: Scene | None = None, t: int | None = None, *,
                     ax=None, floor: int | None = None, others: Sequence[ExplainedEpisode] = (),
                     failures: bool = True, step_numbers: bool = True, others_step_numbers: bool = False,
                     label_objects: bool = False, title: str | None = None, legend: bool = True) -> Figure:
    """Top-down map of an explained episode.

    Rooms, doors and objects (where `scene` exists; real R2R scans: the graph alone), viewpoints,
    navigable edges, the reference path, the agent's trajectory (one line per move, gid
    ``agent0-move-i``) with step numbers, and at step `t` the agent's position and heading (moves from t
    on are drawn dashed). `failures` marks the wrong-turn step, loop revisits, an overshoot and the stop
    position (gids ``failure-wrong_turn``, ``failure-loop``, ``failure-overshoot``, ``stop``/``timeout``).
    `others`: more agents on the same episode, drawn beside the first (``agent1-move-i``, ...; their
    step numbers with `others_step_numbers`).
    One panel per floor the episode touches, or the floor of the position at `t` (else the start) on a
    given `ax` (or `floor`).
    """
    return _episode_map(ep, graph, scene, t, ax=ax, floor=floor, others=others, failures=failures,
                        step_numbers=step_numbers, others_step_numbers=others_step_numbers,
                        label_objects=label_objects, title=title, legend=legend)[0]


def _map_title(ep: ExplainedEpisode, t: int | None, title: str | None, fl: int, several: bool) -> str:
    head = title if title is not None else (f"{ep.instr_id} — {ep.agent.name}" + (f", step {t}" if t is not None else ""))
    return head + (f" — floor {fl}" if several else "")


def _episode_map(ep: ExplainedEpisode, graph: NavGraph, scene: Scene | None, t: int | None, *, ax, floor, others,
                 failures, step_numbers, others_step_numbers, label_objects, title, legend):
    """`draw_episode_map`'s figure, its panels [(axes, floor, viewpoints on it)] and the positions."""
    if t is not None and not 0 <= t < len(ep.steps):
        raise DataError(f"{ep.instr_id}: no step {t} (the episode has {len(ep.steps)})")
    pos = {vp: graph.position(vp) for vp in graph.viewpoints}
    for e in (ep, *others):
        missing = [v for v in e.path + e.episode.path if v not in pos]
        if missing:
            raise DataError(f"{e.instr_id}: viewpoint {missing[0]!r} is not in scan {graph.scan}")
    current = ep.steps[t].viewpoint if t is not None else ep.episode.path[0]
    agents = [ep, *others]
    fig, panels, vp_floor = _panels(graph, scene, floor, ax, current, size=4.0,
                                    visited=[v for e in agents for v in e.path + e.episode.path])
    drawn = []
    for a, fl in panels:
        on_floor = _draw_base(a, fl, graph, scene, pos, vp_floor, label_objects)
        drawn.append((a, fl, on_floor))
        _draw_route(a, ep.episode.path, on_floor, pos, ROLE["reference"], 3.2, "reference", gid="reference")
        for k, e in enumerate(agents):
            color = ROLE["agent"] if k == 0 else agent_color(k)
            _draw_route(a, e.path, on_floor, pos, color, 1.6, e.agent.name, gid=f"agent{k}",
                        offset=0.12 * k, upto=t if k == 0 else None, repeats=True)
            if step_numbers and (k == 0 or others_step_numbers):
                _step_labels(a, e.path, on_floor, pos, color, dy=-10 * k)
        if failures:
            _failure_markers(a, ep, on_floor, pos)
        if t is not None and current in on_floor:
            _heading_arrow(a, pos[current][:2], ep.steps[t].heading, ROLE["agent"])
        _finish(a, _map_title(ep, t, title, fl, False), fl, len(panels) > 1, legend)
    _place_labels(fig, [a for a, _, _ in drawn])
    return fig, drawn, pos


class EpisodeMapFrames:
    """`draw_episode_map(ep, graph, scene, t)` as PNG for every step t of one episode, fast: the figure is
    built and laid out once, what lies under the routes (rooms, doors, objects, edges, viewpoints) is
    rendered once, and each frame draws over it only the routes, marks and labels, with the agent's moves
    dashed from t on, its position and heading at t, and the title of step t (Agg blitting). A frame looks
    as the figure drawn for t does (tests/test_viz.py compares their pixels)."""

    #: artists at or above this z-order are drawn at every frame (the routes are at 4)
    DYNAMIC_ZORDER = 4

    def __init__(self, ep: ExplainedEpisode, graph: NavGraph, scene: Scene | None = None, *, failures: bool = True,
                 dpi: int = 90, step_numbers: bool = True, title: Callable[[int], str] | None = None) -> None:
        """`step_numbers` and `title` (step t -> the title, default the map's own) as `draw_episode_map`'s."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        last = len(ep.steps) - 1
        with figure_style():
            self.fig, self.panels, self.pos = _episode_map(         # at the last step: the legend's line is solid
                ep, graph, scene, last, ax=None, floor=None, others=(), failures=failures, step_numbers=step_numbers,
                others_step_numbers=False, label_objects=False, title=title(last) if title else None, legend=True)
        self.ep, self.dpi, self.title = ep, dpi, title
        self.fig.set_dpi(dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self._background = None

    def _dynamic(self, a) -> list:
        from matplotlib.legend import Legend

        arts = [c for c in a.get_children() if c.get_zorder() >= self.DYNAMIC_ZORDER and c.get_visible()
                and not isinstance(c, Legend)]           # the legend, below the map, is part of the background
        return sorted(arts + [a.title], key=lambda c: c.get_zorder())

    def _set_step(self, t: int) -> None:
        several = len(self.panels) > 1
        current = self.ep.steps[t].viewpoint
        for a, fl, on_floor in self.panels:
            for c in list(a.get_children()):
                gid = c.get_gid() or ""
                if gid in ("current", "heading-arrow"):
                    c.remove()
                elif gid.startswith("agent0-move-"):
                    future = int(gid.rsplit("-", 1)[1]) >= t
                    c.set_alpha(0.35 if future else 0.9)
                    c.set_linestyle("--" if future else "-")
            if current in on_floor:
                _heading_arrow(a, self.pos[current][:2], self.ep.steps[t].heading, ROLE["agent"])
            a.set_title(_map_title(self.ep, t, self.title(t) if self.title else None, fl, several))

    def png(self, t: int) -> bytes:
        """Frame t as PNG bytes (no metadata)."""
        import io

        from PIL import Image

        if not 0 <= t < len(self.ep.steps):
            raise DataError(f"{self.ep.instr_id}: no step {t} (the episode has {len(self.ep.steps)})")
        with figure_style():
            self._set_step(t)
            if self._background is None:         # everything under the routes, rendered once
                self.canvas.draw()               # laid out with every artist, then the layout is kept
                self.fig.set_layout_engine("none")
                hidden = [c for a, _, _ in self.panels for c in self._dynamic(a)]
                for c in hidden:
                    c.set_visible(False)
                self.canvas.draw()
                self._background = self.canvas.copy_from_bbox(self.fig.bbox)
                for c in hidden:
                    c.set_visible(True)
            self.canvas.restore_region(self._background)
            renderer = self.canvas.get_renderer()
            for a, _, _ in self.panels:
                for c in self._dynamic(a):
                    c.draw(renderer)
        buf = io.BytesIO()                       # RGB at zlib level 1: a third of the time of level 6 on RGBA
        Image.fromarray(np.asarray(self.canvas.buffer_rgba())[..., :3]).save(buf, format="png", compress_level=1)
        return buf.getvalue()
