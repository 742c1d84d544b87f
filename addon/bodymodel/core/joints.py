"""Joint regressor: the rig's joints as fixed sparse combinations of the model's vertices (bpy-free).

Each joint (a bone's head or tail) is an affine combination of K template vertices — the ring of
surface vertices around the limb at the joint (nearest vertices, distance along the bone counted
double, so the ring is a cross-section rather than a cap):

    J_i(V) = sum_k w_ik V[idx_ik],   sum_k w_ik = 1

with the weights solved once (minimum change from uniform weights under the constraints) so that
the joints of the mean (where the rig was built) are reproduced exactly. Because the model is
linear, the joints of a body with coefficients b (in standard deviations, like the PC sliders)
are exactly

    J(b) = J_mean + Q b,   Q[i, :, j] = sum_k w_ik sigma_j p_j[idx_ik]

Model-file extras (all plain arrays, no pickle):
    joint_bone_names  (B,) str     the bones, in rig order
    joint_parents     (B,) int64   parent bone index, -1 for a root
    joint_rows        (B,2) int64  the regressor rows of each bone's head and tail (shared rows
                                   where a child's head sits on its parent's tail)
    joint_indices     (J,K) int64  regressor vertex indices
    joint_weights     (J,K) f64    regressor weights (rows sum to 1)
    joint_mean        (J,3) f64    the joints of the mean
    joint_Q           (J,3,t) f64  joint displacement per +1 sigma of each component
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EXTRA_KEYS = ("joint_bone_names", "joint_parents", "joint_rows", "joint_indices", "joint_weights",
              "joint_mean", "joint_Q")


@dataclass
class JointRegressor:
    bone_names: list
    parents: np.ndarray   # (B,)
    rows: np.ndarray      # (B,2)
    indices: np.ndarray   # (J,K)
    weights: np.ndarray   # (J,K)
    mean: np.ndarray      # (J,3)
    Q: np.ndarray         # (J,3,t)

    def joints(self, b) -> np.ndarray:
        """(J,3) joints at coefficients b (t,) in standard deviations."""
        b = np.asarray(b, np.float64).reshape(-1)
        t = self.Q.shape[2]
        bb = np.zeros(t)
        bb[:min(t, len(b))] = b[:t]
        return self.mean + self.Q @ bb

    def regress(self, vertices) -> np.ndarray:
        """(J,3) joints of any mesh of the template's topology."""
        V = np.asarray(vertices, np.float64)
        return np.einsum("jk,jkc->jc", self.weights, V[self.indices])

    def heads_tails(self, J) -> tuple[np.ndarray, np.ndarray]:
        J = np.asarray(J)
        return J[self.rows[:, 0]], J[self.rows[:, 1]]

    def to_extras(self) -> dict:
        return {"joint_bone_names": np.array(list(self.bone_names), dtype=str),
                "joint_parents": self.parents.astype(np.int64),
                "joint_rows": self.rows.astype(np.int64),
                "joint_indices": self.indices.astype(np.int64),
                "joint_weights": self.weights.astype(np.float64),
                "joint_mean": self.mean.astype(np.float64),
                "joint_Q": self.Q.astype(np.float64)}

    def to_json(self) -> dict:
        """For engines: J(b) = mean + Q b per bone head/tail (b in standard deviations)."""
        heads_m, tails_m = self.heads_tails(self.mean)
        Qh, Qt = self.Q[self.rows[:, 0]], self.Q[self.rows[:, 1]]
        return {"description": "joint(b) = mean + Q @ b, b = PC shape-key values in standard "
                               "deviations (the glTF morph-target weights); model units, "
                               "the mesh's object space",
                "n_components": int(self.Q.shape[2]),
                "bones": [{"name": n, "parent": int(p),
                           "head_mean": heads_m[i].tolist(), "tail_mean": tails_m[i].tolist(),
                           "head_Q": Qh[i].tolist(), "tail_Q": Qt[i].tolist()}
                          for i, (n, p) in enumerate(zip(self.bone_names, self.parents))]}


def from_extras(extras) -> JointRegressor | None:
    if not extras or any(k not in extras for k in EXTRA_KEYS):
        return None
    e = extras
    return JointRegressor([str(s) for s in np.asarray(e["joint_bone_names"]).reshape(-1)],
                          np.asarray(e["joint_parents"], np.int64), np.asarray(e["joint_rows"], np.int64),
                          np.asarray(e["joint_indices"], np.int64), np.asarray(e["joint_weights"], np.float64),
                          np.asarray(e["joint_mean"], np.float64), np.asarray(e["joint_Q"], np.float64))


