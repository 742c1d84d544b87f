"""A shape model as a prior: fit its coefficients b and a rigid pose to points, landmarks or stature.

    fit = fit_shape(mean, components, variances, target)             # dense correspondences (k,3)
    fit = fit_landmarks(mean, components, variances, anchors, faces, targets)   # a few landmarks
    b = coefficients_from_stature(train_b, train_statures, stature)  # the expected b for a stature

The model is x(b) = mean + sum_j b_j components[j] (components orthonormal when flattened,
variances sigma_j^2 as in bodymodel.core.pca). Every fit minimises

    sum_i w_i |R x_i(b) + t - y_i|^2 + regularization * sum_j b_j^2 / sigma_j^2

alternating the rigid pose (R, t) (weighted Kabsch) and b (a t x t ridge system), starting from
the pose of the mean. With regularization = 1 and unit weights this is the posterior mode of a
Gaussian shape prior under unit-variance (mm^2) isotropic noise. bpy-free, numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .pca import rigid_transform

__all__ = ["ModelFit", "fit_shape", "fit_landmarks", "coefficients_from_stature"]


@dataclass
class ModelFit:
    b: np.ndarray            # (t,) shape coefficients
    rotation: np.ndarray     # (3,3) model frame -> target frame
    translation: np.ndarray  # (3,)
    vertices: np.ndarray     # (k,3) the fitted shape in the target frame
    residual_rms: float      # weighted RMS distance to the targets (target units)


def _check_model(mean, components, variances, n_components):
    mean = np.asarray(mean, dtype=np.float64)
    comps = np.asarray(components, dtype=np.float64)
    var = np.asarray(variances, dtype=np.float64)
    if mean.ndim != 2 or mean.shape[1] != 3:
        raise ValueError(f"the model mean must have shape (k, 3), got {mean.shape}")
    if comps.ndim != 3 or comps.shape[1:] != mean.shape or var.shape != (comps.shape[0],):
        raise ValueError(f"model components {comps.shape} / variances {var.shape} do not match the mean {mean.shape}")
    t = comps.shape[0] if n_components is None else min(int(n_components), comps.shape[0])
    if t < 0:
        raise ValueError(f"n_components must be >= 0, got {n_components}")
    return mean, comps[:t], np.maximum(var[:t], 1e-12)


def _solve_b(P, var, resid, w, regularization):
    """Ridge solve for b: (P W P^T + reg diag(1/var)) b = P W resid. P (t, k, 3); resid (k, 3)."""
    t = P.shape[0]
    if t == 0:
        return np.zeros(0)
    Pf = P.reshape(t, -1)                                 # the same sums as matrix products (BLAS)
    Pw = Pf * np.repeat(w, 3)[None, :]
    A = Pw @ Pf.T + np.diag(regularization / var)
    rhs = Pw @ np.asarray(resid, np.float64).reshape(-1)
    return np.linalg.solve(A, rhs)


def fit_shape(mean, components, variances, target, weights=None, *, n_components=None,
              regularization: float = 1.0, iterations: int = 5, b0=None) -> ModelFit:
    """Fits b and a rigid pose so that the model's vertices match `target` (k,3) point for point.
    b0: the shape the alternation starts from (default the mean), e.g. the previous round's b of
    an ICP loop, so that one alternation per round continues the fit instead of restarting it."""
    mean, P, var = _check_model(mean, components, variances, n_components)
    y = np.asarray(target, dtype=np.float64)
    if y.shape != mean.shape:
        raise ValueError(f"target must have the model's shape {mean.shape}, got {y.shape}")
    w = np.ones(len(y)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(y),) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weights must be one finite value >= 0 per vertex")
    if not regularization >= 0:
        raise ValueError(f"regularization must be >= 0, got {regularization}")
    b = np.zeros(P.shape[0])
    x = mean.copy()
    if b0 is not None:
        b0 = np.asarray(b0, np.float64)[:P.shape[0]]
        if not np.all(np.isfinite(b0)):
            raise ValueError("b0 must be finite")
        x = mean + np.einsum("i,ikd->kd", b0, P[:len(b0)])
    for _ in range(max(1, int(iterations))):
        r, t, _ = rigid_transform(x, y, weights=w)
        y_model = (y - t) @ r          # targets in the model frame (R orthonormal: inverse = R^T)
        b = _solve_b(P, var, y_model - mean, w, regularization)
        x = mean + np.einsum("i,ikd->kd", b, P)
    r, t, _ = rigid_transform(x, y, weights=w)
    v = x @ r.T + t
    rms = float(np.sqrt((w * np.sum((v - y) ** 2, axis=1)).sum() / max(w.sum(), 1e-300)))
    return ModelFit(b=b, rotation=r, translation=t, vertices=v, residual_rms=rms)


def fit_landmarks(mean, components, variances, anchor_faces, anchor_bary, faces, targets, *,
                  n_components=None, regularization: float = 1.0, iterations: int = 10) -> ModelFit:
    """Fits b and a rigid pose from landmarks alone: anchors (face, barycentric) on the model's faces."""
    mean, P, var = _check_model(mean, components, variances, n_components)
    tri = np.asarray(faces)[np.asarray(anchor_faces)]           # (L,3)
    bary = np.asarray(anchor_bary, dtype=np.float64)            # (L,3)
    y = np.asarray(targets, dtype=np.float64)
    if y.shape != (len(tri), 3) or bary.shape != (len(tri), 3):
        raise ValueError("landmark targets and anchors must be (L,3) with one row per landmark")
    if len(tri) < 3:
        raise ValueError("a landmark fit needs at least 3 landmarks")
    lm = lambda shape: np.einsum("lc,lcd->ld", bary, shape[tri])   # noqa: E731
    m_l = lm(mean)
    P_l = np.stack([lm(p) for p in P]) if P.shape[0] else np.zeros((0, len(tri), 3))
    w = np.ones(len(tri))
    b = np.zeros(P.shape[0])
    x_l = m_l.copy()
    for _ in range(max(1, int(iterations))):
        r, t, _ = rigid_transform(x_l, y, weights=w)
        b = _solve_b(P_l, var, (y - t) @ r - m_l, w, regularization)
        x_l = m_l + np.einsum("i,ild->ld", b, P_l)
    r, t, _ = rigid_transform(x_l, y, weights=w)
    x = mean + np.einsum("i,ikd->kd", b, P)
    v = x @ r.T + t
    rms = float(np.sqrt(np.mean(np.sum((x_l @ r.T + t - y) ** 2, axis=1))))
    return ModelFit(b=b, rotation=r, translation=t, vertices=v, residual_rms=rms)


def coefficients_from_stature(train_b, train_statures, stature) -> np.ndarray:
    """Expected b for a stature: per-component linear regression of the training coefficients
    (N,t) on the training statures (N,) (the conditional mean of a joint Gaussian)."""
    B = np.asarray(train_b, dtype=np.float64)
    h = np.asarray(train_statures, dtype=np.float64)
    if B.ndim != 2 or h.shape != (B.shape[0],) or B.shape[0] < 2:
        raise ValueError("train_b must be (N,t) and train_statures (N,) with N >= 2")
    hc = h - h.mean()
    var = float(hc @ hc)
    if not var > 0:
        raise ValueError("the training statures are all equal; stature cannot predict a shape")
    slope = hc @ (B - B.mean(0)) / var
    return B.mean(0) + slope * (float(stature) - h.mean())
