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

The rest follows the shape (issue 11). fit_rest_to_shape() moves the rest skeleton to J(b0) for
the current slider values b0 (heads and tails; each bone's roll value and every pose channel and
key kept) and re-installs the pivots relative to it: d_k(b) = head_k(b) - head_k(b0). So for the
shape the artist set, the bones Blender draws, that props parented to a bone follow and that
exporters read sit at the body's joints, and the deformation is exact for any b (animated PC
keys included: the pivots carry b - b0). A depsgraph handler (register_handlers) refits the rest
whenever the PC sliders change and are not animated; b0 is stored on the armature
("bodymodel_rest_coefficients").
"""
from __future__ import annotations

import numpy as np

import bpy

from ..core import joints as core_joints
from . import compat, meshdata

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
    Off = offs @ M[:3, :3].T
    b0 = rest_coefficients(arm, len(Off))
    # the body the rest skeleton was fitted to (the mean unless fit_rest_to_shape moved it)
    Vb = basis @ M[:3, :3].T + M[:3, 3] + (np.einsum("j,jkc->kc", b0, Off) if len(Off) else 0.0)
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
    reg.Q = np.einsum("rk,jrkc->rcj", reg.weights, Off[:, reg.indices, :]) if len(Off) else \
        np.zeros((len(reg.weights), 3, 0))
    rest = np.einsum("rk,rkc->rc", reg.weights, Vb[reg.indices])
    rest[reg.rows[:, 0]] = heads
    rest[reg.rows[:, 1]] = tails
    reg.mean = rest - (reg.Q @ b0 if len(Off) else 0.0)   # J(0): the joints of the mean
    return reg


REST_PROP = "bodymodel_rest_coefficients"


def rest_coefficients(arm, t: int | None = None) -> np.ndarray:
    """b0: the PC values the rest skeleton sits at (zeros: the mean's joints)."""
    b0 = np.array(arm.get(REST_PROP, []), np.float64).reshape(-1)
    if t is None:
        return b0
    out = np.zeros(t)
    out[:min(t, len(b0))] = b0[:t]
    return out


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


def _edit_rest(arm, edit) -> None:
    """Calls edit(arm.data.edit_bones) in the armature's edit mode, then restores the active
    object and the mode the user was in (object or pose)."""
    view_layer = bpy.context.view_layer
    prev = view_layer.objects.active
    prev_mode = prev.mode if prev is not None else "OBJECT"
    if prev is not None and prev_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    hidden = arm.hide_get()
    arm.hide_set(False)
    view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        edit(arm.data.edit_bones)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        arm.hide_set(hidden)
        view_layer.objects.active = prev
        if prev is not None and prev_mode in ("POSE", "SCULPT", "WEIGHT_PAINT", "VERTEX_PAINT",
                                              "TEXTURE_PAINT"):
            try:
                bpy.ops.object.mode_set(mode=prev_mode)
            except RuntimeError:
                pass


def disconnect_bones(arm) -> None:
    """use_connect off for every bone (rest unchanged): a connected bone ignores its location."""
    if not any(b.use_connect for b in arm.data.bones):
        return

    def edit(ebs):
        for eb in ebs:
            eb.use_connect = False
    _edit_rest(arm, edit)


def fit_rest_to_shape(obj, arm, b=None, *, tol: float = 1e-6) -> bool:
    """Moves arm's rest skeleton to the joints J(b) of obj's body (b: the PC values, default the
    current slider values) and re-installs the pivots relative to it. Each bone keeps its roll
    value, parent and name; pose channels, keys and constraints of the user are untouched.
    Returns False when the rest already sits at b (nothing done)."""
    reg = stored(arm)
    if reg is None:
        raise ValueError(f"'{arm.name}' has no joint regressor; run live_joints.install first")
    t = reg.Q.shape[2]
    b = coefficients(obj) if b is None else np.asarray(b, np.float64).reshape(-1)
    bb = np.zeros(t)
    bb[:min(t, len(b))] = b[:t]
    if np.abs(bb - rest_coefficients(arm, t)).max(initial=0.0) <= tol:
        return False
    H, T = reg.heads_tails(reg.joints(bb))
    index = {n: i for i, n in enumerate(reg.bone_names)}

    def edit(ebs):
        for eb in ebs:
            i = index.get(eb.name)
            if i is None:
                continue
            roll = eb.roll
            eb.use_connect = False
            eb.head = tuple(H[i])
            eb.tail = tuple(T[i])
            eb.roll = roll
    _edit_rest(arm, edit)
    arm[REST_PROP] = bb.tolist()
    install(obj, arm, reg=reg)
    return True


def follows_shape(obj, arm) -> bool:
    """Whether the rest may follow obj's sliders now: a live rig whose PC values are set by
    hand (neither keyframed nor driven: while they are animated the pivots keep the deformation
    exact and the rest stays where it was last fitted)."""
    if stored(arm) is None or not arm.get("bodymodel_follow_shape", True):
        return False
    key = obj.data.shape_keys
    ad = key.animation_data if key is not None else None
    if ad is not None:
        names = {kb.name for kb in meshdata.pc_keys(obj)}
        fcs = list(ad.drivers) + compat.animation_fcurves(key)
        for fc in fcs:
            if any(f'key_blocks["{n}"]' in fc.data_path for n in names):
                return False
    return True


def model_rigs(objects=None) -> list:
    """(body, armature) pairs of the live rigs among objects (default: all objects)."""
    out = []
    for o in (bpy.data.objects if objects is None else objects):
        if o.type != "MESH" or o.data.shape_keys is None:
            continue
        arm = next((m.object for m in o.modifiers if m.type == "ARMATURE" and m.object is not None), None)
        if arm is not None and "bodymodel_joint_Q" in arm:
            out.append((o, arm))
    return out


def pending_refits(keys=None) -> list:
    """(body, armature) pairs whose sliders moved away from the rest's b0 and may follow."""
    objs = None
    if keys is not None:
        meshes = {k.user for k in keys}
        objs = [o for o in bpy.data.objects if o.type == "MESH" and o.data in meshes]
    out = []
    for o, arm in model_rigs(objs):
        reg_t = int(arm["bodymodel_joint_shape"][2])
        b = coefficients(o)
        if np.abs(b[:reg_t] - rest_coefficients(arm, reg_t)[:len(b)]).max(initial=0.0) > 1e-6 \
                and follows_shape(o, arm):
            out.append((o, arm))
    return out


FLOOR_PROP = "bodymodel_floor_coefficients"


def install_floor_offset(obj, arm=None, *, spread: float = 3.0) -> tuple[np.ndarray, float]:
    """Feet on the floor: a driver on the root's delta_location Z (the armature's when there is
    one, so bones, props and exporters move with the mesh; else the mesh's) of -c . b, c the
    linear fit of the lowest point's world height over shapes within +-spread (core.floor).
    Returns (c, the fit's spread of the corrected lowest point over its sample shapes, in scene
    units). The mesh's own coordinates (and so the keys) are untouched."""
    from ..core import floor
    root = arm if arm is not None else obj
    if obj.data.shape_keys is None:
        raise ValueError(f"'{obj.name}' has no shape keys, so there is no shape to keep on the floor")
    basis, offs = _key_arrays(obj)
    M = np.array(obj.matrix_world, np.float64)
    c, fit_spread = floor.floor_fit(basis @ M[2, :3] + M[2, 3], offs @ M[2, :3], spread)
    try:
        root.driver_remove("delta_location", 2)
    except TypeError:
        pass
    root[FLOOR_PROP] = c.tolist()
    keys = meshdata.pc_keys(obj)
    scale = float(np.ptp(basis @ M[:3, :3].T, axis=0).max()) or 1.0
    order = [j for j in np.argsort(-np.abs(c)) if abs(c[j]) * spread > 1e-6 * scale]
    if not order:
        root.delta_location[2] = 0.0
        return c, fit_spread
    drv = root.driver_add("delta_location", 2).driver
    drv.type = "SCRIPTED"
    parts, expr = [], "0"
    for n, j in enumerate(order):
        term = f"{_num(-float(c[j]))}*a{n}"
        cand = "+".join(parts + [term]).replace("+-", "-")
        if len(cand) > 250:   # Blender's 256-character expressions: the smallest terms go
            break
        _single_prop(drv, f"a{n}", "KEY", obj.data.shape_keys, f'key_blocks["{keys[j].name}"].value')
        parts.append(term)
        expr = cand
    drv.expression = expr
    return c, fit_spread


def lowest_point(obj, depsgraph=None) -> float:
    """World height of obj's lowest evaluated vertex (shape, pose, root offset all applied)."""
    dg = depsgraph or bpy.context.evaluated_depsgraph_get()
    co = meshdata.evaluated_vertices(obj, dg)
    M = np.array(obj.evaluated_get(dg).matrix_world, np.float64)
    return float((co @ M[2, :3] + M[2, 3]).min())


_pending: set = set()


def _refit_pending():
    """Timer: refits the rigs the handler noted (outside the depsgraph update, where mode
    switches are safe); skipped while anything is in edit mode."""
    ctx = bpy.context
    if ctx.object is not None and ctx.object.mode == "EDIT":
        return 0.5
    names = list(_pending)
    _pending.clear()
    for obj_name, arm_name in names:
        o, a = bpy.data.objects.get(obj_name), bpy.data.objects.get(arm_name)
        if o is not None and a is not None and follows_shape(o, a):
            try:
                fit_rest_to_shape(o, a)
            except (RuntimeError, ValueError) as e:
                print(f"bodymodel: could not move the rest of '{a.name}' to the shape: {e}")
    return None


@bpy.app.handlers.persistent
def _on_depsgraph_update(scene, depsgraph=None):
    if bpy.app.background:
        # no event loop to run the timer (blender -b, bpy as a module): scripts call
        # fit_rest_to_shape themselves, and a timer left registered can hang bpy at exit
        return
    screen = getattr(bpy.context, "screen", None)
    if screen is not None and screen.is_animation_playing:
        return
    keys = [u.id.original for u in (depsgraph.updates if depsgraph is not None else [])
            if isinstance(u.id, bpy.types.Key)]
    if not keys:
        return
    for o, a in pending_refits(keys):
        _pending.add((o.name, a.name))
    if _pending and not bpy.app.timers.is_registered(_refit_pending):
        bpy.app.timers.register(_refit_pending, first_interval=0.05)


def register_handlers() -> None:
    if _on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(_on_depsgraph_update)


def unregister_handlers() -> None:
    if _on_depsgraph_update in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(_on_depsgraph_update)
    if bpy.app.timers.is_registered(_refit_pending):
        bpy.app.timers.unregister(_refit_pending)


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
    b0 = rest_coefficients(arm, t)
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
                const = -float(C[c, chunk] @ b0[chunk])   # d(b) = Q (b - b0): rest at J(b0)
                if const != 0.0:
                    parts.append(_num(const))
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
