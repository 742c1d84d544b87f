"""The rig at the body's joints for the shape the artist set (issue 11): the rest skeleton follows
the PC sliders, rolls and the artist's keys are kept, the deformation stays the numpy LBS
reference's; feet on the floor; landmark markers at the scan's scale.

Model: the 6-mannequin, 5-component model of test_joints (same fixtures, same reference).
"""
from __future__ import annotations

import math

import bpy
import numpy as np
import pytest

from conftest import clear_scene, evaluate_frame
from test_joints import _ev, body, model_path, random_pose, reference_mesh, reference_pose, rig_arrays  # noqa: F401

TOL_MM = 0.01


def _rolls(arm):
    from bodymodel.blender import live_joints
    out = {}

    def read(ebs):
        for eb in ebs:
            out[eb.name] = eb.roll
    live_joints._edit_rest(arm, read)
    return out


def _key_pose(arm, rng, frame):
    random_pose(arm, rng)
    for pb in arm.pose.bones:
        pb.keyframe_insert("rotation_quaternion" if pb.rotation_mode == "QUATERNION"
                           else "rotation_euler", frame=frame)


def _pose_channels(arm):
    return {pb.name: (pb.rotation_mode, tuple(pb.rotation_quaternion), tuple(pb.rotation_euler),
                      tuple(pb.location)) for pb in arm.pose.bones}


def test_rest_follows_the_sliders_with_rolls_and_keys_kept(body):
    from bodymodel.blender import compat, live_joints, model_object
    obj, arm, _ = body
    reg = live_joints.stored(arm)
    rolls = _rolls(arm)
    rng = np.random.default_rng(21)
    _key_pose(arm, rng, 1)
    bpy.context.scene.frame_set(1)
    channels = _pose_channels(arm)
    n_fcurves = len(compat.animation_fcurves(arm))
    errs, head_err = [], 0.0
    for b in (np.array([3.0, 0, 0, 0, 0]), np.array([-3.0, 0, 0, 0, 0]), rng.uniform(-3, 3, 5)):
        model_object.set_coefficients(obj, b)
        assert live_joints.fit_rest_to_shape(obj, arm) is True
        assert live_joints.fit_rest_to_shape(obj, arm) is False  # already there
        bpy.context.view_layer.update()
        H, T = reg.heads_tails(reg.joints(b))
        got_h = np.array([tuple(arm.data.bones[n].head_local) for n in reg.bone_names])
        got_t = np.array([tuple(arm.data.bones[n].tail_local) for n in reg.bone_names])
        assert np.abs(got_h - H).max() < 1e-3 and np.abs(got_t - T).max() < 1e-3  # mm
        after = _rolls(arm)
        assert max(abs(after[n] - r) for n, r in rolls.items()) < 1e-5, "rolls kept"
        assert _pose_channels(arm) == channels, "pose channels untouched"
        assert len(compat.animation_fcurves(arm)) == n_fcurves
        # what Blender draws and a bone-parented prop follows: the posed joints of this body
        ae = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        eff_h, _ = live_joints.effective_joints(obj, arm)
        drawn = np.array([tuple(ae.pose.bones[n].head) for n in reg.bone_names])
        head_err = max(head_err, np.abs(drawn - eff_h).max())
        ref, _ = reference_mesh(obj, arm, reg, rig_arrays(obj, arm), live_joints.coefficients(obj))
        errs.append(np.abs(_ev(obj) - ref).max())
        # another body on this rest (an animated slider): still exact
        model_object.set_coefficients(obj, rng.uniform(-3, 3, 5))
        bpy.context.view_layer.update()
        ref, _ = reference_mesh(obj, arm, reg, rig_arrays(obj, arm), live_joints.coefficients(obj))
        errs.append(np.abs(_ev(obj) - ref).max())
    print(f"\nrest at J(b): drawn heads vs posed J(b) {head_err:.1e} mm; "
          f"max |Blender - numpy LBS| {max(errs):.1e} mm (Blender {bpy.app.version_string})")
    assert head_err < 1e-3
    assert max(errs) <= TOL_MM, errs


