"""Joints that follow the body shape, live: bone-location drivers (no Python, no handlers).

The rest pose stays the mean's (J_mean, built once). For a body with PC values b the joints are
J(b) = J_mean + Q b (bodymodel.core.joints). Let d_k(b) = head_k(b) - head_k(mean) (armature space),
B_k the bone's rest orientation, delta_k = B_k^T d_k its displacement in the bone's rest frame and
R_k the bone's own pose rotation. Blender's deform matrix of bone k, with the bone's location set to

    l_k = (I - R_k) delta_k(b)                                   (*)

is exactly the deform matrix of the same pose on a rest skeleton with joints J(b):
M_k(b) x = A_k (x - head_k(b)) + M_parent(b) head_k(b) (A_k the bone's armature-space rotation),
by induction from the root. So the Armature modifier deforms the shape-keyed mesh exactly as
linear-blend (or dual-quaternion) skinning with joints J(b), and orientations and rolls are the
rest bones', untouched.

Mechanism (all in the .blend, evaluated by the depsgraph in the viewport, playback, frame_set,
rendering and headless): (*) is exactly what Blender's Pivot constraint does in the bone's LOCAL
space with a relative offset: it turns the bone's local transform [R | l] about l + offset, giving
location l + (I - R) offset. So each pose bone gets Pivot constraints (first in its stack) whose
offsets are driven by SCRIPTED drivers ``c0*a0 + c1*a1 + ...`` over the PC shape-key values
(at most 8 terms per constraint so expressions stay short; pivots with offsets o1, o2 compose to
one with o1 + o2). The rotation R is the evaluated one (keyframes, drivers, earlier constraints),
read inside the constraint, so no driver reads its own bone. Every expression is one Blender's
simple-expression evaluator runs without Python: the rig works with auto-run of scripts disabled.
The user's own bone locations add on top (exact too). Bones are disconnected (rest unchanged).
Pose-bone scale is assumed 1 (the pivot uses the normalised rotation).
"""
from __future__ import annotations

import numpy as np

import bpy

from ..core import joints as core_joints
from . import meshdata

PREFIX = "bm_j."
CHUNK = 8


def _num(c: float) -> str:
    s = format(float(c), ".9g")
    if "e" in s or "E" in s:
        s = format(float(c), ".15f").rstrip("0").rstrip(".") or "0"
    return s


def _key_arrays(obj) -> tuple[np.ndarray, np.ndarray]:
    """(basis (k,3), offsets (t,k,3)) of the mesh, float64 of the stored float32 keys."""
    keys = obj.data.shape_keys
    basis = meshdata.get_shape_key(keys.key_blocks["Basis"]).astype(np.float64)
    offs = [meshdata.get_shape_key(kb).astype(np.float64) - basis for kb in meshdata.pc_keys(obj)]
    return basis, (np.stack(offs) if offs else np.zeros((0,) + basis.shape))


def _to_armature(obj, arm) -> np.ndarray:
    """4x4: the mesh's local coordinates -> the armature's."""
    return np.array(arm.matrix_world.inverted() @ obj.matrix_world, np.float64)


def regressor(obj, arm, model=None) -> core_joints.JointRegressor:
    """The joint regressor of arm's bones on obj (armature space). Uses the model file's regressor
    (vertex rings and weights) when it matches the rig, else builds one; Q is always recomputed
    from the stored shape keys, so it matches what Blender blends."""
    M = _to_armature(obj, arm)
    basis, offs = _key_arrays(obj)
    Vb = basis @ M[:3, :3].T + M[:3, 3]
    Off = offs @ M[:3, :3].T
    bones = list(arm.data.bones)
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    heads = np.array([tuple(b.head_local) for b in bones], np.float64)
    tails = np.array([tuple(b.tail_local) for b in bones], np.float64)
    parents = np.array([index[b.parent.name] if b.parent else -1 for b in bones], np.int64)
    reg = core_joints.from_extras(getattr(model, "extras", None)) if model is not None else None
    tol = 1e-4 * (float(np.ptp(Vb, axis=0).max()) or 1.0)
    if reg is not None and reg.bone_names == names and reg.indices.max() < len(Vb):
        Jh, Jt = reg.heads_tails(reg.regress(Vb))
        if np.abs(Jh - heads).max() > tol or np.abs(Jt - tails).max() > tol:
            reg = None
    else:
        reg = None
    if reg is None:
        reg = core_joints.build_regressor(Vb, Off, np.ones(len(Off)), names, heads, tails, parents)
    # exact on the rig as built: rows of the rest joints, Q from the keys as Blender stores them
    reg.mean = np.einsum("rk,rkc->rc", reg.weights, Vb[reg.indices])
    reg.mean[reg.rows[:, 0]] = heads
    reg.mean[reg.rows[:, 1]] = tails
    reg.Q = np.einsum("rk,jrkc->rcj", reg.weights, Off[:, reg.indices, :]) if len(Off) else \
        np.zeros((len(reg.mean), 3, 0))
    return reg


def store(arm, reg: core_joints.JointRegressor) -> None:
    """The regressor on the armature object (survives save/reload; read by the glTF export)."""
    arm["bodymodel_joint_bones"] = list(reg.bone_names)
    arm["bodymodel_joint_rows"] = reg.rows.ravel().tolist()
    arm["bodymodel_joint_indices"] = reg.indices.ravel().tolist()
    arm["bodymodel_joint_weights"] = reg.weights.ravel().tolist()
    arm["bodymodel_joint_shape"] = [int(s) for s in reg.Q.shape] + [int(reg.indices.shape[1])]
    arm["bodymodel_joint_mean"] = reg.mean.ravel().tolist()
    arm["bodymodel_joint_Q"] = reg.Q.ravel().tolist()
    arm["bodymodel_joint_parents"] = reg.parents.tolist()


