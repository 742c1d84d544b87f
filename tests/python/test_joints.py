"""Joint regressor (bodymodel.core.joints): exact joints of the mean, J(b) = J_mean + Q b, file round trip."""
from __future__ import annotations

import numpy as np

from bodymodel.core import joints
from bodymodel.core.model_file import BodyModelData, load_model, save_model


def _cylinder_body(n_rings=30, n_seg=16, length=1000.0, radius=80.0):
    z = np.linspace(0.0, length, n_rings)
    a = np.linspace(0, 2 * np.pi, n_seg, endpoint=False)
    V = np.array([[radius * np.cos(t), radius * np.sin(t), zz] for zz in z for t in a])
    F = []
    for i in range(n_rings - 1):
        for j in range(n_seg):
            p, q = i * n_seg + j, i * n_seg + (j + 1) % n_seg
            F += [[p, q, q + n_seg], [p, q + n_seg, p + n_seg]]
    return V, np.array(F, np.int32)


def test_regressor_is_exact_and_linear(tmp_path):
    V, F = _cylinder_body()
    rng = np.random.default_rng(0)
    comps = rng.standard_normal((4,) + V.shape)
    var = np.array([40.0, 20.0, 5.0, 1.0])
    heads = np.array([[0.0, 0, 100], [0.0, 0, 500]])
    tails = np.array([[0.0, 0, 500], [5.0, 3, 900]])
    reg = joints.build_regressor(V, comps, var, ["a", "b"], heads, tails, [-1, 0])
    assert reg.indices.shape[0] == 3  # b's head shares a's tail row
    Jh, Jt = reg.heads_tails(reg.regress(V))
    assert np.allclose(Jh, heads, atol=1e-9) and np.allclose(Jt, tails, atol=1e-9)
    assert np.allclose(reg.weights.sum(axis=1), 1.0)
    b = rng.uniform(-3, 3, 4)
    Vb = V + np.einsum("j,jkc->kc", b * np.sqrt(var), comps)
    assert np.abs(reg.regress(Vb) - reg.joints(b)).max() < 1e-9
    model = BodyModelData(mean=V, components=comps, variances=var, explained_ratio=var / var.sum(),
                          faces=F, landmark_names=[], template_landmarks=np.zeros((0, 3)),
                          metadata={}, extras=reg.to_extras())
    save_model(tmp_path / "m.npz", model)
    back = joints.from_extras(load_model(tmp_path / "m.npz").extras)
    assert back.bone_names == ["a", "b"] and np.array_equal(back.Q, reg.Q)
    doc = reg.to_json()
    assert doc["n_components"] == 4 and len(doc["bones"]) == 2
    assert np.allclose(doc["bones"][1]["head_Q"], reg.Q[reg.rows[1, 0]])


def test_an_off_centre_joint_is_held_by_a_ring_all_around_it():
    import numpy as np

    from bodymodel.core.joints import ring_weights
    # a tube (radius 100) around z; the joint near its +x wall, like the spine near the back
    ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    z = np.linspace(-100, 100, 9)
    V = np.array([[100 * np.cos(a), 100 * np.sin(a), h] for h in z for a in ang])
    p = np.array([70.0, 0.0, 0.0])
    idx, w = ring_weights(V, p, [0, 0, 1.0])
    np.testing.assert_allclose(w @ V[idx], p, atol=1e-9)
    np.testing.assert_allclose(w.sum(), 1.0, atol=1e-12)
    sides = np.sign(V[idx, 0])
    assert (sides < 0).sum() >= 6 and (sides > 0).sum() >= 6     # both walls, not the nearest only
    seen_from_joint = np.degrees(np.arctan2(V[idx, 1] - p[1], V[idx, 0] - p[0]))
    sectors = set((seen_from_joint // 45).astype(int))
    assert len(sectors) == 8


def test_a_wrist_outside_the_body_moves_to_the_centre_of_its_cross_section():
    from bodymodel.core.rig_layout import Bone
    V, F = _cylinder_body()
    outside = np.array([120.0, 0.0, 500.0])            # 40 mm beyond the 80 mm radius
    bones = [Bone("lower_arm_x", np.array([0.0, 0, 100]), outside.copy(), None),
             Bone("hand_x", outside.copy(), np.array([10.0, 5, 900]), "lower_arm_x", True),
             Bone("shin_x", np.array([150.0, 0, 300]), np.array([0.0, 0, 200]), None)]
    assert joints.winding_numbers([outside], V, F)[0] < 0.1
    forearm, hand, shin = joints.joints_inside(bones, V, F)
    np.testing.assert_array_equal(forearm.tail, hand.head)      # the wrist moved once, for both bones
    assert np.linalg.norm(hand.head[:2]) < 0.2 * 80.0          # near the axis, in the forearm's section
    assert abs((hand.head - outside) @ (outside - bones[0].head)) < 1e-6 * 400.0 ** 2
    assert joints.winding_numbers([hand.head], V, F)[0] > 0.5
    # the other joints stay where the landmarks put them (a hip or knee is not moved), inputs unchanged
    np.testing.assert_array_equal(forearm.head, bones[0].head)
    np.testing.assert_array_equal(hand.tail, bones[1].tail)
    np.testing.assert_array_equal(shin.head, bones[2].head)
    np.testing.assert_array_equal(bones[1].head, outside)
