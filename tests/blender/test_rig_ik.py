"""IK on the control rig (issue 11): an artist's IK constraints (chain length 2, an empty as
target, a pole on the leg) on lower_arm_l and shin_l work with the driven constraints that put the
heads at J(b). The chain's end reaches its target at the mean and at PC01 +-3 sigma, hand-set or
keyframed; the mesh is the numpy LBS reference with joints J(b) and the orientations the IK
solved (the deform rig follows the control rig); ours stay first in each stack, and a refit or a
model rebuild keeps the artist's constraints.

Model: the 6-mannequin, 5-component model of test_joints (same fixtures, same reference).
"""
from __future__ import annotations

import math

import bpy
import numpy as np
import pytest

from conftest import evaluate_frame
from test_joints import _ev, body, model_path, reference_mesh, reference_pose, rig_arrays  # noqa: F401

TOL_MM = 0.01     # the mesh and the drawn heads against the numpy reference (as test_rig_shape)
IK_TOL_MM = 0.1   # the chain's end against its target (Blender's IK alone: ~0.02 mm here)
CHAINS = {"lower_arm_l": ("upper_arm_l", "hand_l"), "shin_l": ("thigh_l", "foot_l")}


def _ik_targets(reg, b) -> dict:
    """Per IK bone: a reachable target (armature space) for the body b, from the numpy joints
    J(b): 80 % of the way from the chain's root to its end, pushed sideways so the chain bends
    (arm forward, knee forward). Linear in b, like J(b)."""
    H, _ = reg.heads_tails(reg.joints(b))
    at = {n: H[i] for i, n in enumerate(reg.bone_names)}
    out = {}
    for bone, (root, end) in CHAINS.items():
        out[bone] = at[root] + 0.8 * (at[end] - at[root]) + np.array([0.0, -60.0, 0.0])
    return out


def _add_ik(arm, reg):
    """The artist's IK: an empty per chain, children of the rig (the floor offset moves them
    with it), an IK constraint (chain 2) after ours; the leg with a pole in front of the knee."""
    targets = _ik_targets(reg, np.zeros(reg.Q.shape[2]))
    empties = {}
    for bone, at in targets.items():
        e = bpy.data.objects.new(f"{bone} target", None)
        bpy.context.scene.collection.objects.link(e)
        e.parent = arm
        e.matrix_parent_inverse.identity()
        e.location = tuple(at)
        con = arm.pose.bones[bone].constraints.new("IK")
        con.name = "artist IK"
        con.target = e
        con.chain_count = 2
        if bone == "shin_l":
            p = bpy.data.objects.new("knee pole", None)
            bpy.context.scene.collection.objects.link(p)
            p.parent = arm
            p.matrix_parent_inverse.identity()
            p.location = tuple(np.array(arm.data.bones["shin_l"].head_local) + [0.0, -400.0, 0.0])
            con.pole_target = p
            con.pole_angle = -math.pi / 2
        empties[bone] = e
    return empties


