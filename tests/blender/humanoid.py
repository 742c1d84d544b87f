"""A small synthetic humanoid (bpy-free) for the Blender tests: tubes and a sphere along an
A-pose skeleton, in mm, +Z up, facing -Y, the subject's left towards +X (the data's frame),
with the 25 default landmarks on its surface. Different `segments` give unrelated triangulations.

humanoid(height=1700, girth=1.0, arm=1.0, segments=16, rings=10) -> (V (n,3), F (m,3) int32, landmarks)
"""
from __future__ import annotations

import numpy as np


def _tube(a, b, ra, rb, segments, rings, ry_scale=1.0):
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    L = np.linalg.norm(axis)
    w = axis / L
    u = np.cross(w, [0.0, 1.0, 0.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(w, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    verts = []
    for i in range(rings + 1):
        t = i / rings
        r = ra + (rb - ra) * t
        c = a + axis * t
        ring = c + r * np.cos(ang)[:, None] * u + r * ry_scale * np.sin(ang)[:, None] * v
        verts.append(ring)
    verts = np.concatenate(verts)
    verts = np.vstack([verts, a - w * ra * 0.5, b + w * rb * 0.5])
    faces = []
    for i in range(rings):
        for j in range(segments):
            p0 = i * segments + j
            p1 = i * segments + (j + 1) % segments
            q0, q1 = p0 + segments, p1 + segments
            faces += [(p0, p1, q1), (p0, q1, q0)]
    cap_a, cap_b = len(verts) - 2, len(verts) - 1
    last = rings * segments
    for j in range(segments):
        faces.append((cap_a, (j + 1) % segments, j))
        faces.append((cap_b, last + j, last + (j + 1) % segments))
    return verts, np.array(faces, np.int64)


def _sphere(c, r, segments, rings):
    verts = [np.asarray(c, float) + [0, 0, -r]]
    for i in range(1, rings):
        th = np.pi * i / rings
        ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
        z = -r * np.cos(th)
        rr = r * np.sin(th)
        verts += list(np.asarray(c, float) + np.stack([rr * np.cos(ang), rr * np.sin(ang), np.full(segments, z)], 1))
    verts.append(np.asarray(c, float) + [0, 0, r])
    verts = np.array(verts)
    faces = []
    for j in range(segments):
        faces.append((0, 1 + (j + 1) % segments, 1 + j))
    for i in range(rings - 2):
        for j in range(segments):
            p0 = 1 + i * segments + j
            p1 = 1 + i * segments + (j + 1) % segments
            faces += [(p0, p1, p1 + segments), (p0, p1 + segments, p0 + segments)]
    top = len(verts) - 1
    base = 1 + (rings - 2) * segments
    for j in range(segments):
        faces.append((top, base + j, base + (j + 1) % segments))
    return verts, np.array(faces, np.int64)


def humanoid(height=1700.0, girth=1.0, arm=1.0, segments=16, rings=10, offset=(0.0, 0.0, 0.0)):
    H = float(height)
    g = float(girth)
    parts = []
    lm = {}
    pelvis_z, neck_z = 0.53 * H, 0.82 * H
    torso_rx, torso_ry = 0.095 * H * g, 0.06 * H * g
    parts.append(_tube((0, 0, 0.47 * H), (0, 0, neck_z), torso_rx, torso_rx * 0.95, segments, rings,
                       ry_scale=torso_ry / torso_rx))
    neck_r = 0.03 * H
    parts.append(_tube((0, 0, neck_z - 0.02 * H), (0, 0, 0.87 * H), neck_r, neck_r, segments, 3))
    head_r, head_c = 0.065 * H, 0.91 * H
    parts.append(_sphere((0, 0, head_c), head_r, segments, max(6, rings)))
    lm["vertex"] = (0, 0, head_c + head_r)
    lm["pronasale"] = (0, -head_r, head_c)
    lm["sellion"] = (0, -head_r * np.cos(0.35), head_c + head_r * np.sin(0.35))
    lm["cervicale"] = (0, torso_ry * 0.95, neck_z)
    lm["suprasternale"] = (0, -torso_ry * 0.95, neck_z)
    for side, s in (("l", 1.0), ("r", -1.0)):
        sh = np.array([s * 0.115 * H * g, 0, 0.80 * H])
        el = sh + arm * np.array([s * 0.07 * H, 0, -0.17 * H])
        wr = el + arm * np.array([s * 0.06 * H, 0, -0.15 * H])
        ft = wr + arm * np.array([s * 0.025 * H, 0, -0.10 * H])
        ra, rf, rh = 0.024 * H * g, 0.019 * H * g, 0.014 * H
        parts.append(_tube(sh, el, ra, rf * 1.05, segments, rings))
        parts.append(_tube(el, wr, rf, rf * 0.8, segments, rings))
        parts.append(_tube(wr, ft, rh, rh * 0.7, segments, 4))
        lm[f"acromion_{side}"] = tuple(sh + [s * 0.5 * ra, 0, ra])
        lm[f"olecranon_{side}"] = tuple(el + [0, rf, 0])
        lm[f"radial_styloid_{side}"] = tuple(wr + [0, -rf * 0.8, 0])
        lm[f"dactylion_{side}"] = tuple(ft + (ft - wr) / np.linalg.norm(ft - wr) * rh * 0.35)
        hip = np.array([s * 0.05 * H * g, 0, 0.50 * H])
        kn = np.array([s * 0.055 * H, 0, 0.285 * H])
        an = np.array([s * 0.058 * H, 0, 0.045 * H])
        toe = np.array([s * 0.065 * H, -0.11 * H, 0.012 * H])
        heel = np.array([s * 0.058 * H, 0.025 * H, 0.012 * H])
        rt, rs, rfoot = 0.045 * H * g, 0.028 * H * g, 0.018 * H
        parts.append(_tube(hip, kn, rt, rs * 1.1, segments, rings))
        parts.append(_tube(kn, an, rs, rs * 0.6, segments, rings))
        parts.append(_tube(heel, toe, rfoot, rfoot * 0.7, segments, rings))
        lm[f"asis_{side}"] = (s * 0.06 * H * g, -torso_ry * 0.8, pelvis_z + 0.03 * H)
        lm[f"trochanterion_{side}"] = (s * torso_rx, 0, 0.50 * H)
        lm[f"femoral_lateral_epicondyle_{side}"] = tuple(kn + [s * rs * 1.05, 0, 0])
        lm[f"lateral_malleolus_{side}"] = tuple(an + [s * rs * 0.6, 0, 0])
        lm[f"digit_ii_{side}"] = tuple(toe + [0, -rfoot * 0.35, 0])
        lm[f"calcaneus_posterior_{side}"] = tuple(heel + [0, rfoot * 0.5, 0])
    V, F, n = [], [], 0
    for v, f in parts:
        V.append(v)
        F.append(f + n)
        n += len(v)
    off = np.asarray(offset, float)
    V = np.concatenate(V) + off
    F = np.concatenate(F).astype(np.int32)
    landmarks = {k: np.asarray(p, float) + off for k, p in lm.items()}
    return V, F, landmarks


def synthetic_model(V, F, landmarks, n_components=5, seed=0):
    """A BodyModelData-like namespace: mean V, orthonormal random smooth components."""
    from types import SimpleNamespace
    rng = np.random.default_rng(seed)
    k = len(V)
    comps = []
    for j in range(n_components):
        c = np.sin(V * (0.002 * (j + 1)) + rng.uniform(0, 6, 3)) * rng.uniform(0.5, 1.5, 3)
        for q in comps:
            c = c - (c.ravel() @ q.ravel()) * q
        comps.append(c / np.linalg.norm(c))
    var = (np.array([40.0, 20.0, 10.0, 5.0, 2.5, 1.2, 0.6, 0.3][:n_components]) ** 2)
    if len(var) < n_components:
        var = np.concatenate([var, np.full(n_components - len(var), 0.01)])
    names = list(landmarks)
    return SimpleNamespace(mean=np.asarray(V, float), components=np.stack(comps), variances=var,
                           explained_ratio=var / var.sum(), faces=np.asarray(F, np.int32),
                           landmark_names=names,
                           template_landmarks=np.array([landmarks[n] for n in names]),
                           metadata={"units": "mm"}, extras={}, total_variance=float(var.sum()))
