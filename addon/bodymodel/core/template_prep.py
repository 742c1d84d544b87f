"""Template preparation: a clean, closed template of even density from a scan (bpy-free).

    mesh, landmarks, report = prepare_template_mesh(mesh, landmarks, target_vertices=13000)

1. make vertices at exactly the same position one (an unwelded file: a triangle soup, split texture
   seams), wind the faces outward (a scan exported inside out or wound every which way), then keep
   the largest connected piece (scan islands are dropped) and the vertices its faces use;
2. close every boundary loop (crown, armpits, soles, random holes): concentric rings from the rim
   to its centroid, triangulated with the rim's orientation, then faired: the new vertices solve
   the bi-Laplacian (uniform weights) with every original vertex fixed, so the patch continues the
   surrounding curvature instead of lying flat;
3. even out the density to target_vertices with quadric edge-collapse decimation (native
   ``decimate``), which keeps the shape where it is curved and removes vertices where it is flat;
4. re-snap the landmarks onto the prepared surface (closest point).
The result is what registration uses and what OUT/template.ply must hold.
"""
from __future__ import annotations

import numpy as np

from .mesh_io import Mesh, merge_coincident_vertices

__all__ = ["prepare_template_mesh", "boundary_loops", "fill_holes", "largest_component"]


def _lib():
    from .native import lib
    return lib


def face_components(faces: np.ndarray) -> np.ndarray:
    """Connected piece of every face (m,) (faces sharing a vertex are connected), numbered from 0
    in the order of each piece's smallest vertex index (the native graph_components)."""
    from .native import lib

    f = np.ascontiguousarray(faces, np.int32)
    if f.size == 0:
        return np.zeros(0, np.int64)
    n = int(f.max()) + 1
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    root = np.asarray(lib.graph_components(n, np.ascontiguousarray(edges[:, 0]),
                                           np.ascontiguousarray(edges[:, 1])), np.int64)
    return np.unique(root[f[:, 0]], return_inverse=True)[1].reshape(-1)


def largest_component(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The largest face-connected piece (by face count), compacted (unused vertices dropped)."""
    n = len(vertices)
    f = np.asarray(faces, np.int64)
    face_label = face_components(f)
    values, counts = np.unique(face_label, return_counts=True)
    kf = f[face_label == values[np.argmax(counts)]]
    used = np.unique(kf)
    remap = -np.ones(n, np.int64)
    remap[used] = np.arange(len(used))
    return np.ascontiguousarray(vertices[used]), np.ascontiguousarray(remap[kf], dtype=np.int32)


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Boundary loops as vertex index arrays, each in the direction of its faces' half-edges."""
    f = np.asarray(faces, np.int64)
    he = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    boundary = he[~np.isin(key, rev)]
    nxt: dict[int, list[int]] = {}
    for a, b in boundary:
        nxt.setdefault(int(a), []).append(int(b))
    loops = []
    while nxt:
        start = next(iter(nxt))
        loop = [start]
        cur = start
        while True:
            outs = nxt.get(cur)
            if not outs:
                break
            b = outs.pop()
            if not outs:
                del nxt[cur]
            if b == start:
                break
            loop.append(b)
            cur = b
        if len(loop) >= 3:
            loops.append(np.array(loop, np.int64))
    return loops


def fill_holes(vertices: np.ndarray, faces: np.ndarray, *, max_loop_fraction: float = 0.5):
    """Closes every boundary loop (see the module docstring). Loops with more than
    max_loop_fraction of all boundary vertices AND more than half the mesh's extent are kept open
    (that is not a hole but the mesh's own rim). Returns (vertices, faces, n_filled)."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    loops = boundary_loops(F)
    if not loops:
        return V.copy(), F.astype(np.int32), 0
    extent = float(np.linalg.norm(V.max(0) - V.min(0)))
    new_v, new_f = [V], [F]
    n = len(V)
    filled = 0
    starts = []   # (first, last + 1) new vertex of each closed hole
    for loop in loops:
        p = V[loop]
        c = p.mean(axis=0)
        if np.linalg.norm(p.max(0) - p.min(0)) > 0.5 * extent:
            continue
        first = n
        m = len(loop)
        edge = float(np.mean(np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1)))
        radius = float(np.mean(np.linalg.norm(p - c, axis=1)))
        rings = max(1, int(round(radius / max(edge, 1e-12))))
        outer = loop
        for r in range(1, rings):
            pts = c + (p - c) * (1.0 - r / rings)
            inner = np.arange(n, n + m)
            n += m
            new_v.append(pts)
            o1, i1 = np.roll(outer, -1), np.roll(inner, -1)
            new_f.append(np.stack([o1, outer, inner], axis=1))
            new_f.append(np.stack([o1, inner, i1], axis=1))
            outer = inner
        centre = n
        n += 1
        new_v.append(c[None])
        new_f.append(np.stack([np.roll(outer, -1), outer, np.full(m, centre)], axis=1))
        starts.append((first, n))
        filled += 1
    if not filled:
        return V.copy(), F.astype(np.int32), 0
    V2 = np.concatenate(new_v)
    F2 = np.concatenate(new_f)
    # fairing: the bi-Laplacian of the new vertices vanishes, the original ones fixed (one sparse solve)
    F2 = np.ascontiguousarray(F2, dtype=np.int32)
    unknown = np.concatenate([np.arange(a, b) for a, b in starts]).astype(np.int32)
    V2 = np.asarray(_lib().fair_vertices(np.ascontiguousarray(V2, np.float64), F2, unknown))
    return V2, F2, filled


def prepare_template_mesh(mesh: Mesh, landmarks: dict, *, target_vertices: int | None = None,
                          fill: bool = True) -> tuple[Mesh, dict, dict]:
    """(prepared mesh, re-snapped landmarks, report); see the module docstring."""
    from .correspondence import RayScene

    V, F, merged = merge_coincident_vertices(mesh.vertices, mesh.faces)
    oriented = _lib().orient_outward(np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int32))
    V, F = largest_component(V, oriented["faces"])
    report = {"input_vertices": int(len(mesh.vertices)), "coincident_vertices_merged": merged,
              "faces_turned_outward": int(oriented["faces_turned"]), "largest_piece_vertices": int(len(V))}
    if fill:
        V, F, filled = fill_holes(V, F)
        report["holes_filled"] = int(filled)
        report["open_loops_left"] = len(boundary_loops(F))
    if target_vertices is not None:
        if target_vertices < 100:
            raise ValueError(f"--template-vertices must be at least 100, got {target_vertices}")
        if target_vertices < len(V):
            d = _lib().decimate(np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int32),
                                int(target_vertices))
            V, F = d["vertices"], d["faces"]
    V = np.ascontiguousarray(V, np.float64)
    F = np.ascontiguousarray(F, np.int32)
    scene = RayScene(V, F)
    names = list(landmarks)
    pts = np.array([landmarks[k] for k in names], np.float64)
    snapped = scene.closest_points(pts)
    new_lms = {k: np.asarray(snapped["points"][i], np.float64) for i, k in enumerate(names)}
    report["vertices"] = int(len(V))
    report["faces"] = int(len(F))
    report["landmark_snap_max"] = float(np.nanmax(snapped["distance"])) if names else 0.0
    return Mesh(vertices=V, faces=F), new_lms, report
