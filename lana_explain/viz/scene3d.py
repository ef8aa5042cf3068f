"""The house in 3D with meshcat: rooms as translucent boxes, doors, stairs and objects, viewpoints as
spheres, navigable edges, the reference path and the agent's trajectory as lines, the agent at step t.
A real R2R scan (no Scene) is its graph in 3D.

    s = scene3d(graph, scene, ep, t=3)      # -> Scene3D
    s.save("episode_3d.html")               # one file, meshcat's viewer inlined: opens with no server
    s                                       # in a notebook: the same page in an iframe (srcdoc)

Drawing goes through a `meshcat.Visualizer`. By default its window is `SceneRecorder`, an in-process
stand-in for meshcat's server that keeps the scene tree the way the server does and writes the same
static page as ``Visualizer.static_html()`` (the viewer's JavaScript inlined, no script fetched from
anywhere); object ids are renumbered so the same episode gives the same file. Pass
``vis=meshcat.Visualizer()`` to draw into a live meshcat server instead.
"""
from __future__ import annotations

import base64
import html as _html
import json
import math
import os
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import ConfigError, DataError
from ..explain.episode import ExplainedEpisode
from ..files import atomic_file
from ..world.graph import NavGraph
from ..world.scene import FLOOR_HEIGHT, Scene
from .style import ROLE, agent_color
from .topdown import room_color

__all__ = ["Scene3D", "SceneRecorder", "scene3d", "external_scripts"]

ROOM_HEIGHT = 2.6


def _hex(color: str) -> int:
    return int(color.lstrip("#"), 16)


class SceneRecorder:
    """A meshcat window that records commands into a scene tree (as meshcat's zmq server does) and
    renders the standalone page; no server, no port, no network."""

    def __init__(self) -> None:
        self.nodes: dict[str, dict] = {}
        self.commands = 0
        self._uuids: dict[str, str] = {}

    def send(self, command) -> None:
        import umsgpack

        data = command.lower()
        self._renumber(data)
        path = data["path"]
        kind = data["type"]
        self.commands += 1
        if kind == "delete":
            for p in [p for p in self.nodes if p == path or p.startswith(path.rstrip("/") + "/")]:
                del self.nodes[p]
            return
        node = self.nodes.setdefault(path, {"object": None, "transform": None, "properties": [], "animation": None})
        blob = umsgpack.packb(data)
        if kind == "set_object":
            node["object"], node["properties"] = blob, []
        elif kind == "set_transform":
            node["transform"] = blob
        elif kind == "set_property":
            node["properties"].append(blob)
        elif kind == "set_animation":
            node["animation"] = blob

    def _renumber(self, x) -> None:
        """Replace meshcat's time-based uuids by a counter (deterministic pages): every "uuid" is numbered
        first, in order, then every reference to one (a geometry, a material, a texture map) follows it."""
        def number(y) -> None:
            if isinstance(y, dict):
                for k, v in y.items():
                    if k == "uuid" and isinstance(v, str):
                        self._uuids.setdefault(v, f"00000000-0000-4000-8000-{len(self._uuids):012d}")
                    else:
                        number(v)
            elif isinstance(y, list):
                for v in y:
                    number(v)

        def replace(y) -> None:
            items = y.items() if isinstance(y, dict) else enumerate(y) if isinstance(y, list) else ()
            for k, v in list(items):
                if isinstance(v, str) and v in self._uuids:
                    y[k] = self._uuids[v]
                else:
                    replace(v)

        number(x)
        replace(x)

    def count(self, prefix: str = "") -> int:
        """Objects in the scene whose path starts with /meshcat/`prefix`."""
        p = "/meshcat/" + prefix.strip("/")
        return sum(1 for k, n in self.nodes.items() if n["object"] is not None and k.startswith(p))

    def get_scene(self, title: str = "lana_explain 3D scene", legend: Sequence[tuple[str, str]] = ()) -> str:
        """The static page; `legend`: (label, colour) pairs shown over the scene, top left."""
        import meshcat

        js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
        cmds = []
        for n in self.nodes.values():
            for blob in ([n["object"]] + n["properties"] + [n["transform"], n["animation"]]):
                if blob is not None:
                    cmds.append('fetch("data:application/octet-binary;base64,%s").then(r => r.arrayBuffer())'
                                '.then(b => viewer.handle_command_bytearray(new Uint8Array(b)));'
                                % base64.b64encode(blob).decode("ascii"))
        return ("<!DOCTYPE html>\n<html>\n<head><meta charset=\"utf-8\"><title>" + _html.escape(title)
                + "</title>\n<style>body{margin:0}#meshcat-pane{width:100vw;height:100vh;overflow:hidden}"
                + _LEGEND_CSS + "</style>"
                "</head>\n<body>\n<div id=\"meshcat-pane\"></div>\n" + legend_html(title, legend)
                + "<script>\n" + js + "\n</script>\n<script>\n"
                "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
                + "\n".join(cmds) + "\n</script>\n</body>\n</html>\n")


