"""Humanoid joint layout from body landmarks (bpy-free: numpy only).

Conventions of the data (../shared/bodies README): +Z up, subject facing -Y, subject's left
towards +X, any length unit (lengths below scale with stature). `_l` = subject's left.

joints_from_landmarks(landmarks) -> list of Bone(name, head (3,), tail (3,), parent or None),
parents listed before children. A missing landmark raises ValueError naming it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

REQUIRED_LANDMARKS = (
    "vertex", "sellion", "cervicale", "suprasternale",
    "acromion_l", "acromion_r", "olecranon_l", "olecranon_r",
    "radial_styloid_l", "radial_styloid_r", "dactylion_l", "dactylion_r",
    "asis_l", "asis_r", "trochanterion_l", "trochanterion_r",
    "femoral_lateral_epicondyle_l", "femoral_lateral_epicondyle_r",
    "lateral_malleolus_l", "lateral_malleolus_r", "digit_ii_l", "digit_ii_r",
    "calcaneus_posterior_l", "calcaneus_posterior_r",
)

BONE_NAMES = (
    "pelvis", "spine", "chest", "neck", "head",
    "clavicle_l", "upper_arm_l", "lower_arm_l", "hand_l",
    "clavicle_r", "upper_arm_r", "lower_arm_r", "hand_r",
    "thigh_l", "shin_l", "foot_l", "toe_l",
    "thigh_r", "shin_r", "foot_r", "toe_r",
)


@dataclass
class Bone:
    name: str
    head: np.ndarray  # (3,)
    tail: np.ndarray  # (3,)
    parent: str | None
    connected: bool = False


def missing_landmarks(landmarks: Mapping[str, object]) -> list[str]:
    return [n for n in REQUIRED_LANDMARKS if n not in landmarks]


def _lerp(a, b, t):
    return a + (b - a) * t


def joints_from_landmarks(landmarks: Mapping[str, object]) -> list[Bone]:
    """The humanoid skeleton placed from the 25-landmark set (24 of them are used)."""
    missing = missing_landmarks(landmarks)
    if missing:
        raise ValueError("the template lacks the landmark(s) the rig needs: " + ", ".join(missing))
    L = {k: np.asarray(landmarks[k], dtype=np.float64).reshape(3) for k in REQUIRED_LANDMARKS}
    up = np.array([0.0, 0.0, 1.0])
    floor = min(L["calcaneus_posterior_l"][2], L["calcaneus_posterior_r"][2],
                L["digit_ii_l"][2], L["digit_ii_r"][2])
    stature = float(L["vertex"][2] - floor)
    if not np.isfinite(stature) or stature <= 0:
        raise ValueError("the template's landmarks are not upright (+Z up): 'vertex' must lie above the feet")
    s = stature / 1700.0  # lengths below are for a 1700-unit (mm) body

    def medial(p, side_sign, amount):
        # side_sign +1 for the left (+X) side: medial is -X
        return p - np.array([side_sign * amount * s, 0.0, 0.0])

    bones: list[Bone] = []
    hip_mid_troch = 0.5 * (L["trochanterion_l"] + L["trochanterion_r"])
    asis_mid = 0.5 * (L["asis_l"] + L["asis_r"])
    hips = {}
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        t = L[f"trochanterion_{side}"]
        a = L[f"asis_{side}"]
        hip = _lerp(t, hip_mid_troch, 0.35)
        hip[1] = 0.5 * (t[1] + a[1]) + 0.3 * (a[1] - t[1])
        hip[2] = t[2] - 10.0 * s
        hips[side] = hip
    pelvis_head = 0.5 * (hips["l"] + hips["r"])
    pelvis_head[2] = 0.5 * (asis_mid[2] + hip_mid_troch[2])
    neck_base = 0.5 * (L["cervicale"] + L["suprasternale"])
    spine_vec = neck_base - pelvis_head
    spine_start = pelvis_head + 0.22 * spine_vec
    chest_start = pelvis_head + 0.58 * spine_vec
    head_base = _lerp(neck_base, L["vertex"], 0.35)
    head_base[:2] = _lerp(neck_base[:2], L["sellion"][:2], 0.3)
    bones += [
        Bone("pelvis", pelvis_head, spine_start, None),
        Bone("spine", spine_start, chest_start, "pelvis", True),
        Bone("chest", chest_start, neck_base, "spine", True),
        Bone("neck", neck_base, head_base, "chest", True),
        Bone("head", head_base, L["vertex"].copy(), "neck", True),
    ]
    shoulder_width = float(np.linalg.norm(L["acromion_l"] - L["acromion_r"]))
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        acr = L[f"acromion_{side}"]
        elbow = L[f"olecranon_{side}"].copy()
        wrist = L[f"radial_styloid_{side}"]
        finger = L[f"dactylion_{side}"]
        shoulder = _lerp(acr, elbow, 0.12)
        shoulder = shoulder - np.array([sgn * 0.06 * shoulder_width, 0.0, 0.0])
        shoulder[1] = 0.5 * (shoulder[1] + neck_base[1])
        elbow = elbow + np.array([0.0, -15.0 * s, 0.0])  # olecranon is the back of the elbow
        wrist_c = wrist - np.array([sgn * 12.0 * s, 0.0, 0.0])
        clav_head = neck_base + np.array([sgn * 0.12 * shoulder_width, 0.0, 0.0])
        clav_head[1] = L["suprasternale"][1] * 0.6 + neck_base[1] * 0.4
        clav_head[2] = neck_base[2] - 15.0 * s
        bones += [
            Bone(f"clavicle_{side}", clav_head, shoulder, "chest"),
            Bone(f"upper_arm_{side}", shoulder, elbow, f"clavicle_{side}", True),
            Bone(f"lower_arm_{side}", elbow, wrist_c, f"upper_arm_{side}", True),
            Bone(f"hand_{side}", wrist_c, _lerp(wrist_c, finger, 0.85), f"lower_arm_{side}", True),
        ]
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        knee = medial(L[f"femoral_lateral_epicondyle_{side}"], sgn, 45.0)
        ankle = medial(L[f"lateral_malleolus_{side}"], sgn, 28.0)
        heel = L[f"calcaneus_posterior_{side}"]
        toe_tip = L[f"digit_ii_{side}"]
        ball = _lerp(heel, toe_tip, 0.72)
        ball[2] = floor + 0.25 * (ankle[2] - floor)
        bones += [
            Bone(f"thigh_{side}", hips[side], knee, "pelvis"),
            Bone(f"shin_{side}", knee, ankle, f"thigh_{side}", True),
            Bone(f"foot_{side}", ankle, ball, f"shin_{side}", True),
            Bone(f"toe_{side}", ball, np.array([toe_tip[0], toe_tip[1], ball[2]]), f"foot_{side}", True),
        ]
    for b in bones:
        if np.linalg.norm(b.tail - b.head) < 1e-6 * max(stature, 1e-9):
            b.tail = b.head + up * 0.02 * stature
    return bones
