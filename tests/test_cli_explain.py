"""explain / tags / faithfulness / reports / demo through the CLI, and batch runs that resume after a crash."""
from __future__ import annotations

import json

import pytest

from lana_explain.cli import main
from lana_explain.explain import Explainer, ExplainedEpisode
from lana_explain.explain.batch import EPISODES_FILE, explain_split, read_episodes


@pytest.fixture(scope="module")
def world():
    from lana_explain.world import load_world

    return load_world("toy")


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_explain_writes_records_and_summary_with_comparison(tmp_path, capsys):
    code, out, _ = run(capsys, "explain", "--agent", "mt", "--compare", "st", "--split", "val_unseen", "--limit", "3",
                       "--batch-size", "2", "--no-attention", "--out", str(tmp_path / "run"), "--json")
    assert code == 0
    summary = json.loads(out)
    lines = (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 6
    for line in lines:
        rec = json.loads(line)
        assert {"instr_id", "scan", "agent", "trajectory", "metrics", "failure_tags", "steps"} <= set(rec)
        for s in rec["steps"]:
            assert {"viewpoint", "heading", "action", "candidates", "report"} <= set(s) and s["report"]["text"]
        ExplainedEpisode.from_dict(rec)
    assert summary["episodes"] == 3 and set(summary["metrics"]) >= {"success_rate", "spl", "ndtw", "nav_error"}
    assert sum(summary["failure_modes"].values()) >= 3
    assert set(summary["agents"]) == {"LANA_mt", "LANA_st-follower"}
    table = summary["comparison"]["table"]
    assert table["LANA_mt"]["episodes"] == table["LANA_st-follower"]["episodes"] == 3
    # the describing side: each agent's speaker on the reference paths, scored as `evaluate` scores them
    from lana_explain.agent import load_agent
    from lana_explain.agent.evaluate import evaluate_describe
    from lana_explain.world import load_world

    world = load_world("toy")
    eps = world.episodes("val_unseen")[:3]
    for name, speaker in (("LANA_mt", "mt"), ("LANA_st-follower", "st-speaker")):
        scores, _ = evaluate_describe(load_agent(speaker), world, eps)
        assert table[name]["bleu_4"] == pytest.approx(scores["bleu_4"]) and 0 < scores["bleu_4"] < 1
        assert table[name]["cider"] == pytest.approx(scores["cider"])
    assert table["LANA_st-follower"]["bleu_4"] != table["LANA_mt"]["bleu_4"]
    from collections import Counter

    recs = [json.loads(x) for x in lines]
    for n in ("LANA_mt", "LANA_st-follower"):           # the tag histograms side by side
        kinds = Counter(t["kind"] for r in recs if r["agent"]["name"] == n for t in r["failure_tags"])
        assert {k: v for k, v in summary["comparison"]["failure_modes"][n].items() if v} == dict(kinds)
    only = summary["comparison"]["solved_by_one_only"]
    solved = {n: {json.loads(x)["instr_id"] for x in lines if json.loads(x)["agent"]["name"] == n
                  and json.loads(x)["metrics"]["success"]} for n in ("LANA_mt", "LANA_st-follower")}
    assert set(only["LANA_mt not LANA_st-follower"]) == solved["LANA_mt"] - solved["LANA_st-follower"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == summary
    # each agent's trajectories in the R2R results format, which `tags` and `evaluate` read
    assert summary["trajectories"] == {"LANA_mt": "trajectories.json",
                                       "LANA_st-follower": "trajectories.LANA_st-follower.json"}
    mt_recs = {r["instr_id"]: r for r in recs if r["agent"]["name"] == "LANA_mt"}
    results = json.loads((tmp_path / "run" / "trajectories.json").read_text())
    assert [r["instr_id"] for r in results] == [e.instr_id for e in eps]
    assert all(r["trajectory"] == mt_recs[r["instr_id"]]["trajectory"] for r in results)
    code, out, _ = run(capsys, "tags", "--trajectories", str(tmp_path / "run" / "trajectories.json"), "--split",
                       "val_unseen", "--json")
    assert code == 0
    tagged = json.loads(out)
    for iid, rec in mt_recs.items():     # the same trajectory tags as the records' (no model tags in a results file)
        model_free = [t["kind"] for t in rec["failure_tags"] if t["kind"] not in ("forced_stop", "hesitation",
                                                                                 "room_confusion", "landmark_neglect")]
        assert [t["kind"] for t in tagged["episodes"][iid]] == model_free
    assert tagged["histogram"]["hesitation"] is None and tagged["histogram"]["success"] is not None
    code, out, _ = run(capsys, "tags", "--trajectories", str(tmp_path / "run" / "trajectories.json"), "--split",
                       "val_unseen")
    assert code == 0 and all(iid in out for iid in mt_recs) and "hesitation         n/a" in out
    code, out, _ = run(capsys, "evaluate", "--trajectories", str(tmp_path / "run" / "trajectories.json"), "--split",
                       "val_unseen", "--json")
    assert code == 2                      # a sample of the split: refused unless asked for
    code, out, _ = run(capsys, "evaluate", "--trajectories", str(tmp_path / "run" / "trajectories.json"), "--split",
                       "val_unseen", "--allow-missing", "--json")
    assert code == 0
    scored = json.loads(out)
    assert scored["success_rate"] == pytest.approx(summary["agents"]["LANA_mt"]["metrics"]["success_rate"])


def test_batch_explain_resumes_to_the_uninterrupted_result(tmp_path, world, monkeypatch):
    from lana_explain.agent import load_agent

    mt = load_agent("mt")
    eps = world.episodes("val_unseen")[:5]
    explainers = {"LANA_mt": Explainer(mt, world, attention=False)}
    full = explain_split(explainers, eps, tmp_path / "full", batch_size=2, progress=False)
    reference = (tmp_path / "full" / EPISODES_FILE).read_bytes()

    calls = {"n": 0}
    real = Explainer.run_batch

    def crashing(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(Explainer, "run_batch", crashing)
    with pytest.raises(KeyboardInterrupt):
        explain_split(explainers, eps, tmp_path / "cut", batch_size=2, progress=False)
    monkeypatch.setattr(Explainer, "run_batch", real)
    assert len(read_episodes(tmp_path / "cut")) == 2
    with open(tmp_path / "cut" / EPISODES_FILE, "ab") as f:      # a write torn by a crash
        f.write(reference.splitlines(True)[2][:100])
    again = explain_split(explainers, eps, tmp_path / "cut", batch_size=2, progress=False)
    assert (tmp_path / "cut" / EPISODES_FILE).read_bytes() == reference
    assert again == full
    explain_split(explainers, eps, tmp_path / "cut", batch_size=2, progress=False)     # a finished run: nothing added
    assert (tmp_path / "cut" / EPISODES_FILE).read_bytes() == reference
    from lana_explain.errors import ConfigError

    with pytest.raises(ConfigError, match="holds a run with other episodes, episodes_sha256"):
        explain_split(explainers, eps[:3], tmp_path / "cut", batch_size=2, progress=False)


def test_tags_on_a_results_file(tmp_path, world, capsys):
    eps = world.episodes("val_unseen")[:3]
    results = [{"instr_id": e.instr_id, "trajectory": [[v, 0.0, 0.0] for v in e.path]} for e in eps[:2]]
    results.append({"instr_id": eps[2].instr_id, "trajectory": [[v, 0.0, 0.0] for v in eps[2].path[:2]]})
    f = tmp_path / "results.json"
    f.write_text(json.dumps(results))
    code, out, _ = run(capsys, "tags", "--trajectories", str(f), "--world", "toy", "--split", "val_unseen", "--json")
    assert code == 0
    d = json.loads(out)
    assert [t["kind"] for t in d["episodes"][eps[0].instr_id]] == ["success"]
    assert [t["kind"] for t in d["episodes"][eps[2].instr_id]] == ["early_stop"]
    assert d["episodes"][eps[2].instr_id][0]["step"] == 1
    assert d["histogram"]["success"] == 2 and d["histogram"]["early_stop"] == 1
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"instr_id": "nope_0", "trajectory": [["v000", 0, 0]]}]))
    code, _, err = run(capsys, "tags", "--trajectories", str(bad), "--world", "toy", "--split", "val_unseen")
    assert code == 2 and "nope_0" in err


def test_tags_on_a_real_r2r_results_file(tmp_path, r2r_dir, capsys):
    """The trajectory-level tags need no model: a results file over real R2R val_unseen paths."""
    from lana_explain.world import r2r_world

    eps = r2r_world(r2r_dir).episodes("val_unseen")[:3]
    results = [{"instr_id": eps[0].instr_id, "trajectory": [[v, 0.0, 0.0] for v in eps[0].path]},
               {"instr_id": eps[1].instr_id, "trajectory": [[v, 0.0, 0.0] for v in eps[1].path[:1]]}]
    f = tmp_path / "results.json"
    f.write_text(json.dumps(results))
    code, out, _ = run(capsys, "tags", "--trajectories", str(f), "--world", f"r2r:{r2r_dir}", "--split", "val_unseen",
                       "--json")
    assert code == 0
    d = json.loads(out)
    assert [t["kind"] for t in d["episodes"][eps[0].instr_id]] == ["success"]
    assert [t["kind"] for t in d["episodes"][eps[1].instr_id]] == ["early_stop"]      # stopped at the start
    assert d["histogram"]["success"] == d["histogram"]["early_stop"] == 1 and len(d["episodes"]) == 2


def test_faithfulness_table_beats_random(capsys):
    code, out, _ = run(capsys, "faithfulness", "--agent", "mt", "--split", "val_unseen", "--limit", "4", "--json")
    assert code == 0
    t = json.loads(out)
    assert set(t) == {"attention", "integrated_gradients", "saliency", "input_x_gradient", "occlusion", "random"}
    for m, v in t.items():
        assert {"aopc", "aligned_mass", "pointing_game"} <= set(v) and v["steps"] > 0
        assert 0 <= v["aligned_mass"] <= 1 and 0 <= v["pointing_game"] <= 1
    assert t["integrated_gradients"]["aopc"] > t["random"]["aopc"]
    assert t["occlusion"]["aopc"] > t["random"]["aopc"]
    curve = t["occlusion"]["deletion_curve"]
    assert len(curve) == 11 and curve[0] >= curve[-1]        # p(target) with 0..10 words removed


