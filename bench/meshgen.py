"""Mesh resizing for the scaling benchmark (numpy only): midpoint subdivision and vertex clustering.

These make templates / scans of a chosen size from a real mesh so that time can be plotted against
size on the same body. Quality is not the point (clustering can leave a few non-manifold spots);
the vertex and triangle counts are.
"""
from __future__ import annotations

import numpy as np


def subdivide_midpoint(V, F):
    """One 1-to-4 midpoint subdivision: (n,3),(m,3) -> (n + edges, 3), (4m, 3)."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e.sort(axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.ravel()
    mid = V.shape[0] + inv.reshape(3, -1).T  # (m,3): midpoints of edges 01, 12, 20
    Vn = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    Fn = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                         np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
    return Vn, Fn.astype(np.int32)


def cluster(V, F, cell):
    """Vertex clustering on a grid of `cell` size: cell means become vertices; degenerate and
    duplicate triangles are dropped; unreferenced vertices removed. Returns (V, F)."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    key = np.floor((V - V.min(axis=0)) / cell).astype(np.int64)
    _, cid = np.unique(key, axis=0, return_inverse=True)
    cid = cid.ravel()
    nc = cid.max() + 1
    cnt = np.bincount(cid, minlength=nc).astype(np.float64)
    C = np.stack([np.bincount(cid, V[:, k], minlength=nc) for k in range(3)], axis=1) / cnt[:, None]
    G = cid[F]
    ok = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 2] != G[:, 0])
    G = G[ok]
    srt = np.sort(G, axis=1)
    _, first = np.unique(srt, axis=0, return_index=True)
    G = G[np.sort(first)]
    used = np.unique(G)
    remap = np.full(nc, -1, np.int64)
    remap[used] = np.arange(used.size)
    return C[used], remap[G].astype(np.int32)


def resize(V, F, target_vertices, tol=0.04, max_iter=30):
    """A mesh of about `target_vertices` vertices (within tol) from (V, F): subdivides first when
    the target is larger than the mesh, then clusters with a bisected cell size."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int32)
    while V.shape[0] < target_vertices * 1.2:
        V, F = subdivide_midpoint(V, F)
    if abs(V.shape[0] - target_vertices) <= tol * target_vertices:
        return V, F
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    lo, hi = 1e-6 * diag, 0.2 * diag  # small cell -> many vertices
    best = (V, F)
    for _ in range(max_iter):
        mid = np.sqrt(lo * hi)
        Vc, Fc = cluster(V, F, mid)
        best = (Vc, Fc)
        n = Vc.shape[0]
        if abs(n - target_vertices) <= tol * target_vertices:
            break
        if n > target_vertices:
            lo = mid
        else:
            hi = mid
    return best


def resize_faces(V, F, target_faces, tol=0.05):
    """A mesh of about `target_faces` triangles (a closed surface has ~2x faces as vertices)."""
    F = np.asarray(F)
    if F.shape[0] * 1.2 < target_faces and abs(4 * F.shape[0] - target_faces) <= tol * target_faces * 4:
        return subdivide_midpoint(V, F)
    ratio = F.shape[0] / max(1, np.asarray(V).shape[0])
    return resize(V, F, int(round(target_faces / ratio)), tol=tol)
