"""Shared pytest fixtures for the bpy-free tests."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
# What the launcher names for the CLI (core/cli.py), for the CLI runs of the tests.
os.environ.setdefault("BODYMODEL_TO_BLEND", str(REPO / "addon" / "to_blend.py"))
os.environ.setdefault("BODYMODEL_SAMPLES", str(REPO / "blend-samples" / "mannequins"))


def _find_shared_bodies() -> Path:
    """../shared/bodies beside the clone (CI), or one level up (developer worktrees), or $BODYMODEL_SHARED_BODIES."""
    if os.environ.get("BODYMODEL_SHARED_BODIES"):
        return Path(os.environ["BODYMODEL_SHARED_BODIES"])
    candidates = [REPO.parent / "shared" / "bodies", REPO.parent.parent / "shared" / "bodies"]
    return next((c for c in candidates if c.is_dir()), candidates[0])


SHARED_BODIES = _find_shared_bodies()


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
