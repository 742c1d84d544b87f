"""Skinning weights for the humanoid rig, computed from arrays (bpy-free: numpy, native when built).

bone_weights(vertices (n,3), faces (m,3), heads (B,3), tails (B,3)) -> (n,B) float32, rows sum to 1.

1. Each vertex gets the bone segment it is nearest to (Euclidean).
2. Bleeding is removed: of each bone's vertices only the connected surface patch that contains
   its most clearly nearest vertex is kept (a hand hanging beside the hip does not capture
   hip vertices), and with the rig's parents also the patches that border one of the bone's
   children (a short pelvis between wide hips has two: belly and buttocks); the others take the
   label of their surface neighbours.
3. The one-hot labels are diffused over the mesh's edges, so weights blend smoothly across the
   joints over about 4 % of the stature (`blend`).
With the rig's parents, the blends are one-sided where a limb leaves the trunk (on the limb's
side, see bone_weights and cut_weights) and centred at the joints along a limb: the add-on's rig,
where posing must not drag the torso.
Deterministic. The distances, edges and graph steps (components, label fill, diffusion) run in
the native module when it is loaded (skinning.hpp: the same rules), otherwise in numpy: a
97k-vertex template with 21 bones takes ~0.3 s instead of ~8 s on 2 cores. Labels, components and
fills are the same integers; the diffused weights agree to float32 rounding (on the benchmark's
97k-vertex template, bit for bit); tests/python/test_skinning.py holds the two to that.
"""
from __future__ import annotations

import numpy as np


_BLOCK = 8192


def segment_distances(P, heads, tails) -> np.ndarray:
    """(n,B) distance of each point to each segment head->tail."""
    P = np.asarray(P, np.float64)
    H = np.asarray(heads, np.float64)
    T = np.asarray(tails, np.float64)
    out = np.empty((len(P), len(H)))
    # In blocks of rows: per element the same operations as on the whole array (the same bits; the
    # labels below break near-ties by them), with temporaries that stay in the cache.
    for r0 in range(0, len(P), _BLOCK):
        Pb = P[r0:r0 + _BLOCK]
        ob = out[r0:r0 + _BLOCK]
        for b in range(len(H)):
            d = T[b] - H[b]
            L2 = float(d @ d) or 1e-30
            t = np.clip((Pb - H[b]) @ d / L2, 0.0, 1.0)
            ob[:, b] = np.linalg.norm(Pb - (H[b] + t[:, None] * d), axis=1)
    return out


def _native():
    """The compiled module when it has the skinning steps, else None (numpy fallback)."""
    try:
        from .native import lib
    except ImportError:
        return None
    return lib if hasattr(lib, "diffuse_labels") else None


def _distances_and_labels(V, H, T):
    """D (n,B) point-to-bone distances, labels (n,) the nearest bone (the first of equals) and
    margin (n,) the second-nearest distance less the nearest (ones for a single bone).

    Natively, D is rounded a little differently from segment_distances (~1e-13 of the coordinates:
    numpy's dot product is BLAS's), which only matters where two bones are equally near to that
    precision: the back of a bent joint, where both segments' nearest point is the joint itself
    (~1.5 % of a body's vertices). Those rows are recomputed in numpy, so every label is the one
    segment_distances gives."""
    n, B = len(V), len(H)
    lib = _native()
    if lib is not None:
        D = lib.segment_distances(*(np.ascontiguousarray(a, np.float64) for a in (V, H, T)))
    else:
        D = segment_distances(V, H, T)
    if B == 1:
        return D, np.zeros(n, np.int64), np.ones(n)

    def nearest_two(D):
        labels = np.argmin(D, axis=1)
        d0 = D[np.arange(len(D)), labels]
        D2 = D.copy()
        D2[np.arange(len(D)), labels] = np.inf
        return labels, d0, D2.min(axis=1)   # the next one (equal to d0 where two bones tie)

    labels, d0, d1 = nearest_two(D)
    if lib is not None:
        scale = max(float(np.abs(V).max(initial=0.0)), float(np.abs(H).max()), float(np.abs(T).max()), 1.0)
        near = np.flatnonzero(d1 - d0 <= 1e-9 * scale)
        if near.size:
            D[near] = segment_distances(V[near], H, T)
            labels[near], d0[near], d1[near] = nearest_two(D[near])
    return D, labels.astype(np.int64), d1 - d0


