"""Parametric human mannequins for the bodymodel demo and tests (run inside headless Blender).

    blender -b --factory-startup --python-exit-code 1 \
        --python blend-samples/make_mannequins.py -- --out DIR --n 12 --seed 1

Each subject is a set of smooth primitives (metaball capsules, balls and ellipsoids) placed
along a simple skeleton in an A-pose. The metaball is tessellated, scaled to the sampled
stature, placed with a small random yaw and translation, voxel-remeshed (one closed,
manifold surface whose triangulation depends on the placement) and triangulated; small
noise along the normals is added and vertex/face order is shuffled. The 25 landmarks
(the population's names and meanings) are found by casting a ray from a skeleton point
inside the body part outwards to the final surface, and snapped to the closest point of
the float32 mesh that is written.

Frame and units of the output: millimetres, +Z up, feet on z = 0, subject facing -Y,
subject's left towards +X (before the small random yaw and translation).

Output: DIR/scans/<id>.ply (binary little-endian, float32 x y z, `list uchar int`
triangles), DIR/scans/<id>.landmarks.json, DIR/subjects.csv, DIR/landmarks.json.
Works with Blender 3.4 and 4.x (only metaballs, modifiers, to_mesh and foreach_get).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time

import numpy as np

try:
    import bpy
except ImportError:  # pragma: no cover - this script needs Blender
    bpy = None

# (name, description, mirror): the 25 landmarks of the population, CAESAR meanings.
LANDMARKS = [
    ("vertex", "Top of the head: highest point of the head, head upright", None),
    ("pronasale", "Tip of the nose: most anterior point of the nose", None),
    ("sellion", "Deepest point of the nasal bridge, between the eyes", None),
    ("cervicale", "Back of the neck base: spinous process of the 7th cervical vertebra", None),
    ("suprasternale", "Jugular notch: top of the sternum, between the clavicles", None),
    ("acromion_l", "Left acromion: lateral tip of the shoulder", "acromion_r"),
    ("acromion_r", "Right acromion: lateral tip of the shoulder", "acromion_l"),
    ("olecranon_l", "Left olecranon: posterior tip of the elbow", "olecranon_r"),
    ("olecranon_r", "Right olecranon: posterior tip of the elbow", "olecranon_l"),
    ("radial_styloid_l", "Left radial styloid: thumb-side point of the wrist", "radial_styloid_r"),
    ("radial_styloid_r", "Right radial styloid: thumb-side point of the wrist", "radial_styloid_l"),
    ("dactylion_l", "Left dactylion: tip of the middle finger", "dactylion_r"),
    ("dactylion_r", "Right dactylion: tip of the middle finger", "dactylion_l"),
    ("asis_l", "Left anterior superior iliac spine (front of the pelvis)", "asis_r"),
    ("asis_r", "Right anterior superior iliac spine (front of the pelvis)", "asis_l"),
    ("trochanterion_l", "Left trochanterion: top of the greater trochanter, lateral hip", "trochanterion_r"),
    ("trochanterion_r", "Right trochanterion: top of the greater trochanter, lateral hip", "trochanterion_l"),
    ("femoral_lateral_epicondyle_l", "Left lateral femoral epicondyle: outer side of the knee",
     "femoral_lateral_epicondyle_r"),
    ("femoral_lateral_epicondyle_r", "Right lateral femoral epicondyle: outer side of the knee",
     "femoral_lateral_epicondyle_l"),
    ("lateral_malleolus_l", "Left lateral malleolus: outer ankle bone", "lateral_malleolus_r"),
    ("lateral_malleolus_r", "Right lateral malleolus: outer ankle bone", "lateral_malleolus_l"),
    ("digit_ii_l", "Left foot: tip of the second toe", "digit_ii_r"),
    ("digit_ii_r", "Right foot: tip of the second toe", "digit_ii_l"),
    ("calcaneus_posterior_l", "Left heel: most posterior point of the heel", "calcaneus_posterior_r"),
    ("calcaneus_posterior_r", "Right heel: most posterior point of the heel", "calcaneus_posterior_l"),
]
LANDMARK_NAMES = [n for n, _, _ in LANDMARKS]

# Metaball field of one element: s * (1 - r^2/R^2)^3; surface where the sum reaches THRESHOLD.
STIFFNESS = 6.0
THRESHOLD = 1.0
# radius of the isolated element's surface / R  ->  R = surface radius * RAD_FACTOR
RAD_FACTOR = 1.0 / math.sqrt(1.0 - (THRESHOLD / STIFFNESS) ** (1.0 / 3.0))


# --------------------------------------------------------------------------- parameters
def sample_subjects(n: int, seed: int) -> list[dict]:
    """n subjects with stratified statures over 150-195 cm (the dominant variation)."""
    rng = np.random.default_rng(seed)
    u = (np.arange(n) + rng.uniform(0.15, 0.85, n)) / n
    statures = 1500.0 + 450.0 * u
    rng.shuffle(statures)
    # half of them "female-ish", more often the shorter ones (rank plus noise, lowest half)
    score = np.argsort(np.argsort(statures)) / n + rng.normal(0.0, 0.3, n)
    female = np.zeros(n, bool)
    female[np.argsort(score)[: n // 2]] = True
    subjects = []
    for i, stature in enumerate(statures):
        r = np.random.default_rng([seed, i])
        male = not female[i]
        sex = 1.0 if male else 0.0
        subjects.append(dict(
            id=f"mq{i:03d}",
            sex="male" if male else "female",
            target_stature_mm=round(float(stature), 1),
            girth=round(float(r.uniform(0.82, 1.32)), 3),           # weight / overall girth
            belly=round(float(r.uniform(0.0, 1.0)), 3),            # extra abdomen with girth
            shoulder_width=round(float(r.normal(1.0 + 0.05 * sex, 0.04)), 3),
            hip_width=round(float(r.normal(1.05 - 0.06 * sex, 0.04)), 3),
            leg_length=round(float(r.uniform(0.94, 1.06)), 3),
            arm_length=round(float(r.uniform(0.95, 1.05)), 3),
            head_size=round(float(r.uniform(0.94, 1.06)), 3),
            muscle=round(float(r.uniform(0.0, 1.0)), 3),
            arm_abduction_deg=round(float(r.uniform(28.0, 40.0)), 2),
            elbow_flexion_deg=round(float(r.uniform(25.0, 50.0)), 2),
            foot_out_deg=round(float(r.uniform(4.0, 12.0)), 2),
            yaw_deg=round(float(r.uniform(-10.0, 10.0)), 3),
            tx_mm=round(float(r.uniform(-100.0, 100.0)), 3),
            ty_mm=round(float(r.uniform(-100.0, 100.0)), 3),
            noise_mm=0.3,
            vertex_factor=round(float(r.uniform(0.8, 1.2)), 3),   # scan resolution varies a little
            noise_seed=int(r.integers(0, 2**31 - 1)),
        ))
    return subjects


# --------------------------------------------------------------------------- skeleton + primitives
def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


class Body:
    """Primitives (normalised units: stature ~ 1, +Z up, facing -Y, left +X) and ray probes."""

    def __init__(self, p: dict):
        self.p = p
        self.elements = []   # (kind, centre, axis_x, axis_y, semi (3,) or (half_len, radius))
        self.probes = {}     # landmark -> (origin, direction) in normalised units
        self._build()

    # element helpers ----------------------------------------------------------------------
    def ellipsoid(self, c, semi, ax=(1, 0, 0), ay=(0, 1, 0)):
        self.elements.append(("ELLIPSOID", np.asarray(c, float), _unit(ax), _unit(ay), np.asarray(semi, float)))

    def ball(self, c, r):
        self.ellipsoid(c, (r, r, r))

    def capsule(self, a, b, r):
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        ax = _unit(b - a)
        helper = (0, 0, 1) if abs(ax[2]) < 0.9 else (1, 0, 0)
        ay = _unit(np.cross(helper, ax))
        self.elements.append(("CAPSULE", (a + b) / 2, ax, ay, np.array([np.linalg.norm(b - a) / 2, r])))

    # the body ----------------------------------------------------------------------------
    def _build(self):
        p = self.p
        g = p["girth"]
        gs = math.sqrt(g)
        male = p["sex"] == "male"
        mus = p["muscle"]
        hs = p["head_size"]
        sw = p["shoulder_width"]
        hw = p["hip_width"]
        ll = p["leg_length"]
        al = p["arm_length"]

        # vertical layout: legs (ankle..hip joint) scale with leg_length, the rest does not
        ankle_z = 0.045
        hip_z = ankle_z + 0.475 * ll
        crotch_z = hip_z - 0.045
        trunk0 = hip_z - 0.52          # shift of the standard (unit-stature) trunk layout
        z = lambda v: v + trunk0      # noqa: E731  trunk heights from a 1.0 stature layout

        # head and neck
        head_c = np.array([0.0, 0.004, z(0.935) + 0.01 * (hs - 1)])
        self.ellipsoid(head_c, np.array([0.050, 0.056, 0.062]) * hs)                     # cranium
        face_c = head_c + np.array([0.0, -0.014, -0.038]) * hs
        self.ellipsoid(face_c, np.array([0.036, 0.040, 0.040]) * hs)                     # face / jaw
        nose_c = head_c + np.array([0.0, -0.060, -0.026]) * hs
        self.ellipsoid(nose_c, np.array([0.010, 0.016, 0.020]) * hs, ax=(1, 0, 0), ay=(0, 0.94, 0.34))
        neck_base = np.array([0.0, 0.012, z(0.835)])
        neck_top = head_c + np.array([0.0, 0.010, -0.05 * hs])
        neck_r = 0.033 * g ** 0.3 * (1.08 if male else 1.0)
        self.capsule(neck_base, neck_top, neck_r)

        # trunk
        sh_x = 0.108 * sw * (1.04 if male else 0.98)
        sh_z = z(0.818)
        chest_c = np.array([0.0, 0.0, z(0.735)])
        self.ellipsoid(chest_c, np.array([0.098 * sw * gs * (1.04 if male else 0.96), 0.064 * g, 0.095]))
        self.capsule([-sh_x * 0.78, 0.006, sh_z - 0.012], [sh_x * 0.78, 0.006, sh_z - 0.012], 0.036 * gs)
        waist_c = np.array([0.0, -0.004 * p["belly"] * g, z(0.625)])
        self.ellipsoid(waist_c, np.array([0.080 * g * (1.0 if male else 0.92) + 0.004 * hw,
                                          0.060 * g * (1 + 0.12 * p["belly"] * (g - 0.85)), 0.085]))
        pelvis_c = np.array([0.0, 0.004, hip_z + 0.025])
        pel_x = 0.084 * hw * gs * (1.0 if male else 1.05)
        self.ellipsoid(pelvis_c, np.array([pel_x, 0.062 * g ** 0.7, 0.072]))
        for sx in (-1, 1):
            self.ellipsoid([sx * 0.040 * hw, 0.030 * g ** 0.6, hip_z - 0.02], np.array([0.042, 0.040, 0.05]) * gs)  # buttocks
            if not male:
                self.ball([sx * 0.042 * sw, -0.052 * g, z(0.722)], 0.030 * gs)               # bust
            else:
                self.ellipsoid([sx * 0.045 * sw, -0.036 * g, z(0.745)],
                               np.array([0.048, 0.026, 0.036]) * (0.9 + 0.2 * mus) * gs)  # pectoral

        # arms (sx = +1 is the subject's left, +X)
        ab = math.radians(p["arm_abduction_deg"])
        fl = math.radians(p["elbow_flexion_deg"])
        arm_r = 0.027 * g ** 0.8 * (0.95 + 0.15 * mus)
        fore_r = 0.021 * g ** 0.6 * (0.95 + 0.1 * mus)
        self.arm = {}
        for sx, side in ((1, "l"), (-1, "r")):
            sh = np.array([sx * sh_x, 0.006, sh_z - 0.012])
            d1 = np.array([sx * math.sin(ab), 0.0, -math.cos(ab)])
            elbow = sh + 0.172 * al * d1
            d2 = _unit(math.cos(fl) * d1 + math.sin(fl) * np.array([0, -1, 0]))
            wrist = elbow + 0.150 * al * d2
            self.ball(sh + np.array([sx * 0.002, 0, 0.0]), 0.034 * gs * (0.95 + 0.15 * mus))  # deltoid
            self.capsule(sh, elbow, arm_r)
            self.ellipsoid(sh + 0.45 * (elbow - sh), np.array([0.075 * al, arm_r * 1.15, arm_r * 1.15]),
                           ax=d1, ay=(0, 1, 0))                                            # upper-arm belly
            self.ball(elbow, fore_r * 1.05)
            self.capsule(elbow, wrist, fore_r * 0.8)
            self.ellipsoid(elbow + 0.3 * (wrist - elbow), np.array([0.06 * al, fore_r * 1.1, fore_r * 1.1]),
                           ax=d2, ay=(0, 1, 0))                                            # forearm belly
            # hand: palm facing the body (normal ~ -sx X), thumb forward (-Y)
            side_ax = _unit(np.cross(d2, [0, 1, 0])) * sx     # across the hand (roughly front-back)
            width_ax = _unit(np.cross(side_ax, d2))            # palm width direction
            thick = _unit(np.cross(d2, width_ax))               # palm normal
            hand_len = 0.108 * al
            palm_c = wrist + d2 * 0.034 * al
            self.ellipsoid(palm_c, np.array([0.036 * al, 0.024, 0.013 * g ** 0.3]), ax=d2, ay=width_ax)
            fing_c = wrist + d2 * 0.075 * al
            self.ellipsoid(fing_c, np.array([0.034 * al, 0.020, 0.010]), ax=d2, ay=width_ax)
            fwd = -1.0 if np.dot(width_ax, [0, -1, 0]) > 0 else 1.0   # width_ax sign pointing forward
            thumb_base = wrist + d2 * 0.022 + width_ax * fwd * 0.018
            thumb_tip = thumb_base + _unit(d2 * 0.8 + width_ax * fwd * 0.6) * 0.045 * al
            self.capsule(thumb_base, thumb_tip, 0.0085)
            self.arm[side] = dict(sh=sh, elbow=elbow, wrist=wrist, d1=d1, d2=d2, palm=palm_c,
                                  fwd_ax=width_ax * fwd, hand_len=hand_len)
            # probes
            self.probes[f"acromion_{side}"] = (sh + np.array([sx * 0.01, 0, 0]), _unit([sx * 0.45, 0, 1]))
            self.probes[f"olecranon_{side}"] = (elbow, _unit(-d2 + d1 * 0.3 + np.array([0, 0.6, 0])))
            self.probes[f"radial_styloid_{side}"] = (wrist, _unit(width_ax * fwd))
            self.probes[f"dactylion_{side}"] = (palm_c, d2)

        # legs
        th_r = 0.048 * gs * (0.95 + 0.1 * mus) * (1.0 if male else 1.04)
        self.leg = {}
        for sx, side in ((1, "l"), (-1, "r")):
            hip = np.array([sx * 0.080 * hw, 0.0, hip_z])
            knee = np.array([sx * 0.060 * hw, -0.006, ankle_z + 0.24 * ll])
            ankle = np.array([sx * 0.058 * hw, 0.010, ankle_z])
            self.ellipsoid(hip + 0.38 * (knee - hip) + np.array([sx * 0.004, -0.004, 0]),
                           np.array([0.17 * ll, th_r, th_r]), ax=knee - hip, ay=(0, 1, 0))   # thigh
            self.capsule(hip, knee, 0.036 * g ** 0.6)
            self.ball(knee, 0.030 * g ** 0.5)
            self.capsule(knee, ankle, 0.024 * g ** 0.4)
            self.ellipsoid(knee + 0.32 * (ankle - knee) + np.array([0, 0.012, 0]),
                           np.array([0.11 * ll, 0.032 * g ** 0.6 * (0.95 + 0.1 * mus),
                                     0.032 * g ** 0.6 * (0.95 + 0.1 * mus)]),
                           ax=ankle - knee, ay=(0, 1, 0))                                   # calf
            # foot, turned out
            fo = math.radians(p["foot_out_deg"]) * sx
            fwd = np.array([math.sin(fo), -math.cos(fo), 0.0])
            lat = np.array([math.cos(fo), math.sin(fo), 0.0])
            self.ball(ankle + np.array([0, 0, 0.002]), 0.024)
            heel = ankle + fwd * -0.018 + np.array([0, 0, -0.024])
            self.ball(heel, 0.021)
            foot_c = ankle + fwd * 0.040 + np.array([0, 0, -0.027])
            self.ellipsoid(foot_c, np.array([0.030, 0.066, 0.019]), ax=lat, ay=fwd)
            toe_c = ankle + fwd * 0.100 + np.array([0, 0, -0.034]) - lat * sx * 0.004
            self.ellipsoid(toe_c, np.array([0.028, 0.026, 0.011]), ax=lat, ay=fwd)
            self.leg[side] = dict(hip=hip, knee=knee, ankle=ankle)
            self.probes[f"asis_{side}"] = (np.array([sx * 0.062 * hw, 0.0, hip_z + 0.05]), _unit([sx * 0.15, -1, 0.1]))
            self.probes[f"trochanterion_{side}"] = (hip + np.array([0, 0, 0.005]), np.array([sx, 0.0, 0.0]))
            self.probes[f"femoral_lateral_epicondyle_{side}"] = (knee, np.array([sx, 0.0, 0.0]))
            self.probes[f"lateral_malleolus_{side}"] = (ankle, lat * sx)
            self.probes[f"digit_ii_{side}"] = (toe_c - lat * sx * 0.008, fwd)
            self.probes[f"calcaneus_posterior_{side}"] = (heel + np.array([0, 0, 0.002]), -fwd)

        # midline probes
        self.probes["pronasale"] = (nose_c + np.array([0, 0.05, 0]), np.array([0.0, -1.0, 0.0]))
        sell = head_c + np.array([0.0, 0.0, -0.006 * hs])
        self.probes["sellion"] = (sell, np.array([0.0, -1.0, 0.0]))
        self.probes["cervicale"] = (neck_base + np.array([0, 0, 0.005]), _unit([0, 1, 0.15]))
        self.probes["suprasternale"] = (neck_base + np.array([0, 0, -0.012]), _unit([0, -1, 0.2]))
        self.probes["vertex"] = (head_c, np.array([0.0, 0.0, 1.0]))


# --------------------------------------------------------------------------- Blender side
def _quat_from_axes(ax, ay):
    from mathutils import Matrix
    ax = _unit(ax)
    az = _unit(np.cross(ax, ay))
    ay = np.cross(az, ax)
    m = Matrix((tuple(ax), tuple(ay), tuple(az))).transposed()
    return m.to_quaternion()


def tessellate_metaball(body: Body, name: str, resolution: float):
    """The body's metaball tessellated -> (V (n,3) float64, F (m,3) int32), normalised units."""
    mb = bpy.data.metaballs.new(name)
    mb.resolution = resolution
    mb.render_resolution = resolution
    mb.threshold = THRESHOLD
    if hasattr(mb, "update_method"):
        mb.update_method = "UPDATE_ALWAYS"
    for kind, c, ax, ay, dims in body.elements:
        el = mb.elements.new()
        el.co = tuple(c)
        el.rotation = _quat_from_axes(ax, ay)
        el.stiffness = STIFFNESS
        if kind == "ELLIPSOID":
            el.type = "ELLIPSOID"
            m = float(np.max(dims))
            el.radius = m * RAD_FACTOR
            el.size_x, el.size_y, el.size_z = (float(d / m) for d in dims)
        else:
            el.type = "CAPSULE"
            el.radius = float(dims[1]) * RAD_FACTOR
            el.size_x = float(dims[0])
    obj = bpy.data.objects.new(name, mb)
    bpy.context.scene.collection.objects.link(obj)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    V, F = _mesh_arrays(me)
    ev.to_mesh_clear()
    bpy.data.objects.remove(obj)
    bpy.data.metaballs.remove(mb)
    return V, F


