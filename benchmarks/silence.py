"""The longest silence of each command: every byte a command writes to its terminal (stdout and stderr,
progress bars' carriage-return updates included) is timestamped, and the longest gap between two writes
(and before the first) is reported. Target: no gap over 2 s.

    .venv/bin/python benchmarks/silence.py [--out benchmarks/results/silence.json] [--only demo ...]

Each command runs in a fresh process on a pseudo-terminal (so tqdm draws as it does for a user) in a
scratch directory under /tmp, importing the package of the tree this script sits in (PYTHONPATH), not
whatever the virtual environment's editable install points at; each result names its date, commit and
machine. `--only NAME` re-measures those commands and keeps the others' results in the output file.
`train` runs the whole recipe set (pre-training, then mt, st-follower and st-speaker in two processes, as
`train --recipe all` does) on a schedule of a few steps, so that every phase around the steps (the world
and its generated paths, the routes of a 'cider' and a 'truth' stage, quick evaluations, calibration,
saving) is reached within a minute or so.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import pty
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI = str(REPO / ".venv" / "bin" / "lana-explain")

#: name -> arguments (OUT is replaced by a fresh directory)
COMMANDS = {
    "demo": ["demo", "--out", "OUT"],
    "explain --limit 5 --compare st": ["explain", "--agent", "mt", "--compare", "st", "--split", "val_unseen",
                                       "--limit", "5", "--out", "OUT"],
    "reports --sample 10": ["reports", "--agent", "mt", "--split", "val_unseen", "--sample", "10"],
    "faithfulness --limit 2": ["faithfulness", "--agent", "mt", "--split", "val_unseen", "--limit", "2"],
    "figures --batch 8 --faith 2": ["figures", "--out", "OUT", "--batch", "8", "--faith", "2"],
    "train (a 12-step schedule)": ["train", "--recipe", "all", "--out", "OUT", "--augment-paths", "20",
                                   "--stage", "pretrain:3:1:1", "--stage", "finetune:3:1:1",
                                   "--stage", "polish:3:1:0:1.0:constant:cider", "--stage", "truth:3:1:0:1.0:constant:truth"],
}


def longest_silence(argv: list[str], timeout: float = 900) -> dict:
    """Run `argv` on a pty; the gaps between its writes."""
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))   # a 120-column terminal
    t0 = time.monotonic()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    p = subprocess.Popen(argv, stdout=slave, stderr=slave, stdin=subprocess.DEVNULL, cwd=tempfile.gettempdir(), env=env)
    os.close(slave)
    writes, last, first = 0, t0, None
    gap, where, tail, before = 0.0, 0.0, b"", b""
    long_gaps = []                  # every gap over 2 s: when, how long, and what the screen said before it
    while True:
        r, _, _ = select.select([master], [], [], 0.2)
        now = time.monotonic()
        if r:
            try:
                data = os.read(master, 65536)
            except OSError:
                data = b""
            if not data:
                break
            writes += 1
            first = first if first is not None else now - t0
            if now - last > gap:
                gap, where, before = now - last, last - t0, tail
            if now - last > 2.0:
                long_gaps.append({"at_s": round(last - t0, 1), "seconds": round(now - last, 2), "after": _screen(tail)})
            last, tail = now, (tail + data)[-300:]
        elif p.poll() is not None:
            break
        if now - t0 > timeout:
            p.kill()
            break
    p.wait()
    os.close(master)
    return {"seconds": round(time.monotonic() - t0, 1), "first_output_s": round(first or 0.0, 2),
            "longest_silence_s": round(gap, 2), "silence_starts_at_s": round(where, 1), "writes": writes,
            "returncode": p.returncode, "before_longest_silence": _screen(before), "gaps_over_2s": long_gaps[:20],
            "load_average_at_end": [round(x, 2) for x in os.getloadavg()], "last_output": _screen(tail)}


def _screen(data: bytes) -> str:
    """The last line a terminal shows of `data` (a bar's last redraw after its carriage returns)."""
    text = data.decode(errors="replace").replace("\r", "\n").strip()
    return text.splitlines()[-1][-160:] if text else ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "silence.json"))
    ap.add_argument("--only", action="append", choices=sorted(COMMANDS))
    a = ap.parse_args(argv)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    old = json.loads(Path(a.out).read_text()) if a.only and Path(a.out).is_file() else {}
    results = {name: {"date": old.get("date"), "commit": old.get("commit"), "machine": old.get("machine"), **r}
               for name, r in old.get("commands", {}).items() if name in COMMANDS}
    for name in a.only or COMMANDS:
        with tempfile.TemporaryDirectory(prefix="lana_silence_") as tmp:
            args = [x.replace("OUT", str(Path(tmp) / "out")) for x in COMMANDS[name]]
            res = longest_silence([CLI, *args], timeout=3600 if name.startswith("train") else 900)
        results[name] = {"date": time.strftime("%Y-%m-%d"), "commit": commit, "machine": machine, **res}
        print(f"{name:34s} first output {res['first_output_s']:5.2f} s, longest silence {res['longest_silence_s']:5.2f} s "
              f"(at {res['silence_starts_at_s']} s), {res['seconds']} s in all, rc {res['returncode']}", flush=True)
    record = {"date": time.strftime("%Y-%m-%d"), "commit": commit, "machine": machine, "commands": results}
    Path(a.out).write_text(json.dumps(record, indent=1) + "\n")
    return 0 if all(r["longest_silence_s"] <= 2.0 for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
