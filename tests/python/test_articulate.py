"""Per-limb pre-alignment (core/articulate.py) on a bundled mannequin posed by known rotations."""
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.articulate import (SHAPE_SWING_DEG, LimbRig, axis_rotation, posture_part_deg,
                                       rotation_angle_deg, rotation_between)
from bodymodel.core.landmarks import read_landmarks
from bodymodel.core.mesh_io import Mesh, read_mesh
from bodymodel.core.pipeline import RegistrationOptions, Template, register_scan

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"


rotation = axis_rotation


@pytest.fixture(scope="module")
def mannequin():
    scans = sorted(SAMPLES.glob("*.ply"))
    if not scans:
        pytest.fail(f"the bundled sample {SAMPLES} is missing (expected committed scans)")
    mesh = read_mesh(scans[0])
    lms = read_landmarks(scans[0].with_name(scans[0].stem + ".landmarks.json"))
    return mesh, lms, LimbRig.from_template(mesh.vertices, mesh.faces, lms)


def posed_copy(rig, changes):
    """The rig's template posed by local rotations {bone: (axis, degrees)} about the bone heads,
    composed down the hierarchy (the generator of bench_posed_population does the same)."""
    return rig.transforms_from_local({name: rotation(*turn) for name, turn in changes.items()})


def test_the_template_posed_like_itself_stays_in_place(mannequin):
    mesh, lms, rig = mannequin
    posed = rig.pose_like(lms)
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    assert np.abs(posed.vertices - mesh.vertices).max() < 1e-9 * diag
    assert max(posed.pose.swing_deg.values()) < 1e-6 and posed.pose.skipped == []


