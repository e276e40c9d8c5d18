"""Shared test fixtures.

``shared_dir`` locates ``../shared`` (the workplace's shared data); tests that need it skip cleanly
when it is absent, so the project also stands alone. Set ``LSDFLOW_SHARED`` to point elsewhere.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


def _shared_dir() -> Path | None:
    env = os.environ.get("LSDFLOW_SHARED")
    candidates = [Path(env)] if env else []
    candidates.append(REPO_ROOT.parent / "shared")
    for c in candidates:
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    d = _shared_dir()
    if d is None:
        pytest.skip("../shared is absent (set LSDFLOW_SHARED to run the real-data tests)")
    return d


@pytest.fixture(scope="session")
def tum_xyz(shared_dir: Path) -> Path:
    d = shared_dir / "datasets" / "tum-fr1-xyz-head37"
    if not (d / "rgb.txt").is_file():
        pytest.skip(f"{d} is absent")
    return d
