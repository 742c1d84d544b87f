"""Feet on the floor: the vertical offset that keeps a body's lowest point where the mean's is
(bpy-free, numpy only).

The PCs of a population move the whole body up and down as they change stature and leg length
(the lowest point of a model from the shared population spreads over ~0.4 m at +-3 sigma). The
lowest point of V(b) = V0 + sum_j b_j D_j is

    low(b) = min_i z_i(b),   z_i(b) = z0_i + Dz_i . b,

a concave piecewise-linear function of b: a linear fit of it misses by millimetres where the
lowest vertex changes (heel to ball of the foot, one foot to the other). Only a few vertices are
ever the lowest for shapes within the sliders' range, so low(b) is evaluated exactly as the
minimum over those candidates (lowest_candidates): a handful of linear expressions and one min,
which Blender's drivers evaluate per frame without Python.
"""
from __future__ import annotations

import numpy as np


def sample_coefficients(t: int, spread: float = 3.0, n_random: int = 200, seed: int = 0) -> np.ndarray:
    """(n,t) shapes within +-spread: each PC alone at +-spread and +-spread/2, random bodies
    (standard normal coefficients, clipped to +-spread) and as many random corners of the box
    (every PC at +-spread), where a linear function's extremes lie."""
    rows = [np.zeros(t)]
    for j in range(t):
        for v in (-spread, -spread / 2, spread / 2, spread):
            r = np.zeros(t)
            r[j] = v
            rows.append(r)
    rng = np.random.default_rng(seed)
    if n_random and t:
        rows += list(np.clip(rng.standard_normal((n_random, t)), -spread, spread))
        rows += list(spread * rng.choice([-1.0, 1.0], size=(n_random, t)))
    return np.array(rows).reshape(-1, t)


def lowest_heights(basis_z, offsets_z, B) -> np.ndarray:
    """(n,) min over vertices of z(b) for each row b of B; basis_z (k,), offsets_z (t,k)."""
    return heights(basis_z, offsets_z, B).min(axis=1)


def heights(basis_z, offsets_z, B) -> np.ndarray:
    """(n,k) z_i(b) for each row b of B."""
    Dz = np.asarray(offsets_z, np.float64).reshape(-1, len(basis_z))
    return np.asarray(basis_z, np.float64)[None, :] + np.asarray(B, np.float64).reshape(-1, len(Dz)) @ Dz


def lowest_candidates(basis_z, offsets_z, spread: float = 3.0, *, tol: float | None = None,
                      rounds: int = 6, n_random: int = 400) -> tuple[np.ndarray, float]:
    """(indices (m,) of the vertices that can be the lowest for shapes within +-spread, the
    largest error of min over them against the true lowest point on the last round's fresh
    shapes). The set holds the lowest vertex of every sampled shape; fresh random shapes are drawn
    until none is missed by more than tol (default 1e-5 of the height range) or `rounds` ran."""
    z0 = np.asarray(basis_z, np.float64).reshape(-1)
    Dz = np.asarray(offsets_z, np.float64).reshape(-1, len(z0))
    if len(z0) == 0:
        raise ValueError("the body has no vertices, so it has no lowest point")
    if tol is None:
        tol = 1e-5 * (float(np.ptp(z0)) or 1.0)
    t = len(Dz)
    if t == 0:
        return np.array([int(np.argmin(z0))]), 0.0
    cand = set(np.argmin(heights(z0, Dz, sample_coefficients(t, spread, n_random, seed=0)), axis=1).tolist())
    err = 0.0
    for r in range(1, rounds + 1):
        Z = heights(z0, Dz, sample_coefficients(t, spread, n_random, seed=r))
        idx = np.array(sorted(cand))
        miss = Z[:, idx].min(axis=1) - Z.min(axis=1)
        err = float(miss.max())
        if err <= tol:
            break
        cand.update(np.argmin(Z[miss > tol], axis=1).tolist())
    return np.array(sorted(cand)), err