def test_faithfulness_over_views_and_the_report_quality_beside_it(capsys):
    """Views deleted by zeroing their features in the order each method ranks them; the report numbers
    printed beside the table are `lana-explain reports`' own (one implementation)."""
    code, out, _ = run(capsys, "faithfulness", "--subject", "views", "--limit", "3", "--k", "6", "--json", "--reports",
                       "--methods", "attention,integrated_gradients,occlusion,random")
    assert code == 0
    t = json.loads(out)
    assert set(t) == {"attention", "integrated_gradients", "occlusion", "random", "reports"}
    for m in ("attention", "integrated_gradients", "occlusion", "random"):
        assert t[m]["aligned_mass"] is None and t[m]["pointing_game"] is None and t[m]["steps"] > 0
        assert len(t[m]["deletion_curve"]) == 7
    assert t["integrated_gradients"]["aopc"] > t["random"]["aopc"] and t["occlusion"]["aopc"] > t["random"]["aopc"]
    code, out, _ = run(capsys, "reports", "--agent", "mt", "--split", "val_unseen", "--limit", "3", "--json")
    assert t["reports"] == json.loads(out)
    code, out, _ = run(capsys, "faithfulness", "--limit", "1", "--methods", "random")
    assert "method (words)" in out and "reports of the same 1 episodes" in out and "true_rate" in out


