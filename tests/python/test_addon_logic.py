"""bpy-free landmark placing, rig layout and skinning (bodymodel.core.placing / rig_layout / skinning)."""
from __future__ import annotations

import numpy as np
import pytest

from bodymodel.core import placing, rig_layout, skinning
from bodymodel.core.surface_points import closest_surface_points


def _box():
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                  [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    F = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], np.int32)
    return V, F


def test_raycast_nearest_front_hit_and_miss():
    V, F = _box()
    h = placing.raycast([0.3, 0.4, 5.0], [0, 0, -1], V, F)
    assert np.allclose(h.point, [0.3, 0.4, 1.0]) and h.distance == pytest.approx(4.0)
    assert placing.raycast([0.3, 0.4, 5.0], [0, 0, 1], V, F) is None  # behind the origin
    assert placing.raycast([3, 3, 5.0], [0, 0, -1], V, F) is None
    with pytest.raises(ValueError):
        placing.raycast([0, 0, 0], [0, 0, 0], V, F)


@pytest.mark.parametrize("p,expect", [([0.5, 0.5, 2.0], [0.5, 0.5, 1.0]),   # face
                                      ([2.0, 2.0, 2.0], [1.0, 1.0, 1.0]),   # vertex
                                      ([0.5, -1.0, -1.0], [0.5, 0.0, 0.0])])  # edge
def test_closest_point_regions(p, expect):
    V, F = _box()
    h = placing.closest_point(p, V, F)
    assert np.allclose(h.point, expect, atol=1e-12)


def test_next_missing_is_cyclic():
    order = ["a", "b", "c", "d"]
    assert placing.next_missing(order, {"a", "b"}, "a") == "c"
    assert placing.next_missing(order, {"c", "d"}, "d") == "a"
    assert placing.next_missing(order, set(order), "b") is None
    assert placing.next_missing(order, set(), None) == "a"


def test_mirror_across_the_landmark_plane():
    V, F = _box()
    V = V * [2.0, 1.0, 1.0] - [1.0, 0.0, 0.0]  # x in -1..1, symmetric about x = 0
    lms = {"l": np.array([1.0, 0.3, 0.6]), "r": np.array([-1.0, 0.3, 0.6]), "mid": np.array([0.0, 0.0, 0.5])}
    partners = {"l": "r", "r": "l", "mid": None}
    lms["l"] = np.array([1.0, 0.2, 0.7])
    name, pos = placing.mirror_partner_position("l", lms, partners, V, F)
    assert name == "r" and np.allclose(pos, [-1.0, 0.2, 0.7], atol=1e-9)
    with pytest.raises(ValueError, match="partner"):
        placing.mirror_partner_position("mid", lms, partners, V, F)


def test_embed_and_evaluate_follow_the_surface():
    V, F = _box()
    P = np.array([[0.25, 0.5, 1.2], [1.3, 0.5, 0.5]])
    where, _ = closest_surface_points(P, V, F)
    assert np.allclose(where.positions(V, F), [[0.25, 0.5, 1.0], [1.0, 0.5, 0.5]])
    assert np.allclose(where.positions(V * 2, F), [[0.5, 1.0, 2.0], [2.0, 1.0, 1.0]])


def _landmarks(height=1700.0):
    """A plausible 25-landmark set (mm, +Z up, facing -Y, left +X)."""
    H = height / 1700.0
    base = {"vertex": (0, 0, 1700), "pronasale": (0, -100, 1590), "sellion": (0, -90, 1620),
            "cervicale": (0, 60, 1450), "suprasternale": (0, -60, 1400)}
    side = {"acromion": (190, 0, 1400), "olecranon": (260, 40, 1100), "radial_styloid": (300, -20, 850),
            "dactylion": (330, -20, 650), "asis": (110, -90, 950), "trochanterion": (170, 0, 870),
            "femoral_lateral_epicondyle": (110, 0, 480), "lateral_malleolus": (100, 10, 70),
            "digit_ii": (110, -200, 10), "calcaneus_posterior": (100, 60, 20)}
    out = {k: np.array(v, float) * H for k, v in base.items()}
    for k, (x, y, z) in side.items():
        out[f"{k}_l"] = np.array([x, y, z], float) * H
        out[f"{k}_r"] = np.array([-x, y, z], float) * H
    return out


