"""The README's two set-up commands are the ones CI runs and the package provides."""
from __future__ import annotations

import re

from conftest import REPO


def _readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    block = re.search(r"## Set-up: two commands\n(.*?)\n## ", text, re.S).group(1)
    return re.findall(r"```bash\n(.+?)\n```", block)


def test_readme_has_exactly_two_setup_commands():
    cmds = _readme_commands()
    assert len(cmds) == 2
    assert cmds[0].endswith(".venv/bin/lana-explain demo")
    assert cmds[1].endswith(".venv/bin/python -m pytest -q -n 2 --dist loadfile --durations=10")   # two workers
    for c in cmds:
        assert "pip install -q -r environment.txt " in c and "python3 -m venv .venv" in c
    assert "environment-test.txt" not in cmds[0] and "[test]" not in cmds[0]          # the demo needs no test tools
    assert '-r environment-test.txt -e ".[test]"' in cmds[1]


def test_ci_runs_the_readme_test_command_verbatim():
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert _readme_commands()[1] in ci


def test_torch_is_pinned_exactly_and_the_test_tools_are_apart():
    import tomllib

    env = (REPO / "environment.txt").read_text().splitlines()
    assert "torch==2.13.0" in env
    test_env = (REPO / "environment-test.txt").read_text().splitlines()
    pins = [line for line in env + test_env if line and not line.startswith("#")]
    assert all("==" in p for p in pins), [p for p in pins if "==" not in p]
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert "torch==2.13.0" in project["dependencies"]
    names = lambda lines: {re.split(r"[=<>]", x)[0].lower() for x in lines if x and not x.startswith("#")}  # noqa: E731
    assert not names(env) & {"pytest", "hypothesis", "playwright", "nbclient", "nbformat"}   # only in the test pins
    assert names(test_env) == names(project["optional-dependencies"]["test"])


def _pytest_without_shared(tmp_path, **env):
    import os
    import subprocess
    import sys

    e = {k: v for k, v in os.environ.items() if k not in ("CI", "LANA_REQUIRE_SHARED_DATA")}
    e.update(LANA_SHARED_R2R=str(tmp_path / "no-such-r2r"), **env)
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "tests/test_r2r_real.py::test_position_is_pose_translation"],
                          cwd=REPO, env=e, capture_output=True, text=True, timeout=300)


def test_missing_shared_data_is_said_loudly_and_fails_ci(tmp_path):
    quiet = _pytest_without_shared(tmp_path)
    assert quiet.returncode == 0 and "1 skipped" in quiet.stdout
    assert "REAL R2R DATA MISSING" in quiet.stdout and "1 skipped that needed it" in quiet.stdout
    required = _pytest_without_shared(tmp_path, LANA_REQUIRE_SHARED_DATA="1")
    assert required.returncode != 0 and "real R2R data expected at" in required.stdout
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert "export LANA_REQUIRE_SHARED_DATA=1" in ci
    assert ci.index("export LANA_REQUIRE_SHARED_DATA=1") < ci.index(_readme_commands()[1])
