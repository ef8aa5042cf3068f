"""`lana-explain` command line: parse, call the library, print or write. Nothing else lives here."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import LanaExplainError

__all__ = ["main", "build_parser"]


def _world_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", default="toy",
                   help="'toy' (embedded default), 'toy:SEED', or 'r2r:DIR' (a directory laid out like "
                        "../shared/data/r2r)")
    p.add_argument("--features", default=None, help="HDF5 view-feature file for an r2r world")


def cmd_world(args) -> int:
    from .world import load_world, world_stats

    world = load_world(args.world, features=args.features)
    stats = world_stats(world, args.split)
    if args.json:
        print(json.dumps(stats.to_dict()))
    else:
        print(f"world {world.name}, split {args.split}")
        for k, v in stats.to_dict().items():
            print(f"  {k:22s} {v}")
    return 0


def cmd_map(args) -> int:
    from .viz.topdown import draw_topdown
    from .world import load_world

    world = load_world(args.world, features=args.features)
    graph = world.graph(args.scan)
    path = None
    title = args.scan
    if args.episode:
        ep = _find_episode(world, args.episode, args.split, scan=args.scan)
        path = ep.path
        title = f"{args.scan} — {ep.instr_id}"
    fig = draw_topdown(graph, world.scene(args.scan), path=path, title=title)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=args.dpi)
    print(f"wrote {out}")
    return 0


def _find_episode(world, instr_id: str, split: str | None, scan: str | None = None):
    from .errors import DataError

    for s in [split] if split else [s for s in world.splits if not s.startswith("r4r_")]:
        for e in world.episodes(s):
            if e.instr_id == instr_id and (scan is None or e.scan == scan):
                return e
    where = f" in scan {scan}" if scan else ""
    raise DataError(f"world {world.name}: no episode {instr_id!r}{where} (split {split or 'any'})")


def cmd_demo(args) -> int:
    from .viz.topdown import draw_topdown
    from .world import load_world

    world = load_world(args.world)
    ep = world.episodes(args.split)[args.index]
    regions = world.regions(ep.scan)
    print(f"world {world.name} · split {args.split} · episode {ep.instr_id} · scan {ep.scan}")
    print(f"instruction: {ep.instruction}")
    graph = world.graph(ep.scan)
    print(f"path ({len(ep.path)} viewpoints, {graph.path_length(ep.path):.2f} m):")
    for i, vp in enumerate(ep.path):
        room = regions.get(vp) if regions else None
        print(f"  {i}: {vp}" + (f"  ({room})" if room else ""))
    if ep.sub_instructions:
        print("sub-instructions:")
        for s in ep.sub_instructions:
            print(f"  steps {s.start}-{s.end}: {s.text}")
    out = Path(args.out) / f"demo_{ep.instr_id}_map.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    draw_topdown(graph, world.scene(ep.scan), path=ep.path, title=f"{ep.scan} — {ep.instr_id}").savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lana-explain", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("world", help="statistics of a world split")
    _world_arg(p)
    p.add_argument("--split", default="val_unseen")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_world)

    p = sub.add_parser("map", help="top-down map of a scan (rooms, objects, viewpoints, edges, a path)")
    _world_arg(p)
    p.add_argument("--scan", required=True)
    p.add_argument("--episode", default=None, help="instr_id whose reference path to draw")
    p.add_argument("--split", default=None, help="split holding the episode (default: search all)")
    p.add_argument("--out", required=True, help="output image (.png, .pdf, .svg)")
    p.add_argument("--dpi", type=int, default=120)
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("demo", help="the main job on the embedded default world")
    p.add_argument("--world", default="toy")
    p.add_argument("--split", default="val_unseen")
    p.add_argument("--index", type=int, default=0, help="which episode of the split")
    p.add_argument("--out", default="out/demo", help="output directory")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except LanaExplainError as exc:
        print(f"lana-explain {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
