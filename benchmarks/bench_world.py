"""Benchmark: time and peak memory to load the world.

Cases, each in a fresh subprocess so that its peak RSS is its own:
  r2r_all_scans   load all 90 real Matterport3D graphs (../shared/data/r2r) with all-pairs shortest paths
  r2r_networkx    the same with networkx all_pairs_dijkstra (the common hand-written baseline), for a ratio
  toy_splits      generate every toy split (houses, graphs, episodes) from seed 0
  toy_features    ... and compute the view features of every toy house

Usage: .venv/bin/python benchmarks/bench_world.py [--out benchmarks/results/world.json]
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
R2R = REPO.parent / "shared" / "data" / "r2r"


def _case(name: str) -> dict:
    t0 = time.perf_counter()
    if name in ("r2r_all_scans", "r2r_networkx"):
        from lana_explain.world import r2r_world

        w = r2r_world(R2R)
        n = 0
        for s in w.scans:
            g = w.graph(s)
            if name == "r2r_all_scans":
                g.compute_shortest_paths()
            else:
                import networkx as nx

                dict(nx.all_pairs_dijkstra(g.to_networkx(), weight="weight"))
            n += len(g)
        info = {"scans": len(w.scans), "viewpoints": n}
    else:
        from lana_explain.world import toy_world

        w = toy_world(0)
        n_eps = sum(len(w.episodes(s)) for s in w.splits if not s.startswith("r4r_"))
        n_vp = 0
        scans = sorted({s for sp in w.splits if not sp.startswith("r4r_") for s in w.split_scans(sp)})
        for s in scans:
            g = w.graph(s)
            n_vp += len(g)
            if name == "toy_features":
                for vp in g.viewpoints:
                    w.features.get(s, vp)
        info = {"scans": len(scans), "viewpoints": n_vp, "instructions": n_eps}
    info["seconds"] = round(time.perf_counter() - t0, 3)
    info["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return info


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "world.json"))
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(_case(args.case)))
        return
    base = subprocess.run([sys.executable, "-c", "import lana_explain.world, resource;"
                           "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"],
                          capture_output=True, text=True, check=True)
    results = {"import_only_peak_rss_mb": round(float(base.stdout), 1)}
    for name in ("r2r_all_scans", "r2r_networkx", "toy_splits", "toy_features"):
        out = subprocess.run([sys.executable, __file__, "--case", name], capture_output=True, text=True)
        if out.returncode != 0:
            raise SystemExit(f"case {name} failed:\n{out.stderr}")
        results[name] = json.loads(out.stdout.strip().splitlines()[-1])
        print(name, results[name], flush=True)
    results["ratio_networkx_over_ours_seconds"] = round(
        results["r2r_networkx"]["seconds"] / results["r2r_all_scans"]["seconds"], 2)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