def _mesh_arrays(me):
    n = len(me.vertices)
    co = np.empty(n * 3, np.float32)
    me.vertices.foreach_get("co", co)
    me.calc_loop_triangles()
    tris = np.empty(len(me.loop_triangles) * 3, np.int32)
    me.loop_triangles.foreach_get("vertices", tris)
    return co.reshape(-1, 3).astype(np.float64), tris.reshape(-1, 3)


def voxel_remesh(V, F, voxel_size: float, name: str, target_vertices: int = 0):
    """One closed surface from (V, F) by Blender's voxel remesh, then (if target_vertices) a
    collapse decimation to about that many vertices; returns triangles."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(V.tolist(), [], F.tolist())
    me.update()
    me.validate()
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    mod = obj.modifiers.new("remesh", "REMESH")
    mod.mode = "VOXEL"
    mod.voxel_size = voxel_size
    mod.adaptivity = 0.0
    if hasattr(mod, "use_smooth_shade"):
        mod.use_smooth_shade = False
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    ev = obj.evaluated_get(dg)
    out = ev.to_mesh()
    n_quads = len(out.polygons)
    n_verts = len(out.vertices)
    ev.to_mesh_clear()
    if target_vertices and n_verts > target_vertices:
        dec = obj.modifiers.new("decimate", "DECIMATE")
        dec.decimate_type = "COLLAPSE"
        dec.ratio = target_vertices / n_verts
        dec.use_collapse_triangulate = True
        dg = bpy.context.evaluated_depsgraph_get()
        dg.update()
        ev = obj.evaluated_get(dg)
    out = ev.to_mesh()
    V2, F2 = _mesh_arrays(out)
    ev.to_mesh_clear()
    bpy.data.objects.remove(obj)
    bpy.data.meshes.remove(me)
    return V2, F2


# --------------------------------------------------------------------------- geometry (numpy)
def largest_component(V, F):
    """Keep the largest connected piece and compact the vertices."""
    # vectorised label propagation (min label over edges, with pointer jumping)
    lab = np.arange(len(V))
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    while True:
        m = np.minimum(lab[E[:, 0]], lab[E[:, 1]])
        new = lab.copy()
        np.minimum.at(new, E[:, 0], m)
        np.minimum.at(new, E[:, 1], m)
        new = new[new]
        if np.array_equal(new, lab):
            break
        lab = new
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    counts = np.bincount(lab[used], minlength=len(V))
    small = np.sort(counts[counts > 0])[:-1]
    if small.size:
        print(f"  dropped {small.size} small piece(s) of {small.tolist()} vertices")
    keep_label = int(np.argmax(counts))
    fkeep = lab[F[:, 0]] == keep_label
    F = F[fkeep]
    vkeep = np.zeros(len(V), bool)
    vkeep[F.ravel()] = True
    remap = -np.ones(len(V), np.int64)
    remap[vkeep] = np.arange(int(vkeep.sum()))
    return V[vkeep], remap[F].astype(np.int32), int(len(np.unique(lab[used])))


def vertex_normals(V, F):
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    ln = np.linalg.norm(N, axis=1, keepdims=True)
    return N / np.where(ln > 0, ln, 1.0)


def edge_use_counts(F):
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(E, axis=0, return_counts=True)
    return counts


def ray_first_hit(V, F, origin, direction):
    """Nearest intersection with t > 0 of the ray (Moller-Trumbore over all triangles)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    pv = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - a
    u = np.einsum("ij,ij->i", tv, pv) * inv
    qv = np.cross(tv, e1)
    v = (qv @ direction) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    if not hit.any():
        raise RuntimeError(f"ray from {origin} along {direction} misses the mesh")
    i = np.flatnonzero(hit)[np.argmin(t[hit])]
    return origin + t[i] * direction


