"""Quality figures of a statistical shape model (bpy-free, numpy + the native PCA).

All distances are mean per-vertex Euclidean distances (the data's units, mm), computed in the
model's rigidly aligned frame (generalized Procrustes, as build-model does by default).

- compactness(m): cumulative explained variance ratio of the first m components.
- generalization(m): leave-one-out: PCA of the other N-1 shapes with m components; the left-out
  shape (aligned to that model's reference) is projected and reconstructed; mean vertex error,
  averaged over the N shapes. How well the model describes a body it has not seen.
- specificity(m): random shapes b_j ~ N(0, sigma_j^2) of the full-data model with m components;
  distance of each to its nearest training shape, averaged over the samples. How realistic the
  model's shapes are.
- PC1-stature correlation: Pearson r between b_1 of the training shapes and their stature (the
  extent along the vertical axis, +Z by the data's convention, of each registered shape).
- shape_key_artifacts: what an artist sees on the shape keys. For PC j = 1..n at +sigma and
  -sigma standard deviations (x = mean + s sqrt(var_j) P_j), the fraction of faces whose normal
  is turned by more than fold_deg from the same face's normal on the mean ("folded faces"), and
  the roughness: the mean over interior edges of the change of the signed dihedral angle (degrees)
  from the mean to x. Needs only the model file (mean, components, variances, faces).
"""
from __future__ import annotations

import numpy as np

from .mesh_geometry import face_cross
from .pca import fit_pca

__all__ = ["compactness", "generalization", "specificity", "stature_of", "pc_stature_correlation",
           "model_quality", "shape_key_artifacts", "format_shape_key_artifacts"]


def compactness(explained_ratio) -> np.ndarray:
    return np.cumsum(np.asarray(explained_ratio, dtype=np.float64))


def generalization(shapes, max_components: int, align: str = "rigid") -> np.ndarray:
    """(max_components,) mean leave-one-out reconstruction error for m = 1..max_components."""
    S = np.asarray(shapes, dtype=np.float64)
    n = S.shape[0]
    if n < 3:
        raise ValueError(f"leave-one-out generalization needs at least 3 shapes, got {n}")
    m_max = min(int(max_components), n - 2)
    errs = np.zeros((n, m_max))
    for i in range(n):
        pca = fit_pca(np.delete(S, i, axis=0), m_max, align=align)
        x = pca.align(S[i])
        b = pca.project(x)
        for m in range(1, m_max + 1):
            rec = pca.reconstruct(b[:m])
            errs[i, m - 1] = np.linalg.norm(rec - x, axis=1).mean()
    return errs.mean(axis=0)


def specificity(shapes, max_components: int, samples: int = 200, seed: int = 0, align: str = "rigid",
                max_vertices: int = 2000) -> np.ndarray:
    """(max_components,) mean distance of random model shapes to their nearest training shape.

    The mean vertex distance is estimated on a fixed random subset of max_vertices vertices
    (all of them for smaller meshes): an unbiased estimate that keeps 40 x 200 comparisons cheap."""
    S = np.asarray(shapes, dtype=np.float64)
    pca = fit_pca(S, max_components, align=align)
    train = pca.alignment["aligned"] if pca.alignment is not None else S
    rng = np.random.default_rng(seed)
    k = S.shape[1]
    sub = np.sort(rng.choice(k, max_vertices, replace=False)) if k > max_vertices else np.arange(k)
    mean = pca.mean[sub]
    comps = pca.components[:, sub]
    train = train[:, sub]
    m_max = pca.n_components
    z = rng.standard_normal((samples, m_max))
    out = np.zeros(m_max)
    for m in range(1, m_max + 1):
        b = z[:, :m] * np.sqrt(pca.variances[:m])
        gen = mean[None] + np.einsum("sm,mkd->skd", b, comps[:m])   # (samples, k', 3)
        d = np.stack([np.linalg.norm(gen - t[None], axis=2).mean(axis=1) for t in train], axis=1)
        out[m - 1] = d.min(axis=1).mean()
    return out


def stature_of(shapes, up_axis: int = 2) -> np.ndarray:
    """Extent of each shape (N,k,3) along the up axis (+Z for this project's data)."""
    S = np.asarray(shapes, dtype=np.float64)
    return S[:, :, up_axis].max(axis=1) - S[:, :, up_axis].min(axis=1)


def pc_stature_correlation(shapes, n_components: int = 5, align: str = "rigid") -> list[float]:
    """Pearson r of b_j (training shapes) with stature, j = 1..n_components."""
    S = np.asarray(shapes, dtype=np.float64)
    pca = fit_pca(S, n_components, align=align)
    train = pca.alignment["aligned"] if pca.alignment is not None else S
    B = np.stack([pca.project(s) for s in train])
    h = stature_of(S)
    return [float(np.corrcoef(B[:, j], h)[0, 1]) for j in range(B.shape[1])]


