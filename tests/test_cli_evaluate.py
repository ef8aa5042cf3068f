"""`lana-explain evaluate --trajectories` scores any agent's R2R results file like the official evaluator."""
from __future__ import annotations

import json

import pytest

from lana_explain.cli import main

NAV = ["nav_error", "oracle_error", "success_rate", "oracle_success_rate", "spl", "trajectory_length", "ndtw",
       "sdtw", "cls"]


def _results(r2r, transform=lambda e, traj: traj):
    out = []
    for e in r2r.episodes("val_unseen"):
        traj = [[vp, 0.0, 0.0] for vp in e.path]
        out.append({"instr_id": e.instr_id, "trajectory": transform(e, traj)})
    return out


def _run(capsys, r2r_dir, path, split="val_unseen"):
    code = main(["evaluate", "--trajectories", str(path), "--world", f"r2r:{r2r_dir}", "--split", split, "--json"])
    cap = capsys.readouterr()
    return code, (json.loads(cap.out) if code == 0 else cap.err)


def test_reference_trajectories_score_perfectly(r2r, r2r_dir, tmp_path, capsys):
    f = tmp_path / "ref.json"
    f.write_text(json.dumps(_results(r2r)))
    code, out = _run(capsys, r2r_dir, f)
    assert code == 0 and set(NAV) <= set(out) and out["episodes"] == 2349
    assert out["success_rate"] == 1.0 and out["spl"] == pytest.approx(1.0) and out["ndtw"] == pytest.approx(1.0)
    assert out["cls"] == pytest.approx(1.0) and out["nav_error"] == 0.0
    assert out["trajectory_length"] == pytest.approx(9.50, abs=0.01)


def test_staying_at_the_start(r2r, r2r_dir, tmp_path, capsys):
    f = tmp_path / "stay.json"
    f.write_text(json.dumps(_results(r2r, lambda e, t: t[:1])))
    code, out = _run(capsys, r2r_dir, f)
    eps = r2r.episodes("val_unseen")
    expect_sr = sum(r2r.graph(e.scan).distance(e.start, e.goal) < 3.0 for e in eps) / len(eps)
    assert out["success_rate"] == pytest.approx(expect_sr) and out["trajectory_length"] == 0.0


def test_bad_results_are_reported_by_id(r2r, r2r_dir, tmp_path, capsys):
    res = _results(r2r)
    first = res[0]["instr_id"]
    bad = [dict(r) for r in res]
    bad[0] = {"instr_id": first, "trajectory": [bad[0]["trajectory"][0], bad[0]["trajectory"][-1]]}
    f = tmp_path / "jump.json"
    f.write_text(json.dumps(bad))
    code, err = _run(capsys, r2r_dir, f)
    assert code == 2 and f"instr_id {first}: trajectory jumps from" in err
    f.write_text(json.dumps(res[1:]))
    code, err = _run(capsys, r2r_dir, f)
    assert code == 2 and f"no trajectory for instr_id '{first}'" in err
    f.write_text(json.dumps(res + res[:1]))
    code, err = _run(capsys, r2r_dir, f)
    assert code == 2 and f"instr_id '{first}' appears more than once" in err
    f.write_text(json.dumps(res + [{"instr_id": "999999_0", "trajectory": [["x", 0, 0]]}]))
    code, err = _run(capsys, r2r_dir, f)
    assert code == 2 and "instr_id '999999_0' matches no episode" in err
    wrong_start = [dict(r) for r in res]
    wrong_start[0] = {"instr_id": first, "trajectory": res[0]["trajectory"][1:]}
    f.write_text(json.dumps(wrong_start))
    code, err = _run(capsys, r2r_dir, f)
    assert code == 2 and f"instr_id {first}: trajectory starts at" in err
