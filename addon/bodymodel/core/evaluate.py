"""Dense-correspondence error against ground truth, and body-region labels (bpy-free, numpy).

The error is the one of issue 2. The template is a mesh of one subject (the "template subject")
whose ground-truth body T0 (a fixed-topology mesh, e.g. MakeHuman's 13380 vertices) is known:

1. ``carry_template_to_truth``: every template vertex j is projected onto its closest point on T0,
   stored as a barycentric point (face f_j, b_j0, b_j1, b_j2) of the truth topology.
2. For subject i with ground truth T_i (same topology), the true position of template vertex j is
   the same barycentric point on T_i:  c_ij = sum_k b_jk * T_i[faces[f_j, k]].
3. ``correspondence_errors``: e_ij = |registered_ij - c_ij| (in the units of the data, mm).

Closest points are exact point-triangle distances. The native ``RayScene.closest_points`` is used
when the compiled module provides it; otherwise a kd-tree (scipy, imported lazily) picks candidate
triangles and the projection is done exactly in numpy. Without scipy a brute-force numpy search is
used (fine for small meshes, slow for large ones).

Regions (``region_labels``) are defined from landmark geometry only, so they work on any template
with the 25 landmarks; see the docstring there for the exact definitions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "CarriedPoints", "closest_points_on_mesh", "carry_template_to_truth", "carried_positions",
    "correspondence_errors", "correspondence_error_components", "summary", "REGION_NAMES", "region_labels", "per_region_summary",
    "body_frame",
]


# ----------------------------------------------------------------------------------------------
# exact point-triangle projection (vectorised; Ericson, Real-Time Collision Detection, 5.1.5)
# ----------------------------------------------------------------------------------------------
def _closest_on_triangles(p, a, b, c):
    """Closest points of p (k,3) on triangles (a,b,c) (k,3 each): returns (bary (k,3), dist2 (k,))."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    k = p.shape[0]
    bary = np.empty((k, 3))
    done = np.zeros(k, bool)

    def put(mask, u, v, w):
        m = mask & ~done
        bary[m, 0] = u[m] if np.ndim(u) else u
        bary[m, 1] = v[m] if np.ndim(v) else v
        bary[m, 2] = w[m] if np.ndim(w) else w
        done[m] = True

    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), 1.0, 0.0, 0.0)                      # vertex a
        put((d3 >= 0) & (d4 <= d3), 0.0, 1.0, 0.0)                     # vertex b
        vc = d1 * d4 - d3 * d2
        t = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t, t, 0.0)          # edge ab
        put((d6 >= 0) & (d5 <= d6), 0.0, 0.0, 1.0)                     # vertex c
        vb = d5 * d2 - d1 * d6
        t = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t, 0.0, t)          # edge ac
        va = d3 * d6 - d5 * d4
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), 0.0, 1 - t, t)  # edge bc
        den = va + vb + vc
        v = vb / den
        w = vc / den
        put(np.ones(k, bool), 1 - v - w, v, w)                          # face interior
    # degenerate triangles can give NaN: fall back to the nearest vertex
    bad = ~np.all(np.isfinite(bary), axis=1)
    if bad.any():
        dv = np.stack([np.sum((p[bad] - x[bad]) ** 2, axis=1) for x in (a, b, c)], axis=1)
        bary[bad] = np.eye(3)[np.argmin(dv, axis=1)]
    q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return bary, np.sum((p - q) ** 2, axis=1)


