"""Skinning weights for the humanoid rig, computed from arrays (bpy-free: numpy only).

bone_weights(vertices (n,3), faces (m,3), heads (B,3), tails (B,3)) -> (n,B) float32, rows sum to 1.

1. Each vertex gets the bone segment it is nearest to (Euclidean).
2. Bleeding is removed: of each bone's vertices only the connected surface patch that contains
   its most clearly nearest vertex is kept (a hand hanging beside the hip does not capture
   hip vertices); the others take the label of their surface neighbours.
3. The one-hot labels are diffused over the mesh's edges, so weights blend smoothly across the
   joints over about 4 % of the stature.
Deterministic; a 50k-vertex mesh with 21 bones takes about a second.
"""
from __future__ import annotations

import numpy as np


def segment_distances(P, heads, tails) -> np.ndarray:
    """(n,B) distance of each point to each segment head->tail."""
    P = np.asarray(P, np.float64)
    H = np.asarray(heads, np.float64)
    T = np.asarray(tails, np.float64)
    out = np.empty((len(P), len(H)))
    for b in range(len(H)):
        d = T[b] - H[b]
        L2 = float(d @ d) or 1e-30
        t = np.clip((P - H[b]) @ d / L2, 0.0, 1.0)
        out[:, b] = np.linalg.norm(P - (H[b] + t[:, None] * d), axis=1)
    return out


def mesh_edges(faces, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e.sort(axis=1)
    e = np.unique(e[e[:, 0] != e[:, 1]], axis=0)
    return e[:, 0], e[:, 1]


def _scatter_min(target, idx, vals) -> None:
    """target[idx] = min(target[idx], vals), repeated indices allowed (faster than np.minimum.at)."""
    if len(idx) == 0:
        return
    order = np.lexsort((vals, idx))
    uniq, first = np.unique(idx[order], return_index=True)
    target[uniq] = np.minimum(target[uniq], vals[order][first])


def connected_components(n: int, ea, eb) -> np.ndarray:
    """Component label (the smallest vertex index) of each vertex of the graph (ea, eb)."""
    c = np.arange(n)
    if len(ea) == 0:
        return c
    while True:
        m = np.minimum(c[ea], c[eb])
        _scatter_min(c, c[ea], m)
        _scatter_min(c, c[eb], m)
        while True:
            c2 = c[c]
            if np.array_equal(c2, c):
                break
            c = c2
        if np.array_equal(c[ea], c[eb]):
            return c


def _propagate_labels(labels, ea, eb, max_iter=10000):
    """Fills labels == -1 from labelled neighbours (smallest label wins ties)."""
    labels = labels.copy()
    for _ in range(max_iter):
        todo = labels < 0
        if not todo.any():
            break
        cand = np.full(len(labels), np.iinfo(np.int64).max)
        la, lb = labels[ea], labels[eb]
        sel = todo[ea] & (lb >= 0)
        _scatter_min(cand, ea[sel], lb[sel])
        sel = todo[eb] & (la >= 0)
        _scatter_min(cand, eb[sel], la[sel])
        fill = todo & (cand < np.iinfo(np.int64).max)
        if not fill.any():
            break
        labels[fill] = cand[fill]
    return labels


def bone_weights(vertices, faces, heads, tails, *, blend=0.04, max_iterations=80) -> np.ndarray:
    V = np.asarray(vertices, np.float64).reshape(-1, 3)
    H = np.asarray(heads, np.float64).reshape(-1, 3)
    T = np.asarray(tails, np.float64).reshape(-1, 3)
    n, B = len(V), len(H)
    if n == 0 or B == 0:
        return np.zeros((n, B), np.float32)
    D = segment_distances(V, H, T)
    labels = np.argmin(D, axis=1).astype(np.int64)
    ea, eb = mesh_edges(faces, n)

    # 2. keep, per bone, the patch that holds the vertex nearest the bone's middle
    same = labels[ea] == labels[eb]
    comp = connected_components(n, ea[same], eb[same])
    # the core of a bone: its vertex that is most clearly nearer to it than to any other bone
    Ds = np.sort(D, axis=1)
    margin = (Ds[:, 1] - Ds[:, 0]) if B > 1 else np.ones(n)
    keep = np.zeros(n, bool)
    for b in range(B):
        idx = np.flatnonzero(labels == b)
        if len(idx) == 0:
            continue
        core = idx[np.argmax(margin[idx])]
        keep |= comp == comp[core]
    # keep whole disconnected mesh islands (fingers, fragments) that hold no core at all
    island = connected_components(n, ea, eb)
    has_core = np.zeros(n, bool)
    has_core[np.unique(island[keep])] = True
    keep |= ~has_core[island]
    labels = np.where(keep, labels, -1)
    labels = _propagate_labels(labels, ea, eb)
    unfilled = labels < 0
    labels[unfilled] = np.argmin(D[unfilled], axis=1)

    # 3. diffuse the one-hot labels over the edges
    W = np.zeros((n, B), np.float32)
    W[np.arange(n), labels] = 1.0
    if len(ea):
        lens = np.linalg.norm(V[ea] - V[eb], axis=1)
        mean_edge = float(np.median(lens)) or 1.0
        extent = float(np.ptp(V, axis=0).max()) or 1.0
        iters = int(min(max_iterations, max(2, (blend * extent / mean_edge) ** 2 / 4)))
        src = np.concatenate([ea, eb])
        dst = np.concatenate([eb, ea])
        order = np.argsort(src, kind="stable")
        src, dst = src[order], dst[order]
        deg = np.bincount(src, minlength=n).astype(np.float32)
        starts = np.searchsorted(src, np.arange(n))
        has = deg > 0
        inv_deg = (0.5 / np.maximum(deg[has], 1))[:, None]
        st = starts[has]
        for _ in range(iters):
            # only bones present around a vertex matter: diffuse the columns that are in use
            acc = np.add.reduceat(W[dst], st, axis=0)
            W[has] = 0.5 * W[has] + acc * inv_deg
    W[W < 1e-3] = 0.0
    W /= W.sum(axis=1, keepdims=True)
    return W