_LEGEND_CSS = ("#lana-legend{position:absolute;top:8px;left:8px;z-index:10;background:rgba(255,255,255,.88);"
               "font:12px sans-serif;padding:6px 8px;border-radius:4px;pointer-events:none}"
               "#lana-legend b{display:block;margin-bottom:3px}#lana-legend span{display:inline-block;width:18px;"
               "height:6px;margin-right:6px;vertical-align:middle;border-radius:2px}")


def legend_html(title: str, legend: Sequence[tuple[str, str]]) -> str:
    """The page's legend box: its title and one colour swatch per entry."""
    rows = "".join(f'<div><span style="background:{_html.escape(c)}"></span>{_html.escape(label)}</div>'
                   for label, c in legend)
    return f'<div id="lana-legend"><b>{_html.escape(title)}</b>{rows}</div>\n'


def external_scripts(page: str) -> list[str]:
    """The src of every <script src=...> in an HTML page (a standalone page has none)."""
    return re.findall(r"<script[^>]*\bsrc\s*=\s*[\"']?([^\"'\s>]+)", page, flags=re.I)


class Scene3D:
    """A drawn 3D scene: `vis` (the meshcat Visualizer), `html()`, `save(path)`, notebook display."""

    def __init__(self, vis, title: str, legend: Sequence[tuple[str, str]] = (), steps: int = 0,
                 step: int | None = None) -> None:
        self.vis = vis
        self.title = title
        self.legend = list(legend)
        self.steps, self.step = steps, step
        #: a CSS selector of an ipywidgets slider in the page that holds this scene's iframe: the shown
        #: step follows its value (`follow_slider`)
        self.follow: str | None = None

    def follow_slider(self, slider) -> "Scene3D":
        """Make the page's current step follow `slider` (an ipywidgets IntSlider shown in the same
        notebook): the slider gets a CSS class, and the page, in its iframe, reads the slider's readout
        and switches the `visible` property of the step groups (meshcat's set_property), with no kernel
        round trip and no page rebuilt."""
        cls = f"lana-step-{slider.model_id}"
        slider.add_class(cls)
        self.follow = f".{cls}"
        return self

    def step_script(self) -> str:
        """The page's JavaScript that shows step t: `lanaShowStep(t)`, and the slider follower."""
        if not self.steps:
            return ""
        follow = json.dumps(self.follow)
        return _STEP_JS % (self.steps, self.step, follow)

    @property
    def recorder(self) -> SceneRecorder | None:
        w = self.vis.window
        return w if isinstance(w, SceneRecorder) else None

    def html(self) -> str:
        """The standalone page (meshcat's viewer inlined)."""
        page = self.recorder.get_scene(self.title, self.legend) if self.recorder is not None else self.vis.static_html()
        if self.step is not None:
            page = page.replace("&lt;t&gt;", f'<em id="lana-step" style="font-style:normal">{self.step}</em>', 1)
        return page.replace("</body>", f"<script>\n{self.step_script()}</script>\n</body>", 1) if self.steps else page

    def save(self, path: str | os.PathLike) -> Path:
        """Write the standalone HTML page atomically."""
        path = Path(path)
        with atomic_file(path) as tmp:
            tmp.write_text(self.html(), encoding="utf-8")
        return path

    def _repr_html_(self) -> str:
        doc = self.html().replace("&", "&amp;").replace('"', "&quot;")
        return (f'<div style="height:480px;width:100%;resize:both;overflow:hidden">'
                f'<iframe srcdoc="{doc}" style="width:100%;height:100%;border:none"></iframe></div>')