def ring_weights(vertices, point, direction, k: int = 24, axial_factor: float = 2.0, sectors: int = 8):
    """(idx (k,), w (k,)): affine weights of k ring vertices reproducing `point` exactly.

    The ring surrounds the joint: the k // sectors nearest vertices (distance across the bone plus
    axial_factor x along it) in each of `sectors` angular sectors around the bone's direction, the
    rest the nearest overall. A joint off the centre of its cross-section (the spine, near the
    back) is then held by the surface all around it, not by the nearest side alone, and stays
    inside the body as the shape changes.
    """
    V = np.asarray(vertices, np.float64)
    p = np.asarray(point, np.float64)
    u = np.asarray(direction, np.float64)
    n = np.linalg.norm(u)
    u = u / n if n > 0 else np.array([0.0, 0.0, 1.0])
    d = V - p
    ax = d @ u
    perp2 = np.einsum("ij,ij->i", d, d) - ax * ax
    score = perp2 + (axial_factor * ax) ** 2
    k = int(min(k, len(V)))
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    sector = np.floor((np.arctan2(d @ e2, d @ e1) + np.pi) / (2 * np.pi) * sectors).astype(np.int64) % sectors
    per = k // max(1, sectors)
    chosen = []
    for sct in range(sectors if per > 0 else 0):
        cand = np.flatnonzero(sector == sct)
        if cand.size:
            m = min(per, cand.size)
            chosen.append(cand[np.argpartition(score[cand], m - 1)[:m]])
    taken = np.concatenate(chosen) if chosen else np.zeros(0, np.int64)
    if taken.size < k:   # sectors without vertices (the end of a limb): the nearest others
        rest = np.setdiff1d(np.argpartition(score, min(len(V) - 1, 2 * k))[:2 * k + 1], taken)
        rest = rest[np.argsort(score[rest], kind="stable")][:k - taken.size]
        taken = np.concatenate([taken, rest])
    idx = taken[np.argsort(score[taken], kind="stable")]
    A = np.vstack([V[idx].T, np.ones(k)])      # (4,k)
    c = np.append(p, 1.0)
    w0 = np.full(k, 1.0 / k)
    corr, *_ = np.linalg.lstsq(A, c - A @ w0, rcond=None)  # minimum-norm correction
    w = w0 + corr
    if np.abs(A @ w - c).max() > 1e-9 * max(1.0, np.abs(V).max()):
        raise ValueError("the joint regressor cannot reproduce a joint: its ring of vertices is degenerate")
    return idx.astype(np.int64), w