def mesh_edges(faces, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """The undirected edges (ea < eb), each once, sorted by (ea, eb); int64."""
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    n = max(int(n_vertices), int(F.max()) + 1) if F.size else int(n_vertices)
    lib = _native()
    if lib is not None and F.size and F.min() >= 0:
        E = lib.mesh_edges(np.ascontiguousarray(F, np.int32), n).astype(np.int64)
        return E[:, 0], E[:, 1]
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e.sort(axis=1)
    e = e[e[:, 0] != e[:, 1]]
    if len(e) == 0:
        return e[:, 0], e[:, 1]
    # one int64 key per edge: np.unique on it is the row-wise unique in the same (lexicographic) order
    key = np.unique(e[:, 0] * n + e[:, 1])
    return key // n, key % n


def _scatter_min(target, idx, vals) -> None:
    """target[idx] = min(target[idx], vals), repeated indices allowed (faster than np.minimum.at)."""
    if len(idx) == 0:
        return
    order = np.lexsort((vals, idx))
    uniq, first = np.unique(idx[order], return_index=True)
    target[uniq] = np.minimum(target[uniq], vals[order][first])


def _int32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int32)


def connected_components(n: int, ea, eb) -> np.ndarray:
    """Component label (the smallest vertex index) of each vertex of the graph (ea, eb)."""
    lib = _native()
    if lib is not None:
        return lib.graph_components(int(n), _int32(ea), _int32(eb)).astype(np.int64)
    return _connected_components_numpy(n, ea, eb)


def _connected_components_numpy(n: int, ea, eb) -> np.ndarray:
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
    """Fills labels == -1 from labelled neighbours (smallest label wins ties), one layer per sweep."""
    lib = _native()
    if lib is not None:
        return lib.propagate_labels(_int32(labels), _int32(ea), _int32(eb), int(max_iter)).astype(np.int64)
    return _propagate_labels_numpy(labels, ea, eb, max_iter)


def _propagate_labels_numpy(labels, ea, eb, max_iter=10000):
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


def descendants(parents) -> np.ndarray:
    """(B,B) bool: [p, c] when bone c is below bone p in the hierarchy (not p itself)."""
    parents = np.asarray(parents, np.int64).reshape(-1)
    B = len(parents)
    out = np.zeros((B, B), bool)
    for c in range(B):
        p, seen = parents[c], 0
        while p >= 0 and seen <= B:
            out[p, c] = True
            p, seen = parents[p], seen + 1
    return out


def cut_weights(parents) -> np.ndarray:
    """(B,B) bool: [p, c] when a vertex whose own bone is p takes no weight of bone c: the bones
    below p, except p's child where p is a bone along a limb (one child: thigh, shin, upper arm,
    spine, ...). So the trunk's branch joints (pelvis to thighs and spine, chest to clavicles and
    neck) are one-sided, and a raised arm or thigh leaves the torso in place, while a knee or an
    elbow blends on both sides of the joint, as a bending knee's skin does (a blend on the shin's
    side alone pinched the back of a knee bent 90 degrees)."""
    P = np.asarray(parents, np.int64).reshape(-1)
    out = descendants(P)
    branch = np.bincount(P[P >= 0], minlength=len(P)) > 1
    for c in np.flatnonzero(P >= 0):
        if not branch[P[c]]:
            out[P[c], c] = False
    return out


