"""Per-limb pre-alignment: pose the template like the scan before the TPS (bpy-free, numpy only).

A TPS from 25 landmarks bends a template whose arms hang at 40 degrees onto a scan whose arms
hang at 55 degrees: the whole shoulder, armpit and flank are smeared to follow, and the error stays
after the rays (they cannot slide points along the surface). Posing the template first turns the
posture difference into rigid limb rotations and leaves the TPS the shape difference only:

    rig = template.limb_rig()                                 # per template (pipeline.Template owns it)
    rig = LimbRig.from_template(vertices, faces, landmarks)   # the same, built from arrays
    posed = rig.pose_like(scan_landmarks)                     # per scan -> PosedTemplate
    posed.vertices, posed.landmark_points(points), posed.pose.swing_deg
    x_template = rig.unpose(x_scan, posed.pose)               # and back: rig.repose(x_template, pose)

The rig is the add-on's humanoid skeleton (core/rig_layout.py, from the landmarks) with its skin
weights (core/skinning.py). For a scan:
  1. a rigid fit of the template's trunk landmarks onto the scan's brings the scan's landmarks
     into the template's frame (posture is measured there, not the scan's placement);
  2. the scan's skeleton is placed from those landmarks by the same rules;
  3. down each limb chain (clavicle, upper arm, forearm, hand; thigh, shin, foot, toe), each bone
     turns by the smallest rotation that takes its direction -- as already turned by its parent --
     to the scan bone's direction, about its head as carried by the parent (trunk bones do not
     turn: their directions from the landmarks are too short to trust). A rotation about the
     bone's own axis is not observable from two points and is left out; a swing over
     MAX_SWING_DEG (a misplaced landmark, not a posture) is not applied;
  4. linear blend skinning with the rig's weights poses the template.
For the registration's start (pose_like), a swing of the size that bodies' shapes give in one
posture is mostly left to the TPS: a swing of theta degrees turns the bone by
theta * theta^2 / (theta^2 + SHAPE_SWING_DEG^2) (half of a 10-degree swing, 80 % of a 20-degree
one, 94 % of a 40-degree one). In scans of one posture the limbs' directions differ by 2-6 degrees
(up to ~11) from the template's through shape alone -- a wide pelvis, a thick thigh, a landmark
placed on the bone -- and turning a thigh or a shoulder rigidly for that bends the crotch,
buttocks and armpit by the skin weights, where the TPS bends them smoothly. Measured on nine
populations (bench/ACCURACY.md, "The limb pre-alignment for posture, not shape"): every one
better in mean and p95 than with the whole swing applied, the re-posed ones too. Posture for the
model (scan_pose, unpose: model_building, prior_rounds, person_fit) takes the whole swing.
Then the TPS maps the posed template's landmarks onto the scan's (its affine part takes the
scan's placement). Scans missing a landmark the rig needs are not pre-aligned (the reason is
returned, and the registration goes on from the plain TPS).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .pca import rigid_transform
from .rig_layout import Bone, joints_from_landmarks, missing_landmarks
from .skinning import bone_weights

TRUNK_LANDMARKS = ("vertex", "sellion", "pronasale", "cervicale", "suprasternale", "acromion_l", "acromion_r",
                   "asis_l", "asis_r", "trochanterion_l", "trochanterion_r")
LIMB_PREFIXES = ("clavicle_", "upper_arm_", "lower_arm_", "hand_", "thigh_", "shin_", "foot_", "toe_")
MAX_SWING_DEG = 60.0
# The size of swing that bodies' shapes give in one posture (degrees), left mostly to the TPS by
# the registration's pre-alignment (module docstring). Measured: 7, 10 and 14 all better than the
# whole swing on every population tried (bench/ACCURACY.md); 10 is the middle of that plateau.
SHAPE_SWING_DEG = 10.0


def axis_rotation(axis, degrees: float) -> np.ndarray:
    """The rotation (3x3) by `degrees` about `axis` (right-handed)."""
    k = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction a to direction b (3x3)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: half a turn about any axis perpendicular to a
        p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2.0 * np.outer(p, p) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1.0 - c) / (s * s))


def posture_part_deg(swing_deg: float, shape_swing_deg: float) -> float:
    """The part of a swing that the pre-alignment applies: theta^3 / (theta^2 + s^2) for s > 0
    (smooth, ~theta^3/s^2 for small swings, -> theta for large ones); theta itself for s = 0."""
    t, m = float(swing_deg), float(shape_swing_deg)
    if m <= 0.0 or t <= 0.0:
        return t
    return t * t * t / (t * t + m * m)


def rotation_angle_deg(R: np.ndarray) -> float:
    """The angle of rotation R (3x3), degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


