"""Skin weights (core/skinning.py): the native graph steps against the numpy ones they replace.

The native module (skinning.hpp) runs the components, the label fill and the diffusion; numpy is
the fallback when a module without them is loaded. Components and labels are integers and must
agree exactly; the diffusion adds the neighbour sums in another order, so the weights agree to
float32 rounding (the tolerances below), and the rig posed with either set of weights agrees
to well under a micrometre per millimetre of the body.
"""
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core import skinning
from bodymodel.core.landmarks import read_landmarks
from bodymodel.core.mesh_io import read_mesh
from bodymodel.core.rig_layout import joints_from_landmarks

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"

# float32 sums in another order, over up to 80 steps: a few units in the last place of values <= 1
DIFFUSION_ATOL = 2e-6
# bone_weights zeroes weights under 1e-3 and renormalises: a weight within the rounding of that
# threshold may be kept by one and dropped by the other (it moves its row by ~1e-3)
WEIGHT_ATOL = 2e-3

native = pytest.mark.skipif(skinning._native() is None, reason="the native module lacks the skinning steps")


def _subdivide(V, F):
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    mid = len(V) + inv.ravel().reshape(3, -1).T
    Vn = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
    a, b, c = F.T
    ab, bc, ca = mid.T
    Fn = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return Vn, Fn.astype(np.int32)


@pytest.fixture(scope="module")
def body():
    """The first bundled mannequin subdivided once (~22k vertices), with its rig's bones."""
    scans = sorted(SAMPLES.glob("*.ply"))
    if not scans:
        pytest.fail(f"the bundled sample {SAMPLES} is missing (expected committed scans)")
    mesh = read_mesh(scans[0])
    lms = read_landmarks(scans[0].with_name(scans[0].stem + ".landmarks.json"))
    V, F = _subdivide(mesh.vertices, mesh.faces)
    bones = joints_from_landmarks(lms)
    return V, F, np.array([b.head for b in bones]), np.array([b.tail for b in bones])


def _old_mesh_edges(faces):
    F = np.asarray(faces, np.int64).reshape(-1, 3)
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e.sort(axis=1)
    e = np.unique(e[e[:, 0] != e[:, 1]], axis=0)
    return e[:, 0], e[:, 1]


def test_mesh_edges_are_the_row_unique_edges_in_the_same_order(body):
    V, F, _, _ = body
    F = F.copy()
    F[5, 2] = F[5, 1]   # a degenerate face: its zero-length edge is dropped
    ea, eb = skinning.mesh_edges(F, len(V))
    oa, ob = _old_mesh_edges(F)
    assert np.array_equal(ea, oa) and np.array_equal(eb, ob)
    assert skinning.mesh_edges(np.zeros((0, 3), np.int32), 0)[0].shape == (0,)


@native
def test_nearest_bone_labels_are_those_of_the_numpy_distances(body):
    V, F, H, T = body
    D, labels, margin = skinning._distances_and_labels(V, H, T)
    ref = skinning.segment_distances(V, H, T)
    assert np.array_equal(labels, np.argmin(ref, axis=1))
    np.testing.assert_allclose(D, ref, rtol=0, atol=1e-9)
    two = np.sort(ref, axis=1)
    np.testing.assert_allclose(margin, two[:, 1] - two[:, 0], rtol=0, atol=1e-9)
    # behind a bent joint both segments' nearest point is the joint: a tie to the last bit
    h, j, t = np.array([0.0, 0, 0]), np.array([0.0, 0, 10]), np.array([7.0, 0, 17])
    P = j + np.array([[-1.0, 0, 0.5], [-2.0, 0.3, 0.2], [-3.0, -1, 1.0]])
    Dt, lt, mt = skinning._distances_and_labels(P, np.array([h, j]), np.array([j, t]))
    assert np.array_equal(lt, np.argmin(skinning.segment_distances(P, [h, j], [j, t]), axis=1))
    assert np.all(mt < 1e-9)


