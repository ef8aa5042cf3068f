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
import shutil
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

from ..files import atomic_write_json, read_json
from ..data.episodes import episodes_to_r2r, load_r2r_annotations
from ..errors import WorldError
from .features import FeatureStore, HDF5FeatureStore, write_hdf5_features
from .graph import NavGraph
from .scene import Scene
from .world import World

__all__ = ["load_connectivity", "write_connectivity", "r2r_world", "export_world", "R4R_PREFIX"]

R4R_PREFIX = "r4r_"
_SPLIT_RE = re.compile(r"^R2R_(.+)\.json$")


def _read_json(path: Path, what: str):
    return read_json(path, what, WorldError)


def load_connectivity(path: str | os.PathLike, scan: str | None = None) -> NavGraph:
    """Read `{scan}_connectivity.json` into a NavGraph of the included viewpoints."""
    path = Path(path)
    scan = scan or path.name.replace("_connectivity.json", "")
    data = _read_json(path, f"connectivity file of scan {scan}")
    if not isinstance(data, list) or not data:
        raise WorldError(f"{path}: expected a non-empty list of viewpoint objects")
    n = len(data)
    positions, heights, included = {}, {}, []
    for i, item in enumerate(data):
        if not isinstance(item, dict):
            raise WorldError(f"{path}: entry {i} is not an object")
        for key in ("image_id", "pose", "included", "unobstructed"):
            if key not in item:
                raise WorldError(f"{path}: entry {i} (viewpoint {item.get('image_id', '?')}) has no field {key!r}")
        vp, pose, unob = item["image_id"], item["pose"], item["unobstructed"]
        if not isinstance(pose, list) or len(pose) != 16:
            raise WorldError(f"{path}: viewpoint {vp} field 'pose' must be 16 numbers")
        if not isinstance(unob, list) or len(unob) != n:
            raise WorldError(f"{path}: viewpoint {vp} field 'unobstructed' has {len(unob) if isinstance(unob, list) else 'no'} "
                             f"flags, expected {n}")
        included.append(bool(item["included"]))
        if item["included"]:
            try:
                positions[vp] = (float(pose[3]), float(pose[7]), float(pose[11]))
            except (TypeError, ValueError):
                raise WorldError(f"{path}: viewpoint {vp} field 'pose' holds a non-number") from None
            if "height" in item:
                heights[vp] = float(item["height"])
    edges = []
    for i, item in enumerate(data):
        if not included[i]:
            continue
        for j, flag in enumerate(item["unobstructed"]):
            if flag and included[j] and j != i:
                edges.append((item["image_id"], data[j]["image_id"]))
    return NavGraph(scan, positions, edges, source=str(path), heights=heights)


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


def _scan_list(root: Path) -> list[str]:
    conn = root / "connectivity"
    if not conn.is_dir():
        raise WorldError(f"{root}: no connectivity/ directory (expected connectivity/{{scan}}_connectivity.json)")
    listed = conn / "scans.txt"
    if listed.is_file():
        scans = [s.strip() for s in listed.read_text().split() if s.strip()]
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

    root = Path(root)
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

    def load_regions(scan: str):
        f = region_dir / f"{scan}_regions.json"
        if not f.is_file():
            return None
        data = _read_json(f, f"regions of scan {scan}")
        if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
            raise WorldError(f"{f}: expected an object {{viewpoint: room label}}")
        return data

    def load_scene(scan: str):
        f = scene_dir / f"{scan}_scene.json"
        if not f.is_file():
            return None
        try:
            return Scene.from_dict(_read_json(f, f"scene of scan {scan}"))
        except (KeyError, TypeError) as exc:
            raise WorldError(f"{f}: malformed scene ({exc})") from None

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
                  region_loader=load_regions if region_dir.is_dir() else None,
                  scene_loader=load_scene if scene_dir.is_dir() else None)
    world_ref.append(world)
    return world


def export_world(world: World, out_dir: str | os.PathLike, splits: Sequence[str] | None = None,
                 scans: Iterable[str] | None = None, features: bool = True) -> Path:
    """Write a World (e.g. toy houses) in the R2R layout; readable back by `r2r_world`.

    Written to a temporary sibling directory and renamed at the end: nothing half-written.
    """
    out = Path(out_dir)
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
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=out.name + ".tmp"))
    try:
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
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