#: shows step t of the page (`lanaShowStep`), and where the page sits in an iframe of a notebook beside a
#: slider (selector `follow`), shows the slider's value: the step groups' `visible` switched by meshcat's
#: own set_property command. Polls the readout 6 times a second (a readout's text changes fire no event).
_STEP_JS = """(function () {
  var n = %d, shown = %d, follow = %s;
  function show(t) {
    if (!(t >= 0 && t < n) || t === shown) return;
    viewer.handle_command({type: "set_property", path: "/meshcat/steps/" + shown, property: "visible", value: false});
    viewer.handle_command({type: "set_property", path: "/meshcat/steps/" + t, property: "visible", value: true});
    shown = t;
    var label = document.getElementById("lana-step");
    if (label) label.textContent = String(t);
  }
  window.lanaShowStep = show;
  if (follow && window.parent !== window) {
    setInterval(function () {
      try {
        var el = window.parent.document.querySelector(follow);
        var readout = el && el.querySelector(".widget-readout");
        var v = readout ? parseInt(readout.textContent, 10) : NaN;
        if (!isNaN(v)) show(v);
      } catch (e) { /* a parent of another origin: the page stays at its step */ }
    }, 160);
  }
})();
"""


def _line(vis, points: np.ndarray, color: str, width: float = 2.0, segments: bool = False) -> None:
    import meshcat.geometry as g

    geom = g.PointsGeometry(np.asarray(points, np.float32).T)
    mat = g.LineBasicMaterial(color=_hex(color), linewidth=width)
    vis.set_object((g.LineSegments if segments else g.Line)(geom, mat))


#: radius (m) of the reference path's and the trajectories' tubes: a WebGL line is one pixel wide whatever
#: its linewidth, so a route is drawn as cylinders
ROUTE_RADIUS = 0.07
#: the camera frames at least this many metres (a one-step route is not seen from 10 cm)
MIN_CAMERA_SPAN = 6.0


def _tube(vis, points: np.ndarray, color: str, radius: float = ROUTE_RADIUS) -> None:
    """A polyline as one cylinder per segment (`vis[i]`), with a sphere at each joint."""
    import meshcat.geometry as g
    import meshcat.transformations as tf

    mat = g.MeshLambertMaterial(color=_hex(color))
    for i, (p, q) in enumerate(zip(points[:-1], points[1:])):
        d = np.asarray(q, float) - np.asarray(p, float)
        length = float(np.linalg.norm(d))
        if length < 1e-9:
            continue
        node = vis[f"segment{i}"]
        node.set_object(g.Cylinder(length, radius), mat)
        y = np.array([0.0, 1.0, 0.0])             # a meshcat (three.js) cylinder lies along y
        u = d / length
        axis, cos = np.cross(y, u), float(np.dot(y, u))
        if np.linalg.norm(axis) < 1e-9:
            rot = np.eye(4) if cos > 0 else tf.rotation_matrix(math.pi, [1.0, 0.0, 0.0])
        else:
            rot = tf.rotation_matrix(math.acos(max(-1.0, min(1.0, cos))), axis / np.linalg.norm(axis))
        node.set_transform(tf.translation_matrix([float(v) for v in (np.asarray(p) + d / 2)]) @ rot)