def test_rig_layout_bones_and_symmetry():
    bones = {b.name: b for b in rig_layout.joints_from_landmarks(_landmarks())}
    assert set(bones) == set(rig_layout.BONE_NAMES)
    for name, b in bones.items():
        assert b.parent is None or b.parent in bones
        if name.endswith("_l"):
            r = bones[name[:-2] + "_r"]
            assert np.allclose(b.head * [-1, 1, 1], r.head) and np.allclose(b.tail * [-1, 1, 1], r.tail)
    assert bones["head"].tail[2] == pytest.approx(1700.0)
    assert bones["thigh_l"].head[2] > bones["shin_l"].head[2] > bones["foot_l"].head[2]
    assert bones["upper_arm_l"].head[0] > bones["clavicle_l"].head[0] > 0


def test_rig_layout_scales_and_names_missing_landmarks():
    a = rig_layout.joints_from_landmarks(_landmarks(1700))
    b = rig_layout.joints_from_landmarks(_landmarks(850))
    for x, y in zip(a, b):
        assert np.allclose(x.head * 0.5, y.head) and np.allclose(x.tail * 0.5, y.tail)
    lms = _landmarks()
    del lms["olecranon_l"]
    with pytest.raises(ValueError, match="olecranon_l"):
        rig_layout.joints_from_landmarks(lms)


def test_bone_weights_two_segment_bar():
    # a bar along z, two bones: bottom half and top half; weights blend only near the joint
    z = np.linspace(0, 10, 101)
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    V = np.array([[np.cos(a) * 0.5, np.sin(a) * 0.5, zz] for zz in z for a in ang])
    F = []
    for i in range(len(z) - 1):
        for j in range(8):
            p0, p1 = i * 8 + j, i * 8 + (j + 1) % 8
            F += [(p0, p1, p1 + 8), (p0, p1 + 8, p0 + 8)]
    F = np.array(F, np.int32)
    W = skinning.bone_weights(V, F, [[0, 0, 0], [0, 0, 5]], [[0, 0, 5], [0, 0, 10]], blend=0.1)
    assert W.shape == (len(V), 2) and np.allclose(W.sum(1), 1, atol=1e-6)
    assert np.all(W[V[:, 2] < 3, 0] > 0.99) and np.all(W[V[:, 2] > 7, 1] > 0.99)
    mid = np.abs(V[:, 2] - 5) < 0.06
    assert np.all((W[mid, 0] > 0.2) & (W[mid, 0] < 0.8))  # blended at the joint


def test_bone_weights_do_not_bleed_across_a_gap():
    # two separate bars side by side: the bone of bar A must not capture bar B's near side
    def bar(x0):
        z = np.linspace(0, 10, 41)
        ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        return np.array([[x0 + np.cos(a), np.sin(a), zz] for zz in z for a in ang])
    Va, Vb = bar(0.0), bar(2.6)
    def faces(off):
        F = []
        for i in range(40):
            for j in range(8):
                p0, p1 = off + i * 8 + j, off + i * 8 + (j + 1) % 8
                F += [(p0, p1, p1 + 8), (p0, p1 + 8, p0 + 8)]
        return F
    V = np.vstack([Va, Vb])
    F = np.array(faces(0) + faces(len(Va)), np.int32)
    # bone A runs close to bar B's inner surface (x = 1.6), bone B on bar B's far side
    W = skinning.bone_weights(V, F, [[1.05, 0, 0], [3.4, 0, 0]], [[1.05, 0, 10], [3.4, 0, 10]])
    assert np.all(W[len(Va):, 1] > 0.99)


