"""Real R2R / Matterport3D files: read and write the public formats.

Directory layout (as `../shared/data/r2r`):

    R2R_{split}.json                    annotations, one entry per path with 3 instructions
    R4R_{split}.json                    optional R4R annotations (else built by joining R2R paths)
    connectivity/{scan}_connectivity.json   navigation graph per scan (connectivity/scans.txt optional)
    features.hdf5 | features/*.hdf5     optional view features, datasets "{scan}_{viewpoint}" (36, D)
    regions/{scan}_regions.json         optional room label per viewpoint {viewpoint: label}
    scenes/{scan}_scene.json            optional geometry (toy houses exported to this layout)

Connectivity: one object per viewpoint with `image_id`, `pose` (4x4 row-major; position =
pose[3], pose[7], pose[11]), `included`, `unobstructed` (navigable flags, one per entry), `visible`,
`height`. Only included viewpoints and edges between included viewpoints are kept.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..schema import describe_type
from ..files import as_path, atomic_dir, atomic_write_json, read_json, read_text
from ..data.episodes import episodes_to_r2r, load_r2r_annotations
from ..errors import WorldError
from .features import FeatureStore, HDF5FeatureStore, write_hdf5_features
from .graph import NavGraph
from .scene import Scene
from .world import World

__all__ = ["load_connectivity", "load_regions", "load_scene", "write_connectivity", "r2r_world", "export_world",
           "R4R_PREFIX"]

R4R_PREFIX = "r4r_"
_SPLIT_RE = re.compile(r"^R2R_(.+)\.json$")


def _read_json(path: Path, what: str):
    return read_json(path, what, WorldError)


def load_connectivity(path: str | os.PathLike, scan: str | None = None) -> NavGraph:
    """Read `{scan}_connectivity.json` into a NavGraph of the included viewpoints.

    Validated first as a whole (`schema.CONNECTIVITY`: flags are JSON booleans, poses 16 finite numbers,
    heights finite), then: one `unobstructed` flag per entry, each `image_id` once, at least one
    included viewpoint, symmetric flags among the included ones (the graph is undirected). Errors name
    the file, the entry, the viewpoint and the field.
    """
    from ..schema import CONNECTIVITY, validate

    path = as_path(path, "connectivity file", WorldError)
    scan = scan or path.name.replace("_connectivity.json", "")
    data = _read_json(path, f"connectivity file of scan {scan}")
    if not isinstance(data, list) or not data:
        raise WorldError(f"{path}: expected a non-empty list of viewpoint objects")

    def label(i) -> str:
        item = data[i] if isinstance(i, int) and 0 <= i < len(data) else None
        if isinstance(item, dict) and isinstance(item.get("image_id"), str):
            return f"entry {i}, viewpoint {item['image_id']}"
        return f"entry {i}"

    entries = validate(CONNECTIVITY, data, str(path), WorldError, label)
    n = len(entries)
    first_entry: dict[str, int] = {}
    for i, item in enumerate(entries):
        vp = item["image_id"]
        if len(item["unobstructed"]) != n:
            raise WorldError(f"{path}: {label(i)} field 'unobstructed' has {len(item['unobstructed'])} "
                             f"flags, expected {n}")
        if "visible" in item and len(item["visible"]) != n:
            raise WorldError(f"{path}: {label(i)} field 'visible' has {len(item['visible'])} flags, expected {n}")
        j = first_entry.setdefault(vp, i)
        if j != i:
            raise WorldError(f"{path}: viewpoint {vp} is listed twice (entries {j} and {i}): "
                             "field 'image_id' must be unique")
    included = [item["included"] for item in entries]
    if not any(included):
        raise WorldError(f"{path}: no viewpoint of scan {scan} is included (every 'included' is false)")
    positions = {it["image_id"]: (it["pose"][3], it["pose"][7], it["pose"][11]) for it in entries if it["included"]}
    heights = {it["image_id"]: it["height"] for it in entries if it["included"] and "height" in it}
    keep = np.flatnonzero(included)
    flags = np.array([entries[i]["unobstructed"] for i in keep], dtype=bool)[:, keep]
    np.fill_diagonal(flags, False)
    odd = np.argwhere(flags != flags.T)
    if len(odd):  # the graph is undirected: a one-sided flag would silently become a two-way edge
        a, b = (entries[keep[k]]["image_id"] for k in odd[0])
        raise WorldError(f"{path}: viewpoint {a} field 'unobstructed' marks {b} navigable but viewpoint {b} "
                         f"does not mark {a}: the flags must be symmetric")
    ids = [entries[i]["image_id"] for i in keep]
    edges = [(ids[i], ids[j]) for i, j in np.argwhere(np.triu(flags))]
    return NavGraph(scan, positions, edges, source=str(path), heights=heights)


def load_regions(path: str | os.PathLike, scan: str | None = None) -> dict[str, str]:
    """Read `{scan}_regions.json`: an object {viewpoint id: room label}."""
    from ..schema import REGIONS, validate

    path = as_path(path, "regions file", WorldError)
    scan = scan or path.name.replace("_regions.json", "")
    data = _read_json(path, f"regions of scan {scan}")
    if not isinstance(data, dict):
        raise WorldError(f"{path}: expected an object {{viewpoint: room label}}, found {describe_type(data)}")
    return validate(REGIONS, data, str(path), WorldError, lambda vp: f"viewpoint {vp} room label")


def write_connectivity(path: str | os.PathLike, graph: NavGraph) -> Path:
    """Write a NavGraph in the Matterport3D connectivity format (identity rotation in `pose`)."""
    ids = graph.viewpoints
    index = {vp: i for i, vp in enumerate(ids)}
    out = []
    for vp in ids:
        x, y, z = (float(v) for v in graph.position(vp))
        flags = [False] * len(ids)
        for nb in graph.neighbors(vp):
            flags[index[nb]] = True
        out.append({"image_id": vp, "pose": [1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1],
                    "included": True, "visible": flags, "unobstructed": flags,
                    "height": graph.heights.get(vp, 1.5)})
    return atomic_write_json(path, out)


def load_scene(path: str | os.PathLike, scan: str | None = None) -> Scene:
    """Read `{scan}_scene.json` (rooms, doors, objects; see `Scene.to_dict`)."""
    path = as_path(path, "scene file", WorldError)
    scan = scan or path.name.replace("_scene.json", "")
    data = _read_json(path, f"scene of scan {scan}")
    if not isinstance(data, dict):
        raise WorldError(f"{path}: expected a scene object, found {describe_type(data)}")
    from ..schema import SCENE, validate

    data = validate(SCENE, data, str(path), WorldError)
    if data["scan"] != scan:
        raise WorldError(f"{path}: field 'scan' is {data['scan']!r}, but the file is the scene of scan {scan!r}")
    try:
        return Scene.from_dict(data)
    except WorldError as exc:
        raise WorldError(f"{path}: {exc}") from None


def _scan_list(root: Path) -> list[str]:
    conn = root / "connectivity"
    if not conn.is_dir():
        raise WorldError(f"{root}: no connectivity/ directory (expected connectivity/{{scan}}_connectivity.json)")
    listed = conn / "scans.txt"
    if listed.is_file():
        from ..schema import SCAN_ID_PATTERN

        scans = read_text(listed, "scan list", WorldError).split()
        pattern = re.compile(SCAN_ID_PATTERN)
        seen: set[str] = set()
        for k, s in enumerate(scans):
            if not pattern.match(s):
                raise WorldError(f"{listed}: scan {k + 1} {s!r} is not a scan id "
                                 "(letters, digits, '_', '-', '.'; no path separators)")
            if s in seen:
                raise WorldError(f"{listed}: scan {s} is listed twice")
            seen.add(s)
    else:
        scans = sorted(p.name[: -len("_connectivity.json")] for p in conn.glob("*_connectivity.json"))
    if not scans:
        raise WorldError(f"{conn}: no scans found")
    return scans


def _find_features(root: Path) -> Path | None:
    if (root / "features.hdf5").is_file():
        return root / "features.hdf5"
    found = sorted((root / "features").glob("*.hdf5")) if (root / "features").is_dir() else []
    return found[0] if found else None


def r2r_world(root: str | os.PathLike, features: str | os.PathLike | FeatureStore | None = None,
              name: str | None = None) -> World:
    """A World over an R2R-layout directory; graphs and splits load lazily on first use.

    Splits: every `R2R_{split}.json` gives `split`; `R4R_{split}.json` gives `r4r_{split}`, else
    `r4r_{split}` is built from the R2R split by joining paths (Jain et al. 2019).
    """
    from ..data.r4r import build_r4r

    root = as_path(root, "R2R directory", WorldError)
    if not root.is_dir():
        raise WorldError(f"{root}: R2R directory not found")
    scans = _scan_list(root)
    conn = root / "connectivity"

    def load_graph(scan: str) -> NavGraph:
        f = conn / f"{scan}_connectivity.json"
        if not f.is_file():
            raise WorldError(f"{f}: connectivity file of scan {scan} not found")
        return load_connectivity(f, scan)

    region_dir, scene_dir = root / "regions", root / "scenes"

    def regions_of(scan: str):
        f = region_dir / f"{scan}_regions.json"
        if not f.is_file():
            return None
        return load_regions(f, scan)

    def scene_of(scan: str):
        f = scene_dir / f"{scan}_scene.json"
        return load_scene(f, scan) if f.is_file() else None

    world_ref: list[World] = []
    splits = {}
    for f in sorted(root.glob("R2R_*.json")):
        m = _SPLIT_RE.match(f.name)
        if not m:
            continue
        split = m.group(1)
        splits[split] = (lambda f=f: load_r2r_annotations(f))
        r4r_file = root / f"R4R_{split}.json"
        if r4r_file.is_file():
            splits[R4R_PREFIX + split] = (lambda f=r4r_file: load_r2r_annotations(f))
        else:
            splits[R4R_PREFIX + split] = (lambda s=split: build_r4r(world_ref[0].episodes(s), world_ref[0].graph))
    if isinstance(features, FeatureStore) or features is None:
        store = features
        if store is None:
            found = _find_features(root)
            store = HDF5FeatureStore(found) if found else None
    else:
        store = HDF5FeatureStore(features)
    world = World(name or f"r2r:{root}", scans, load_graph, splits, features=store,
                  region_loader=regions_of if region_dir.is_dir() else None,
                  scene_loader=scene_of if scene_dir.is_dir() else None)
    world_ref.append(world)
    return world


def export_world(world: World, out_dir: str | os.PathLike, splits: Sequence[str] | None = None,
                 scans: Iterable[str] | None = None, features: bool = True) -> Path:
    """Write a World (e.g. toy houses) in the R2R layout; readable back by `r2r_world`.

    Written to a temporary sibling directory and renamed at the end: nothing half-written.
    """
    out = as_path(out_dir, "export directory", WorldError)
    if out.exists() and any(out.iterdir()):
        raise WorldError(f"{out}: export directory exists and is not empty")
    splits = [s for s in (splits or world.splits) if not s.startswith(R4R_PREFIX)]
    if scans is None:
        scan_set: set[str] = set()
        for s in splits:
            scan_set.update(world.split_scans(s))
        scans = sorted(scan_set)
    scans = list(scans)
    for s in scans:
        world.graph(s)  # raises UnknownScanError early
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_dir(out) as tmp:   # the user's umask, removed on failure
        (tmp / "connectivity").mkdir()
        for s in scans:
            write_connectivity(tmp / "connectivity" / f"{s}_connectivity.json", world.graph(s))
        (tmp / "connectivity" / "scans.txt").write_text("\n".join(scans) + "\n")
        keep = set(scans)
        for split in splits:
            eps = [e for e in world.episodes(split) if e.scan in keep]
            atomic_write_json(tmp / f"R2R_{split}.json", episodes_to_r2r(eps))
        regions = {s: world.regions(s) for s in scans}
        if any(r is not None for r in regions.values()):
            for s, r in regions.items():
                if r is not None:
                    atomic_write_json(tmp / "regions" / f"{s}_regions.json", r)
        scenes = {s: world.scene(s) for s in scans}
        if any(sc is not None for sc in scenes.values()):
            for s, sc in scenes.items():
                if sc is not None:
                    atomic_write_json(tmp / "scenes" / f"{s}_scene.json", sc.to_dict())
        if features and world.features is not None:
            write_hdf5_features(tmp / "features.hdf5",
                                ((s, vp, world.features.get(s, vp)) for s in scans for vp in world.graph(s).viewpoints))
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    return out