def _check_ik(obj, arm, reg, rig, empties) -> tuple[float, float, float, float, float]:
    """(max |chain end - target|, max |mesh - numpy LBS|, max |drawn heads - posed J(b)|, the
    smallest bend of an IK chain's upper bone away from its rest direction, degrees, max |the
    chain's child head (hand, foot) - target|) now."""
    from bodymodel.blender import live_joints
    dg = bpy.context.evaluated_depsgraph_get()
    ae = arm.evaluated_get(dg)
    Minv = np.linalg.inv(np.array(ae.matrix_world, np.float64))
    reach, child = 0.0, 0.0
    for bone, e in empties.items():
        goal = (Minv @ np.array(e.evaluated_get(dg).matrix_world, np.float64)[:, 3])[:3]
        reach = max(reach, float(np.linalg.norm(np.array(ae.pose.bones[bone].tail) - goal)))
        end = np.array(ae.pose.bones[CHAINS[bone][1]].head)
        child = max(child, float(np.linalg.norm(end - goal)))
    b = live_joints.coefficients(obj)
    # the reference: rotations as Blender's IK solved them, every position from the numpy J(b)
    rot = np.array([np.array(ae.pose.bones[n].matrix, np.float64)[:3, :3] for n in rig[0]])
    ref, _ = reference_mesh(obj, arm, reg, rig, b, rot)
    mesh = float(np.abs(_ev(obj) - ref).max())
    _, heads, A, t = reference_pose(obj, arm, reg, rig, b, rot)
    drawn = np.array([tuple(ae.pose.bones[n].head) for n in rig[0]])
    head = float(np.abs(drawn - (np.einsum("kij,kj->ki", A, heads) + t)).max())
    bend = min(math.degrees(ae.pose.bones[root].y_axis.angle(arm.data.bones[root].y_axis))
               for root, _ in CHAINS.values())
    return reach, mesh, head, bend, child


def _stack_ok(arm) -> None:
    from bodymodel.blender import live_joints
    for bone, e in _chain_targets(arm).items():
        names = [c.name for c in arm.pose.bones[bone].constraints]
        assert names[-1] == "artist IK" and all(n.startswith(live_joints.PREFIX) for n in names[:-1]), names
        assert len(names) >= 2
        con = arm.pose.bones[bone].constraints["artist IK"]
        assert con.target == e and con.chain_count == 2 and not con.mute
    assert arm.pose.bones["shin_l"].constraints["artist IK"].pole_target.name == "knee pole"


def _chain_targets(arm) -> dict:
    return {bone: bpy.data.objects[f"{bone} target"] for bone in CHAINS}


def _place(empties, reg, b):
    for bone, at in _ik_targets(reg, b).items():
        empties[bone].location = tuple(at)


def test_ik_reaches_its_target_with_hand_set_shapes(body):
    """Mean, PC01 +3 and -3 sigma set by hand: first on the mean's rest (the driven offsets carry
    the shape), then after fit_rest_to_shape (the rest at J(b), the offsets zero)."""
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    reg = live_joints.stored(arm)
    empties = _add_ik(arm, reg)
    reach, mesh, head, bend, fitted_child = [], [], [], [], []
    for b in (np.zeros(5), np.eye(5)[0] * 3.0, np.eye(5)[0] * -3.0):
        for refit in (False, True):
            model_object.set_coefficients(obj, b)
            _place(empties, reg, b)
            if refit:
                live_joints.fit_rest_to_shape(obj, arm)
            bpy.context.view_layer.update()
            r, m, h, g, c = _check_ik(obj, arm, reg, rig_arrays(obj, arm), empties)
            reach.append(r), mesh.append(m), head.append(h), bend.append(g)
            if refit:   # the rest at J(b): the tail is the child's head, the hand on the target
                fitted_child.append(c)
            _stack_ok(arm)
    print(f"\nIK, hand-set shapes (mean, PC01 +-3 sigma, with and without a refit): chain end vs "
          f"target {max(reach):.1e} mm; max |Blender - numpy LBS| {max(mesh):.1e} mm; drawn heads "
          f"vs posed J(b) {max(head):.1e} mm; chains bent >= {min(bend):.0f} deg; refitted, hand/foot "
          f"vs target {max(fitted_child):.1e} mm (Blender {bpy.app.version_string})")
    assert min(bend) > 5.0            # the IK really turned the chains
    assert max(reach) <= IK_TOL_MM, reach
    assert max(fitted_child) <= IK_TOL_MM, fitted_child
    assert max(head) <= TOL_MM, head
    assert max(mesh) <= TOL_MM, mesh


