"""Registration QA over a population (bpy-free): which registered scans are outliers.

A scan is an outlier when its QA distance (median ray distance) or its miss fraction (1 - hit
fraction) lies above the population's median + k robust deviations (MAD x 1.4826). The deviation
has a floor (10 % of the median distance; 2 % of miss fraction) so a tight population does not
flag ordinary scatter, and fewer than MIN_POPULATION scans flag nothing (too few to judge).
"""
from __future__ import annotations

from dataclasses import dataclass, field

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


# --------------------------------------------------------------------------- one registration

# The QA gate on one registration: limits on its own figures, distances as fractions of the
# body's height (so they hold in any unit and for any population). They were set with a wide
# margin around every good registration of the shared population (40 scans, and its re-posed
# version) and the bundled mannequins (the worst of those: bench figures in README), and far from
# what a bad input gives (all faces degenerate: 0 % hits; landmarks in one plane: 15 % hits).
MIN_HIT_FRACTION = 0.5             # share of template vertices whose normal ray hit the scan
MAX_HIT_DISTANCE_MEDIAN = 0.01     # x body height (18 mm on a 1.8 m body)
MAX_HIT_DISTANCE_P95 = 0.06        # x body height
MAX_LANDMARK_ERROR_MEDIAN = 0.02   # x body height: registered landmarks vs the scan's
# The worst landmark is reported, not judged: one unbounded ray in paper mode puts a single
# landmark far off (53 % of the height on a population scan) on registrations that are otherwise good.


@dataclass
class QaVerdict:
    """Whether one registration is fit to be used, and the reasons (sentences) when it is not."""
    passed: bool
    reasons: list = field(default_factory=list)
    figures: dict = field(default_factory=dict)   # the relative figures judged

    def to_dict(self) -> dict:
        return {"passed": self.passed, "reasons": list(self.reasons), "figures": dict(self.figures)}

    @staticmethod
    def from_stats(stats: dict) -> "QaVerdict":
        """The verdict stored in a registration's stats (stats["qa"]); judged again if absent."""
        q = (stats or {}).get("qa")
        if q is None:
            return registration_verdict(stats or {})
        return QaVerdict(passed=bool(q.get("passed", True)), reasons=list(q.get("reasons", [])),
                         figures=dict(q.get("figures", {})))

    def summary(self) -> str:
        return "; ".join(self.reasons) if self.reasons else "passed"


def registration_verdict(stats: dict) -> QaVerdict:
    """Judges one registration from its stats (pipeline.register_scan's: fractions, hit distances,
    landmark errors, body_height). A figure that is absent is not judged."""
    reasons, figures = [], {}
    height = stats.get("body_height")
    hit = (stats.get("fractions") or {}).get("hit")
    if hit is not None:
        figures["hit_fraction"] = float(hit)
        if hit < MIN_HIT_FRACTION:
            reasons.append(f"only {100 * hit:.0f} % of the template's rays hit the scan (a good registration "
                           f"hits over {100 * MIN_HIT_FRACTION:.0f} %)")

    def rel(key):
        v = stats.get(key)
        if v is None or not height:
            return None
        return float(v) / float(height)

    for key, limit, what in (
            ("hit_distance_median", MAX_HIT_DISTANCE_MEDIAN, "the median ray distance"),
            ("hit_distance_p95", MAX_HIT_DISTANCE_P95, "the 95th-percentile ray distance"),
            ("landmark_error_median", MAX_LANDMARK_ERROR_MEDIAN, "the median landmark error")):
        r = rel(key)
        if r is None:
            continue
        figures[key] = r
        if not np.isfinite(r) or r > limit:   # NaN: no finite figure is garbage too
            reasons.append(f"{what} is {100 * r:.1f} % of the body's height ({float(stats[key]):.3g} units; "
                           f"a good registration stays under {100 * limit:g} %)")
    if rel("landmark_error_max") is not None:
        figures["landmark_error_max"] = rel("landmark_error_max")
    return QaVerdict(passed=not reasons, reasons=reasons, figures=figures)
