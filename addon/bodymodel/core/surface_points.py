"""Points on a triangle mesh as (face, barycentric): the one surface-point type, and its one query.

    sp, distance = closest_surface_points(points, V, F)   # exact closest points (native, Embree)
    Q = sp.positions(V2, F)        # the same surface points on any mesh of F's topology

A surface point stays attached to the surface when the mesh deforms: landmark anchors on a
template, template vertices carried onto a ground-truth topology, a coarse level's vertices on its
fine template. bpy-free; the query is the native RayScene.closest_points.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SurfacePoints", "closest_surface_points"]


@dataclass(frozen=True)
class SurfacePoints:
    """k points on a mesh: point i = sum_c bary[i, c] * V[F[face[i], c]]."""
    face: np.ndarray   # (k,) int64 face index
    bary: np.ndarray   # (k,3) float64 barycentric coordinates, rows sum to 1

    def __post_init__(self) -> None:
        face = np.asarray(self.face, np.int64).reshape(-1)
        bary = np.ascontiguousarray(self.bary, np.float64).reshape(-1, 3) if np.size(self.bary) \
            else np.zeros((0, 3))
        if bary.shape[0] != face.shape[0]:
            raise ValueError(f"{face.shape[0]} faces but {bary.shape[0]} barycentric rows were given; "
                             "a surface point needs one of each.")
        object.__setattr__(self, "face", face)
        object.__setattr__(self, "bary", bary)

    def __len__(self) -> int:
        return int(self.face.shape[0])

    def positions(self, vertices, faces) -> np.ndarray:
        """(k,3) positions of the points on a mesh with these faces (the topology they were made on)."""
        V = np.asarray(vertices, np.float64)
        F = np.asarray(faces)
        if len(self) and (self.face.min() < 0 or self.face.max() >= F.shape[0]):
            raise ValueError(f"surface points name faces up to {int(self.face.max())}, but the mesh has "
                             f"{F.shape[0]} faces: use the topology they were made on.")
        return np.einsum("kc,kcd->kd", self.bary, V[F[self.face]])

    def subset(self, index) -> "SurfacePoints":
        index = np.asarray(index, np.int64)
        return SurfacePoints(self.face[index], self.bary[index])


def closest_surface_points(points, vertices, faces, *, scene=None) -> tuple[SurfacePoints, np.ndarray]:
    """The exact closest point of each of ``points`` (k,3) on the mesh (vertices (n,3), faces (m,3)),
    as surface points, and each point's distance to it (k,).

    scene: a RayScene of exactly this mesh, when the caller already has one (else one is built).
    Degenerate (zero-area) faces are never chosen.
    """
    from .correspondence import RayScene

    P = _points("points", points)
    V = _points("vertices", vertices)
    F = np.ascontiguousarray(faces, dtype=np.int32)
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise ValueError(f"faces must be a non-empty (m, 3) integer array; got shape {F.shape}")
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise ValueError(f"faces index vertices 0..{V.shape[0] - 1}, but contain {F.min()}..{F.max()}")
    if P.shape[0] == 0:
        return SurfacePoints(np.zeros(0, np.int64), np.zeros((0, 3))), np.zeros(0)
    hits = (RayScene(V, F) if scene is None else scene).closest_points(P, float("inf"), 0)
    face = np.asarray(hits["face"], np.int64)
    if np.any(face < 0):
        raise ValueError("the mesh has no face with non-zero area to place points on.")
    return SurfacePoints(face, np.asarray(hits["bary"])), np.asarray(hits["distance"], np.float64)


def _points(name, x) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.size == 0:
        a = a.reshape(0, 3)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be a (k, 3) array; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return a
