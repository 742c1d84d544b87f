"""A floor (or wall, or table) left in a scan, found and taken out before the matching (bpy-free).

Raw scans keep what the person stood on or leaned against: a floor around the feet, a platform, a
wall behind the back. Such a surface lies within the matching's reach of the body (the floor
touches the soles and runs under the toes), faces the same way as the body's surface next to it,
and is matched like body: a floor under the feet drags the template's toes and the rims of its
feet down onto it (measured on 10 scans of the shared population with a 0.9 m floor square 1 mm
below the soles: feet 6.4 -> 10.2 mm mean error; bench/ACCURACY.md).

What marks such a surface, whatever the body or the scanner:
  - it is flat and large, and most of it lies far from the body (beyond FAR_FRACTION of the
    body's diagonal from the landmark-warped template, where no part of the scanned person is);
  - the body stands on one side of it and comes close to it (touches or nearly touches; the
    warped template, ~20 mm off at its worst, may reach a little through it).
So planes are looked for among the scan's faces far from the warped template only (the body's
own flat parts are near it by definition): candidate planes through sampled far faces
(area-weighted, RANSAC-like), scored by the far area on them, the best refined by a weighted
least-squares fit on every scan face near it. A plane is taken when its far area is at least
MIN_AREA_FRACTION of the squared diagonal, when no more than a sliver of the warped template lies
beyond it by more than FAR_FRACTION, and when the body comes within FAR_FRACTION of it. Then every
face of the scan on it (within the fit's own residual, at least PLANE_TOLERANCE_FRACTION of the
diagonal) and facing the body's side (within MAX_TILT_DEG; as a scanner sees a floor or a wall: a
sole lying on the floor faces the other way and stays) is taken out, near the feet too; up to
MAX_PLANES planes (a floor and a wall). Nothing else is touched; a scan without such a plane is
left as it is.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .correspondence import RayScene
from .mesh_geometry import face_cross

# beyond this fraction of the warped template's bbox diagonal from it, a scan face is no part of
# the person (the TPS start is within ~20 mm at p95 on a 1.7 m body, this is ~75 mm)
FAR_FRACTION = 0.04
# the plane's area far from the body, in squared bbox diagonals of the warped template (a body's
# surface is ~0.4 of that: on an adult 0.008 m^2, a 9 x 9 cm patch)
MIN_AREA_FRACTION = 0.002
# thickness of the plane: the fit's residual (3 robust sigmas) but at least this fraction of the
# diagonal (~3.5 mm on a body: scanner noise on a floor)
PLANE_TOLERANCE_FRACTION = 0.002
# a face on the plane belongs to it when its normal is within this angle of the plane's (either way
# while looking for it; towards the body when taking it out)
MAX_TILT_DEG = 30.0
# at most this fraction of the warped template may lie farther than FAR_FRACTION beyond the plane
# (a plane through the body is no floor; nearer, the start's own error: a TPS-warped template's
# soles reach ~20 mm through the floor they stand on)
MAX_THROUGH_FRACTION = 0.005
MAX_PLANES = 3             # a floor, a wall, a platform's edge
DETECTION_FACES = 5_000   # faces looked at to find the plane (every n-th face; all of them are cleaned)
CANDIDATES = 64            # RANSAC candidate planes


@dataclass
class Floor:
    """The plane found: unit normal (pointing to the side the body is on), a point on it, its
    thickness, and what was taken out of the scan."""
    normal: np.ndarray
    point: np.ndarray
    tolerance: float
    removed_faces: int
    removed_area: float

    def to_dict(self) -> dict:
        return {"normal": [round(float(x), 6) for x in self.normal],
                "point": [round(float(x), 4) for x in self.point],
                "tolerance": float(self.tolerance), "removed_faces": int(self.removed_faces),
                "removed_area": float(self.removed_area)}


def _face_geometry(V: np.ndarray, F: np.ndarray):
    """Centroids (m,3), unit normals (m,3; 0 for a degenerate face) and areas (m,) of faces F."""
    cross = face_cross(V, F)
    norm = np.linalg.norm(cross, axis=1)
    normal = np.divide(cross, norm[:, None], out=np.zeros_like(cross), where=norm[:, None] > 0)
    Vt, Ft = np.ascontiguousarray(V.T), np.ascontiguousarray(F.T)
    centroid = np.stack([sum(Vt[d].take(Ft[k]) for k in range(3)) / 3.0 for d in range(3)], axis=1)
    return centroid, normal, 0.5 * norm


def _plane_fit(points: np.ndarray, weights: np.ndarray):
    """Weighted least-squares plane: (unit normal, centroid)."""
    w = weights / weights.sum()
    centre = w @ points
    d = points - centre
    cov = (d * w[:, None]).T @ d
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, 0], centre


def find_floors(scan_vertices, scan_faces, body_vertices, body_faces, *, seed: int = 0):
    """The floor-like planes of a scan (see the module's docstring; at most MAX_PLANES: a floor and
    a wall, say), or None when there is none. body_*: the template warped onto the scan by the
    landmarks (the TPS start), in the scan's frame and units. Returns (planes, keep): the Floor of
    each plane found and keep (#F,) bool, the scan faces that stay."""
    V = np.asarray(scan_vertices, np.float64)
    F = np.asarray(scan_faces)
    W = np.asarray(body_vertices, np.float64)
    if len(F) == 0 or len(W) == 0:
        return None
    diag = float(np.linalg.norm(W.max(axis=0) - W.min(axis=0)))
    if not diag > 0:
        return None
    far = FAR_FRACTION * diag
    # a sample of the scan's faces, and of those the ones far from the body: where a plane is looked for
    step = max(1, len(F) // DETECTION_FACES)
    C, N, A = _face_geometry(V, F[::step])
    C, N, A = C[A > 0], N[A > 0], A[A > 0]
    if len(C) == 0:
        return None
    near = RayScene(W, np.asarray(body_faces, np.int32)).closest_points(C, max_distance=far)["found"]
    far_side = ~np.asarray(near, bool)
    C, N, A = C[far_side], N[far_side], A[far_side]
    min_area = MIN_AREA_FRACTION * diag * diag / step   # in the sample's units
    cos_tilt = np.cos(np.radians(MAX_TILT_DEG))
    tol0 = 2.0 * PLANE_TOLERANCE_FRACTION * diag
    rng = np.random.default_rng(seed)
    geometry = None   # every face's (centroid, normal, area), computed once a plane is found
    planes, removed = [], np.zeros(len(F), bool)
    while len(planes) < MAX_PLANES and len(C) >= 3 and A.sum() >= min_area:
        # candidate planes through sampled far faces (area-weighted), scored by the far area on them
        picks = rng.choice(len(C), size=min(CANDIDATES, len(C)), replace=False, p=A / A.sum())
        best, best_area = None, 0.0
        for i in picks:
            inl = (np.abs((C - C[i]) @ N[i]) < tol0) & (np.abs(N @ N[i]) > cos_tilt)
            a = float(A[inl].sum())
            if a > best_area:
                best, best_area = inl, a
        if best is None or best_area < min_area:
            break
        n, p = _plane_fit(C[best], A[best])
        C, N, A = C[~best], N[~best], A[~best]   # the next plane is looked for among the rest
        # refined on every face of the scan near it
        if geometry is None:
            geometry = _face_geometry(V, F)
        centroid, normal, area = geometry
        near_plane = (np.abs((centroid - p) @ n) < tol0) & (np.abs(normal @ n) > cos_tilt)
        if not near_plane.any():
            continue
        n, p = _plane_fit(centroid[near_plane], area[near_plane])
        r = np.abs((centroid[near_plane] - p) @ n)
        tol = max(3.0 * 1.4826 * float(np.median(r)), PLANE_TOLERANCE_FRACTION * diag)
        # the body on one side of it (but for a sliver) and near it
        sd = (W - p) @ n
        if np.median(sd) < 0:
            n, sd = -n, -sd
        if np.mean(sd < -far) > MAX_THROUGH_FRACTION or sd.min() > far:
            continue
        # its faces: on it and facing the body's side, as the scanner saw it (a sole lying on the
        # floor faces away and stays)
        on_plane = (np.abs((centroid - p) @ n) < tol) & (normal @ n > cos_tilt) & ~removed
        if not on_plane.any():
            continue
        removed |= on_plane
        planes.append(Floor(normal=n, point=p, tolerance=tol, removed_faces=int(on_plane.sum()),
                            removed_area=float(area[on_plane].sum())))
    if not planes:
        return None
    return planes, ~removed


def floor_free_scene(scan_vertices, scan_faces, body_vertices, body_faces):
    """find_floors, for a registration: (report, scene) = the planes found as dicts (the scan
    report's "floor"; None when there is none) and a RayScene of the scan without them (None when
    there is none: a scene of the whole scan stands)."""
    found = find_floors(scan_vertices, scan_faces, body_vertices, body_faces)
    if found is None:
        return None, None
    planes, keep = found
    return [f.to_dict() for f in planes], RayScene(scan_vertices, np.asarray(scan_faces)[keep])