def _plane(width: float, height: float):
    """three.js's PlaneGeometry (meshcat has none): one face, facing +z, its texture upright along +y."""
    import meshcat.geometry as g

    class Plane(g.Geometry):
        def lower(self, object_data):
            return {"uuid": self.uuid, "type": "PlaneGeometry", "width": width, "height": height}

    return Plane()


def _label(vis, text: str, xyz, size: float = 2.0) -> None:
    """`text` on a square above `xyz`, read from above (the viewer's canvas text texture on a one-sided
    plane facing up: a box would show the text mirrored through its transparent bottom face too)."""
    import meshcat.geometry as g

    texture = g.GenericTexture({"type": "_text", "text": text, "font_size": 48, "font_face": "sans-serif"})
    vis.set_object(_plane(size, size), g.MeshPhongMaterial(map=texture, transparent=True))
    _at(vis, xyz)


def _at(vis, xyz) -> None:
    import meshcat.transformations as tf

    vis.set_transform(tf.translation_matrix([float(v) for v in xyz]))


def _draw_house(vis, scene: Scene) -> None:
    import meshcat.geometry as g

    for r in scene.rooms:
        w, d = r.x1 - r.x0, r.y1 - r.y0
        z0 = r.floor * FLOOR_HEIGHT
        node = vis["house"][f"floor{r.floor}"]["rooms"][r.id]
        node.set_object(g.Box([w, d, ROOM_HEIGHT]),
                        g.MeshLambertMaterial(color=_hex(room_color(r.type)), opacity=0.18, transparent=True))
        _at(node, ((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2, z0 + ROOM_HEIGHT / 2))
        slab = vis["house"][f"floor{r.floor}"]["floors"][r.id]
        slab.set_object(g.Box([w, d, 0.04]), g.MeshLambertMaterial(color=_hex(room_color(r.type))))
        _at(slab, ((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2, z0 - 0.02))
        _label(vis["labels"]["rooms"][r.id], r.type, ((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2, z0 + ROOM_HEIGHT + 0.05),
               size=min(2.4, max(1.2, min(w, d))))
    for d in scene.doors:
        node = vis["house"]["doors"][d.id]
        if d.kind == "stairs":
            node.set_object(g.Box([1.0, 1.0, FLOOR_HEIGHT]), g.MeshLambertMaterial(color=0x8c8c8c, opacity=0.6))
            _at(node, (d.position[0], d.position[1], d.position[2] + FLOOR_HEIGHT / 2))
        else:
            node.set_object(g.Box([max(d.width, 0.3), max(d.width, 0.3), 2.1]),
                            g.MeshLambertMaterial(color=0x8c510a, opacity=0.35))
            _at(node, (d.position[0], d.position[1], d.position[2] + 1.05))
    for o in scene.objects:
        node = vis["house"]["objects"][o.id]
        node.set_object(g.Box([max(float(s), 0.05) for s in o.size]), g.MeshLambertMaterial(color=0x6a51a3))
        _at(node, o.position)


def _meshcat():
    """meshcat, imported without its pyzmq deprecation warning (its server module loads on import)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
        import meshcat.geometry
        import meshcat.transformations
    return meshcat


def scene3d(graph: NavGraph, scene: Scene | None = None, ep: ExplainedEpisode | None = None, t: int | None = None, *,
            others: Sequence[ExplainedEpisode] = (), vis=None, title: str | None = None) -> Scene3D:
    """Draw the scan (the house where `scene` exists, else the graph alone), its viewpoints (spheres)
    and navigable edges, and with `ep` the reference path, the trajectory (and those of `others`) and
    the agent at step `t` (default: the last step) with its heading. Returns a Scene3D."""
    meshcat = _meshcat()
    g = meshcat.geometry

    if ep is not None and t is not None and not 0 <= t < len(ep.steps):
        raise DataError(f"{ep.instr_id}: no step {t} (the episode has {len(ep.steps)})")
    if vis is None:
        vis = meshcat.Visualizer(window=SceneRecorder())
    elif not isinstance(vis, meshcat.Visualizer):
        raise ConfigError(f"vis must be a meshcat.Visualizer, not {type(vis).__name__}")
    pos = {vp: np.asarray(graph.position(vp), np.float64) for vp in graph.viewpoints}
    if scene is not None:
        _draw_house(vis, scene)
    sphere = g.Sphere(0.12)
    grey = g.MeshLambertMaterial(color=0x424242)
    for vp in graph.viewpoints:
        node = vis["graph"]["viewpoints"][vp]
        node.set_object(sphere, grey)
        _at(node, pos[vp])
    edges = [pos[u] for e in graph.edges() for u in e]
    if edges:
        _line(vis["graph"]["edges"], np.array(edges), "#9e9e9e", 1.0, segments=True)
    if ep is not None:
        for e in (ep, *others):
            missing = [v for v in e.path + e.episode.path if v not in pos]
            if missing:
                raise DataError(f"{e.instr_id}: viewpoint {missing[0]!r} is not in scan {graph.scan}")
        lift = np.array([0.0, 0.0, 0.05])
        _tube(vis["paths"]["reference"], np.array([pos[v] + lift for v in ep.episode.path]), ROLE["reference"],
              1.4 * ROUTE_RADIUS)
        legend = [("reference path", ROLE["reference"])]
        for k, e in enumerate((ep, *others)):
            color = ROLE["agent"] if k == 0 else agent_color(k)
            off = np.array([0.1 * k, 0.1 * k, 0.12 + 0.05 * k])
            _tube(vis["paths"][f"agent{k}"], np.array([pos[v] + off for v in e.path]), color)
            legend.append((f"{e.agent.name}'s trajectory", color))
        current = len(ep.steps) - 1 if t is None else t
        body = g.Sphere(0.25)
        for k, step in enumerate(ep.steps):        # every step drawn once; only the current one visible
            here = pos[step.viewpoint]
            node = vis["steps"][str(k)]
            node["body"].set_object(body, g.MeshLambertMaterial(color=_hex(ROLE["agent"])))
            _at(node["body"], here)
            h = step.heading
            _tube(node["heading"], np.array([here, here + 0.9 * np.array([math.sin(h), math.cos(h), 0.0])]),
                  ROLE["agent"], 0.05)
            node.set_property("visible", k == current)
        goal = vis["paths"]["goal"]
        goal.set_object(g.Sphere(0.2), g.MeshLambertMaterial(color=_hex(ROLE["reference"])))
        _at(goal, pos[ep.episode.path[-1]])
        legend += [("the agent at step <t> (heading)", ROLE["agent"]),
                   ("goal (the reference path's end)", ROLE["reference"])]
    # the camera looks at the routes (the reference and every trajectory) where there are some, else at the house
    framed = [pos[v] for e in ((ep, *others) if ep is not None else ()) for v in e.path + e.episode.path]
    xs = np.array(framed or list(pos.values()))
    centre = (xs.min(0) + xs.max(0)) / 2 if len(xs) else np.zeros(3)
    span = max(float(np.ptp(xs[:, :2], axis=0).max()), MIN_CAMERA_SPAN) if len(xs) else 10.0
    tf = meshcat.transformations
    vis["/Cameras/default"].set_transform(tf.translation_matrix([float(c) for c in centre]))
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.0, 1.1 * span, 0.9 * span])
    name = title or (f"{ep.instr_id} — {ep.agent.name}" if ep is not None else f"scan {graph.scan}")
    legend = legend if ep is not None else []
    legend += [("navigable edges, viewpoints", "#9e9e9e")]
    if scene is not None:
        legend += [(f"room: {t}", room_color(t)) for t in sorted({r.type for r in scene.rooms})]
    return Scene3D(vis, name, legend, steps=len(ep.steps) if ep is not None else 0,
                   step=(len(ep.steps) - 1 if t is None else t) if ep is not None else None)
