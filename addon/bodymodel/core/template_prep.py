"""Template preparation: a clean, closed template of even density from a scan (bpy-free).

    mesh, landmarks, report = prepare_template_mesh(mesh, landmarks, target_vertices=13000)

1. keep the largest connected piece (scan islands are dropped) and the vertices its faces use;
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

from .mesh_io import Mesh

__all__ = ["prepare_template_mesh", "boundary_loops", "fill_holes", "largest_component"]


def _lib():
    from .native import lib
    return lib


def _vertex_adjacency(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR adjacency (offsets (n+1,), neighbours) of the mesh's vertices, each edge once per direction."""
    f = np.asarray(faces, np.int64)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    key = np.unique(i * n + j)
    i, j = key // n, key % n
    return np.concatenate([[0], np.cumsum(np.bincount(i, minlength=n))]), j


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


def _fair(V: np.ndarray, adjacency, unknown: np.ndarray) -> np.ndarray:
    """Positions of the `unknown` vertices that make the uniform bi-Laplacian vanish there, every
    other vertex fixed. Dense and local (the unknowns, their 2-ring and the rows it needs): a
    closed hole has a few hundred new vertices at most, and numpy alone serves (no scipy)."""
    n = len(V)
    offsets, nbr = adjacency

    def rows_of(vs):   # (row vertex, neighbour) of every edge leaving the vertices vs
        counts = offsets[vs + 1] - offsets[vs]
        idx = np.repeat(offsets[vs] - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(counts.sum())
        return np.repeat(vs, counts), nbr[idx]

    _, n1 = rows_of(unknown)
    ring1 = np.unique(np.concatenate([unknown, n1]))
    ri, rj = rows_of(ring1)
    ring2 = np.unique(np.concatenate([ring1, rj]))
    local = -np.ones(n, np.int64)
    local[ring2] = np.arange(len(ring2))
    # L restricted to rows ring1 and columns ring2 (exact: a ring-1 vertex's neighbours are in ring 2)
    L = np.zeros((len(ring2), len(ring2)))
    L[local[ring1], local[ring1]] = np.diff(offsets)[ring1]
    L[local[ri], local[rj]] = -1.0
    L2 = L[local[unknown]][:, :] @ L                  # rows: the unknowns; columns: ring 2
    u = local[unknown]
    fixed = np.setdiff1d(np.arange(len(ring2)), u)
    X = np.linalg.solve(L2[:, u], -(L2[:, fixed] @ V[ring2[fixed]]))
    out = V.copy()
    out[unknown] = X
    return out


def _coupled_holes(starts, adjacency) -> list:
    """The new vertices of the closed holes, grouped so that holes within two rings of each other
    (their bi-Laplacian rows share unknowns) are faired together, exactly as one joint solve."""
    offsets, nbr = adjacency

    def grow(vs):
        counts = offsets[vs + 1] - offsets[vs]
        idx = np.repeat(offsets[vs] - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(counts.sum())
        return np.unique(np.concatenate([vs, nbr[idx]]))

    groups = [np.arange(a, b) for a, b in starts]
    reach = [grow(grow(grow(grow(g)))) for g in groups]   # 4 rings: rows 2 rings out meet
    merged = True
    while merged:
        merged = False
        for x in range(len(groups)):
            for y in range(x + 1, len(groups)):
                if np.intersect1d(reach[x], groups[y]).size:
                    groups[x] = np.concatenate([groups[x], groups[y]])
                    reach[x] = np.union1d(reach[x], reach[y])
                    del groups[y], reach[y]
                    merged = True
                    break
            if merged:
                break
    return groups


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
    # fairing: bi-Laplacian of the new vertices, the original ones fixed (hole by hole)
    adjacency = _vertex_adjacency(F2, len(V2))
    for unknown in _coupled_holes(starts, adjacency):
        V2 = _fair(V2, adjacency, unknown)
    return V2, np.ascontiguousarray(F2, dtype=np.int32), filled


def prepare_template_mesh(mesh: Mesh, landmarks: dict, *, target_vertices: int | None = None,
                          fill: bool = True) -> tuple[Mesh, dict, dict]:
    """(prepared mesh, re-snapped landmarks, report); see the module docstring."""
    from .correspondence import RayScene

    V, F = largest_component(mesh.vertices, mesh.faces)
    report = {"input_vertices": int(len(mesh.vertices)), "largest_piece_vertices": int(len(V))}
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