def closest_point_on_mesh(V, F, p):
    """Exact closest point of the triangle mesh to p (Ericson's region test, all triangles)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        res = a + ab * v[:, None] + ac * w[:, None]
        # edge regions
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        res[m] = (a + ab * t[:, None])[m]
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        res[m] = (a + ac * t[:, None])[m]
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        res[m] = (b + (c - b) * t[:, None])[m]
    # vertex regions
    m = (d1 <= 0) & (d2 <= 0)
    res[m] = a[m]
    m = (d3 >= 0) & (d4 <= d3)
    res[m] = b[m]
    m = (d6 >= 0) & (d5 <= d6)
    res[m] = c[m]
    dist = np.linalg.norm(res - p, axis=1)
    i = int(np.argmin(dist))
    return res[i], float(dist[i])


# --------------------------------------------------------------------------- output
def write_ply(path, V, F):
    header = ("ply\nformat binary_little_endian 1.0\ncomment bodymodel mannequin (blend-samples/make_mannequins.py)\n"
              f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
              f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.empty(len(F), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = F
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(np.ascontiguousarray(V, dtype="<f4").tobytes())
        fh.write(faces.tobytes())
    os.replace(tmp, path)


def write_json(path, obj):
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, path)


# --------------------------------------------------------------------------- one subject
def make_subject(p: dict, voxel_mm: float, mb_resolution: float, target_vertices: int):
    body = Body(p)
    V0, F0 = tessellate_metaball(body, "MB_" + p["id"], mb_resolution)
    if len(F0) == 0:
        raise RuntimeError(f"metaball of {p['id']} produced no surface")
    # scale to the sampled stature, feet on z = 0
    zmin, zmax = V0[:, 2].min(), V0[:, 2].max()
    s = p["target_stature_mm"] / (zmax - zmin)
    shift = np.array([0.0, 0.0, -zmin * s])
    yaw = math.radians(p["yaw_deg"])
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    t = np.array([p["tx_mm"], p["ty_mm"], 0.0])

    def place(P):
        return (np.asarray(P) * s + shift) @ R.T + t

    V1 = place(V0)
    # voxel remesh in the placed frame: the grid and so the triangulation differ per subject
    V, F = voxel_remesh(V1, F0, voxel_mm, "RM_" + p["id"], int(round(target_vertices * p["vertex_factor"])))
    V, F, n_comp = largest_component(V, F)
    counts = edge_use_counts(F)
    if not np.all(counts == 2):
        raise RuntimeError(f"{p['id']}: the remeshed surface is not closed and manifold "
                           f"({int(np.sum(counts != 2))} edges not shared by exactly two faces); "
                           "try another --voxel-mm or --target-vertices")
    rng = np.random.default_rng(p["noise_seed"])
    V = V + vertex_normals(V, F) * rng.normal(0.0, p["noise_mm"], (len(V), 1))
    V[:, 2] -= V[:, 2].min()                       # feet exactly on z = 0
    # shuffle vertex and face order
    perm = rng.permutation(len(V))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(V))
    V = V[perm]
    F = inv[F][rng.permutation(len(F))].astype(np.int32)
    F = np.roll(F, int(rng.integers(0, 3)), axis=1)
    V = V.astype(np.float32).astype(np.float64)    # exactly what the PLY stores
    # landmarks: ray from inside the body part outwards, then closest point of the final mesh
    lms = {}
    for name in LANDMARK_NAMES:
        if name == "vertex":
            q = V[np.argmax(V[:, 2])]
        else:
            o, d = body.probes[name]
            q = ray_first_hit(V, F, place(o), _unit(np.asarray(d) @ R.T))
        q, dist = closest_point_on_mesh(V, F, q)
        lms[name] = q
    stats = dict(n_components_remesh=n_comp, scan_vertices=len(V), scan_faces=len(F),
                 stature_mm=round(float(lms["vertex"][2] - V[:, 2].min()), 2))
    return V, F, lms, stats


def main(argv=None):
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output folder (scans/, subjects.csv, landmarks.json)")
    ap.add_argument("--n", type=int, default=12, help="number of subjects")
    ap.add_argument("--seed", type=int, default=1, help="random seed (results are deterministic)")
    ap.add_argument("--voxel-mm", type=float, default=12.0, help="voxel remesh size in mm")
    ap.add_argument("--target-vertices", type=int, default=6000,
                    help="decimate each scan to about this many vertices (0: keep the remesh)")
    ap.add_argument("--mb-resolution", type=float, default=0.008,
                    help="metaball tessellation step in stature units")
    args = ap.parse_args(argv)
    if bpy is None:
        raise SystemExit("make_mannequins.py must run inside Blender: blender -b --python ... -- --out DIR")
    t0 = time.time()
    scans = os.path.join(args.out, "scans")
    os.makedirs(scans, exist_ok=True)
    subjects = sample_subjects(args.n, args.seed)
    rows = []
    for p in subjects:
        ts = time.time()
        V, F, lms, stats = make_subject(p, args.voxel_mm, args.mb_resolution, args.target_vertices)
        write_ply(os.path.join(scans, p["id"] + ".ply"), V, F)
        write_json(os.path.join(scans, p["id"] + ".landmarks.json"),
                   {"units": "mm", "landmarks": {k: [round(float(x), 6) for x in v] for k, v in lms.items()}})
        row = dict(id=p["id"], sex=p["sex"], stature_mm=stats["stature_mm"])
        row.update({k: v for k, v in p.items() if k not in ("id", "sex")})
        row.update(voxel_mm=args.voxel_mm, seed=args.seed, scan_vertices=stats["scan_vertices"],
                   scan_faces=stats["scan_faces"])
        rows.append(row)
        print(f"{p['id']}: {p['sex']:6s} stature {stats['stature_mm']:.1f} mm, girth {p['girth']:.2f}, "
              f"{stats['scan_vertices']} vertices, {stats['scan_faces']} faces, "
              f"{stats['n_components_remesh']} piece(s), {time.time() - ts:.2f} s", flush=True)
    tmp = os.path.join(args.out, "subjects.csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, os.path.join(args.out, "subjects.csv"))
    write_json(os.path.join(args.out, "landmarks.json"),
               [{"name": n, "description": d, "mirror": m} for n, d, m in LANDMARKS])
    print(f"wrote {len(rows)} mannequins to {args.out} in {time.time() - t0:.1f} s")


if __name__ == "__main__":
    main()