def bone_weights(vertices, faces, heads, tails, *, blend=0.04, max_iterations=80,
                 parents=None, seam: float = 1.0, max_influences: int | None = None) -> np.ndarray:
    """parents (B,): one-sided blends. The labels of each child bone next to its parent's region
    are given to the parent first (_erode_children), then after the diffusion a vertex whose
    nearest bone (after step 2) is p takes no weight from the bones that cut_weights names
    (those below p, but a limb bone's own child): a raised thigh or arm does not pull the pelvis
    or the chest with it, and the blend across a branch joint lies on the limb's side, so it can
    be wide (few stretched faces) without dragging the torso. The add-on's rig uses it
    (model_object.build_rig, blend 0.08); the registration's pre-alignment does not.
    The step the cut leaves where a limb meets the trunk is then smoothed by diffusing the
    weights over seam * blend (0 leaves it). On three models (the demo mannequins', two of the
    shared population; 60-degree limb turns, bench/rig_quality_in_blender.py) the worst turn
    stretches 0.08 / 0.07 / 0.13 % of the faces more than 3x; seam 0.5 gave 0.23 / 0.16 / 0.20 %
    (measured before the knees were centred).
    max_influences: each vertex keeps only its that many largest weights (renormalised), as a
    glTF file (and most engines) skins: 4. The rig uses it, so the body Blender deforms is the
    one an engine reads; without it the exporter drops the rest itself, and the re-imported
    glTF differed from Blender's body by 0.66 mm where five bones meet (tests/blender/test_exports)."""
    V = np.asarray(vertices, np.float64).reshape(-1, 3)
    H = np.asarray(heads, np.float64).reshape(-1, 3)
    T = np.asarray(tails, np.float64).reshape(-1, 3)
    n, B = len(V), len(H)
    if n == 0 or B == 0:
        return np.zeros((n, B), np.float32)
    D, labels, margin = _distances_and_labels(V, H, T)
    ea, eb = mesh_edges(faces, n)

    # 2. keep, per bone, the patch that holds the vertex nearest the bone's middle
    same = labels[ea] == labels[eb]
    comp = connected_components(n, ea[same], eb[same])
    # the core of a bone: its vertex that is most clearly nearer to it than to any other bone
    keep = np.zeros(n, bool)
    for b in range(B):
        idx = np.flatnonzero(labels == b)
        if len(idx) == 0:
            continue
        core = idx[np.argmax(margin[idx])]
        keep |= comp == comp[core]
    if parents is not None and len(parents) == B:
        # a trunk bone's region can be split in two by its children's (a short pelvis between
        # wide hips: the belly and the buttocks): a patch that borders a child bone's vertices
        # is the bone's own too, not a bleed (a bleeding patch, a hand's on the hip, borders no
        # child of its bone). Dropped, the buttocks went to the thighs and a raised thigh
        # dragged them across the midline.
        P = np.asarray(parents, np.int64)
        la, lb = labels[ea], labels[eb]
        keep |= np.isin(comp, np.concatenate([comp[ea][P[lb] == la], comp[eb][P[la] == lb]]))
    # keep whole disconnected mesh islands (fingers, fragments) that hold no core at all
    island = connected_components(n, ea, eb)
    has_core = np.zeros(n, bool)
    has_core[np.unique(island[keep])] = True
    keep |= ~has_core[island]
    labels = np.where(keep, labels, -1)
    labels = _propagate_labels(labels, ea, eb)
    unfilled = labels < 0
    labels[unfilled] = np.argmin(D[unfilled], axis=1)

    owner = labels
    if parents is not None and len(parents) == B and len(ea):
        # one-sided: the child's band next to its parent's region becomes the parent's before the
        # diffusion, so the child's weight has faded to ~0 where the parent's vertices begin
        labels = _erode_children(labels, np.asarray(parents, np.int64), ea, eb, V, blend)

    # 3. diffuse the one-hot labels over the edges
    extent = float(np.ptp(V, axis=0).max()) or 1.0
    mean_edge = 1.0
    if len(ea):
        lens = np.linalg.norm(V[ea] - V[eb], axis=1)
        mean_edge = float(np.median(lens)) or 1.0
        iters = int(min(max_iterations, max(2, (blend * extent / mean_edge) ** 2 / 4)))
        lib = _native()
        if lib is not None:
            # one thread: the steps are memory-bound, and on 2 shared cores a second thread only
            # adds a barrier wait per step (measured: slower, by wall and by CPU time)
            W = lib.diffuse_labels(_int32(labels), B, _int32(ea), _int32(eb), iters, 1)
        else:
            W = _diffuse_numpy(labels, B, ea, eb, iters)
    else:
        W = np.zeros((n, B), np.float32)
        W[np.arange(n), labels] = 1.0
    if parents is not None and len(parents) == B:
        below = cut_weights(parents)
        W = np.where(below[owner], np.float32(0.0), W)
        W[np.arange(n), owner] = np.maximum(W[np.arange(n), owner], 1e-3)
        if len(ea) and seam > 0:
            # the cut leaves a step where a limb's vertices meet a trunk bone's that is not the
            # limb's parent (the armpit: upper arm against spine), where the erosion above does
            # not reach: a short diffusion of the weights themselves, over seam * the blend
            # width, with the cut held in every step (a vertex keeps no weight of the bones
            # below its own), so the step fades on the limb's side and the trunk stays put
            W /= W.sum(axis=1, keepdims=True)
            seam_iters = int(max(1, (seam * blend * extent / mean_edge) ** 2 / 4))
            W = _diffuse_weights(W, ea, eb, seam_iters, zero=below[owner])
    W[W < 1e-3] = 0.0
    if max_influences is not None and 0 < max_influences < B:
        drop = np.argsort(-W, axis=1, kind="stable")[:, max_influences:]
        np.put_along_axis(W, drop, np.float32(0.0), axis=1)
    W /= W.sum(axis=1, keepdims=True)
    return W


