"""Shared pytest fixtures for the bpy-free tests."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED_BODIES = Path(os.environ.get("BODYMODEL_SHARED_BODIES", REPO.parent / "shared" / "bodies"))


@pytest.fixture(scope="session")
def shared_bodies() -> Path:
    """The shared simulated population (../shared/bodies); skips where it is absent."""
    pop = SHARED_BODIES / "population"
    if not (pop / "scans").is_dir() or not (pop / "truth").is_dir():
        pytest.skip(f"shared body population not found at {pop} (only CI and developers have ../shared)")
    return SHARED_BODIES


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO
