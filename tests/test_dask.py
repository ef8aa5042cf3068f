"""Batch explanation on a Dask LocalCluster of 2 workers writes the files a single-process run writes."""
from __future__ import annotations

import pytest

from lana_explain.explain import Explainer
from lana_explain.explain.batch import EPISODES_FILE, explain_split, explainer_spec


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


def test_two_workers_write_what_one_process_writes(tmp_path, cluster):
    from lana_explain.agent import load_agent
    from lana_explain.world import load_world

    world = load_world("toy")
    eps = world.episodes("val_unseen")[:6]
    explainers = {"LANA_mt": Explainer(load_agent("mt"), world, attention=False),
                  "LANA_st-follower": Explainer(load_agent("st-follower"), world, speaker=load_agent("st-speaker"),
                                                attention=False)}
    specs = {"LANA_mt": explainer_spec(explainers["LANA_mt"], "mt", "toy"),
             "LANA_st-follower": explainer_spec(explainers["LANA_st-follower"], "st-follower", "toy", "st-speaker")}
    one = explain_split(explainers, eps, tmp_path / "one", batch_size=2, progress=False)
    two = explain_split(explainers, eps, tmp_path / "two", batch_size=2, progress=False, client=cluster, specs=specs,
                        split="val_unseen")
    assert (tmp_path / "two" / EPISODES_FILE).read_bytes() == (tmp_path / "one" / EPISODES_FILE).read_bytes()
    assert two == one and two["episodes"] == 6
    workers = cluster.run(lambda: __import__("lana_explain.explain.batch", fromlist=["x"])._WORKER_EXPLAINERS.__len__())
    assert len(workers) == 2 and sum(workers.values()) >= 2      # both workers built explainers and ran chunks


def test_cli_workers_flag_gives_the_single_process_files(tmp_path, capsys):
    import json

    from lana_explain.cli import main

    args = ["explain", "--agent", "mt", "--split", "val_unseen", "--limit", "3", "--batch-size", "1", "--no-attention",
            "--json"]
    assert main(args + ["--out", str(tmp_path / "one")]) == 0
    one = json.loads(capsys.readouterr().out)
    assert main(args + ["--out", str(tmp_path / "two"), "--workers", "2"]) == 0
    two = json.loads(capsys.readouterr().out)
    assert one == two
    assert (tmp_path / "one" / EPISODES_FILE).read_bytes() == (tmp_path / "two" / EPISODES_FILE).read_bytes()


def test_diagnose_parts_on_two_workers_equal_one_process(tmp_path, cluster):
    """`diagnose_split` with a client: the workers load the agents by name and compute the parts; the
    parts and diagnostics.json equal a single-process run's."""
    import json

    from lana_explain.agent import load_agent
    from lana_explain.diagnose import diagnose_split
    from lana_explain.world import load_world

    world = load_world("toy")
    eps = world.episodes("val_unseen")[:3]
    mt = load_agent("mt")
    agents = {"LANA_mt": (mt, mt)}
    spec = {"world": "toy", "features": None, "split": "val_unseen", "agents": {"LANA_mt": ["mt", "mt"]}}
    sections = ("skill_probes", "skill_success")
    one = diagnose_split(agents, world, eps, tmp_path / "one", sections=sections, progress=False, figures=False)
    two = diagnose_split(agents, world, eps, tmp_path / "two", sections=sections, progress=False, figures=False,
                         client=cluster, spec=spec)
    assert json.dumps(two, sort_keys=True) == json.dumps(one, sort_keys=True)
    names = sorted(p.name for p in (tmp_path / "two").glob("part.*.json"))
    assert names == ["part.skill_probes.LANA_mt.json", "part.skill_probes.random-init.json",
                     "part.skill_success.LANA_mt.json"]
    for n in names:
        assert (tmp_path / "two" / n).read_bytes() == (tmp_path / "one" / n).read_bytes()