def test_bones_follow_animated_pc_keys_with_the_artists_pose(body):
    """PC keys keyframed (PC01 -3 -> +3 sigma, PC03 driven by PC01) and an artist's pose keyed on
    the control rig: at every checked frame the heads Blender draws (the bones the artist poses,
    that props and IK targets follow) sit at the posed joints J(b) of that frame's body, rolls
    and the artist's keys are what they were, and the mesh is the numpy LBS reference with
    joints J(b). The rest is not refitted in between (the handler leaves animated shapes)."""
    from bodymodel.blender import compat, live_joints, model_object
    obj, arm, _ = body
    scene = bpy.context.scene
    reg = live_joints.stored(arm)
    rig = rig_arrays(obj, arm)
    rolls = _rolls(arm)
    keys = model_object.model_keys(obj)
    for f, v in ((1, -3.0), (21, 3.0)):
        keys[0].value = v
        keys[0].keyframe_insert("value", frame=f)
        keys[1].value = -0.5 * v
        keys[1].keyframe_insert("value", frame=f)
    for fc in compat.animation_fcurves(obj.data.shape_keys):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
    drv = keys[2].driver_add("value").driver   # a driven PC key too
    drv.type = "SCRIPTED"
    var = drv.variables.new()
    var.name = "p"
    var.targets[0].id_type = "KEY"
    var.targets[0].id = obj.data.shape_keys
    var.targets[0].data_path = f'key_blocks["{keys[0].name}"].value'
    drv.expression = "0.5*p+1"
    rng = np.random.default_rng(31)
    _key_pose(arm, rng, 1)
    _key_pose(arm, rng, 21)
    rest_heads = np.array([tuple(b.head_local) for b in arm.data.bones])
    n_fcurves = len(compat.animation_fcurves(arm))

    def errors(f):
        b = live_joints.coefficients(obj)
        assert b[0] == pytest.approx(-3.0 + 0.3 * (f - 1), abs=1e-5)
        assert b[2] == pytest.approx(0.5 * b[0] + 1.0, abs=1e-5)
        V, heads, A, t = reference_pose(obj, arm, reg, rig, b)
        want = np.einsum("kij,kj->ki", A, heads) + t      # the posed J(b)
        ae = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        drawn = np.array([tuple(ae.pose.bones[n].head) for n in rig[0]])
        eff_h, _ = live_joints.effective_joints(obj, arm)
        ref, _ = reference_mesh(obj, arm, reg, rig, b)
        return (max(float(np.abs(drawn - want).max()), float(np.abs(eff_h - want).max())),
                float(np.abs(_ev(obj) - ref).max()))

    head_err, mesh_err, missed = 0.0, 0.0, []
    for f in (1, 4, 11, 17, 21, 8):
        (h, m), again = evaluate_frame(f, lambda: errors(f), lambda r: max(r) <= TOL_MM)
        if again:
            missed.append(f)
        head_err, mesh_err = max(head_err, h), max(mesh_err, m)
        # the rest (and so every roll) is untouched: the control rig's drivers carry b
        assert np.abs(np.array([tuple(x.head_local) for x in arm.data.bones]) - rest_heads).max() < 1e-9
    # the bones really moved with the shape: the mean's joints are far from J(b) at +3 sigma
    scene.frame_set(21)
    _, heads, _, _ = reference_pose(obj, arm, reg, rig, live_joints.coefficients(obj))
    off = float(np.linalg.norm(heads - reg.heads_tails(reg.mean)[0], axis=1).max())
    after = _rolls(arm)
    assert max(abs(after[n] - r) for n, r in rolls.items()) < 1e-9
    assert len(compat.animation_fcurves(arm)) == n_fcurves
    print(f"\nanimated PC keys, 6 frames: drawn heads vs posed J(b) {head_err:.1e} mm (J(b) up to "
          f"{off:.0f} mm from the mean's); max |Blender - numpy LBS| {mesh_err:.1e} mm "
          f"(Blender {bpy.app.version_string}); first evaluations off: {missed}")
    assert off > 20.0
    assert len(missed) <= 1, missed
    assert head_err <= TOL_MM   # float32 rounding of Blender's matrices along the chains
    assert mesh_err <= TOL_MM


