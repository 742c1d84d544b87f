"""Registration QA over a population (bpy-free): which registered scans are outliers.

A scan is an outlier when its QA distance (median ray distance) or its miss fraction (1 - hit
fraction) lies above the population's median + k robust deviations (MAD x 1.4826). The deviation
has a floor (10 % of the median distance; 2 % of miss fraction) so a tight population does not
flag ordinary scatter, and fewer than MIN_POPULATION scans flag nothing (too few to judge).
"""
from __future__ import annotations

import numpy as np

MIN_POPULATION = 4
MAD_SCALE = 1.4826  # MAD -> standard deviation for normal data


def _above(values: np.ndarray, k: float, floor: float) -> np.ndarray:
    ok = np.isfinite(values)
    out = np.zeros(len(values), bool)
    if ok.sum() < MIN_POPULATION:
        return out
    v = values[ok]
    med = float(np.median(v))
    dev = max(MAD_SCALE * float(np.median(np.abs(v - med))), floor)
    out[ok] = v > med + k * dev
    return out


def population_outliers(distances, hit_fractions, k: float = 3.0) -> np.ndarray:
    """(n,) bool: the scans whose QA distance or miss fraction is above median + k MAD.
    NaN entries (no figure) are never flagged by that figure."""
    d = np.asarray(distances, np.float64).reshape(-1)
    h = np.asarray(hit_fractions, np.float64).reshape(-1)
    if d.shape != h.shape:
        raise ValueError(f"{d.size} distances but {h.size} hit fractions; give one of each per scan")
    d_ok = d[np.isfinite(d)]
    d_floor = 0.1 * float(np.median(d_ok)) if d_ok.size else 0.0
    return _above(d, k, max(d_floor, 1e-12)) | _above(1.0 - h, k, 0.02)
