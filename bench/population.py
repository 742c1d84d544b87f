"""Where the shared simulated population lies: ../shared/bodies/population beside the clone, or
beside a folder above it (developer worktrees). Shared by the benchmarks that take --population."""
from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent


def default_population() -> Path:
    for base in [HERE.parent, *HERE.parents]:
        for p in (base.parent / "shared" / "bodies" / "population", base / "shared" / "bodies" / "population"):
            if p.is_dir():
                return p
    return Path("../shared/bodies/population")
