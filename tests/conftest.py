"""Shared fixtures: the real R2R reference copy in ../shared (skipped with a message only outside CI)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_R2R = REPO.parent / "shared" / "data" / "r2r"


@pytest.fixture(scope="session")
def r2r_dir() -> Path:
    if not (SHARED_R2R / "connectivity").is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"real R2R data expected at {SHARED_R2R} in CI")
        pytest.skip(f"real R2R data not found at {SHARED_R2R} (the ../shared reference copy)")
    return SHARED_R2R


@pytest.fixture(scope="session")
def r2r(r2r_dir):
    from lana_explain.world import r2r_world

    return r2r_world(r2r_dir)