def model_quality(shapes, max_components: int = 15, specificity_samples: int = 200, align: str = "rigid") -> dict:
    """All figures of the module docstring as one JSON-ready dict."""
    S = np.asarray(shapes, dtype=np.float64)
    pca = fit_pca(S, max_components, align=align)
    gen = generalization(S, max_components, align=align)
    spec = specificity(S, max_components, samples=specificity_samples, align=align)
    corr = pc_stature_correlation(S, min(5, pca.n_components), align=align)
    return {
        "n_shapes": int(S.shape[0]), "n_vertices": int(S.shape[1]), "alignment": align,
        "compactness": [float(x) for x in compactness(pca.explained_ratio)],
        "generalization_mm": [float(x) for x in gen],
        "specificity_mm": [float(x) for x in spec],
        "pc_stature_correlation": corr,
        "stature_mm": {"min": float(stature_of(S).min()), "max": float(stature_of(S).max())},
    }


# ----------------------------------------------------------------------------------------------
# shape-key artifacts: folded faces and roughness at +-sigma along each PC
# ----------------------------------------------------------------------------------------------


def interior_edges(F: np.ndarray):
    """Edges shared by exactly two faces: (f1, f2, a, b) with a -> b the edge as f1 walks it."""
    m = F.shape[0]
    a = F.reshape(-1)
    b = np.roll(F, -1, axis=1).reshape(-1)          # directed edges a -> b of every face
    fid = np.repeat(np.arange(m), 3)
    key = np.minimum(a, b).astype(np.int64) * (int(F.max()) + 1 if m else 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[starts, ks.size])
    two = starts[counts == 2]                        # manifold interior edges only
    e1, e2 = order[two], order[two + 1]
    return fid[e1], fid[e2], a[e1], b[e1]


def _signed_dihedral(V: np.ndarray, n: np.ndarray, edges) -> np.ndarray:
    """Signed angle (radians, (-pi, pi]) between the unit normals of the two faces of each edge,
    measured about the edge direction a -> b of the first face."""
    f1, f2, a, b = edges
    e = V[b] - V[a]
    e = e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
    n1, n2 = n[f1], n[f2]
    return np.arctan2(np.einsum("ij,ij->i", np.cross(n1, n2), e), np.einsum("ij,ij->i", n1, n2))


def signed_fold_angles(V: np.ndarray, F: np.ndarray, edges) -> np.ndarray:
    """The signed dihedral angle (radians) at each of interior_edges(F), on the vertices V."""
    return _signed_dihedral(V, _unit(face_cross(V, F))[0], edges)