def test_ik_reaches_its_target_with_keyframed_pc_keys(body):
    """PC01 keyframed -3 -> +3 sigma (PC02 with it), the targets keyframed with it (linear, like
    J(b)): at every checked frame, also between keys, the chain's end is on its target and the
    mesh is the reference; the rest stays the mean's (animated keys are not refitted)."""
    from bodymodel.blender import compat, live_joints, model_object
    obj, arm, _ = body
    reg = live_joints.stored(arm)
    rig = rig_arrays(obj, arm)
    empties = _add_ik(arm, reg)
    keys = model_object.model_keys(obj)
    for f, v in ((1, -3.0), (21, 3.0)):
        b = np.zeros(5)
        b[0], b[1] = v, -0.5 * v
        model_object.set_coefficients(obj, b)
        for kb in keys[:2]:
            kb.keyframe_insert("value", frame=f)
        _place(empties, reg, b)
        for e in empties.values():
            e.keyframe_insert("location", frame=f)
    for idb in [obj.data.shape_keys] + list(empties.values()):
        for fc in compat.animation_fcurves(idb):
            for kp in fc.keyframe_points:
                kp.interpolation = "LINEAR"
    assert not live_joints.follows_shape(obj, arm)
    reach, mesh, head, bend, child, again = [], [], [], [], [], []
    for f in (1, 6, 11, 16, 21, 3):
        (r, m, h, g, c), off = evaluate_frame(f, lambda: _check_ik(obj, arm, reg, rig, empties),
                                              lambda x: x[0] <= IK_TOL_MM and max(x[1], x[2]) <= TOL_MM)
        assert live_joints.coefficients(obj)[0] == pytest.approx(-3.0 + 0.3 * (f - 1), abs=1e-5)
        reach.append(r), mesh.append(m), head.append(h), bend.append(g), child.append(c)
        if off:
            again.append(f)
    _stack_ok(arm)
    print(f"\nIK, keyframed PC keys (6 frames, -3..+3 sigma): chain end vs target {max(reach):.1e} mm; "
          f"max |Blender - numpy LBS| {max(mesh):.1e} mm; drawn heads vs posed J(b) {max(head):.1e} mm; "
          f"hand/foot vs target {max(child):.1f} mm (the tails keep the rest's length: "
          f"live_joints.tail_gaps) (Blender {bpy.app.version_string}); first evaluations off: {again}")
    assert len(again) <= 1, again
    assert min(bend) > 5.0
    assert max(reach) <= IK_TOL_MM, reach
    assert max(head) <= TOL_MM, head
    assert max(mesh) <= TOL_MM, mesh


def test_without_our_offsets_the_ik_chain_misses_the_joints(body):
    """Sanity of the test itself: with our driven constraints muted at PC01 +3 sigma on the mean's
    rest, the IK still reaches its target but the heads miss that body's posed joints and the
    mesh the reference, by far more than the tolerances."""
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    reg = live_joints.stored(arm)
    empties = _add_ik(arm, reg)
    b = np.eye(5)[0] * 3.0
    model_object.set_coefficients(obj, b)
    _place(empties, reg, b)
    for pb in arm.pose.bones:
        for c in pb.constraints:
            if c.name.startswith(live_joints.PREFIX):
                c.mute = True
    bpy.context.view_layer.update()
    reach, mesh, head, _, _ = _check_ik(obj, arm, reg, rig_arrays(obj, arm), empties)
    print(f"\nours muted at PC01 +3 sigma: heads off by {head:.0f} mm, mesh off by {mesh:.0f} mm")
    assert head > 10.0 and mesh > 10.0


