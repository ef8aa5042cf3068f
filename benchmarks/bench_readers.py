"""Benchmark: the validating readers on large inputs (issue 10: "a 200 MB annotation file must still load
in seconds"; "every file reader is linear in its input").

Cases (each timed as parse + validate + build, median of --repeat runs):
  annotations_r2r_train   the real R2R_train.json (../shared/data/r2r), when present
  annotations_{MB}mb      a synthetic annotation file of about MB megabytes (R2R_train's entries repeated
                          with fresh path_ids), --sizes 20 200 by default
  connectivity_all_scans  the 90 real connectivity files, when present
  results_1e5_points      a results file with 100 trajectories of 1000 points each

Usage: .venv/bin/python benchmarks/bench_readers.py [--sizes 20 200] [--out benchmarks/results/readers.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
R2R = REPO.parent / "shared" / "data" / "r2r"
sys.path.insert(0, str(REPO))


def _timed(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _synthetic_annotations(path: Path, megabytes: float) -> int:
    base = json.loads((R2R / "R2R_train.json").read_text()) if (R2R / "R2R_train.json").is_file() else [
        {"distance": 9.5, "scan": "17DRP5sb8fy", "path_id": 0, "heading": 4.1,
         "path": [f"{k:032x}" for k in range(6)],
         "instructions": ["Walk out of the bedroom and turn left, then go down the hall and stop at the door."] * 3}]
    unit = len(json.dumps(base).encode())
    copies = max(1, round(megabytes * 1e6 / unit))
    entries = []
    for c in range(copies):
        for k, e in enumerate(base):
            entries.append({**e, "path_id": c * len(base) + k})
    path.write_text(json.dumps(entries))
    return len(entries)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=float, nargs="*", default=[20, 200])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)

    from lana_explain.data.episodes import load_r2r_annotations
    from lana_explain.metrics.results import load_results_file
    from lana_explain.world import load_connectivity

    rows = []
    if (R2R / "R2R_train.json").is_file():
        f = R2R / "R2R_train.json"
        t, eps = _timed(lambda: load_r2r_annotations(f), args.repeat)
        rows.append({"case": "annotations_r2r_train", "mb": round(f.stat().st_size / 1e6, 1),
                     "instructions": len(eps), "seconds": round(t, 3)})
    with tempfile.TemporaryDirectory() as tmp:
        for mb in args.sizes:
            f = Path(tmp) / f"R2R_{int(mb)}mb.json"
            _synthetic_annotations(f, mb)
            t, eps = _timed(lambda: load_r2r_annotations(f), max(1, args.repeat if mb < 100 else 1))
            rows.append({"case": f"annotations_{int(mb)}mb", "mb": round(f.stat().st_size / 1e6, 1),
                         "instructions": len(eps), "seconds": round(t, 3)})
            del eps
            f.unlink()
        f = Path(tmp) / "results.json"
        f.write_text(json.dumps([{"instr_id": f"{i}_0", "trajectory": [[f"vp{k % 50}", 0.5, 0.0] for k in range(1000)]}
                                 for i in range(100)]))
        t, _ = _timed(lambda: load_results_file(f), args.repeat)
        rows.append({"case": "results_1e5_points", "mb": round(f.stat().st_size / 1e6, 1), "seconds": round(t, 3)})
    conn = sorted((R2R / "connectivity").glob("*_connectivity.json")) if (R2R / "connectivity").is_dir() else []
    if conn:
        t, _ = _timed(lambda: [load_connectivity(c) for c in conn], args.repeat)
        rows.append({"case": "connectivity_all_scans", "files": len(conn),
                     "mb": round(sum(c.stat().st_size for c in conn) / 1e6, 1), "seconds": round(t, 3)})
    for r in rows:
        print(json.dumps(r))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"readers": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
