"""Ship a truth-stage pilot (`benchmarks/truth_stage_pilot.py --out DIR`) as the packaged LANA_mt.

    .venv/bin/python benchmarks/ship_pilot.py DIR/mt/final --label "LANA_mt as shipped at COMMIT" [--via EARLIER/mt/final]

A truth stage updates D^l and F^l alone, so the pilot's follower must be bit for bit the shipped one: the
sha256 of every tensor outside `SPEAKER_MODULES` is computed on both and the script refuses to ship where they
differ. The shipped agent's metadata keeps, from the agent it replaces:
- ``hesitation`` (the follower's thresholds, measured on all of val_seen; the pilot re-measures them on its
  200-episode evaluation subset only, and the follower has not changed);
- ``stage_settings`` of the earlier stages (a pilot records only its own; `--via` names the pilots between);
and ``continued_from`` names the replaced agent (its digest, steps and a label) with the follower's hash. Then run
`bash benchmarks/shipped_agents.sh` to re-measure everything that depends on the agent.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FILES = ("config.json", "metadata.json", "model.safetensors", "vocab.json")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pilot", type=Path, help="the pilot's final agent directory (DIR/mt/final)")
    p.add_argument("--label", required=True, help="how continued_from names the agent replaced")
    p.add_argument("--via", type=Path, action="append", default=[],
                   help="a pilot the pilot continued (its final agent directory), in order: its stage settings are kept")
    a = p.parse_args(argv)
    shipped = ROOT / "lana_explain" / "agents" / "mt"
    missing = [f for f in FILES if not (a.pilot / f).is_file()]
    if missing:
        raise SystemExit(f"{a.pilot}: missing file {missing[0]}")
    old, new = json.loads((shipped / "metadata.json").read_text()), json.loads((a.pilot / "metadata.json").read_text())
    from lana_explain.agent.self_critical import follower_sha256

    before, after = follower_sha256(shipped / "model.safetensors"), follower_sha256(a.pilot / "model.safetensors")
    if before != after:
        raise SystemExit(f"{a.pilot}: its follower differs from the shipped one (sha256 {after} != {before})")
    from lana_explain.agent import load_agent
    from lana_explain.model.checkpoint import load_checkpoint

    current = load_agent("mt")
    n = len(old["train_config"]["stages"])
    if new["train_config"]["stages"][:n] != old["train_config"]["stages"]:
        raise SystemExit(f"{a.pilot}: its stages do not extend the shipped LANA_mt's")
    settings = dict(old.get("stage_settings", {}))
    for d in (*a.via, a.pilot):
        settings.update(json.loads((d / "metadata.json").read_text()).get("stage_settings", {}))
    new["hesitation"] = old["hesitation"]
    new["stage_settings"] = settings
    new["continued_from"] = {"digest": current.digest, "path": f"lana_explain/agents/mt ({a.label})",
                             "training_steps": old["training_steps"], "follower_sha256": after}
    tmp, backup = shipped.with_name("mt.tmp"), shipped.with_name("mt.old")
    for d in (tmp, backup):
        if d.exists():
            shutil.rmtree(d)
    try:
        tmp.mkdir()
        for f in FILES:
            if f != "metadata.json":
                shutil.copy2(a.pilot / f, tmp / f)
        (tmp / "metadata.json").write_text(json.dumps(new, indent=2) + "\n")
        load_checkpoint(tmp)                 # refuses what would not load, before anything is replaced
        shipped.rename(backup)
        try:
            tmp.rename(shipped)
        except BaseException:
            backup.rename(shipped)
            raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    shutil.rmtree(backup)
    print(f"shipped {a.pilot} as {shipped} (follower sha256 {after[:12]}, {new['training_steps']} steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