def _erode_children(labels, parents, ea, eb, V, blend: float, share: float = 0.5,
                    share_along: float = 0.1) -> np.ndarray:
    """Labels with each child bone's vertices next to its parent's region relabelled to the
    parent, over share * blend * extent (in edge hops) where a limb branches off the trunk (the
    parent has several children: thighs off the pelvis, clavicles and neck off the chest) and
    share_along * blend * extent at the joints along a limb (shoulder, elbow, knee, ...)."""
    parents = np.asarray(parents, np.int64)
    branch = np.bincount(parents[parents >= 0], minlength=len(parents)) > 1
    lens = np.linalg.norm(V[ea] - V[eb], axis=1)
    unit = blend * (float(np.ptp(V, axis=0).max()) or 1.0) / (float(np.median(lens)) or 1.0)
    hops_branch, hops_along = int(round(share * unit)), int(round(share_along * unit))
    out = labels.copy()
    for step in range(max(hops_branch, hops_along)):
        ok = branch if step >= hops_along else np.ones(len(parents), bool)
        if step >= hops_branch:
            ok = ok & ~branch
        la, lb = out[ea], out[eb]
        # an edge from a parent-labelled vertex to its child's: the child's end joins the parent
        a_to_b = (lb >= 0) & (la >= 0) & (parents[np.maximum(lb, 0)] == la) & ok[np.maximum(la, 0)]
        b_to_a = (la >= 0) & (lb >= 0) & (parents[np.maximum(la, 0)] == lb) & ok[np.maximum(lb, 0)]
        if not (a_to_b.any() or b_to_a.any()):
            break
        new = out.copy()
        new[eb[a_to_b]] = la[a_to_b]
        new[ea[b_to_a]] = lb[b_to_a]
        out = new
    return out


def _diffuse_numpy(labels, B: int, ea, eb, iters: int) -> np.ndarray:
    """The numpy form of native diffuse_labels: W_i <- W_i / 2 + (sum of the neighbours' W) / (2 deg_i)."""
    n = len(labels)
    W = np.zeros((n, B), np.float32)
    W[np.arange(n), labels] = 1.0
    return _diffuse_weights(W, ea, eb, iters)


def _diffuse_weights(W, ea, eb, iters: int, zero=None) -> np.ndarray:
    """(n,B) float32: iters steps of W_i <- W_i / 2 + (sum of the neighbours' W) / (2 deg_i);
    zero (n,B) bool: entries held at 0 after every step."""
    W = np.array(W, np.float32)
    n = len(W)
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
        acc = np.add.reduceat(W[dst], st, axis=0)
        W[has] = 0.5 * W[has] + acc * inv_deg
        if zero is not None:
            W[zero] = 0.0
    return W
