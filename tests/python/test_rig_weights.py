"""Skin weights that hold when a limb turns, and the floor fit (issue 11), bpy-free.

On a bundled mannequin scan (its own landmarks place the rig): each limb bone turned 60 degrees
about two axes across it, both signs, posed by linear blend skinning in numpy.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bodymodel.core import floor, landmarks, mesh_io, rig_layout, rig_quality, skinning

SCAN = Path(__file__).resolve().parents[2] / "blend-samples" / "mannequins" / "scans" / "mq000.ply"


def _rot(axis, ang):
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def _turn_figures(V, F, bones, W):
    names = [b.name for b in bones]
    parents = [names.index(b.parent) if b.parent else -1 for b in bones]
    H = np.array([b.head for b in bones])
    T = np.array([b.tail for b in bones])
    owner = rig_quality.nearest_bone(V, H, T)
    out = []
    for bn in rig_quality.LIMB_BONES:
        k = names.index(bn)
        chain = rig_quality.chain_of(k, parents)
        y = (T[k] - H[k]) / np.linalg.norm(T[k] - H[k])
        x = np.cross(y, [0, 0, 1.0]) if abs(y[2]) < 0.9 else np.cross(y, [0, 1.0, 0])
        for ax in (x, np.cross(x, y)):
            for sgn in (-1, 1):
                R = _rot(ax, sgn * np.pi / 3)
                w = W[:, chain].sum(axis=1, keepdims=True)
                P = V + w * ((V - H[k]) @ R.T + H[k] - V)
                out.append(rig_quality.limb_pose_figures(V, P, F, owner, chain))
    return np.array(out)


@pytest.fixture(scope="module")
def mannequin():
    if not SCAN.is_file():
        pytest.skip(f"{SCAN} (the bundled sample) is missing")
    mesh = mesh_io.read_mesh(SCAN)
    lms = landmarks.read_landmarks(landmarks.find_landmark_file(SCAN))
    V = np.asarray(mesh.vertices, np.float64)
    return V, np.asarray(mesh.faces), rig_layout.joints_from_landmarks(lms)


def test_chain_and_descendants_agree(mannequin):
    _, _, bones = mannequin
    names = [b.name for b in bones]
    parents = [names.index(b.parent) if b.parent else -1 for b in bones]
    below = skinning.descendants(parents)
    for k in range(len(bones)):
        assert set(rig_quality.chain_of(k, parents)) == {k} | set(np.flatnonzero(below[k]))
    assert set(np.flatnonzero(below[names.index("thigh_l")])) == {names.index(n) for n in ("shin_l", "foot_l", "toe_l")}


def test_one_sided_weights_leave_the_torso_and_stretch_little(mannequin):
    V, F, bones = mannequin
    names = [b.name for b in bones]
    parents = [names.index(b.parent) if b.parent else -1 for b in bones]
    H = np.array([b.head for b in bones])
    T = np.array([b.tail for b in bones])
    plain = _turn_figures(V, F, bones, skinning.bone_weights(V, F, H, T))
    W = skinning.bone_weights(V, F, H, T, blend=0.08, max_iterations=400, parents=parents)
    assert np.allclose(W.sum(axis=1), 1.0, atol=1e-5) and (W >= 0).all()
    one = _turn_figures(V, F, bones, W)
    print(f"\nmannequin, {len(one)} turns of 60 deg: moved > 30 mm worst {100 * plain[:, 0].max():.2f} % -> "
          f"{100 * one[:, 0].max():.2f} %, stretched > 3x worst {100 * plain[:, 1].max():.2f} % -> "
          f"{100 * one[:, 1].max():.2f} %")
    # issue 11's targets, 0.5 % and 0.2 % (measured 0.04 / 0.11 %). Before the pelvis kept its
    # buttock patch (the thighs took it), a raised thigh dragged the buttocks across the midline:
    # 1.38 % moved; with the seam at half the blend width 0.22 % stretched
    assert one[:, 0].max() <= 0.005 and one[:, 0].max() <= 0.1 * plain[:, 0].max()
    assert one[:, 1].max() <= 0.002 and one[:, 1].max() <= 0.3 * plain[:, 1].max()


def test_the_pelvis_keeps_its_buttocks_and_the_knee_blends_on_both_sides(mannequin):
    """The mannequin's short central pelvis bone is nearest to two patches of skin, belly and
    buttocks, that its wide hips keep apart: both are the pelvis's (each borders its children),
    so no thigh weight reaches a vertex the pelvis owns. Along a limb the blend is centred: the
    thigh's vertices next to the knee take some of the shin's weight, and none of the foot's."""
    V, F, bones = mannequin
    names = [b.name for b in bones]
    parents = [names.index(b.parent) if b.parent else -1 for b in bones]
    H = np.array([b.head for b in bones])
    T = np.array([b.tail for b in bones])
    W = skinning.bone_weights(V, F, H, T, blend=0.08, max_iterations=400, parents=parents)
    owner = rig_quality.nearest_bone(V, H, T)
    pelvis, thighs = names.index("pelvis"), [names.index("thigh_l"), names.index("thigh_r")]
    # the buttocks: behind the pelvis bone (the body faces -y), owned by it
    back = (owner == pelvis) & (V[:, 1] > H[pelvis, 1] + 80)
    assert back.sum() > 20
    assert W[back][:, thighs].max() < 0.02          # the thighs took them before: up to 0.78
    cut = skinning.cut_weights(parents)
    sh, th, ft = names.index("shin_l"), names.index("thigh_l"), names.index("foot_l")
    assert cut[pelvis, th] and cut[names.index("chest"), names.index("clavicle_l")]
    assert not cut[th, sh] and cut[th, ft]
    near_knee = (owner == th) & (np.linalg.norm(V - H[sh], axis=1) < 60)
    assert near_knee.sum() > 5 and W[near_knee, sh].max() > 0.2 and W[owner == th, ft].max() == 0.0