@pytest.mark.parametrize("angle_deg", [0.0, 90.0, -90.0, 37.0, 180.0])
def test_mirror_plane_follows_a_body_rotated_about_z(angle_deg):
    """The plane comes from the pairs' names, not from the sign of x: a body turned 90 deg about z
    (left/right along y) mirrors as well as one whose left/right runs along x."""
    lms = {k: np.asarray(v, float) for k, v in _landmarks().items()}
    partners = {}
    for n in lms:
        if n.endswith("_l"):
            partners[n], partners[n[:-2] + "_r"] = n[:-2] + "_r", n
        elif not n.endswith("_r"):
            partners[n] = None
    a = np.radians(angle_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rot = {k: R @ v for k, v in lms.items()}
    # a click is never exact: 1 micrometre off along world x, alternating, flips x's sign per pair at 90 deg
    for i, k in enumerate(sorted(n for n in rot if n.endswith("_l"))):
        rot[k] = rot[k] + [(-1) ** i * 1e-3, 0.0, 0.0]
    c, n = placing.sagittal_plane(rot, partners)
    assert abs(n @ (R @ [1.0, 0.0, 0.0])) == pytest.approx(1.0, abs=1e-6)
    # from the other pairs and the midline: the mirrored landmark lands on its partner
    for name, partner in [("acromion_l", "acromion_r"), ("trochanterion_r", "trochanterion_l")]:
        others = {k: v for k, v in rot.items() if k not in (name, partner)}
        c, n = placing.sagittal_plane(others, partners)
        q = placing.mirror_point(rot[name], c, n)
        assert np.allclose(q, rot[partner], atol=0.05), (angle_deg, name, q, rot[partner])


def test_surface_casts_a_million_faces_interactively():
    """The placing tool casts one ray per mouse move: on a 1M-face scan a cast must take
    milliseconds (the old all-triangles numpy cast took ~3 s)."""
    import time
    n = 708  # 2 * 708^2 = 1.0M triangles
    xs = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(xs, xs)
    V = np.c_[X.ravel(), Y.ravel(), 0.05 * np.sin(7 * X.ravel()) * np.cos(5 * Y.ravel())]
    i = np.arange(n)
    a = (i[:, None] * (n + 1) + i[None, :]).ravel()
    F = np.concatenate([np.c_[a, a + 1, a + n + 2], np.c_[a, a + n + 2, a + n + 1]]).astype(np.int32)
    assert len(F) >= 1_000_000
    s = placing.Surface(V, F)
    rng = np.random.default_rng(0)
    t_ray = t_snap = 0.0
    for _ in range(100):
        x, y = rng.uniform(0.05, 0.95, 2)
        t0 = time.perf_counter()
        h = s.raycast([x, y, 5.0], [0.0, 0.0, -1.0])
        t_ray += time.perf_counter() - t0
        assert h is not None and abs(h.point[2] - 0.05 * np.sin(7 * x) * np.cos(5 * y)) < 1e-3
        t0 = time.perf_counter()
        c = s.closest_point(h.point + [0.0, 0.0, 0.005])  # snapping a point near the surface
        t_snap += time.perf_counter() - t0
        assert c.distance <= 0.005 + 1e-12
    print(f"\nper mouse move: ray {t_ray * 10:.2f} ms, snap {t_snap * 10:.2f} ms")


def test_population_outliers_median_plus_3_mad():
    from bodymodel.core.registration_qa import population_outliers
    rng = np.random.default_rng(1)
    d = 2.0 + 0.1 * rng.standard_normal(20)
    h = 0.95 + 0.01 * rng.standard_normal(20)
    assert not population_outliers(d, h).any()  # ordinary scatter
    d2, h2 = d.copy(), h.copy()
    d2[3] = 4.0     # rays travel twice as far
    h2[7] = 0.85    # 10 % more misses than the others (an absolute 0.8 threshold would pass it)
    flags = population_outliers(d2, h2)
    assert list(np.flatnonzero(flags)) == [3, 7]
    # a whole population at 0.7 hit is not all outliers (it is the population)
    assert not population_outliers(d, h - 0.25).any()
    # too few to judge; NaN figures are not flagged
    assert not population_outliers([1.0, 9.0, 1.1], [0.9, 0.2, 0.9]).any()
    d2[5] = np.nan
    assert not population_outliers(d2, h2)[5]
    with pytest.raises(ValueError, match="hit fractions"):
        population_outliers([1.0, 2.0], [0.9])


def test_confidence_rgba_is_the_uint8_ramp():
    from bodymodel.core.pipeline import confidence_colors, confidence_colors_rgba
    c = np.array([0.0, 0.25, 1.0, 1.7, -1.0])
    rgba = confidence_colors_rgba(c)
    assert rgba.dtype == np.float32 and rgba.shape == (5, 4) and np.all(rgba[:, 3] == 1.0)
    assert np.array_equal(np.round(rgba[:, :3] * 255).astype(np.uint8), confidence_colors(c))


def test_a_click_picks_a_marker_only_on_its_own_dot():
    # two markers 40 px apart, dots 6 px and 2 px in radius (the second far away in the view)
    pts, radii = [[100.0, 100.0], [140.0, 100.0]], [6.0, 2.0]
    assert placing.marker_under_click((104.0, 100.0), pts, radii) == 0       # on the first dot
    assert placing.marker_under_click((110.0, 100.0), pts, radii) is None    # beside it: place
    assert placing.marker_under_click((142.5, 100.0), pts, radii) == 1       # a small dot: 3 px at least
    assert placing.marker_under_click((145.0, 100.0), pts, radii) is None
    # overlapping dots: the nearest; a marker off screen (NaN) is never picked
    assert placing.marker_under_click((118.0, 100.0), [[110.0, 100.0], [120.0, 100.0]], [10.0, 10.0]) == 1
    assert placing.marker_under_click((0.0, 0.0), [[np.nan, np.nan]], [50.0]) is None
    assert placing.marker_under_click((0.0, 0.0), np.zeros((0, 2)), []) is None