def _unit(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ln = np.linalg.norm(n, axis=1)
    return n / np.maximum(ln, 1e-300)[:, None], ln


def shape_key_artifacts(mean, components, variances, faces, n_components: int = 5, sigma: float = 3.0,
                        fold_deg: float = 60.0) -> dict:
    """Folded faces and roughness of the model's bodies at +-sigma along PC 1..n_components.

    For PC j and s in (+sigma, -sigma) the body is x = mean + s * sqrt(variances[j]) * components[j].
    Folded faces: faces whose unit normal on x makes an angle > fold_deg degrees with the same
    face's normal on the mean (a face collapsed to zero area on x also counts as folded). Faces
    that are degenerate (zero area) on the mean itself have no reference normal and are left out of
    the count and of the denominator (their number is reported as "degenerate_mean_faces").
    Roughness (degrees): over the interior edges (exactly two faces, both non-degenerate on the
    mean), the mean of |theta_x(e) - theta_mean(e)| wrapped to [0, 180], where theta is the signed
    dihedral angle between the two face normals about the edge. It is 0 for any rigid motion or
    uniform scaling of the mean, small for a smooth deformation of a fine mesh (it changes
    neighbouring normals alike), and grows with per-vertex jitter (about jitter / edge length
    radians); it has no units, so it is the same in mm or m and comparable across models.
    Also reported: "mean_shape_roughness_deg", the mean |theta_mean| (how rough the mean itself
    is: creases, template noise), for reference.

    Returns a JSON-ready dict: "per_pc": [{"pc", "stddev", "plus": {...}, "minus": {...}}] where
    each side holds folded_faces, folded_fraction, roughness_deg; overall "folded_faces" and
    "folded_fraction" over all faces of all 2n bodies, "roughness_deg" (mean of the 2n bodies),
    "worst_pc" (1-based; the PC with the most folded faces on either side, ties broken by
    roughness) with its "worst_folded_fraction", and the settings. Components beyond those in the
    model are skipped (n = min(n_components, t)).
    """
    M = np.asarray(mean, dtype=np.float64)
    P = np.asarray(components, dtype=np.float64)
    var = np.asarray(variances, dtype=np.float64).reshape(-1)
    F = np.asarray(faces).reshape(-1, 3).astype(np.int64)
    if M.ndim != 2 or M.shape[1] != 3:
        raise ValueError(f"mean must have shape (k, 3), got {M.shape}")
    if P.ndim != 3 or P.shape[1:] != M.shape:
        raise ValueError(f"components must have shape (t, {M.shape[0]}, 3), got {P.shape}")
    if var.shape[0] < P.shape[0]:
        raise ValueError(f"{var.shape[0]} variances for {P.shape[0]} components")
    if F.size and (F.min() < 0 or F.max() >= M.shape[0]):
        raise ValueError("a face index is out of range of the mean's vertices")
    if not sigma > 0 or not 0 < fold_deg < 180:
        raise ValueError(f"sigma must be > 0 and fold_deg in (0, 180); got {sigma}, {fold_deg}")
    n = int(min(max(int(n_components), 0), P.shape[0]))
    n0, a0 = _unit(face_cross(M, F))
    ok = a0 > 1e-12 * max(float(np.median(a0)) if a0.size else 0.0, 1e-300)
    m_ok = int(ok.sum())
    edges = interior_edges(F) if F.size else (np.zeros(0, np.int64),) * 4
    keep = ok[edges[0]] & ok[edges[1]]
    edges = tuple(x[keep] for x in edges)
    theta0 = _signed_dihedral(M, n0, edges)
    cos_fold = np.cos(np.radians(fold_deg))

    def body(x):
        nx, ax = _unit(face_cross(x, F))
        folded = ok & ((np.einsum("ij,ij->i", nx, n0) < cos_fold) | (ax <= 1e-12 * a0))
        d = _signed_dihedral(x, nx, edges) - theta0
        d = np.abs((d + np.pi) % (2 * np.pi) - np.pi)
        f = int(folded.sum())
        return {"folded_faces": f, "folded_fraction": f / m_ok if m_ok else 0.0,
                "roughness_deg": float(np.degrees(d.mean())) if d.size else 0.0}

    per_pc, total, rough = [], 0, []
    for j in range(n):
        sd = float(np.sqrt(max(var[j], 0.0)))
        entry = {"pc": j + 1, "stddev": sd}
        for side, s in (("plus", sigma), ("minus", -sigma)):
            entry[side] = body(M + s * sd * P[j])
            total += entry[side]["folded_faces"]
            rough.append(entry[side]["roughness_deg"])
        per_pc.append(entry)
    worst = max(per_pc, key=lambda e: (max(e["plus"]["folded_faces"], e["minus"]["folded_faces"]),
                                       max(e["plus"]["roughness_deg"], e["minus"]["roughness_deg"])),
                default=None)
    return {
        "n_components": n, "sigma": float(sigma), "fold_deg": float(fold_deg),
        "n_faces": int(F.shape[0]), "degenerate_mean_faces": int(F.shape[0] - m_ok),
        "interior_edges": int(edges[0].size),
        "mean_shape_roughness_deg": float(np.degrees(np.abs(theta0).mean())) if theta0.size else 0.0,
        "per_pc": per_pc,
        "folded_faces": int(total),
        "folded_fraction": total / (2 * n * m_ok) if n and m_ok else 0.0,
        "roughness_deg": float(np.mean(rough)) if rough else 0.0,
        "worst_pc": worst["pc"] if worst else None,
        "worst_folded_fraction": (max(worst["plus"]["folded_fraction"], worst["minus"]["folded_fraction"])
                                  if worst else 0.0),
    }


def format_shape_key_artifacts(art: dict) -> list[str]:
    """Printable lines of shape_key_artifacts (folded faces in %, roughness in degrees)."""
    s, fd = art["sigma"], art["fold_deg"]
    if not art["n_components"]:
        return ["shape-key artifacts: the model has no components"]
    lines = [f"shape-key artifacts at +-{s:g} sd (folded: face normal > {fd:g} deg from the mean's; "
             f"roughness: mean dihedral-angle change, deg):"]
    for e in art["per_pc"]:
        p, m = e["plus"], e["minus"]
        lines.append(f"  PC{e['pc']:<2d} +{s:g}sd folded {100 * p['folded_fraction']:7.3f} %  rough {p['roughness_deg']:6.2f}"
                     f"   -{s:g}sd folded {100 * m['folded_fraction']:7.3f} %  rough {m['roughness_deg']:6.2f}")
    lines.append(f"  all {2 * art['n_components']} bodies: folded {100 * art['folded_fraction']:.3f} % "
                 f"({art['folded_faces']} of {2 * art['n_components']} x {art['n_faces'] - art['degenerate_mean_faces']} faces), "
                 f"roughness {art['roughness_deg']:.2f} deg; worst PC{art['worst_pc']} "
                 f"({100 * art['worst_folded_fraction']:.3f} %); mean shape roughness {art['mean_shape_roughness_deg']:.2f} deg")
    return lines
