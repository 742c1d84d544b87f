"""Landmark placing logic (bpy-free: numpy only), used by the modal placing tool.

All coordinates are in the scan object's local space (the scan file's frame and units).
- raycast(origin, direction, V, F): the nearest surface hit in front of the origin.
- closest_point(p, V, F): the nearest point on the surface (snapping).
- next_missing(order, placed, current): the landmark the tool advances to.
- mirror_partner_position(name, position, landmarks, partner_of, V, F): the L/R partner's
  position, mirrored across the body's sagittal plane and snapped to the surface.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np


@dataclass
class Hit:
    point: np.ndarray  # (3,)
    face: int
    distance: float


def raycast(origin, direction, V, F, *, eps=1e-12) -> Hit | None:
    """Möller-Trumbore against all triangles; None when the ray misses the surface."""
    o = np.asarray(origin, np.float64).reshape(3)
    d = np.asarray(direction, np.float64).reshape(3)
    norm = np.linalg.norm(d)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError("the ray direction must be a non-zero vector")
    d = d / norm
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    ok &= (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not ok.any():
        return None
    i = int(np.flatnonzero(ok)[np.argmin(t[ok])])
    return Hit(point=o + t[i] * d, face=i, distance=float(t[i]))


def closest_point(p, V, F) -> Hit:
    """The nearest point of the triangle surface to p (Ericson's region test, vectorised)."""
    p = np.asarray(p, np.float64).reshape(3)
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        res = a + ab * v[:, None] + ac * w[:, None]  # interior
        # edge regions
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        res[m] = (a + ab * t_ab[:, None])[m]
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        res[m] = (a + ac * t_ac[:, None])[m]
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        res[m] = (b + (c - b) * t_bc[:, None])[m]
    # vertex regions
    m = (d1 <= 0) & (d2 <= 0)
    res[m] = a[m]
    m = (d3 >= 0) & (d4 <= d3)
    res[m] = b[m]
    m = (d6 >= 0) & (d5 <= d6)
    res[m] = c[m]
    dist = np.linalg.norm(res - p, axis=1)
    i = int(np.argmin(dist))
    return Hit(point=res[i], face=i, distance=float(dist[i]))


def next_missing(order: Sequence[str], placed, current: str | None) -> str | None:
    """The first landmark after `current` (cyclically) that is not placed; None when all are."""
    placed = set(placed)
    if not order:
        return None
    start = (list(order).index(current) + 1) if current in order else 0
    for k in range(len(order)):
        name = order[(start + k) % len(order)]
        if name not in placed:
            return name
    return None


_LEFT_SUFFIXES = ("_l", ".l", "-l", "_left", ".left", "left")
_RIGHT_SUFFIXES = ("_r", ".r", "-r", "_right", ".right", "right")


def _left_right(name: str, partner: str) -> tuple[str, str] | None:
    """(left, right) of a mirror pair from the _l/_r (or left/right) suffix; None when the names
    do not say which side is which."""
    a, b = name.lower(), partner.lower()
    if a.endswith(_LEFT_SUFFIXES) and b.endswith(_RIGHT_SUFFIXES):
        return name, partner
    if a.endswith(_RIGHT_SUFFIXES) and b.endswith(_LEFT_SUFFIXES):
        return partner, name
    return None


def sagittal_plane(landmarks: Mapping[str, object], partner_of: Mapping[str, str | None]):
    """(point (3,), unit normal (3,)) of the body's mirror plane, from the placed L/R pairs
    (normal = mean left-minus-right direction) and midline landmarks; default: the plane x = 0.

    Each pair's direction is taken by its names (left minus right from the _l/_r suffix, else the
    alphabetically first minus the other) and then turned to agree with the first pair, so the
    mean never cancels whatever way the body faces in the object's frame."""
    normals, points = [], []
    seen = set()
    for name, partner in partner_of.items():
        if not partner or name not in landmarks or partner not in landmarks:
            continue
        if frozenset((name, partner)) in seen:
            continue
        seen.add(frozenset((name, partner)))
        left, right = _left_right(name, partner) or (min(name, partner), max(name, partner))
        a = np.asarray(landmarks[left], float)
        b = np.asarray(landmarks[right], float)
        d = a - b
        if np.linalg.norm(d) > 0:
            d = d / np.linalg.norm(d)
            if normals and d @ normals[0] < 0:
                d = -d
            normals.append(d)
            points.append(0.5 * (a + b))
    for name, partner in partner_of.items():
        if not partner and name in landmarks:
            points.append(np.asarray(landmarks[name], float))
    n = np.mean(normals, axis=0) if normals else np.array([1.0, 0.0, 0.0])
    n = n / (np.linalg.norm(n) or 1.0)
    c = np.mean(points, axis=0) if points else np.zeros(3)
    return c, n


def mirror_point(p, plane_point, plane_normal) -> np.ndarray:
    p = np.asarray(p, float)
    return p - 2.0 * ((p - plane_point) @ plane_normal) * plane_normal


def mirror_partner_position(name: str, landmarks: Mapping[str, object],
                            partner_of: Mapping[str, str | None], V, F):
    """(partner name, snapped position) for mirroring landmark `name` onto its partner."""
    partner = partner_of.get(name)
    if not partner:
        raise ValueError(f"landmark '{name}' has no left/right partner to mirror to")
    if name not in landmarks:
        raise ValueError(f"landmark '{name}' is not placed yet, so it cannot be mirrored")
    others = {k: v for k, v in landmarks.items() if k not in (name, partner)}
    # the plane comes from the OTHER pairs and midline points (the pair being fixed is not trusted);
    # with none of them: the object's x = 0 plane
    c, n = sagittal_plane(others, partner_of)
    q = mirror_point(landmarks[name], c, n)
    return partner, closest_point(q, V, F).point


def embed_points(points, V, F) -> tuple[np.ndarray, np.ndarray]:
    """Surface coordinates of points: (face (n,) int, barycentric (n,3)) of their closest points."""
    P = np.asarray(points, float).reshape(-1, 3)
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    faces = np.empty(len(P), np.int64)
    bary = np.empty((len(P), 3))
    tri = V[F]
    centroid = tri.mean(axis=1)
    diam = np.linalg.norm(tri - centroid[:, None, :], axis=2).max(axis=1)
    for i, p in enumerate(P):
        # only faces that can hold the closest point: |p - centroid| <= d(p, nearest vertex) + radius
        d0 = np.sqrt(((V - p) ** 2).sum(axis=1).min())
        cand = np.flatnonzero(np.linalg.norm(centroid - p, axis=1) <= d0 + diam + 1e-9)
        h = closest_point(p, V, F[cand])
        h.face = int(cand[h.face])
        a, b, c = V[F[h.face]]
        T = np.stack([b - a, c - a], axis=1)
        uv, *_ = np.linalg.lstsq(T, h.point - a, rcond=None)
        faces[i] = h.face
        bary[i] = (1.0 - uv.sum(), uv[0], uv[1])
    return faces, bary


def evaluate_embedded(V, F, faces, bary) -> np.ndarray:
    """Positions (n,3) of embedded points on a mesh of the same topology with vertices V."""
    tri = np.asarray(V, float)[np.asarray(F, np.int64)[faces]]  # (n,3,3)
    return np.einsum("nk,nkd->nd", bary, tri)