def test_the_seam_smooths_the_step_where_a_limb_meets_the_trunk(mannequin):
    """The one-sided cut alone leaves a step of weight across single edges (armpit, hip); the
    seam's diffusion (cut held) fades it: fewer stretched faces, no more weight of a limb on
    the torso (other bones' vertices moved stays within the contact floor, test above)."""
    V, F, bones = mannequin
    names = [b.name for b in bones]
    parents = [names.index(b.parent) if b.parent else -1 for b in bones]
    H = np.array([b.head for b in bones])
    T = np.array([b.tail for b in bones])
    cut = skinning.bone_weights(V, F, H, T, blend=0.08, max_iterations=400, parents=parents, seam=0.0)
    W = skinning.bone_weights(V, F, H, T, blend=0.08, max_iterations=400, parents=parents)
    ea, eb = skinning.mesh_edges(F, len(V))
    step = lambda X: np.abs(X[ea] - X[eb]).max(axis=1)  # noqa: E731
    assert np.percentile(step(W), 99.9) < 0.85 * np.percentile(step(cut), 99.9)  # measured 0.78
    s_cut = _turn_figures(V, F, bones, cut)[:, 1].max()
    s_seam = _turn_figures(V, F, bones, W)[:, 1].max()
    print(f"\nstretched > 3x worst: cut {100 * s_cut:.2f} %, with the seam {100 * s_seam:.2f} %")
    assert s_seam < s_cut


def test_lowest_candidates_give_the_exact_lowest_point():
    """Two feet: PC0 lifts the body rigidly, PC1 lowers the left heel and raises the right one,
    PC2 rocks the left foot from heel to ball. The lowest point is a min of linear functions,
    which no linear fit follows; the candidates' min is it exactly, for any shape in the box."""
    rng = np.random.default_rng(0)
    Vz = rng.uniform(5, 1700, 500)
    Vz[:4] = 0.0                      # heels and balls of both feet
    D = np.zeros((3, 500))
    D[0] = 40.0
    D[1, [0, 1]] += 10.0
    D[1, [2, 3]] -= 10.0
    D[2, 0], D[2, 1] = 8.0, -8.0
    cand, err = floor.lowest_candidates(Vz, D)
    assert set(cand.tolist()) <= {0, 1, 2, 3} and len(cand) >= 3 and err < 1e-6
    B = np.vstack([floor.sample_coefficients(3, n_random=50, seed=9), rng.uniform(-3, 3, (200, 3))])
    exact = floor.lowest_heights(Vz, D, B)
    assert np.abs(floor.heights(Vz, D, B)[:, cand].min(axis=1) - exact).max() < 1e-9
    # what a linear fit leaves: several millimetres over the same shapes
    c, *_ = np.linalg.lstsq(B, exact - exact[0], rcond=None)
    assert np.ptp(exact - B @ c) > 5.0



def _strip(n=40):
    """A flat strip of 2n triangles along x (unit squares), and its vertices bent about the
    line x = n/2 by 90 degrees: in one edge (a crease) or over 10 edges (a smooth bend)."""
    x = np.repeat(np.arange(n + 1.0), 2)
    V = np.c_[x, np.tile([0.0, 1.0], n + 1), np.zeros(2 * (n + 1))]
    F = np.array([[2 * i, 2 * i + 2, 2 * i + 1] for i in range(n)] + [[2 * i + 1, 2 * i + 2, 2 * i + 3] for i in range(n)])

    def bent(width):
        # the strip's direction turns from 0 to 90 degrees over `width` units past the middle;
        # each unit keeps its length (the columns are placed by summing the directions)
        ang = np.clip((np.arange(n + 1.0) - n / 2) / width, 0, 1) * np.pi / 2
        cx = np.concatenate([[0.0], np.cumsum(np.cos(ang[:-1]))])
        cz = np.concatenate([[0.0], np.cumsum(np.sin(ang[:-1]))])
        P = V.copy()
        col = V[:, 0].astype(int)
        P[:, 0], P[:, 2] = cx[col], cz[col]
        return P
    return V, F, bent


def test_creased_fraction_sees_a_sharp_fold_not_a_smooth_bend():
    V, F, bent = _strip()
    sharp, smooth = bent(1), bent(10)
    assert rig_quality.creased_fraction(V, V, F) == 0.0
    # 2n triangles share 2n - 1 edges; the sharp fold turns one of them by 90 degrees
    assert rig_quality.creased_fraction(V, sharp, F) == pytest.approx(1 / 79)
    assert rig_quality.creased_fraction(V, smooth, F) == 0.0
    # a rigid turn of the whole strip changes no fold
    R = _rot(np.array([0.3, 1.0, 0.2]), 1.0)
    assert rig_quality.creased_fraction(V, V @ R.T + 5.0, F) == 0.0
