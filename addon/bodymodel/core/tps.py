"""3D thin-plate spline and vertex normals: checked wrappers over the native core.

    tps = ThinPlateSpline("r2logr2", smoothing=0.0).fit(src, dst)   # src, dst (n,3), n >= 5
    warped = tps.apply(points)                                      # (m,3)
    normals = vertex_normals(V, F, "mean")                          # (n,3) unit, (0,0,0) if isolated

Kernels: "r2logr2" U(r) = r^2 log r^2 (the paper's, default), "r" U(r) = r (3D biharmonic).
`smoothing` (lambda >= 0) is in the data's kernel units (K + lambda I of the raw coordinates;
for "r2logr2" with mm data K is in mm^2 log mm^2, so useful values are large, e.g. 1e3..1e6;
for "r" K is in mm). U = r is conditionally negative definite, so for "r" the regulariser enters
as K - lambda I; for both kernels lambda > 0 smooths and lambda -> inf gives the affine fit.
"""
from __future__ import annotations

import math

import numpy as np

from ._checks import as_faces, as_points, choice
from .native import NativeError, lib

__all__ = ["ThinPlateSpline", "vertex_normals", "KERNELS", "NativeError"]

KERNELS = ("r2logr2", "r")
WEIGHTINGS = ("mean", "angle")


class ThinPlateSpline:
    """Fit once (`fit(src, dst)`), apply many times (`apply(points)`)."""

    def __init__(self, kernel: str = "r2logr2", smoothing: float = 0.0):
        kernel = choice("kernel", kernel, KERNELS)
        try:
            smoothing = float(smoothing)
        except (TypeError, ValueError):
            raise ValueError(f"smoothing must be a number >= 0; got {smoothing!r}.") from None
        if not math.isfinite(smoothing) or smoothing < 0.0:
            raise ValueError(f"smoothing must be a finite number >= 0 (0 = exact interpolation); got {smoothing}.")
        self._native = lib.TPS(kernel, smoothing)

    def fit(self, src, dst) -> "ThinPlateSpline":
        src = as_points("src (control points)", src, min_rows=5)
        dst = as_points("dst (target points)", dst)
        if dst.shape[0] != src.shape[0]:
            raise ValueError(f"src and dst must have the same number of points (one target per control "
                             f"point); got {src.shape[0]} and {dst.shape[0]}.")
        self._native.fit(src, dst)
        return self

    def apply(self, points) -> np.ndarray:
        if not self._native.fitted:
            raise ValueError("this ThinPlateSpline has not been fitted yet; call fit(src, dst) first.")
        return self._native.apply(as_points("points", points))

    __call__ = apply

    @property
    def fitted(self) -> bool:
        return bool(self._native.fitted)

    @property
    def kernel(self) -> str:
        return self._native.kernel

    @property
    def smoothing(self) -> float:
        return self._native.smoothing

    @property
    def control_points(self) -> np.ndarray:
        return self._native.control_points

    @property
    def weights(self) -> np.ndarray:
        """(n,3) in data units: f(p) = [1 p] @ affine + sum_i weights[i] U(|p - c_i|)."""
        return self._native.weights

    @property
    def affine(self) -> np.ndarray:
        """(4,3) in data units (row 0 = translation, rows 1..3 = linear part acting on row vectors)."""
        return self._native.affine

    def __repr__(self) -> str:
        n = self.control_points.shape[0] if self.fitted else 0
        return f"ThinPlateSpline(kernel={self.kernel!r}, smoothing={self.smoothing}, control_points={n})"


def vertex_normals(V, F, weighting: str = "mean") -> np.ndarray:
    """(n,3) unit vertex normals. "mean" (paper): normalised mean of adjacent unit face normals;
    "angle": angle-weighted. Zero-area faces are ignored; vertices with no valid face get (0,0,0)."""
    weighting = choice("weighting", weighting, WEIGHTINGS)
    V = as_points("V (vertices)", V)
    F = as_faces("F (faces)", F, V.shape[0])
    return lib.vertex_normals(V, F, weighting)