def test_refits_keep_the_users_constraints_after_ours(body):
    """A refit rewrites our drivers in place (same layout) and keeps the artist's constraints,
    after ours in the stack; an older file's pivots are replaced."""
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    pb = arm.pose.bones["lower_arm_l"]
    user = pb.constraints.new("LIMIT_ROTATION")
    user.name = "artist limit"
    n_drivers = len(live_joints.our_drivers(arm))
    for b in (np.array([2.0, -1.0, 0.5, 0.0, 1.0]), np.array([-3.0, 0.0, 1.0, -2.0, 0.0])):
        model_object.set_coefficients(obj, b)
        assert live_joints.fit_rest_to_shape(obj, arm) is True
        names = [c.name for c in pb.constraints]
        assert names[-1] == "artist limit" and all(n.startswith(live_joints.PREFIX) for n in names[:-1])
        assert len(live_joints.our_drivers(arm)) == n_drivers
    # the drivers carry the new rest: heads at J(b) for another body on it
    model_object.set_coefficients(obj, np.array([1.0, 1.0, -1.0, 0.5, 2.0]))
    bpy.context.view_layer.update()
    reg, rig = live_joints.stored(arm), rig_arrays(obj, arm)
    V, heads, A, t = reference_pose(obj, arm, reg, rig, live_joints.coefficients(obj))
    ae = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
    drawn = np.array([tuple(ae.pose.bones[n].head) for n in rig[0]])
    assert np.abs(drawn - (np.einsum("kij,kj->ki", A, heads) + t)).max() <= TOL_MM
    # an older file's pivot constraints (same prefix, another kind) give way on install
    old = arm.pose.bones["shin_r"].constraints.new("PIVOT")
    old.name = live_joints.PREFIX + "0"
    live_joints.install(obj, arm)
    assert live_joints.PREFIX + "0" not in arm.pose.bones["shin_r"].constraints


def test_tails_meet_the_child_heads_for_a_static_shape(body):
    """Each connected parent's drawn tail on its child's drawn head, after fit_rest_to_shape at
    PC01 +-3 sigma and a random body, with an artist's rotation pose. With the same bodies
    keyframed on the mean's rest the heads stay exact but the tails keep the rest's direction
    and length: that gap is printed (the limitation live_joints.tail_gaps describes) and must be
    the numpy one, B_p^T (J_c(b) - J_p(b)) - (0, L_p, 0), unposed."""
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    reg = live_joints.stored(arm)
    rng = np.random.default_rng(41)
    bodies = [np.eye(5)[0] * 3.0, np.eye(5)[0] * -3.0, np.clip(rng.standard_normal(5), -3, 3)]
    static = 0.0
    for b in bodies:
        model_object.set_coefficients(obj, b)
        live_joints.fit_rest_to_shape(obj, arm)
        for pb in arm.pose.bones:
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = tuple(rng.uniform(-0.5, 0.5, 3))
        bpy.context.view_layer.update()
        pairs, gaps = live_joints.tail_gaps(arm)
        static = max(static, float(gaps.max()))
    assert len(pairs) >= 8   # spine, neck, arms, legs
    for pb in arm.pose.bones:
        pb.rotation_euler = (0.0, 0.0, 0.0)
    model_object.set_coefficients(obj, np.zeros(5))
    live_joints.fit_rest_to_shape(obj, arm)
    keys = model_object.model_keys(obj)
    for f, b in zip((1, 11, 21), bodies):
        model_object.set_coefficients(obj, b)
        for kb in keys:
            kb.keyframe_insert("value", frame=f)
    index = {n: i for i, n in enumerate(reg.bone_names)}
    animated, model_err = [], 0.0
    for f, b in zip((1, 11, 21), bodies):
        bpy.context.scene.frame_set(f)
        pairs, gaps = live_joints.tail_gaps(arm)
        H, _ = reg.heads_tails(reg.joints(live_joints.coefficients(obj)))
        for (p, c), g in zip(pairs, gaps):
            bone = arm.data.bones[p]
            v = np.array(bone.matrix_local)[:3, :3].T @ (H[index[c]] - H[index[p]])
            model_err = max(model_err, abs(g - float(np.linalg.norm(v - [0.0, bone.length, 0.0]))))
        worst = int(np.argmax(gaps))
        animated.append(f"{gaps[worst]:.1f} mm ({pairs[worst][0]})")
    print(f"\nparent tail vs child head: static shapes {static:.1e} mm; keyframed on the mean's rest "
          f"(PC01 +3, -3 sigma, a random body) {', '.join(animated)}")
    assert static <= TOL_MM
    assert model_err <= TOL_MM


