"""Landmark placing logic (bpy-free: numpy + the native RayScene), used by the modal placing tool.

All coordinates are in the scan object's local space (the scan file's frame and units).
- Surface(V, F): the native ray structure (built once per tool run): .raycast(origin, direction)
  the nearest surface hit in front of the origin, .closest_point(p) the nearest surface point.
- raycast / closest_point(…, V, F): one-off versions that build a Surface.
- next_missing(order, placed, current): the next landmark not placed.
- next_to_review(order, confirmed, predicted, current): the landmark the tool advances to: the
  missing ones first, then the predicted ones by increasing confidence.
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


class Surface:
    """One mesh's native ray/closest-point structure (bodymodel.core.correspondence.RayScene,
    an Embree BVH): build it once (e.g. for one run of the placing tool), query it per mouse event."""

    def __init__(self, V, F):
        from .correspondence import RayScene
        self.vertices = np.ascontiguousarray(V, np.float64)
        self.faces = np.ascontiguousarray(F, np.int32)
        self._scene = RayScene(self.vertices, self.faces)

    def raycast(self, origin, direction) -> Hit | None:
        """The first surface hit in front of origin (t >= 0); None when the ray misses."""
        o = np.asarray(origin, np.float64).reshape(1, 3)
        d = np.asarray(direction, np.float64).reshape(1, 3)
        norm = float(np.linalg.norm(d))
        if not np.isfinite(norm) or norm == 0:
            raise ValueError("the ray direction must be a non-zero vector")
        r = self._scene.cast_rays(o, d / norm)
        if not bool(r["hit"][0]):
            return None
        return Hit(point=np.array(r["points"][0]), face=int(r["face"][0]), distance=float(r["t"][0]))

    def closest_points(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (k,3), face (k,), distance (k,)): the nearest surface points."""
        P = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        r = self._scene.closest_points(P)
        return np.asarray(r["points"]), np.asarray(r["face"], np.int64), np.asarray(r["distance"])

    def closest_point(self, p) -> Hit:
        q, f, d = self.closest_points(p)
        return Hit(point=q[0], face=int(f[0]), distance=float(d[0]))


def raycast(origin, direction, V, F) -> Hit | None:
    """One-off ray cast (builds a Surface; for many casts build one Surface and reuse it)."""
    return Surface(V, F).raycast(origin, direction)


def closest_point(p, V, F) -> Hit:
    """One-off nearest surface point (builds a Surface; reuse one for many queries)."""
    return Surface(V, F).closest_point(p)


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


def next_to_review(order: Sequence[str], confirmed, predicted: Mapping[str, float], current: str | None) -> str | None:
    """The landmark the tool goes to next: the first landmark after `current` (cyclically) that
    is neither confirmed nor predicted; when none is left, the predicted one of lowest confidence
    (ties in `order`'s order); None when every landmark is confirmed."""
    nxt = next_missing(order, set(confirmed) | set(predicted), current)
    if nxt is not None:
        return nxt
    pending = [n for n in order if n in predicted and n not in set(confirmed) and n != current]
    if not pending:
        return None
    return min(pending, key=lambda n: (float(predicted[n]), list(order).index(n)))


_LEFT_SUFFIXES = ("_l", ".l", "-l", "_left", ".left", "left")
_RIGHT_SUFFIXES = ("_r", ".r", "-r", "_right", ".right", "right")


# A click picks a marker only on its own dot (its drawn radius on screen, but at least this many
# pixels, so a far-away marker can still be grabbed); anywhere else it places the current landmark.
MIN_PICK_PIXELS = 3.0


def marker_under_click(click, marker_points, marker_radii) -> int | None:
    """Index of the marker whose dot the click (x, y) is on (the nearest when dots overlap), or None:
    marker_points (n,2) screen positions (NaN rows: not on screen), marker_radii (n,) their drawn
    radii in pixels."""
    P = np.asarray(marker_points, np.float64).reshape(-1, 2)
    if not len(P):
        return None
    r = np.maximum(np.asarray(marker_radii, np.float64).reshape(-1), MIN_PICK_PIXELS)
    d = np.linalg.norm(P - np.asarray(click, np.float64).reshape(1, 2), axis=1)
    on = np.isfinite(d) & (d <= r)
    if not on.any():
        return None
    return int(np.flatnonzero(on)[np.argmin(d[on])])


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
                            partner_of: Mapping[str, str | None], V, F=None):
    """(partner name, snapped position) for mirroring landmark `name` onto its partner.
    V, F: the mesh, or pass a Surface as V (and no F) to reuse its ray structure."""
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
    surface = V if isinstance(V, Surface) else Surface(V, F)
    return partner, surface.closest_point(q).point