def test_swing_is_the_smallest_rotation_between_two_directions():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        S = rotation_between(a, b)
        np.testing.assert_allclose(S @ S.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(S @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        assert abs(np.dot(np.cross(a, b), S @ np.cross(a, b)) - np.dot(np.cross(a, b), np.cross(a, b))) < 1e-9
    np.testing.assert_allclose(rotation_between(np.array([0, 0, 1.0]), np.array([0, 0, -1.0])) @ [0, 0, 1.0], [0, 0, -1.0],
                               atol=1e-12)


def test_a_raised_arm_and_a_bent_knee_are_recovered_from_the_landmarks(mannequin):
    mesh, lms, rig = mannequin
    R, t = posed_copy(rig, {"upper_arm_l": ((0, 1, 0), 20.0), "lower_arm_l": ((1, 0, 0), -25.0),
                            "shin_r": ((1, 0, 0), 12.0)})
    target = rig.pose(R, t)
    names = list(lms)
    target_lms = dict(zip(names, rig.pose_points(np.array([lms[n] for n in names]), R, t)))
    posed = rig.pose_like(target_lms, shape_swing_deg=0.0)   # each swing whole
    before = np.linalg.norm(mesh.vertices - target, axis=1)
    after = np.linalg.norm(posed.vertices - target, axis=1)
    moved = before > 1e-6 * np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    assert after[moved].mean() < 0.2 * before[moved].mean()
    # joints are placed from surface landmarks (the acromion moves only partly with the arm;
    # rig_layout offsets them along fixed axes), so the angles come back to a few degrees
    assert posed.pose.swing_deg["upper_arm_l"] == pytest.approx(20.0, abs=6.0)
    assert posed.pose.swing_deg["lower_arm_l"] == pytest.approx(25.0, abs=6.0)
    assert posed.pose.swing_deg["shin_r"] == pytest.approx(12.0, abs=3.0)


def test_the_registration_start_leaves_a_shape_sized_swing_to_the_tps_and_takes_a_posture(mannequin):
    """pose_like turns each bone by posture_part_deg of its swing: little of a few degrees (what
    shape gives in one posture), nearly all of a posture; scan_pose (the model's posture) all."""
    assert posture_part_deg(0.0, 10.0) == 0.0 and posture_part_deg(7.0, 0.0) == 7.0
    assert posture_part_deg(10.0, 10.0) == pytest.approx(5.0)
    assert posture_part_deg(3.0, 10.0) < 0.1 * 3.0 and posture_part_deg(40.0, 10.0) > 0.9 * 40.0
    parts = [posture_part_deg(t, SHAPE_SWING_DEG) for t in np.linspace(0.0, 60.0, 121)]
    assert np.all(np.diff(parts) > 0)                                 # a larger swing turns further
    mesh, lms, rig = mannequin
    R, t = posed_copy(rig, {"upper_arm_l": ((0, 1, 0), 3.0), "lower_arm_r": ((1, 0, 0), -35.0)})
    names = list(lms)
    scan_lms = dict(zip(names, rig.pose_points(np.array([lms[n] for n in names]), R, t)))
    start = rig.pose_like(scan_lms)
    whole = rig.scan_pose(scan_lms)
    index = {b.name: i for i, b in enumerate(rig.bones)}
    for bone in ("upper_arm_l", "lower_arm_r"):
        swing, part = start.pose.swing_deg[bone], start.pose.applied_deg[bone]
        assert part == pytest.approx(posture_part_deg(swing, SHAPE_SWING_DEG))
        assert whole.applied_deg[bone] == pytest.approx(whole.swing_deg[bone])
        b = rig.bones[index[bone]]
        parent = index[b.parent]
        # the bone's own turn (relative to its parent) is the applied part, not the whole swing
        own = start.pose.rotations[parent].T @ start.pose.rotations[index[bone]]
        assert rotation_angle_deg(own) == pytest.approx(part, abs=1e-6)
    assert start.pose.applied_deg["upper_arm_l"] < 0.15 * start.pose.swing_deg["upper_arm_l"]
    assert start.pose.applied_deg["lower_arm_r"] > 0.85 * start.pose.swing_deg["lower_arm_r"]


def test_registration_onto_a_reposed_body_is_better_with_the_limbs_prealigned(mannequin):
    mesh, lms, rig = mannequin
    R, t = posed_copy(rig, {"upper_arm_l": ((0, 1, 0), 18.0), "upper_arm_r": ((0, 1, 0), -12.0),
                            "lower_arm_r": ((1, 0, 0), -20.0), "thigh_l": ((0, 1, 0), 6.0)})
    truth = rig.pose(R, t)
    names = list(lms)
    scan_lms = dict(zip(names, rig.pose_points(np.array([lms[n] for n in names]), R, t)))
    template = Template(mesh=mesh, landmarks=lms)
    scan = Mesh(vertices=truth, faces=mesh.faces)
    err = {}
    for prealign in ("none", "limbs"):
        res = register_scan(template, scan, scan_lms, RegistrationOptions(prealign=prealign))
        err[prealign] = np.linalg.norm(res.vertices - truth, axis=1).mean()
        if prealign == "limbs":
            assert res.stats["prealign"]["applied"] is True
    assert err["limbs"] < 0.6 * err["none"], err


def test_a_scan_missing_a_rig_landmark_falls_back_to_the_plain_tps_and_says_why(mannequin):
    mesh, lms, rig = mannequin
    scan_lms = {k: v for k, v in lms.items() if k != "olecranon_l"}
    with pytest.raises(ValueError, match="olecranon_l"):
        rig.pose_like(scan_lms)
    res = register_scan(Template(mesh=mesh, landmarks=lms), mesh, scan_lms, RegistrationOptions(prealign="limbs"))
    assert res.stats["prealign"]["applied"] is False and "olecranon_l" in res.stats["prealign"]["reason"]
    with pytest.raises(ValueError, match="pre-alignment"):
        RegistrationOptions(prealign="bones").validate()
    with pytest.raises(ValueError, match="robust"):
        RegistrationOptions(prealign="limbs", mode="paper").validate()


def test_unpose_undoes_repose_and_brings_a_reposed_body_back_to_the_template(mannequin):
    mesh, lms, rig = mannequin
    R, t = posed_copy(rig, {"upper_arm_l": ((0, 1, 0), 15.0), "lower_arm_r": ((1, 0, 0), -20.0),
                            "thigh_r": ((0, 1, 0), -6.0), "shin_l": ((1, 0, 0), 8.0)})
    names = list(lms)
    # the posed body placed somewhere else, as a scan would be
    Rg = rotation((0, 0, 1), 25.0)
    tg = np.array([300.0, -120.0, 40.0])
    posed = rig.pose(R, t) @ Rg.T + tg
    scan_lms = dict(zip(names, rig.pose_points(np.array([lms[n] for n in names]), R, t) @ Rg.T + tg))
    pose = rig.scan_pose(scan_lms)
    back = rig.unpose(posed, pose)
    before = np.linalg.norm(posed - (mesh.vertices @ Rg.T + tg), axis=1)
    # unpose inverts the skinning (fixed-point steps), so the round trip is exact to ~0.01 mm
    np.testing.assert_allclose(rig.repose(back, pose), posed, atol=1e-2)
    np.testing.assert_allclose(rig.unpose(rig.repose(back, pose), pose), back, atol=1e-2)
    # unposed, the body is the template again up to what the landmark-placed joints miss
    after = np.linalg.norm(back - mesh.vertices, axis=1)
    assert after.mean() < 0.25 * before.mean(), (after.mean(), before.mean())


def test_limbs_are_prealigned_by_default_in_robust_mode_only(mannequin):
    from types import SimpleNamespace

    from bodymodel.core.cli import _prealign_choice
    mesh, lms, rig = mannequin
    template = Template(mesh=mesh, landmarks=lms)
    robust = register_scan(template, mesh, lms, RegistrationOptions())
    assert RegistrationOptions().prealign == "auto" and robust.stats["prealign"]["applied"] is True
    paper = register_scan(template, mesh, lms, RegistrationOptions(mode="paper"))
    assert "prealign" not in paper.stats
    off = register_scan(template, mesh, lms, RegistrationOptions(prealign="none"))
    assert "prealign" not in off.stats
    assert _prealign_choice(SimpleNamespace(prealign=None)) == "auto"
    assert _prealign_choice(SimpleNamespace(prealign="none")) == "none"


def test_the_template_owns_its_rig_built_once_and_dropped_with_it(mannequin):
    import threading
    import weakref

    mesh, lms, rig = mannequin
    template = Template(mesh=mesh, landmarks=lms)
    got = []
    threads = [threading.Thread(target=lambda: got.append(template.limb_rig())) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 3 and all(r is got[0] for r in got)          # one build, shared by every scan
    assert got[0] is template.limb_rig()
    np.testing.assert_allclose(got[0].weights, rig.weights)         # the same rig as built from arrays
    other = Template(mesh=mesh, landmarks=lms)
    assert other.limb_rig() is not got[0]                           # no module-level cache between templates
    gone = weakref.ref(got[0])
    del template, got, threads
    import gc
    gc.collect()
    assert gone() is None                                          # dropped with its template
    no_arms = Template(mesh=mesh, landmarks={k: v for k, v in lms.items() if not k.startswith("olecranon")})
    for _ in range(2):   # the reason is kept and raised each time, naming the landmarks it needs
        with pytest.raises(ValueError, match="olecranon_l, olecranon_r"):
            no_arms.limb_rig()


def test_points_are_posed_with_the_weights_of_their_own_nearest_vertex_each_call(mannequin):
    # pose_points remembers the nearest vertices of points it has seen (the template's landmarks,
    # every scan): other points must still get their own, and the remembered ones the same answer
    mesh, lms, rig = mannequin
    R, t = posed_copy(rig, {"upper_arm_l": ((0, 1, 0), 30.0), "shin_r": ((1, 0, 0), 20.0)})
    hand, foot = mesh.vertices[np.argmax(mesh.vertices[:, 0])], mesh.vertices[np.argmin(mesh.vertices[:, 2])]
    for P in (np.array([hand]), np.array([foot]), np.array([hand])):
        nearest = np.argmin(((mesh.vertices - P[0]) ** 2).sum(1))
        expected = rig.pose(R, t, vertices=P, weights=rig.weights[[nearest]])
        np.testing.assert_array_equal(rig.pose_points(P, R, t), expected)