def stored(arm) -> core_joints.JointRegressor | None:
    if "bodymodel_joint_Q" not in arm:
        return None
    J, _, t, K = (int(v) for v in arm["bodymodel_joint_shape"])
    return core_joints.JointRegressor(
        list(arm["bodymodel_joint_bones"]), np.array(arm["bodymodel_joint_parents"], np.int64),
        np.array(arm["bodymodel_joint_rows"], np.int64).reshape(-1, 2),
        np.array(arm["bodymodel_joint_indices"], np.int64).reshape(J, K),
        np.array(arm["bodymodel_joint_weights"], np.float64).reshape(J, K),
        np.array(arm["bodymodel_joint_mean"], np.float64).reshape(J, 3),
        np.array(arm["bodymodel_joint_Q"], np.float64).reshape(J, 3, t))


def disconnect_bones(arm) -> None:
    """use_connect off for every bone (rest unchanged): a connected bone ignores its location."""
    if not any(b.use_connect for b in arm.data.bones):
        return
    view_layer = bpy.context.view_layer
    prev = view_layer.objects.active
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    hidden = arm.hide_get()
    arm.hide_set(False)
    view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        for eb in arm.data.edit_bones:
            eb.use_connect = False
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = prev
        arm.hide_set(hidden)


def remove_drivers(arm) -> None:
    """Removes the constraints (and their drivers) install() added."""
    for pb in arm.pose.bones:
        for con in [c for c in pb.constraints if c.name.startswith(PREFIX)]:
            for c in range(3):
                try:
                    con.driver_remove("offset", c)
                except TypeError:
                    pass
            pb.constraints.remove(con)


def _single_prop(drv, name, id_type, idb, path):
    v = drv.variables.new()
    v.name = name
    v.type = "SINGLE_PROP"
    t = v.targets[0]
    t.id_type = id_type
    t.id = idb
    t.data_path = path
    return v


def install(obj, arm, model=None, reg: core_joints.JointRegressor | None = None) -> core_joints.JointRegressor:
    """Pivot constraints whose driven offsets make arm's effective joints J(b) of obj's PC keys."""
    if obj.data.shape_keys is None:
        raise ValueError(f"'{obj.name}' has no shape keys, so its joints cannot follow them")
    reg = reg or regressor(obj, arm, model)
    disconnect_bones(arm)
    remove_drivers(arm)
    keys = meshdata.pc_keys(obj)
    key_id = obj.data.shape_keys
    t = reg.Q.shape[2]
    for bi, bone in enumerate(arm.data.bones):
        B = np.array(bone.matrix_local, np.float64)[:3, :3]
        C = B.T @ reg.Q[reg.rows[bi, 0]]          # (3,t): delta_k per sigma, bone rest frame
        used = [j for j in range(t) if np.any(C[:, j] != 0.0)]
        if not used:
            continue
        pb = arm.pose.bones[bone.name]
        for ci in range(0, len(used), CHUNK):
            chunk = used[ci:ci + CHUNK]
            con = pb.constraints.new("PIVOT")
            con.name = f"{PREFIX}{ci // CHUNK}"
            con.owner_space = "LOCAL"
            con.use_relative_location = True
            con.rotation_range = "ALWAYS_ACTIVE"
            con.show_expanded = False
            # first in the stack: the user's own constraints act on the corrected transform
            n_ours = sum(1 for c in pb.constraints if c.name.startswith(PREFIX))
            pb.constraints.move(len(pb.constraints) - 1, n_ours - 1)
            for c in range(3):
                fc = con.driver_add("offset", c)
                drv = fc.driver
                drv.type = "SCRIPTED"
                parts = []
                for n, j in enumerate(chunk):
                    _single_prop(drv, f"a{n}", "KEY", key_id, f'key_blocks["{keys[j].name}"].value')
                    parts.append(f"{_num(C[c, j])}*a{n}")
                drv.expression = "+".join(parts).replace("+-", "-")
    store(arm, reg)
    return reg


def our_drivers(arm) -> list:
    ad = arm.animation_data
    return [] if ad is None else [fc for fc in ad.drivers if f'constraints["{PREFIX}' in fc.data_path]


def coefficients(obj) -> np.ndarray:
    return np.array([kb.value for kb in meshdata.pc_keys(obj)], np.float64)


def effective_joints(obj, arm, depsgraph=None) -> tuple[np.ndarray, np.ndarray]:
    """(heads (B,3), tails (B,3)) where the evaluated rig puts the joints of the current body and
    pose, in the armature's space: M_k(b) J_k(b) with M_k Blender's deform matrix of bone k."""
    reg = stored(arm)
    if reg is None:
        raise ValueError(f"'{arm.name}' has no joint regressor; run live_joints.install first")
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    ae = arm.evaluated_get(depsgraph)
    key = obj.data.shape_keys
    b = np.array([key.key_blocks[kb.name].value for kb in meshdata.pc_keys(obj)], np.float64)
    H, T = reg.heads_tails(reg.joints(b))
    outh, outt = np.empty_like(H), np.empty_like(T)
    for i, name in enumerate(reg.bone_names):
        pb = ae.pose.bones[name]
        D = np.array(pb.matrix, np.float64) @ np.linalg.inv(np.array(pb.bone.matrix_local, np.float64))
        outh[i] = D[:3, :3] @ H[i] + D[:3, 3]
        outt[i] = D[:3, :3] @ T[i] + D[:3, 3]
    return outh, outt
