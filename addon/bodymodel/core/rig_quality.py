"""How well a rig poses a body (bpy-free, numpy only): the figures of issue 11.

limb_pose_figures(rest, posed, faces, owner, chain) for one posed limb bone:
  - moved: the fraction of the vertices that belong to other bones (nearest bone segment at rest
    outside the rotated bone's chain: the bone and its descendants) displaced by more than
    `moved_mm` (the torso dragged by a raised arm);
  - stretched: the fraction of faces with an edge longer than `stretch` times its rest length.
creased_fraction(rest, posed, faces): the fraction of the edges between two faces whose fold
(dihedral) angle changed by more than 45 degrees: where the skin pinches or creases (a knee
bent with a blend too narrow on one side), which neither figure above sees.
The benchmark (bench/rig_quality_in_blender.py) rotates each limb bone by 60 degrees about its
local X and Z, both signs, at PC01 -3, 0, +3 sigma, and reports the worst bone's figures.
"""
from __future__ import annotations

import numpy as np

from .model_quality import interior_edges, signed_fold_angles
from .skinning import segment_distances

LIMB_BONES = ("upper_arm_l", "lower_arm_l", "upper_arm_r", "lower_arm_r",
              "thigh_l", "shin_l", "thigh_r", "shin_r")


def nearest_bone(vertices, heads, tails) -> np.ndarray:
    """(n,) index of the bone segment nearest each vertex."""
    return np.argmin(segment_distances(vertices, heads, tails), axis=1)


def chain_of(bone: int, parents) -> np.ndarray:
    """Indices of bone and all its descendants."""
    parents = np.asarray(parents)
    out, frontier = {int(bone)}, [int(bone)]
    while frontier:
        kids = [int(i) for i in np.flatnonzero(np.isin(parents, frontier)) if int(i) not in out]
        out.update(kids)
        frontier = kids
    return np.array(sorted(out), np.int64)


def edge_stretch(rest, posed, faces) -> np.ndarray:
    """(m,) per face the largest ratio posed / rest of its three edge lengths."""
    F = np.asarray(faces, np.int64)
    R, P = np.asarray(rest, np.float64), np.asarray(posed, np.float64)
    out = np.zeros(len(F))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        lr = np.linalg.norm(R[F[:, a]] - R[F[:, b]], axis=1)
        lp = np.linalg.norm(P[F[:, a]] - P[F[:, b]], axis=1)
        out = np.maximum(out, lp / np.maximum(lr, 1e-12))
    return out


def limb_pose_figures(rest, posed, faces, owner, chain, *, moved_mm: float = 30.0,
                      stretch: float = 3.0) -> tuple[float, float]:
    """(moved fraction, stretched fraction) of one posed limb (see the module docstring)."""
    R, P = np.asarray(rest, np.float64), np.asarray(posed, np.float64)
    others = ~np.isin(np.asarray(owner), np.asarray(chain))
    d = np.linalg.norm(P - R, axis=1)
    moved = float((d[others] > moved_mm).mean()) if others.any() else 0.0
    stretched = float((edge_stretch(R, P, faces) > stretch).mean()) if len(faces) else 0.0
    return moved, stretched


def creased_fraction(rest, posed, faces, *, degrees: float = 45.0) -> float:
    """The fraction of shared edges whose fold angle changed by more than `degrees` (see above)."""
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(F) == 0:
        return 0.0
    edges = interior_edges(F)
    if len(edges[0]) == 0:
        return 0.0
    R, P = np.asarray(rest, np.float64), np.asarray(posed, np.float64)
    change = np.abs(np.abs(signed_fold_angles(P, F, edges)) - np.abs(signed_fold_angles(R, F, edges)))
    return float((np.degrees(change) > degrees).mean())