def test_bones_at_the_joints_inside_the_body_at_pm3_sigma(body):
    """The issue's symptom: at PC01 -3 / +3 sigma the rest heads stayed at the mean's (45 % outside
    the body). Fitted, each head is the regressed joint of that body: inside it."""
    from test_joints import _ev_rest, winding_numbers
    from bodymodel.blender import live_joints, meshdata, model_object
    obj, arm, _ = body
    F = meshdata.get_triangles(obj.data)
    moved = []
    for v in (-3.0, 3.0):
        b = np.zeros(5)
        b[0] = v
        before = np.array([tuple(bn.head_local) for bn in arm.data.bones])
        model_object.set_coefficients(obj, b)
        live_joints.fit_rest_to_shape(obj, arm)
        heads = np.array([tuple(bn.head_local) for bn in arm.data.bones])
        moved.append(np.median(np.linalg.norm(heads - before, axis=1)))
        w = winding_numbers(heads, _ev_rest(obj, b), F)
        assert w.min() > 0.5, [bn.name for bn, x in zip(arm.data.bones, w) if x <= 0.5]
    print(f"\nmedian head move mean -> -3 sigma {moved[0]:.1f} mm, -3 -> +3 sigma {moved[1]:.1f} mm")
    assert min(moved) > 1.0


def test_handler_follows_hand_set_sliders_not_animated_ones(body):
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    b = np.array([1.5, -1.0, 0.5, 0.0, 2.0])
    model_object.set_coefficients(obj, b)
    bpy.context.view_layer.update()
    assert live_joints.pending_refits() == [(obj, arm)]
    # the handler notes it and the timer refits (in the UI); in background neither runs, so the
    # timer's work is done here by hand
    live_joints._pending.add((obj.name, arm.name))
    live_joints._refit_pending()
    assert np.allclose(live_joints.rest_coefficients(arm, 5), b, atol=1e-6)
    assert live_joints.pending_refits() == []
    # keyframed sliders: the rest stays, the pivots carry the difference
    kb = model_object.model_keys(obj)[0]
    kb.keyframe_insert("value", frame=1)
    kb.value = -2.0
    kb.keyframe_insert("value", frame=10)
    bpy.context.scene.frame_set(10)
    assert not live_joints.follows_shape(obj, arm) and live_joints.pending_refits() == []


def _delete_as_the_artist(o):
    for x in bpy.context.view_layer.objects:
        x.select_set(False)
    o.select_set(True)
    bpy.context.view_layer.objects.active = o
    with bpy.context.temp_override(selected_objects=[o], selected_editable_objects=[o],
                                   active_object=o, object=o):
        assert bpy.ops.object.delete() == {"FINISHED"}
    bpy.context.view_layer.update()


def test_deleting_the_control_rig_removes_its_deform_rig(body):
    from bodymodel.blender import live_joints, model_object
    obj, arm, model = body
    deform = live_joints.deform_rig(arm)
    assert deform is not None and live_joints.orphaned_deform_rigs() == []
    model_object.set_coefficients(obj, np.array([2.0, 0.0, -1.0, 0.0, 0.0]))
    bpy.context.view_layer.update()
    M = np.array(obj.matrix_world)
    name = deform.name
    triggers = []

    def seen(scene, depsgraph):
        triggers.append(live_joints.may_have_deleted_objects(depsgraph.updates))
    bpy.context.view_layer.update()
    bpy.app.handlers.depsgraph_update_post.append(seen)
    try:
        _delete_as_the_artist(arm)
    finally:
        bpy.app.handlers.depsgraph_update_post.remove(seen)
    assert any(triggers)  # the handler (UI) sees the deletion
    # the deleted rig is out of every scene, but its deform rig stays, hidden, holding the body
    assert name in bpy.data.objects and live_joints.orphaned_deform_rigs() == [bpy.data.objects[name]]
    # the handler schedules the removal (in the UI); in background it does not run: by hand
    live_joints._remove_orphans_timer()
    assert name not in bpy.data.objects and live_joints.orphaned_deform_rigs() == []
    assert obj.parent is None and np.allclose(np.array(obj.matrix_world), M)
    assert all(m.object is None for m in obj.modifiers if m.type == "ARMATURE")
    # reloading the model clears one left behind too, and builds a fresh pair
    obj = model_object.create_body_model(model)
    _delete_as_the_artist(obj.parent)
    assert len(live_joints.orphaned_deform_rigs()) == 1
    obj = model_object.create_body_model(model)
    assert live_joints.orphaned_deform_rigs() == []
    assert [o.name for o in bpy.data.objects if live_joints.CONTROL_PROP in o] == \
        [live_joints.deform_rig(obj.parent).name]