@dataclass
class ScanPose:
    R0: np.ndarray                     # (3,3) trunk placement: template frame -> scan frame, x @ R0.T + t0
    t0: np.ndarray                     # (3,)
    rotations: np.ndarray              # (B,3,3) per bone, template frame
    translations: np.ndarray           # (B,3)
    swing_deg: dict                    # bone name -> its swing relative to its parent as turned (degrees)
    skipped: list                      # bones whose swing was over MAX_SWING_DEG (not applied)
    applied_deg: dict = field(default_factory=dict)   # bone name -> the part of it applied (posture_part_deg)


@dataclass
class PosedTemplate:
    vertices: np.ndarray               # (k,3) the template posed like the scan (template frame)
    pose: ScanPose
    _rig: "LimbRig" = field(repr=False, default=None)

    def landmark_points(self, points: np.ndarray) -> np.ndarray:
        """Template landmark points (L,3) carried by the pose (each with the skin weights of its
        nearest template vertex)."""
        return self._rig.pose_points(points, self.pose.rotations, self.pose.translations)


@dataclass
class LimbRig:
    bones: list                        # rig_layout.Bone, parents first
    weights: np.ndarray                # (k,B) skin weights of the template's vertices
    vertices: np.ndarray               # (k,3) the template's vertices
    landmarks: dict                    # the template's landmarks the rig was placed from
    _nearest: dict = field(default_factory=dict, repr=False, compare=False)   # points' bytes -> nearest vertices

    @classmethod
    def from_template(cls, vertices, faces, landmarks) -> "LimbRig":
        """The rig of a template (vertices (k,3), faces (m,3), its landmarks), built here (the skin
        weights take ~0.5 s on 13k vertices: a template object keeps its own, pipeline.Template.limb_rig).
        Raises ValueError naming the landmarks the rig needs when the template lacks them."""
        V = np.asarray(vertices, np.float64)
        bones = joints_from_landmarks(landmarks)
        W = np.asarray(bone_weights(V, faces, np.array([b.head for b in bones]), np.array([b.tail for b in bones])),
                       np.float64)
        W /= np.maximum(W.sum(axis=1, keepdims=True), 1e-300)   # float32 weights: rows to 1 in double
        return cls(bones=bones, weights=W, vertices=V,
                   landmarks={k: np.asarray(v, np.float64) for k, v in landmarks.items()})

    def pose(self, R: np.ndarray, t: np.ndarray, vertices=None, weights=None) -> np.ndarray:
        """Linear blend skinning of the template's vertices (or of `vertices` of its topology):
        per vertex the weight-blended matrix and translation, applied at once."""
        V = self.vertices if vertices is None else np.asarray(vertices, np.float64)
        W = self.weights if weights is None else weights
        M = (W @ R.reshape(R.shape[0], 9)).reshape(-1, 3, 3)   # blended matrices as one BLAS product
        return np.einsum("kij,kj->ki", M, V) + W @ t

    def pose_points(self, points, R, t) -> np.ndarray:
        P = np.asarray(points, np.float64).reshape(-1, 3)
        if P.shape[0] == 0:
            return P.copy()
        key = P.tobytes()
        nearest = self._nearest.get(key)
        if nearest is None:   # the same template landmarks come with every scan: found once (~15 ms)
            nearest = np.argmin(((P[:, None, :] - self.vertices[None, :, :]) ** 2).sum(-1), axis=1)
            if len(self._nearest) >= 16:
                self._nearest.clear()
            self._nearest[key] = nearest
        return self.pose(R, t, vertices=P, weights=self.weights[nearest])

    def unpose(self, points, pose: "ScanPose", iterations: int = 2, weights=None) -> np.ndarray:
        """Points of the template's topology (k,3) in the scan's frame and posture -> the template's
        frame and posture: the v with pose(v) = x. Starts from the inverse transforms blended
        with the same weights (exact inside a bone, approximate across the joints) and corrects by
        fixed-point steps v += blended-inverse(x - pose(v)) (the skinning is close to rigid over a
        posture change, so each step shrinks the residual by about the blend's deviation from
        rigid: on a 13k-vertex template posed like a population scan, 2 mm -> 0.04 mm after one step,
        ~0.001 mm after two, 13 + 9 ms)."""
        X = (np.asarray(points, np.float64) - pose.t0) @ pose.R0
        R, t = pose.rotations, pose.translations
        W = self.weights if weights is None else weights     # other points: their own skin weights
        B = R.shape[0]
        M = (W @ R.reshape(B, 9)).reshape(-1, 3, 3)             # blended rotations (skinning), as one
        T = W @ t                                               # BLAS product (~10x the k x B einsum)
        Minv = (W @ R.transpose(0, 2, 1).reshape(B, 9)).reshape(-1, 3, 3)   # blended inverse rotations
        v = np.einsum("kij,kj->ki", Minv, X) - W @ np.einsum("bji,bj->bi", R, t)
        for _ in range(max(0, int(iterations))):
            residual = X - (np.einsum("kij,kj->ki", M, v) + T)
            v += np.einsum("kij,kj->ki", Minv, residual)
        return v

    def repose(self, points, pose: "ScanPose") -> np.ndarray:
        """The inverse of unpose: template frame and posture -> the scan's."""
        return self.pose(pose.rotations, pose.translations, vertices=points) @ pose.R0.T + pose.t0

    def scan_pose(self, scan_landmarks: dict, shape_swing_deg: float = 0.0) -> ScanPose:
        """The posture of the scan whose landmarks are given, relative to the template's: per-bone
        rotations and translations in the template's frame, and the trunk's rigid placement
        (template frame -> scan frame). shape_swing_deg > 0 applies each swing only in part
        (posture_part_deg; pose_like). Raises ValueError naming missing landmarks."""
        missing = missing_landmarks(scan_landmarks)
        if missing:
            raise ValueError("the scan lacks the landmark(s) the limb pre-alignment needs: " + ", ".join(missing))
        trunk = [n for n in TRUNK_LANDMARKS if n in scan_landmarks and n in self.landmarks]
        src = np.array([self.landmarks[n] for n in trunk])
        dst = np.array([np.asarray(scan_landmarks[n], np.float64) for n in trunk])
        R0, t0, _ = rigid_transform(src, dst)       # template frame -> scan frame: x @ R0.T + t0
        in_template = {n: (np.asarray(p, np.float64) - t0) @ R0 for n, p in scan_landmarks.items()}
        scan_bones = {b.name: b for b in joints_from_landmarks(in_template)}
        B = len(self.bones)
        R = np.repeat(np.eye(3)[None], B, axis=0)
        t = np.zeros((B, 3))
        index = {b.name: i for i, b in enumerate(self.bones)}
        swing, applied, skipped = {}, {}, []
        for i, b in enumerate(self.bones):
            if b.parent is None:
                continue
            p = index[b.parent]
            Rp, tp = R[p], t[p]
            head_posed = Rp @ b.head + tp
            Ri = Rp
            if b.name.startswith(LIMB_PREFIXES):
                sb: Bone = scan_bones[b.name]
                d_now = Rp @ (b.tail - b.head)
                d_scan = sb.tail - sb.head
                if np.linalg.norm(d_now) > 0 and np.linalg.norm(d_scan) > 0:
                    S = rotation_between(d_now, d_scan)
                    ang = rotation_angle_deg(S)
                    if ang <= MAX_SWING_DEG:
                        part = posture_part_deg(ang, shape_swing_deg)
                        if part < ang:   # the same axis, a smaller angle
                            axis = np.cross(d_now, d_scan)
                            if np.linalg.norm(axis) > 0:
                                S = axis_rotation(axis, part)
                        Ri = S @ Rp
                        swing[b.name], applied[b.name] = ang, part
                    else:
                        skipped.append(b.name)
            R[i] = Ri
            t[i] = head_posed - Ri @ b.head
        return ScanPose(R0=R0, t0=t0, rotations=R, translations=t, swing_deg=swing, applied_deg=applied,
                        skipped=skipped)

    def pose_like(self, scan_landmarks: dict, shape_swing_deg: float = SHAPE_SWING_DEG) -> PosedTemplate:
        """The template posed like the scan as the registration's start: swings of the size shape
        gives mostly left to the TPS (shape_swing_deg, module docstring; 0 = each swing whole)."""
        pose = self.scan_pose(scan_landmarks, shape_swing_deg=shape_swing_deg)
        return PosedTemplate(vertices=self.pose(pose.rotations, pose.translations), pose=pose, _rig=self)

    def transforms_from_local(self, local: dict) -> tuple[np.ndarray, np.ndarray]:
        """Per-bone (R (B,3,3), t (B,3)) of local rotations {bone name: 3x3} about each bone's
        head, composed down the hierarchy (a bone not named keeps its parent's transform)."""
        index = {b.name: i for i, b in enumerate(self.bones)}
        B = len(self.bones)
        R = np.repeat(np.eye(3)[None], B, axis=0)
        t = np.zeros((B, 3))
        for i, b in enumerate(self.bones):
            L = np.asarray(local.get(b.name, np.eye(3)), np.float64)
            lt = b.head - L @ b.head
            if b.parent is None:
                R[i], t[i] = L, lt
            else:
                p = index[b.parent]
                R[i], t[i] = R[p] @ L, R[p] @ lt + t[p]
        return R, t




