"""Feet on the floor: the vertical offset that keeps a body's lowest point where the mean's is
(bpy-free, numpy only).

The PCs of a population move the whole body up and down as they change stature and leg length
(the lowest point of a model from the shared population spreads over ~0.2 m at +-3 sigma). The
lowest point of V(b) = V0 + sum_j b_j D_j is min_i z_i(b), a concave piecewise-linear function of
b. Its least-squares linear fit over shapes within the sliders' range,

    low(b) ~= low(0) + c . b,

gives a root offset -c . b that is one linear driver in Blender (exporters and bones see it,
since it moves the armature) and stays within millimetres of the exact lowest point: the soles
keep the same few vertices lowest across the shapes.
"""
from __future__ import annotations

import numpy as np


def sample_coefficients(t: int, spread: float = 3.0, n_random: int = 200, seed: int = 0) -> np.ndarray:
    """(n,t) shapes within +-spread: each PC alone at +-spread and +-spread/2, and random bodies
    (standard normal coefficients, clipped to +-spread)."""
    rows = [np.zeros(t)]
    for j in range(t):
        for v in (-spread, -spread / 2, spread / 2, spread):
            r = np.zeros(t)
            r[j] = v
            rows.append(r)
    rng = np.random.default_rng(seed)
    if n_random and t:
        rows += list(np.clip(rng.standard_normal((n_random, t)), -spread, spread))
    return np.array(rows).reshape(-1, t)


def lowest_heights(basis_z, offsets_z, B) -> np.ndarray:
    """(n,) min over vertices of z(b) for each row b of B; basis_z (k,), offsets_z (t,k)."""
    return (np.asarray(basis_z, np.float64)[None, :] + np.asarray(B, np.float64) @ np.asarray(offsets_z, np.float64)).min(axis=1)


def floor_fit(basis_z, offsets_z, spread: float = 3.0) -> tuple[np.ndarray, float]:
    """(c (t,), spread of the corrected lowest point over the samples): the offset -c . b keeps
    the lowest point within that spread of the mean's for the sampled shapes."""
    Dz = np.asarray(offsets_z, np.float64).reshape(-1, len(basis_z))
    t = len(Dz)
    if t == 0:
        return np.zeros(0), 0.0
    B = sample_coefficients(t, spread)
    low = lowest_heights(basis_z, Dz, B)
    low0 = low[0]
    c, *_ = np.linalg.lstsq(B, low - low0, rcond=None)
    corrected = low - B @ c
    return c, float(np.ptp(corrected))