def test_save_reload_keeps_the_fitted_rest(body, tmp_path):
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    b = np.array([-2.0, 1.0, 0.0, 3.0, -1.0])
    model_object.set_coefficients(obj, b)
    live_joints.fit_rest_to_shape(obj, arm)
    random_pose(arm, np.random.default_rng(4))
    bpy.context.view_layer.update()
    before = _ev(obj)
    path = tmp_path / "fitted.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects["BodyModel"]
    arm = bpy.data.objects["BodyModel.Rig"]
    bpy.context.view_layer.update()
    assert np.abs(_ev(obj) - before).max() < 1e-4
    assert np.allclose(live_joints.rest_coefficients(arm, 5), b)


def test_imported_scan_markers_are_small_in_scene_units(scene, scan_dir):
    """1,000 markers must not bury the scans: display size ~0.6 % of the body, in scene units,
    whatever the object scale (the 0.001 of millimetre scans included)."""
    from bodymodel.blender import landmark_data, scans
    obj = scans.import_scan(scan_dir / "s01.ply", scale=0.001)
    bpy.context.view_layer.update()
    world_extent = max(obj.dimensions)  # evaluated now: metres
    for m in landmark_data.markers(obj).values():
        world_size = m.empty_display_size * max(m.matrix_world.to_scale())
        assert 0.002 * world_extent < world_size < 0.02 * world_extent, (m.name, world_size)


def test_feet_stay_on_the_floor_over_shapes(body):
    """The lowest point (mesh after shape keys, pose at rest, root offset) stays at the mean's
    height within 5 mm for single PCs at +-3 sigma and random bodies; the bones move with it.
    Also with the PC keys animated (frame_set), the offset is the exact lowest point's."""
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    assert arm.animation_data is not None and any(
        fc.data_path == "delta_location" and fc.array_index == 2 for fc in arm.animation_data.drivers)
    rng = np.random.default_rng(8)
    shapes = [np.zeros(5)] + [v * np.eye(5)[j] for j in range(5) for v in (-3.0, 3.0)] + \
        [np.clip(rng.standard_normal(5), -3, 3) for _ in range(6)]
    lows, raws = [], []
    for b in shapes:
        model_object.set_coefficients(obj, b)
        bpy.context.view_layer.update()
        lows.append(live_joints.lowest_point(obj))
        raws.append(lows[-1] - arm.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world[2][3])
    print(f"\nlowest point over {len(shapes)} shapes: spread {np.ptp(raws):.1f} mm without the "
          f"root offset, {np.ptp(lows):.2f} mm with it")
    assert np.ptp(lows) <= 5.0
    assert np.ptp(raws) > np.ptp(lows)
    # every driver of the floor is one Blender evaluates without Python
    from bodymodel.blender import live_joints as lj
    fcs = [fc for idb in (arm, arm.data) for fc in idb.animation_data.drivers
           if "floor" in fc.data_path or fc.data_path == "delta_location"]
    assert len(fcs) >= 3 and all(fc.driver.is_valid for fc in fcs)
    assert all(fc.driver.type in ("SUM", "MAX") or fc.driver.is_simple_expression for fc in fcs)
    assert len(arm[lj.FLOOR_SUM_PROP]) >= 1
    # animated: PC01 -3 -> +3 and PC02 +3 -> -3 sigma keyed, evaluated per frame
    keys = model_object.model_keys(obj)
    for f, v in ((1, -3.0), (11, 3.0)):
        keys[0].value, keys[1].value = v, -v
        keys[0].keyframe_insert("value", frame=f)
        keys[1].keyframe_insert("value", frame=f)
    animated = []
    for f in range(1, 12, 2):
        bpy.context.scene.frame_set(f)
        animated.append(live_joints.lowest_point(obj))
    print(f"keyed over 6 frames: lowest point spread {np.ptp(animated):.3f} mm")
    assert np.ptp(animated) <= 5.0 and abs(animated[0] - lows[0]) <= 5.0
