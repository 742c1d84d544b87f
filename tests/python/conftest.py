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


def upper_arms_turned(scan_path, degrees):
    """(posed scan Mesh, its posed landmarks, the arm landmarks' names): a bundled mannequin scan
    with both upper arms turned towards straight down by the add-on's own rig, each by
    degrees(bone name, bone direction, down) about the axis across the two."""
    import numpy as np
    from bodymodel.core.articulate import LimbRig, axis_rotation
    from bodymodel.core.landmarks import read_landmarks
    from bodymodel.core.mesh_io import Mesh, read_mesh
    scan = read_mesh(scan_path)
    given = read_landmarks(scan_path.with_name(scan_path.stem + ".landmarks.json"))
    rig = LimbRig.from_template(scan.vertices, scan.faces, given)
    down = np.array([0.0, 0.0, -1.0])
    local = {}
    for side in "lr":
        bone = next(b for b in rig.bones if b.name == f"upper_arm_{side}")
        d = bone.tail - bone.head
        local[bone.name] = axis_rotation(np.cross(d, down), degrees(bone.name, d, down))
    R, t = rig.transforms_from_local(local)
    posed = Mesh(rig.pose(R, t), scan.faces)
    posed_lms = dict(zip(given, rig.pose_points(np.array(list(given.values())), R, t)))
    arms = [n for n in given if n.startswith(("olecranon", "radial_styloid", "dactylion"))]
    return posed, posed_lms, arms