def test_reports_command_keys_are_summary_jsons_report_truth(tmp_path, capsys):
    """`reports --json` prints the keys of summary.json's report_truth, computed by the same code: on the
    same sampled episodes both give the same numbers."""
    code, out, _ = run(capsys, "reports", "--agent", "mt", "--split", "val_unseen", "--sample", "4", "--seed", "1",
                       "--json")
    assert code == 0
    d = json.loads(out)
    for k in ("true_rate", "claim_precision", "stale_rate", "disfluent_rate", "prefix_bleu_4", "prefix_cider",
              "full_bleu_4", "full_cider", "reports", "own", "reference"):
        assert k in d, k
    assert d["reports"] == d["own"]["reports"] > 0 and d["reference"]["reports"] > 0
    assert 0 <= d["true_rate"] <= 1 and d["scans"] == 4            # 4 drawn from 4 houses
    code, out, _ = run(capsys, "explain", "--agent", "mt", "--split", "val_unseen", "--sample", "4", "--seed", "1",
                       "--no-attention", "--out", str(tmp_path / "run"), "--json")
    summary = json.loads(out)
    rt = summary["agents"]["LANA_mt"]["report_truth"]
    assert summary["report_truth"] == rt
    for k in ("true_rate", "claim_precision", "stale_rate", "disfluent_rate", "reports", "episodes", "scans"):
        assert rt[k] == d[k], k
    recs = [json.loads(x) for x in (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()]
    for r in recs:
        for s in r["steps"]:
            assert s["report"]["constrained"] is None and isinstance(s["report"]["claims"], list)
            for c in s["report"]["claims"]:
                assert set(c) == {"kind", "words", "verdict", "evidence"} and c["verdict"] in ("true", "false",
                                                                                               "unverifiable")
    no_false = [all(c["verdict"] != "false" for c in s["report"]["claims"]) for r in recs for s in r["steps"]]
    assert rt["true_rate"] == pytest.approx(sum(no_false) / len(no_false))


def test_explain_guard_stores_both_texts(tmp_path, capsys, world):
    """On 30060000_1, where the guard changes a report of the LANA_mt shipped 2026-12-20."""
    code, out, _ = run(capsys, "explain", "--agent", "mt", "--split", "val_unseen", "--episodes", "30060000_1",
                       "--guard", "--no-attention", "--out", str(tmp_path / "g"), "--json")
    assert code == 0
    (rec,) = [json.loads(x) for x in (tmp_path / "g" / "episodes.jsonl").read_text().splitlines()]
    own = ExplainedEpisode.from_dict(rec)
    from lana_explain.agent import load_agent

    plain = Explainer(load_agent("mt"), world, attention=False).run(world.episode("val_unseen", "30060000_1"))
    for s, p in zip(own.steps, plain.steps):
        assert s.report.text == p.report.text                      # the model's words, guard or not
        c = s.report.constrained
        assert c is not None and set(c) >= {"text", "words", "changed_words", "claims"}
        assert all(0 <= j < len(c["words"]) for j in c["changed_words"])
    assert any(s.report.constrained["changed_words"] for s in own.steps)
    assert json.loads(out)["report_truth"]["constrained"]["changed_reports"] > 0


def test_episode_choice_by_sample_ids_and_file(tmp_path, world):
    from lana_explain.data.selection import parse_episode_ids, sample_episodes, select_episodes

    eps = world.episodes("val_unseen")
    s = sample_episodes(eps, 30, 0)
    assert len(s) == 30 and len({e.instr_id for e in s}) == 30
    assert sorted({e.scan for e in s}) == sorted({e.scan for e in eps})          # 3 from each of the 10 houses
    assert all(sum(e.scan == x for e in s) == 3 for x in {e.scan for e in eps})
    assert [e.instr_id for e in sample_episodes(eps, 30, 0)] == [e.instr_id for e in s]
    assert [e.instr_id for e in sample_episodes(eps, 30, 1)] != [e.instr_id for e in s]
    f = tmp_path / "ids.txt"
    f.write_text("30060000_0  # the demo's\n30061003_1,30062003_1\n")
    assert parse_episode_ids(f) == ["30060000_0", "30061003_1", "30062003_1"]
    assert [e.instr_id for e in select_episodes(eps, ids=parse_episode_ids("30061003_1,30060000_0"))] == \
        ["30061003_1", "30060000_0"]
    from lana_explain.errors import ConfigError, DataError
    with pytest.raises(DataError, match="no episode 'nope'"):
        select_episodes(eps, ids=["nope"])
    with pytest.raises(ConfigError, match="one way"):
        select_episodes(eps, limit=3, sample=3)


def test_demo_explains_and_writes_its_files(tmp_path, capsys):
    code, out, _ = run(capsys, "demo", "--out", str(tmp_path / "demo"))
    assert code == 0
    assert "route so far, in its own words" in out and "words behind it (IG)" in out and "failure tags:" in out
    (js,) = (tmp_path / "demo").glob("demo_*.json")
    ep = ExplainedEpisode.load(js)
    assert ep.steps and all(s.report.text for s in ep.steps)
    assert list((tmp_path / "demo").glob("demo_*_map.png")) and list((tmp_path / "demo").glob("demo_*_strip.png"))
    (page,) = (tmp_path / "demo").glob("demo_*_3d.html")
    html = page.read_text()
    assert "<script" in html and "http://" not in html.replace("http://www.w3.org", "")   # standalone, nothing fetched
    code, _, err = run(capsys, "demo", "--index", "99999", "--out", str(tmp_path / "demo"))
    assert code == 2 and "--index 99999" in err


def test_a_comparisons_language_scores_use_every_instruction_of_each_path(world):
    """One sampled instruction of a path: its BLEU-4 / CIDEr are against all three of the path's instructions
    (the references of the split), as `evaluate` scores them, not against the one that was sampled."""
    from lana_explain.agent import load_agent
    from lana_explain.agent.evaluate import evaluate_describe
    from lana_explain.explain.batch import describe_scores

    mt = load_agent("mt")
    split = world.episodes("val_unseen")
    one = split[4]
    same_path = [e for e in split if (e.scan, e.path_id) == (one.scan, one.path_id)]
    assert len(same_path) == 3
    got = describe_scores({"mt": Explainer(mt, world)}, [one], references=split)["mt"]
    full, _ = evaluate_describe(mt, world, same_path)
    alone, _ = evaluate_describe(mt, world, [one])
    assert got["references"] == 3 and got["paths"] == 1
    assert got["bleu_4"] == pytest.approx(full["bleu_4"]) and got["cider"] == pytest.approx(full["cider"])
    assert got["bleu_4"] != pytest.approx(alone["bleu_4"])
