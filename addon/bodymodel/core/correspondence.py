"""Dense correspondence of a warped template onto a scan (checked wrapper of the native core).

    scene = RayScene(scan_vertices, scan_faces)          # Embree BVH, built once per scan
    res = correspond(scene, warped_vertices, template_faces)   # robust mode by default
    res.positions, res.status, res.confidence, res.fractions()

Statuses: STATUS_HIT (the normal line hit a compatible surface), STATUS_FALLBACK (closest
compatible surface point), STATUS_FILLED (harmonic fill from matched neighbours), STATUS_KEPT
(no data: the warped position is kept). Rules and the confidence formula: native
``correspondence.hpp``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._checks import as_faces, as_points

STATUS_HIT = 0
STATUS_FALLBACK = 1
STATUS_FILLED = 2
STATUS_KEPT = 3
STATUS_NAMES = {STATUS_HIT: "hit", STATUS_FALLBACK: "fallback", STATUS_FILLED: "filled", STATUS_KEPT: "kept"}

MODES = ("robust", "paper")
AUTO_DISTANCE_FRACTION = 0.01  # native kAutoDistanceFraction (correspondence.hpp)
NORMAL_WEIGHTINGS = ("mean", "angle")


def _lib():
    from .native import lib
    return lib


def _points(name: str, a, *, rows: int | None = None, allow_empty: bool = False) -> np.ndarray:
    return as_points(name, a, rows=rows, min_rows=0 if allow_empty else 1)


def _faces(name: str, f, n_vertices: int) -> np.ndarray:
    return as_faces(name, f, n_vertices, min_rows=1)


def _max_distance(value, *, allow_inf: bool) -> float:
    try:
        d = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"max_distance must be a number, not {value!r}.") from None
    if math.isnan(d) or d < 0 or (math.isinf(d) and not allow_inf):
        raise ValueError(f"max_distance must be a {'non-negative number or inf' if allow_inf else 'finite number >= 0 (0 = automatic)'}, not {value!r}.")
    return d


class RayScene:
    """Embree ray/closest-point structure of a triangle mesh (vertices (n,3), faces (m,3)), built once."""

    def __init__(self, vertices, faces):
        v = _points("vertices", vertices)
        f = _faces("faces", faces, v.shape[0])
        self._native = _lib().RayScene(v, f)

    @property
    def n_vertices(self) -> int:
        return self._native.n_vertices

    @property
    def n_faces(self) -> int:
        return self._native.n_faces

    def intersect_lines(self, origins, directions, max_distance: float = math.inf, threads: int = 0) -> dict:
        """Nearest intersection of each whole line (both directions). Returns dict hit (k,) bool,
        t (k,) signed distance along the unit direction, points (k,3), face (k,) int32 (-1 miss), normals (k,3)."""
        o = _points("origins", origins, allow_empty=True)
        d = _points("directions", directions, rows=o.shape[0], allow_empty=True)
        zero = np.linalg.norm(d, axis=1) == 0
        if np.any(zero):
            raise ValueError(f"directions row {int(np.argmax(zero))} is zero; every line needs a direction.")
        return self._native.intersect_lines(o, d, _max_distance(max_distance, allow_inf=True), int(threads))

    def cast_rays(self, origins, directions, max_distance: float = math.inf) -> dict:
        """First hit IN FRONT of each origin (t in [0, max_distance] along the unit direction; a
        view ray). Returns dict hit (k,) bool, t (k,), points (k,3), face (k,) int32 (-1 miss)."""
        o = _points("origins", origins, allow_empty=True)
        d = _points("directions", directions, rows=o.shape[0], allow_empty=True)
        zero = np.linalg.norm(d, axis=1) == 0
        if np.any(zero):
            raise ValueError(f"directions row {int(np.argmax(zero))} is zero; every ray needs a direction.")
        return self._native.cast_rays(o, d, _max_distance(max_distance, allow_inf=True))

    def closest_points(self, points, max_distance: float = math.inf, threads: int = 0) -> dict:
        """Exact closest surface point within max_distance. Returns dict found (k,) bool, points (k,3),
        face (k,) int32, bary (k,3) its barycentric coordinates in that face, distance (k,), normals (k,3)
        (NaN / -1 where not found). For surface points use surface_points.closest_surface_points."""
        p = _points("points", points, allow_empty=True)
        return self._native.closest_points(p, _max_distance(max_distance, allow_inf=True), int(threads))

    def __repr__(self) -> str:
        return f"RayScene(n_vertices={self.n_vertices}, n_faces={self.n_faces})"


@dataclass
class CorrespondenceResult:
    positions: np.ndarray   # (k,3) corresponding points on the scan (or filled / kept)
    status: np.ndarray      # (k,) uint8 STATUS_*
    confidence: np.ndarray  # (k,) float64 in [0,1]
    distance: np.ndarray    # (k,) signed hit distance or closest-point distance; NaN where none
    normals: np.ndarray     # (k,3) template normals used
    max_distance: float = 0.0  # the distance bound used (the automatic value resolved)

    def fractions(self) -> dict:
        """Share of vertices per status: {"hit", "fallback", "filled", "kept"} summing to 1."""
        n = max(int(self.status.shape[0]), 1)
        return {name: float(np.count_nonzero(self.status == code)) / n for code, name in STATUS_NAMES.items()}


def correspond(scene: RayScene, warped_vertices, template_faces, mode: str = "robust",
               max_distance: float = 0.0, max_normal_angle_deg: float = 60.0,
               fallback_closest: bool = True, fill: bool = True, normal_weighting: str = "mean",
               threads: int = 0, fallback_cone_deg: float = 30.0, normals=None) -> CorrespondenceResult:
    """Correspond the warped template (warped_vertices (k,3), template_faces (f,3)) onto scene's scan.

    max_distance 0 = automatic: AUTO_DISTANCE_FRACTION (0.01) x the bbox diagonal of warped_vertices.
    fallback_cone_deg (robust mode; beyond the contract): a closest-point fallback is accepted only
    when its offset lies within this angle of the normal line (negative: no test); mostly tangential
    offsets come from scan holes and are left to the fill.
    """
    if not isinstance(scene, RayScene):
        if type(scene).__name__ == "RayScene" and hasattr(scene, "intersect_lines"):
            native_scene = scene  # the native class itself
        else:
            raise ValueError("scene must be a bodymodel.core.correspondence.RayScene built from the scan.")
    else:
        native_scene = scene._native
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, not {mode!r}.")
    if normal_weighting not in NORMAL_WEIGHTINGS:
        raise ValueError(f"normal_weighting must be one of {NORMAL_WEIGHTINGS}, not {normal_weighting!r}.")
    w = _points("warped_vertices", warped_vertices)
    f = _faces("template_faces", template_faces, w.shape[0])
    d = _max_distance(max_distance, allow_inf=False)
    a = float(max_normal_angle_deg)
    if not (0.0 <= a <= 180.0):
        raise ValueError(f"max_normal_angle_deg must be between 0 and 180, not {max_normal_angle_deg!r}.")
    cone = float(fallback_cone_deg)
    if math.isnan(cone) or cone > 90.0:
        raise ValueError(f"fallback_cone_deg must be <= 90 (negative disables the test), not {fallback_cone_deg!r}.")
    if int(threads) < 0:
        raise ValueError("threads must be >= 0 (0 = all cores).")
    n = None if normals is None else _points("normals", normals, rows=w.shape[0])
    r = _lib().correspond(native_scene, w, f, mode, d, a, bool(fallback_closest), bool(fill),
                          normal_weighting, int(threads), cone, n)
    return CorrespondenceResult(positions=r["positions"], status=r["status"], confidence=r["confidence"],
                                distance=r["distance"], normals=r["normals"],
                                max_distance=float(r["max_distance"]))