@native
def test_native_components_and_label_fill_equal_numpy(body):
    V, F, H, T = body
    n = len(V)
    ea, eb = skinning.mesh_edges(F, n)
    labels = np.argmin(skinning.segment_distances(V, H, T), axis=1)
    same = labels[ea] == labels[eb]
    # two extra islands: an isolated vertex index and a cut
    for sel in (same, np.ones_like(same), same & (np.arange(len(ea)) % 7 != 0)):
        got = skinning.connected_components(n, ea[sel], eb[sel])
        assert np.array_equal(got, skinning._connected_components_numpy(n, ea[sel], eb[sel]))
    rng = np.random.default_rng(0)
    holes = labels.copy()
    holes[rng.random(n) < 0.6] = -1
    holes[: n // 5] = -1   # a large unknown patch, filled over many layers
    for max_iter in (10000, 3):
        got = skinning._propagate_labels(holes, ea, eb, max_iter)
        assert np.array_equal(got, skinning._propagate_labels_numpy(holes, ea, eb, max_iter))


@native
def test_native_diffusion_equals_numpy_to_float32_rounding(body):
    V, F, H, T = body
    ea, eb = skinning.mesh_edges(F, len(V))
    labels = np.argmin(skinning.segment_distances(V, H, T), axis=1)
    lib = skinning._native()
    for iters in (1, 2, 17, 80):
        got = lib.diffuse_labels(labels.astype(np.int32), len(H), ea.astype(np.int32), eb.astype(np.int32), iters)
        ref = skinning._diffuse_numpy(labels, len(H), ea, eb, iters)
        assert got.dtype == np.float32 and got.shape == ref.shape
        assert np.abs(got - ref).max() <= DIFFUSION_ATOL, iters
        # zero where numpy is zero, and where numpy is near the float32 underflow (the native steps
        # flush denormals, numpy keeps them: their sums can end just above the smallest normal)
        assert not np.any((ref == 0) & (got != 0))
        assert not np.any((got == 0) & (ref > 1e-30))
    one = lib.diffuse_labels(labels.astype(np.int32), len(H), ea.astype(np.int32), eb.astype(np.int32), 30, 1)
    two = lib.diffuse_labels(labels.astype(np.int32), len(H), ea.astype(np.int32), eb.astype(np.int32), 30, 2)
    assert np.array_equal(one, two)   # the thread count does not change a bit


@native
def test_native_diffusion_rejects_bad_input():
    lib = skinning._native()
    ea, eb = np.array([0, 1], np.int32), np.array([1, 2], np.int32)
    with pytest.raises(ValueError, match="label"):
        lib.diffuse_labels(np.array([0, 2, 0], np.int32), 2, ea, eb, 3)
    with pytest.raises(ValueError, match="edge 1"):
        lib.diffuse_labels(np.array([0, 1, 0], np.int32), 2, ea, np.array([1, 3], np.int32), 3)
    W = lib.diffuse_labels(np.array([0, 1, 0, 1], np.int32), 2, ea, eb, 1)   # vertex 3 has no edge
    assert np.array_equal(W[3], [0.0, 1.0])
    np.testing.assert_allclose(W[1], [0.5, 0.5])   # 1/2 own + 1/2 mean of (1,0) and (1,0)


@native
def test_bone_weights_native_and_numpy_agree(body, monkeypatch):
    V, F, H, T = body
    fast = skinning.bone_weights(V, F, H, T)
    monkeypatch.setattr(skinning, "_native", lambda: None)
    slow = skinning.bone_weights(V, F, H, T)
    assert fast.shape == slow.shape and fast.dtype == slow.dtype
    d = np.abs(fast - slow)
    assert d.max() <= WEIGHT_ATOL
    # all but a few rows (a weight at the 1e-3 threshold) to float32 rounding
    assert np.count_nonzero(d.max(axis=1) > 1e-5) <= 1e-3 * len(V)
    np.testing.assert_allclose(fast.sum(1), 1.0, atol=1e-6)
    # what the weights are for: the body posed (one bone turned) moves the same
    from bodymodel.core.articulate import axis_rotation
    R = np.repeat(np.eye(3)[None], len(H), axis=0)
    t = np.zeros((len(H), 3))
    b = 6   # upper_arm_l
    R[b] = axis_rotation([0, 1, 0], 30.0)
    t[b] = H[b] - R[b] @ H[b]
    def pose(W):
        return np.einsum("kij,kj->ki", np.einsum("kb,bij->kij", W.astype(np.float64), R), V) + W @ t
    size = np.ptp(V, axis=0).max()
    assert np.abs(pose(fast) - pose(slow)).max() <= 1e-3 * size * WEIGHT_ATOL * 10


def test_max_influences_keeps_the_largest_weights_renormalised(body):
    """As the add-on's rig (model_object.build_rig) skins: one-sided, blend 0.08."""
    V, F, H, T = body
    scans = sorted(SAMPLES.glob("*.ply"))
    bones = joints_from_landmarks(read_landmarks(scans[0].with_name(scans[0].stem + ".landmarks.json")))
    order = {b.name: i for i, b in enumerate(bones)}
    parents = np.array([order[b.parent] if b.parent else -1 for b in bones])
    kw = dict(blend=0.08, max_iterations=400, parents=parents)
    W = skinning.bone_weights(V, F, H, T, **kw)
    W4 = skinning.bone_weights(V, F, H, T, max_influences=4, **kw)
    assert int((W > 0).sum(axis=1).max()) > 4  # the case arises on the mannequin
    assert int((W4 > 0).sum(axis=1).max()) <= 4
    assert np.allclose(W4.sum(axis=1), 1.0, atol=1e-6)
    # where at most 4 bones had weight nothing changed; elsewhere the kept ones are the 4 largest,
    # in the same proportions
    few = (W > 0).sum(axis=1) <= 4
    assert np.array_equal(W4[few], W[few])
    many = np.flatnonzero(~few)
    top = np.argsort(-W[many], axis=1, kind="stable")[:, :4]
    kept = np.take_along_axis(W[many], top, axis=1)
    assert np.allclose(np.take_along_axis(W4[many], top, axis=1),
                       kept / kept.sum(axis=1, keepdims=True), atol=1e-6)