def winding_numbers(points, vertices, faces) -> np.ndarray:
    """Generalised winding number (n,) of each point for the triangle mesh: ~1 inside a closed
    surface, ~0 outside (Jacobson et al. 2013, the solid-angle sum)."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    out = np.zeros(len(points))
    for i, p in enumerate(np.asarray(points, np.float64).reshape(-1, 3)):
        a, b, c = V[F[:, 0]] - p, V[F[:, 1]] - p, V[F[:, 2]] - p
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
               + np.einsum("ij,ij->i", c, a) * lb)
        out[i] = np.arctan2(det, den).sum() / (2.0 * np.pi)
    return out


def cross_section_centre(vertices, faces, point, direction) -> np.ndarray | None:
    """The centroid of the body's cross-section through `point` across `direction`: the plane
    through the point cuts the surface in closed loops (a wrist, and maybe a thigh beside it);
    the loop nearest the point (its crossing faces joined through shared vertices) gives the
    length-weighted mean of its segments. None where the plane misses the surface."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    p = np.asarray(point, np.float64)
    u = np.asarray(direction, np.float64)
    u = u / (np.linalg.norm(u) or 1.0)
    sd = (V - p) @ u
    side = sd[F] > 0
    cut = np.flatnonzero(side.any(axis=1) & ~side.all(axis=1))
    if cut.size == 0:
        return None
    segs = []
    for f in F[cut]:        # each crossing face: the segment between its two edge crossings
        pts = []
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            if (sd[a] > 0) != (sd[b] > 0):
                t = sd[a] / (sd[a] - sd[b])
                pts.append(V[a] + t * (V[b] - V[a]))
        segs.append(pts[:2] if len(pts) >= 2 else [pts[0], pts[0]])
    segs = np.asarray(segs)                        # (c,2,3)
    parent = list(range(len(cut)))                 # faces of one loop share vertices

    def root(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x
    first: dict[int, int] = {}
    for j, f in enumerate(F[cut]):
        for v in f:
            if int(v) in first:
                parent[root(j)] = root(first[int(v)])
            else:
                first[int(v)] = j
    roots = np.array([root(j) for j in range(len(cut))])
    mids = segs.mean(axis=1)
    nearest = roots[int(np.argmin(np.linalg.norm(mids - p, axis=1)))]
    mine = roots == nearest
    length = np.linalg.norm(segs[mine, 1] - segs[mine, 0], axis=1)
    if not length.sum() > 0:
        return mids[mine].mean(axis=0)
    return (mids[mine] * length[:, None]).sum(axis=0) / length.sum()


# The joints joints_inside checks: the wrists (the heads of the hands). The landmark rule puts a
# wrist 12 mm medial of the radial styloid, right with the palms forward; with the palms facing
# the thighs (the A-pose of the shared population and the mannequins) the styloid is at the front
# of the wrist and that point lies outside it (11-12 mm outside the skin of the shared population's
# model, 5 mm outside a mannequin's). Other joints sit deep in the body (the hips, knees,
# shoulders), where a cross-section through them is the pelvis's or the chest's, not the joint's:
# on a coarse subdivision cage a hip just outside the cage's surface would be carried 157 mm to the
# pelvis's centre, so they are left as the rule puts them.
CHECKED_JOINTS = ("hand_",)


def joints_inside(bones, vertices, faces, names=CHECKED_JOINTS) -> list:
    """The bones (rig_layout.Bone, parents first) with the head of each bone named by `names`
    (and the parent's tail there) moved, when it lies outside the body (winding number < 0.5), to
    the centre of the body's cross-section across the parent bone (cross_section_centre: for a
    wrist, the forearm's section), if that is inside. A joint outside the body stays outside as
    the shape changes; inside, the rig's bones stay in the skin."""
    from dataclasses import replace
    V = np.asarray(vertices, np.float64)
    scale = float(np.ptp(V, axis=0).max()) or 1.0
    index = {b.name: i for i, b in enumerate(bones)}
    out = list(bones)
    for i, b in enumerate(bones):
        if not b.name.startswith(tuple(names)) or b.parent is None:
            continue
        p = np.asarray(b.head, np.float64)
        if winding_numbers([p], V, faces)[0] >= 0.5:
            continue
        parent = bones[index[b.parent]]
        new = cross_section_centre(V, faces, p, np.asarray(parent.tail, np.float64) - np.asarray(parent.head, np.float64))
        if new is None or winding_numbers([new], V, faces)[0] < 0.5:
            continue
        out[i] = replace(out[i], head=new.copy())
        j = index[b.parent]
        if np.linalg.norm(np.asarray(out[j].tail, np.float64) - p) <= 1e-9 * scale:   # the forearm's tail with it
            out[j] = replace(out[j], tail=new.copy())
    return out


def build_regressor(vertices, components, variances, bone_names, heads, tails, parents,
                    k: int = 24) -> JointRegressor:
    """The regressor of the rig (heads/tails (B,3), in the mesh's coordinates) on the mean `vertices`."""
    V = np.asarray(vertices, np.float64)
    H = np.asarray(heads, np.float64).reshape(-1, 3)
    T = np.asarray(tails, np.float64).reshape(-1, 3)
    B = len(H)
    scale = float(np.ptp(V, axis=0).max()) or 1.0
    tol = 1e-6 * scale
    points, dirs, rows = [], [], np.zeros((B, 2), np.int64)

    def row_of(p, d):
        for r, q in enumerate(points):
            if np.linalg.norm(q - p) <= tol:
                return r
        points.append(p.copy())
        dirs.append(d)
        return len(points) - 1

    for i in range(B):
        d = T[i] - H[i]
        rows[i, 0] = row_of(H[i], d)
        rows[i, 1] = row_of(T[i], d)
    idx = np.zeros((len(points), k), np.int64)
    w = np.zeros((len(points), k))
    for r, (p, d) in enumerate(zip(points, dirs)):
        idx[r], w[r] = ring_weights(V, p, d, k)
    C = np.asarray(components, np.float64)
    sig = np.sqrt(np.maximum(np.asarray(variances, np.float64).reshape(-1), 0.0))
    # Q[r, c, j] = sum_k w[r,k] sigma_j C[j, idx[r,k], c]
    Q = np.einsum("rk,jrkc->rcj", w, C[:, idx, :]) * sig[None, None, :]
    mean = np.einsum("rk,rkc->rc", w, V[idx])
    return JointRegressor(list(bone_names), np.asarray(parents, np.int64), rows, idx, w, mean, Q)


def regressor_from_landmark_rig(model) -> JointRegressor | None:
    """The regressor of the humanoid rig the add-on places from the landmarks (rig_layout), or None
    when the model has no landmarks on its vertices."""
    from . import rig_layout
    names = list(getattr(model, "landmark_names", []) or [])
    lv = (getattr(model, "extras", {}) or {}).get("landmark_vertices")
    if not names or lv is None or len(lv) != len(names):
        return None
    mean = np.asarray(model.mean, np.float64)
    lms = {n: mean[int(i)] for n, i in zip(names, np.asarray(lv).reshape(-1))}
    if rig_layout.missing_landmarks(lms):
        return None
    bones = joints_inside(rig_layout.joints_from_landmarks(lms), mean, model.faces)
    order = {b.name: i for i, b in enumerate(bones)}
    return build_regressor(mean, model.components, model.variances, [b.name for b in bones],
                           [b.head for b in bones], [b.tail for b in bones],
                           [order[b.parent] if b.parent else -1 for b in bones])
