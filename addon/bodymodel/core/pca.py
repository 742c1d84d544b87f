"""PCA of registered shapes (paper eq. 10-14), with optional generalized Procrustes alignment.

    res = fit_pca(shapes, n_components=10, align="similarity")  # shapes (N,k,3), same k, same order
    b = res.project(shape)            # (t,)  shape (k,3) in the model's (aligned) frame
    x = res.reconstruct(b)            # (k,3) = mean + sum_j b_j components[j]

Variances use 1/N (eq. 11); explained_ratio = variances / total_variance. t = min(n_components, N-1),
less components with ~0 variance. The covariance (3k x 3k) is never formed: "gram" uses the N x N
Gram matrix, "svd" a thin SVD of the centred data.

Alignment ("rigid" | "similarity"): generalized Procrustes to the mean. In "similarity" mode the
reference keeps the MEAN CENTROID SIZE of the inputs, so the model stays in the data's units (mm).
A new shape must be brought into the same frame before project(): use `res.align(shape)`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ._checks import choice
from .native import NativeError, lib

__all__ = ["PcaResult", "fit_pca", "generalized_procrustes", "rigid_transform", "NativeError"]

ALIGN_MODES = ("none", "rigid", "similarity")
METHODS = ("gram", "svd")


def _as_shapes(name: str, value, *, min_shapes: int = 1) -> np.ndarray:
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, k, 3) array of numbers; it could not be converted ({exc}).") from None
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{name} must have shape (N, k, 3): N shapes of k corresponding points; got shape {arr.shape}.")
    if arr.shape[0] < min_shapes:
        raise ValueError(f"{name} needs at least {min_shapes} shapes; got {arr.shape[0]}.")
    if arr.shape[1] < 3:
        raise ValueError(f"{name} needs at least 3 points per shape; got {arr.shape[1]}.")
    bad = ~np.isfinite(arr).all(axis=(1, 2))
    if bad.any():
        idx = np.flatnonzero(bad)
        raise ValueError(f"{name}: shape(s) {', '.join(map(str, idx[:10]))} contain NaN or infinity; "
                         "fix or drop them before fitting.")
    return arr


def generalized_procrustes(shapes, mode: str = "rigid", max_iterations: int = 50, tolerance: float = 1e-10) -> dict:
    """Align shapes (N,k,3) to their mean: aligned_i = s_i * shapes_i @ R_i.T + t_i.
    Returns dict aligned, rotations, translations, scales, reference, iterations, converged."""
    mode = choice("mode", mode, ("rigid", "similarity"))
    if int(max_iterations) < 1:
        raise ValueError(f"max_iterations must be >= 1; got {max_iterations}.")
    if not np.isfinite(tolerance) or tolerance < 0:
        raise ValueError(f"tolerance must be a finite number >= 0; got {tolerance}.")
    arr = _as_shapes("shapes", shapes)
    return lib.generalized_procrustes(arr, mode, int(max_iterations), float(tolerance))


def rigid_transform(source, target, with_scale: bool = False, weights=None):
    """Least-squares (R, t, s) with target ≈ s * source @ R.T + t (Kabsch/Umeyama, det R = +1).

    weights (k,) >= 0 weigh the points (None: equal). The project's one rigid/similarity fit: the
    native procrustes_align, which the generalized Procrustes alignment uses too."""
    src = np.ascontiguousarray(source, dtype=np.float64)
    dst = np.ascontiguousarray(target, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or dst.shape != src.shape:
        raise ValueError(f"a rigid fit needs two (k, 3) arrays of corresponding points; got {src.shape} "
                         f"and {dst.shape}")
    w = None if weights is None else np.ascontiguousarray(weights, dtype=np.float64).reshape(-1)
    R, t, s = lib.procrustes_align(src, dst, w, bool(with_scale))
    return np.asarray(R), np.asarray(t).reshape(3), float(s)


@dataclass
class PcaResult:
    mean: np.ndarray              # (k,3)
    components: np.ndarray        # (t,k,3), orthonormal when flattened
    variances: np.ndarray         # (t,), decreasing, 1/N normalisation
    explained_ratio: np.ndarray   # (t,) = variances / total_variance
    total_variance: float
    alignment: Optional[dict] = None   # generalized_procrustes(...) result, or None for align="none"
    align_mode: str = "none"
    method: str = "gram"
    training: Optional[np.ndarray] = None   # (N,k,3) the shapes fitted, when the caller keeps them

    @property
    def _flat(self) -> np.ndarray:
        """(t, 3k) view of the components (a copy only if they are not C-contiguous float64)."""
        return np.ascontiguousarray(self.components.reshape(self.components.shape[0], -1), dtype=np.float64)

    @property
    def n_components(self) -> int:
        return int(self.variances.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.mean.shape[0])

    def _check_shape(self, shape, name="shape") -> np.ndarray:
        arr = np.asarray(shape, dtype=np.float64)
        if arr.shape[-2:] != self.mean.shape or arr.ndim not in (2, 3):
            raise ValueError(f"{name} must have shape ({self.n_points}, 3) (the model's points) or "
                             f"(M, {self.n_points}, 3); got {arr.shape}.")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or infinity.")
        return arr

    def project(self, shape) -> np.ndarray:
        """Coefficients b (t,) of a shape (k,3) (or (M,t) for (M,k,3)); the shape must be in the
        model's frame (see align())."""
        arr = self._check_shape(shape)
        X = np.ascontiguousarray(arr.reshape(-1, self._flat.shape[1]))
        B = lib.pca_project(np.ascontiguousarray(self.mean.reshape(-1), dtype=np.float64), self._flat, X)
        return B[0] if arr.ndim == 2 else B

    def reconstruct(self, b) -> np.ndarray:
        """mean + sum_j b_j components[j] -> (k,3); b may have fewer than t values (the rest are 0),
        or be (M, <=t) -> (M,k,3)."""
        arr = np.asarray(b, dtype=np.float64)
        if arr.ndim not in (1, 2) or arr.shape[-1] > self.n_components:
            raise ValueError(f"b must have at most {self.n_components} values per shape (one per component); "
                             f"got shape {arr.shape}.")
        if not np.isfinite(arr).all():
            raise ValueError("b contains NaN or infinity.")
        B = np.zeros((1 if arr.ndim == 1 else arr.shape[0], self.n_components))
        B[:, :arr.shape[-1]] = arr.reshape(B.shape[0], -1)
        X = lib.pca_reconstruct(np.ascontiguousarray(self.mean.reshape(-1), dtype=np.float64), self._flat, B)
        out = X.reshape(B.shape[0], self.n_points, 3)
        return out[0] if arr.ndim == 1 else out

    def align(self, shape) -> np.ndarray:
        """Bring a new shape (k,3) into the model's frame: the same rigid or similarity fit onto the
        Procrustes reference that the training shapes got; a copy for align="none"."""
        arr = self._check_shape(shape)
        if arr.ndim != 2:
            raise ValueError("align() takes one shape of shape (k, 3).")
        if self.align_mode == "none":
            return arr.copy()
        R, t, s = rigid_transform(arr, self.alignment["reference"], self.align_mode == "similarity")
        return s * arr @ R.T + t


def fit_pca(shapes, n_components: int, align: str = "none", method: str = "gram") -> PcaResult:
    """PCA of N registered shapes (N,k,3) with the same k points in the same order (N >= 2)."""
    align = choice("align", align, ALIGN_MODES)
    method = choice("method", method, METHODS)
    if isinstance(n_components, bool) or not isinstance(n_components, (int, np.integer)) or n_components < 1:
        raise ValueError(f"n_components must be an integer >= 1; got {n_components!r}.")
    arr = _as_shapes("shapes", shapes, min_shapes=2)
    alignment = None
    if align != "none":
        alignment = lib.generalized_procrustes(arr, align, 50, 1e-10)
        arr = alignment["aligned"]
    N, k, _ = arr.shape
    d = lib.pca_fit(arr.reshape(N, 3 * k), int(n_components), method)
    variances = d["variances"]
    total = float(d["total_variance"])
    ratio = variances / total if total > 0 else np.zeros_like(variances)
    return PcaResult(mean=d["mean"].reshape(k, 3), components=d["components"].reshape(-1, k, 3),
                     variances=variances, explained_ratio=ratio, total_variance=total,
                     alignment=alignment, align_mode=align, method=method)