def _barycentric_of_points_on_faces(q, V, F, face):
    """Barycentrics of points q (k,3) lying on triangles F[face] (exact projection, clamped)."""
    tri = F[face]
    bary, _ = _closest_on_triangles(q, V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
    return bary


def _closest_numpy(points, V, F, chunk=20000):
    """Exact closest points with a kd-tree over triangle centroids (scipy) or brute force.

    Exactness: d0 = distance to the nearest mesh vertex bounds the true distance; any triangle
    with a point within d0 has its centroid within d0 + R (R = largest centroid-to-corner distance),
    so testing every triangle whose centroid lies in that ball is exact (R is taken per size group).
    """
    k = points.shape[0]
    face = np.empty(k, np.int64)
    bary = np.empty((k, 3))
    dist2 = np.empty(k)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cen = (A + B + C) / 3.0
    try:
        from scipy.spatial import cKDTree  # optional, imported lazily
    except ImportError:  # pragma: no cover - brute force for scipy-less installs
        cKDTree = None
    if cKDTree is None:
        step = max(1, int(2e7 // max(1, F.shape[0])))
        for s in range(0, k, step):
            p = points[s:s + step]
            n = p.shape[0]
            pp = np.repeat(p, F.shape[0], axis=0)
            b, d2 = _closest_on_triangles(pp, np.tile(A, (n, 1)), np.tile(B, (n, 1)), np.tile(C, (n, 1)))
            d2 = d2.reshape(n, -1)
            best = np.argmin(d2, axis=1)
            face[s:s + n] = best
            bary[s:s + n] = b.reshape(n, -1, 3)[np.arange(n), best]
            dist2[s:s + n] = d2[np.arange(n), best]
        return face, bary, np.sqrt(dist2)
    vtree = cKDTree(V[np.unique(F)])  # only vertices that belong to a triangle
    # triangles in size groups, each with its own bound R_g: a few big triangles then do not
    # widen the search for all the others (still exact: every triangle is tested with its group's R)
    r = np.sqrt(np.maximum.reduce([np.sum((X - cen) ** 2, 1) for X in (A, B, C)]))
    cuts = np.unique(np.quantile(r, [0.5, 0.9, 0.99, 1.0]))
    groups = []
    lo = -1.0
    for c in cuts:
        ids = np.nonzero((r > lo) & (r <= c))[0]
        lo = c
        if ids.size:
            groups.append((ids, cKDTree(cen[ids]), float(r[ids].max())))
    for s in range(0, k, chunk):
        p = points[s:s + chunk]
        n = p.shape[0]
        d0, _ = vtree.query(p)
        owners, idxs = [], []
        for ids, tree, Rg in groups:
            cand = tree.query_ball_point(p, d0 + Rg + 1e-9)
            lens = np.fromiter((len(c) for c in cand), np.int64, count=n)
            if lens.sum():
                owners.append(np.repeat(np.arange(n), lens))
                idxs.append(ids[np.concatenate([np.asarray(c, np.int64) for c in cand])])
        owner = np.concatenate(owners)
        idx = np.concatenate(idxs)
        b, d2 = _closest_on_triangles(p[owner], A[idx], B[idx], C[idx])
        # per owner: the smallest d2 (sort by owner, then d2; take each owner's first)
        order = np.lexsort((d2, owner))
        counts = np.bincount(owner, minlength=n)
        pick = order[np.r_[0, np.cumsum(counts)[:-1]]]
        face[s:s + n] = idx[pick]
        bary[s:s + n] = b[pick]
        dist2[s:s + n] = d2[pick]
    return face, bary, np.sqrt(dist2)


def _native_scene(V, F):
    try:
        from . import correspondence as corr  # noqa: F401
        scene = corr.RayScene(V, F)
        if hasattr(scene, "closest_points"):
            return scene
    except Exception:  # native core not built / wrapper not there yet: use numpy
        return None
    return None


def closest_points_on_mesh(points, vertices, faces, backend: str = "auto"):
    """Exact closest points of ``points`` (k,3) on the triangle mesh (vertices (n,3), faces (m,3)).

    Returns (face (k,) int64, barycentrics (k,3) summing to 1, distance (k,)).
    backend: "auto" (native RayScene.closest_points if available, else numpy/scipy), "native", "numpy".
    """
    P = _as_points(points, "points")
    V = _as_points(vertices, "vertices")
    F = np.ascontiguousarray(faces, dtype=np.int32)
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise ValueError(f"faces must be a non-empty (m, 3) integer array; got shape {F.shape}")
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise ValueError(f"faces index vertices 0..{V.shape[0] - 1}, but contain {F.min()}..{F.max()}")
    if backend not in ("auto", "native", "numpy"):
        raise ValueError(f"backend must be 'auto', 'native' or 'numpy', not {backend!r}")
    scene = _native_scene(V, F) if backend in ("auto", "native") else None
    if backend == "native" and scene is None:
        raise ValueError("the native RayScene.closest_points is not available (build the native core)")
    if scene is not None:
        res = scene.closest_points(P)
        res = res if isinstance(res, dict) else vars(res)
        face = np.asarray(res["face"], np.int64)
        q = np.asarray(res["points"], np.float64)
        if np.all(face >= 0):
            bary = _barycentric_of_points_on_faces(q, V, F, face)
            return face, bary, np.linalg.norm(P - q, axis=1)
    return _closest_numpy(P, V, F)


def _as_points(x, name):
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be a (k, 3) array; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return a


# ----------------------------------------------------------------------------------------------
# carrying and error
# ----------------------------------------------------------------------------------------------
@dataclass
class CarriedPoints:
    """Template vertices as barycentric points of the truth topology."""
    face: np.ndarray          # (k,) int64, index into truth faces
    bary: np.ndarray          # (k,3) float64, rows sum to 1
    distance: np.ndarray      # (k,) distance of each template vertex to the template truth surface


def carry_template_to_truth(template_vertices, template_truth_vertices, truth_faces, backend="auto"):
    """Closest point of every template vertex on the template subject's truth mesh.

    template_vertices (k,3): the template as used by the registration.
    template_truth_vertices (n,3), truth_faces (m,3): the template subject's ground truth.
    Returns (face (k,), barycentrics (k,3), distance (k,)) — also usable as ``CarriedPoints(*...)``.
    """
    return closest_points_on_mesh(template_vertices, template_truth_vertices, truth_faces, backend)


def carried_positions(subject_truth, truth_faces, face, bary):
    """Positions (k,3) of the barycentric points (face, bary) on a subject's truth mesh."""
    T = _as_points(subject_truth, "subject_truth")
    F = np.asarray(truth_faces)
    face = np.asarray(face, np.int64)
    bary = np.asarray(bary, np.float64)
    if bary.shape != (face.shape[0], 3):
        raise ValueError(f"barycentrics must be ({face.shape[0]}, 3); got {bary.shape}")
    tri = F[face]
    return np.einsum("ij,ijk->ik", bary, T[tri])


def correspondence_errors(registered, subject_truth, faces, face_idx, bary):
    """Dense-correspondence error (k,): |registered_j - carried_j| with carried_j on the subject's truth."""
    R = _as_points(registered, "registered")
    if R.shape[0] != np.asarray(face_idx).shape[0]:
        raise ValueError(f"registered has {R.shape[0]} vertices but {np.asarray(face_idx).shape[0]} "
                         "carried points were given: use the template the registration used")
    C = carried_positions(subject_truth, faces, face_idx, bary)
    return np.linalg.norm(R - C, axis=1)


def correspondence_error_components(registered, subject_truth, faces, face_idx, bary):
    """The error split into its part along the truth surface normal at the carried point and its
    tangential part (sliding along the surface, which normal rays cannot correct): (normal (k,), tangential (k,)),
    normal = |(registered - carried) . n|, tangential = |component orthogonal to n|."""
    R = _as_points(registered, "registered")
    T = _as_points(subject_truth, "subject_truth")
    tri = np.asarray(faces)[np.asarray(face_idx, np.int64)]
    n = np.cross(T[tri[:, 1]] - T[tri[:, 0]], T[tri[:, 2]] - T[tri[:, 0]])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
    d = R - carried_positions(T, faces, face_idx, bary)
    dn = np.einsum("ij,ij->i", d, n)
    return np.abs(dn), np.linalg.norm(d - dn[:, None] * n, axis=1)


def summary(errors) -> dict:
    """mean, median, p95, max (and n) of an error array (NaN entries ignored)."""
    e = np.asarray(errors, np.float64).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"n": int(e.size), "mean": float(e.mean()), "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)), "max": float(e.max())}


# ----------------------------------------------------------------------------------------------
# body regions from landmark geometry
# ----------------------------------------------------------------------------------------------
REGION_NAMES = ("torso", "arms", "legs", "head", "hands", "feet", "armpits", "crotch")
_REGION = {n: i for i, n in enumerate(REGION_NAMES)}

_REQUIRED = ("vertex", "sellion", "cervicale", "acromion_l", "acromion_r", "olecranon_l", "olecranon_r",
             "radial_styloid_l", "radial_styloid_r", "dactylion_l", "dactylion_r", "asis_l", "asis_r",
             "trochanterion_l", "trochanterion_r", "femoral_lateral_epicondyle_l",
             "femoral_lateral_epicondyle_r", "lateral_malleolus_l", "lateral_malleolus_r")

# Tunable constants of the region definitions (fractions of body measures from the landmarks).
AXILLA_DROP = 0.27      # axilla height: this fraction of the way from acromion down to trochanterion
AXILLA_LATERAL = 0.87   # axilla lateral offset: this fraction of the acromion's lateral offset
CROTCH_DROP = 0.55      # crotch point = mid-trochanterion + this x (mid-trochanterion - mid-ASIS)
BALL_RADIUS = 0.20      # armpit / crotch ball radius, as a fraction of the biacromial breadth
HAND_BALL = 0.80        # hand: within this x hand length of the styloid-dactylion midpoint
HEAD_LATERAL = 0.55     # head: lateral offset below this x the acromion's lateral offset


def body_frame(landmarks: dict):
    """An orthonormal body frame from landmarks: origin between the lateral malleoli,
    up (to the vertex), left (acromion_r -> acromion_l, made orthogonal to up), front.
    Returns (origin (3,), R (3,3) rows = left, front, up)."""
    L = {k: np.asarray(v, np.float64) for k, v in landmarks.items()}
    origin = 0.5 * (L["lateral_malleolus_l"] + L["lateral_malleolus_r"])
    up = L["vertex"] - origin
    up /= np.linalg.norm(up)
    left = L["acromion_l"] - L["acromion_r"]
    left -= up * (left @ up)
    left /= np.linalg.norm(left)
    front = np.cross(left, up)
    if (L["sellion"] - L["cervicale"]) @ front < 0:  # landmarks mirrored: keep front to the face
        front = -front
    return origin, np.stack([left, front, up])


def _dist_to_segments(P, pts):
    """Distance of P (k,3) to the polyline through pts (list of (3,))."""
    d = np.full(P.shape[0], np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = np.clip(((P - a) @ ab) / max(ab @ ab, 1e-30), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(P - (a + t[:, None] * ab), axis=1))
    return d


def region_labels(vertices, landmarks: dict) -> np.ndarray:
    """Body region (index into REGION_NAMES) of every vertex (k,3), from the 25-landmark geometry.

    Frame: ``body_frame`` (up from the malleoli midpoint to the vertex landmark, left from the
    acromia); h = height along up, x = signed lateral offset (side s: x*s > 0), all relative to the
    body midline. First match wins, in this order:
      hands   beyond the radial styloid along the forearm (olecranon -> styloid direction) and within
              HAND_BALL x hand length (styloid-dactylion) of the middle of the hand;
      feet    below the height of that side's lateral malleolus;
      head    (head and neck) above the cervicale height, with |x| < HEAD_LATERAL x acromion |x|;
      armpits within BALL_RADIUS x biacromial breadth of the axilla estimate: AXILLA_DROP of the way
              from acromion to trochanterion in height, AXILLA_LATERAL of the acromion's lateral
              offset, at the acromion's depth;
      crotch  within the same radius of mid-trochanterion + CROTCH_DROP x (mid-trochanterion -
              mid-ASIS) (below the pelvis, on the midline);
      arms    lateral beyond the axilla, above the crotch height, and nearer to the arm polyline
              (acromion-olecranon-styloid-dactylion) than to the leg polyline (trochanterion-
              epicondyle-malleolus) of that side;
      legs    below the crotch height;
      torso   the rest.
    The constants were calibrated on MakeHuman bodies (axilla = the scan simulator's armpit-hole
    centre, crotch = lowest midline point between the legs) and are module constants above.
    """
    P = _as_points(vertices, "vertices")
    missing = [n for n in _REQUIRED if n not in landmarks]
    if missing:
        raise ValueError("region labels need the landmarks " + ", ".join(missing))
    L = {k: np.asarray(v, np.float64) for k, v in landmarks.items()}
    origin, Rf = body_frame(L)
    loc = lambda p: (np.asarray(p) - origin) @ Rf.T  # noqa: E731  -> (x left, y front, h up)
    Q = loc(P)
    # midline from the acromia (x = 0 between them)
    mid_x = 0.5 * (loc(L["acromion_l"])[0] + loc(L["acromion_r"])[0])
    x = Q[:, 0] - mid_x
    h = Q[:, 2]
    breadth = float(np.linalg.norm(L["acromion_l"] - L["acromion_r"]))
    ball_r = BALL_RADIUS * breadth
    labels = np.full(P.shape[0], -1, np.int64)

    def claim(mask, name):
        m = mask & (labels < 0)
        labels[m] = _REGION[name]

    sides = (("_l", 1.0), ("_r", -1.0))
    # hands
    for sfx, _ in sides:
        ole, sty, dac = L["olecranon" + sfx], L["radial_styloid" + sfx], L["dactylion" + sfx]
        axis = sty - ole
        axis /= np.linalg.norm(axis)
        hand_len = np.linalg.norm(dac - sty)
        near = np.linalg.norm(P - 0.5 * (sty + dac), axis=1) < HAND_BALL * hand_len
        claim(((P - sty) @ axis > 0) & near, "hands")
    # feet
    for sfx, s in sides:
        hm = loc(L["lateral_malleolus" + sfx])[2]
        claim((h < hm) & (x * s > 0), "feet")
    # head
    acr_x = 0.5 * abs(loc(L["acromion_l"])[0] - loc(L["acromion_r"])[0])
    claim((h > loc(L["cervicale"])[2]) & (np.abs(x) < HEAD_LATERAL * acr_x), "head")
    # armpits
    axillae = {}
    for sfx, s in sides:
        a, t = loc(L["acromion" + sfx]), loc(L["trochanterion" + sfx])
        ax = np.array([mid_x + AXILLA_LATERAL * (a[0] - mid_x), a[1], a[2] + AXILLA_DROP * (t[2] - a[2])])
        axillae[sfx] = ax
        claim(np.linalg.norm(Q - ax, axis=1) < ball_r, "armpits")
    # crotch
    tm = 0.5 * (loc(L["trochanterion_l"]) + loc(L["trochanterion_r"]))
    am = 0.5 * (loc(L["asis_l"]) + loc(L["asis_r"]))
    crotch = tm + CROTCH_DROP * (tm - am)
    crotch[0] = mid_x
    claim(np.linalg.norm(Q - crotch, axis=1) < ball_r, "crotch")
    # arms
    for sfx, s in sides:
        arm = [L[n + sfx] for n in ("acromion", "olecranon", "radial_styloid", "dactylion")]
        leg = [L[n + sfx] for n in ("trochanterion", "femoral_lateral_epicondyle", "lateral_malleolus")]
        lateral = x * s > abs(axillae[sfx][0] - mid_x)
        claim(lateral & (h > crotch[2]) & (_dist_to_segments(P, arm) < _dist_to_segments(P, leg)), "arms")
    claim(h < crotch[2], "legs")
    claim(np.ones(P.shape[0], bool), "torso")
    return labels


def per_region_summary(errors, labels) -> dict:
    """{region name: summary(errors of its vertices)} plus 'all'. errors (k,) or (N,k) (pooled)."""
    e = np.asarray(errors, np.float64)
    lab = np.asarray(labels)
    if e.shape[-1] != lab.shape[0]:
        raise ValueError(f"errors cover {e.shape[-1]} vertices but labels {lab.shape[0]}")
    out = {}
    for i, name in enumerate(REGION_NAMES):
        m = lab == i
        out[name] = summary(e[..., m]) | {"vertices": int(m.sum())}
    out["all"] = summary(e) | {"vertices": int(lab.shape[0])}
    return out