@pytest.mark.parametrize("from_template", [False, True])
def test_model_rebuild_keeps_the_artists_ik(body, from_template):
    """A rebuilt BodyModel (a new model, or the same with the old BodyModel as its rigged
    template) keeps the artist's IK constraints after ours, with their targets and pole, and the
    IK works on the new body at PC01 +3 sigma. Without a template the old rig is replaced: its
    constraints and the empties parented to it move to the new rig. With the old BodyModel as
    template its rig stays the template's, and the empties go to the new rig all the same."""
    from bodymodel.blender import live_joints, model_object
    obj, arm, model = body
    _add_ik(arm, live_joints.stored(arm))
    own = arm.pose.bones["lower_arm_r"].constraints.new("COPY_ROTATION")   # aimed at its own rig
    own.name, own.target, own.subtarget, own.mute = "artist copy", arm, "lower_arm_l", True
    new = model_object.create_body_model(model, template_obj=obj if from_template else None)
    for mod in new.modifiers:
        if mod.type == "ARMATURE":
            mod.use_deform_preserve_volume = False
    arm = new.parent
    assert arm.name == "BodyModel.Rig" and live_joints.deform_rig(arm) is not None
    _stack_ok(arm)
    if not from_template:
        assert "BodyModel.Rig.replaced" not in bpy.data.objects
    else:
        assert obj.name == "BodyModel.template" and obj.parent.name == "BodyModel.template.Rig"
        assert obj.parent is not arm and obj.parent.parent is None
    targets = _chain_targets(arm)
    assert targets and all(e.parent == arm for e in targets.values()), \
        {n: e.parent.name if e.parent else None for n, e in targets.items()}
    assert bpy.data.objects["knee pole"].parent == arm
    assert arm.pose.bones["lower_arm_r"].constraints["artist copy"].target == arm
    reg = live_joints.stored(arm)
    b = np.eye(5)[0] * 3.0
    model_object.set_coefficients(new, b)
    empties = _chain_targets(arm)
    # the targets' placement relative to the new rig (a template's rig stands where it stood)
    M = np.linalg.inv(np.array(arm.matrix_world)) @ np.array(empties["shin_l"].parent.matrix_world)
    for bone, at in _ik_targets(reg, b).items():
        empties[bone].location = tuple(np.linalg.solve(M, np.r_[at, 1.0])[:3])
    bpy.context.view_layer.update()
    reach, mesh, head, bend, _ = _check_ik(new, arm, reg, rig_arrays(new, arm), empties)
    print(f"\nrebuilt ({'template' if from_template else 'new rig'}): chain end vs target "
          f"{reach:.1e} mm, mesh {mesh:.1e} mm, heads {head:.1e} mm")
    assert bend > 5.0 and reach <= IK_TOL_MM and head <= TOL_MM and mesh <= TOL_MM


@pytest.mark.parametrize("from_template", [False, True])
def test_model_rebuild_keeps_the_artists_pose_and_pose_keys(body, from_template):
    """The artist's pose keys (the rig's action) and the pose on the rig survive a rebuild: the
    new rig plays the same action, and the keyed bone turns the same way at each key."""
    from bodymodel.blender import model_object
    obj, arm, model = body
    pb = arm.pose.bones["upper_arm_l"]
    pb.rotation_mode = "XYZ"
    for frame, angle in ((1, 0.0), (10, 0.9)):
        pb.rotation_euler = (angle, 0.0, 0.2)
        pb.keyframe_insert("rotation_euler", frame=frame)
    arm.pose.bones["shin_r"].rotation_mode = "XYZ"
    arm.pose.bones["shin_r"].rotation_euler = (0.5, 0.0, 0.0)   # posed, not keyed
    action = arm.animation_data.action
    new = model_object.create_body_model(model, template_obj=obj if from_template else None)
    rig = new.parent
    assert rig.animation_data is not None and rig.animation_data.action == action
    assert tuple(rig.pose.bones["shin_r"].rotation_euler) == pytest.approx((0.5, 0.0, 0.0))
    scene = bpy.context.scene
    for frame, angle in ((1, 0.0), (10, 0.9)):
        scene.frame_set(frame)
        assert tuple(rig.pose.bones["upper_arm_l"].rotation_euler) == pytest.approx((angle, 0.0, 0.2), abs=1e-6)
    scene.frame_set(1)
