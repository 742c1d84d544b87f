"""Joints that follow the body shape, live: a control rig at J(b) that drives a deform rig
(drivers and constraints, no Python, no handlers).

For a body with PC values b the joints are J(b) = J_mean + Q b (bodymodel.core.joints), linear in
b. The rig the artist sees (the "control rig", e.g. BodyModel.Rig) has its rest at J(b0), b0 the
shape the rest was last fitted to (fit_rest_to_shape; the mean at first). Let d_k(b) = head_k(b) -
head_k(b0) (armature space), B_k bone k's rest orientation, P_k its pose matrix (armature space)
and Rest_k(b) = [B_k | head_k(b)] the rest matrix of bone k on a skeleton with joints J(b).

Control rig. Each bone is translated in its local frame by B_k^T (d_k - d_parent(k)) (driven
Transformation constraints, location added, first in its stack). By induction from the root,
P_k is then the pose matrix of the same pose channels on a rest skeleton with joints J(b)
(orientations and rolls the rest's): with any pose the artist keys, every head Blender draws,
that IK targets and bone-parented props follow, sits at the posed J(b), in every frame, also
while the PC keys are keyframed or driven.

Deform rig ("<rig>.deform", hidden, a child of the control rig; the mesh's Armature modifier
points at it; one parentless bone per control bone with the same name, so the vertex groups hold).
Its bones rest at the identity, so Blender's deform matrix of bone k is its pose matrix, set to

    P_k Rest_k(b)^-1 = P_k [B_k^T | -B_k^T head_k(b)]

(a constant rotation channel B_k^T, a driven translation -B_k^T head_k(b), then Copy Transforms
from control bone k, "before original", pose space): exactly the deform matrix of the control
pose on a rest at J(b). So the mesh is linear-blend (or dual-quaternion) skinned with joints J(b)
for every b, hand-set or animated.

Drivers: SCRIPTED simple expressions ``c0*a0 + c1*a1 + ... + c`` over the PC shape-key values (at
most 8 terms per constraint, Blender's 256-character expressions; constraints whose locations add
compose), which Blender evaluates without Python: the rig works with auto-run of scripts disabled,
in playback, renders and blender -b. The offsets are mapped from a bone of the deform armature that
never moves (ORIGIN), the source a Transformation constraint needs. Bones are disconnected (rest
unchanged). The user's own bone locations add on top (exact too).

The artist's constraints go after ours, and IK works with them (tests/blender/test_rig_ik.py):
Blender's IK solver takes each chain bone's head from its constrained pose, so a chain (e.g.
lower_arm_l, 2 bones, an empty as target, a pole) starts at the posed J(b) and its end reaches the
target for hand-set, keyframed or driven PC keys; the deform rig copies the solved pose, so the
mesh is the reference's with the orientations the IK chose.

Tails. A bone's tail is its head plus its rest direction and length: for a rest fitted to the
current shape it is on the child's head (tail_gaps: ~1e-4 mm), but while the PC keys are animated
away from b0 a connected parent's drawn tail misses its child's head by |B_p^T (J_c(b) - J_p(b))
- (0, L_p, 0)| (up to ~90 mm at PC01 +-3 sigma on the test model, mostly along the bone; with other
PCs also sideways, a few degrees). The heads, the IK chain's start and the mesh stay exact; only
the drawing and the end an IK chain puts on its target (the tail, not the child's head) show it.
A driven Y scale would fix the length only, and any scale or turn of the control bones would be
inherited by their children, copied by the deform rig and exported, so the tails are left as is.

The rest follows the shape (issue 11). fit_rest_to_shape() moves the control rig's rest to J(b0)
for the current slider values b0 (heads and tails; each bone's roll value and every pose channel
and key kept) and re-installs the drivers relative to it, so for a hand-set shape the rest the
exporters read is the body's and every offset is zero. A depsgraph handler (register_handlers)
refits the rest whenever the PC sliders change and are not animated; b0 is stored on the
armature ("bodymodel_rest_coefficients").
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
        arm = control_rig(arm)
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


FLOOR_PROP = "bodymodel_floor_drops"   # on the root's data: per candidate and chunk, driven
FLOOR_SUM_PROP = "bodymodel_floor_candidates"   # on the root: per candidate its drop, driven


def install_floor_offset(obj, arm=None, *, spread: float = 3.0) -> tuple[np.ndarray, float]:
    """Feet on the floor: a driver on the root's delta_location Z (the armature's when there is
    one, so bones, props and exporters move with the mesh; else the mesh's) that lifts the body
    by low(0) - low(b), low(b) its exact lowest point at rest for the current PC values b: the
    minimum over the few vertices that can be lowest for shapes within +-spread
    (core.floor.lowest_candidates), each candidate's height a linear expression in the keys.

    Drivers (no Python, any number of PCs and candidates): per candidate and chunk of at most
    CHUNK PCs a simple expression, an element of the float array FLOOR_PROP on the root's data
    (low(0) - z_i(b), split); per candidate their SUM, an element of FLOOR_SUM_PROP on the root;
    the offset is the MAX of those. Returns (the
    candidate vertex indices, the largest miss of their min against the true lowest point on
    fresh sample shapes, scene units). The mesh's own coordinates (and so the keys) are untouched."""
    from ..core import floor
    root = arm if arm is not None else obj
    if obj.data.shape_keys is None:
        raise ValueError(f"'{obj.name}' has no shape keys, so there is no shape to keep on the floor")
    basis, offs = _key_arrays(obj)
    M = np.array(obj.matrix_world, np.float64)
    z0, Dz = basis @ M[2, :3] + M[2, 3], offs @ M[2, :3]
    cand, miss = floor.lowest_candidates(z0, Dz, spread)
    try:
        root.driver_remove("delta_location", 2)
    except TypeError:
        pass
    data = root.data
    keys = meshdata.pc_keys(obj)
    t = len(keys)
    low0 = float(z0.min())
    # per candidate: the PCs that move it (the rest of its expression is its constant)
    scale = float(np.ptp(z0)) or 1.0
    used = [[j for j in range(t) if abs(Dz[j, i]) * spread > 1e-9 * scale] for i in cand]
    chunks = [[u[c:c + CHUNK] for c in range(0, len(u), CHUNK)] or [[]] for u in used]
    root.delta_location[2] = 0.0
    for idb, prop in ((root, FLOOR_SUM_PROP), (data, FLOOR_PROP)):
        ad = idb.animation_data
        if ad is not None:
            for fc in [f for f in ad.drivers if f.data_path == f'["{prop}"]']:
                ad.drivers.remove(fc)
    n_el = sum(len(ch) for ch in chunks)
    data[FLOOR_PROP] = [0.0] * n_el
    root[FLOOR_SUM_PROP] = [0.0] * len(cand)
    kind = "ARMATURE" if root.type == "ARMATURE" else "MESH"
    el = 0
    for i, vi in enumerate(int(v) for v in cand):
        total = root.driver_add(f'["{FLOOR_SUM_PROP}"]', i).driver
        total.type = "SUM"
        for c, chunk in enumerate(chunks[i]):
            const = low0 - float(z0[vi]) if c == 0 else 0.0
            if chunk:
                d = data.driver_add(f'["{FLOOR_PROP}"]', el).driver
                d.type = "SCRIPTED"
                parts = []
                for n, j in enumerate(chunk):
                    _single_prop(d, f"a{n}", "KEY", obj.data.shape_keys, f'key_blocks["{keys[j].name}"].value')
                    parts.append(f"{_num(-float(Dz[j, vi]))}*a{n}")
                if const != 0.0:
                    parts.append(_num(const))
                d.expression = "+".join(parts).replace("+-", "-")
            else:
                data[FLOOR_PROP][el] = const
            _single_prop(total, f"e{c}", kind, data, f'["{FLOOR_PROP}"][{el}]')
            el += 1
    top = root.driver_add("delta_location", 2).driver
    top.type = "MAX"
    for i in range(len(cand)):
        _single_prop(top, f"d{i}", "OBJECT", root, f'["{FLOOR_SUM_PROP}"][{i}]')
    return cand, miss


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
    updates = list(depsgraph.updates) if depsgraph is not None else []
    # a deform rig left without its control rig is removed from a timer (no data removed inside
    # the depsgraph update)
    if may_have_deleted_objects(updates) and orphaned_deform_rigs() \
            and not bpy.app.timers.is_registered(_remove_orphans_timer):
        bpy.app.timers.register(_remove_orphans_timer, first_interval=0.05)
    keys = [u.id.original for u in updates if isinstance(u.id, bpy.types.Key)]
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
    if bpy.app.timers.is_registered(_remove_orphans_timer):
        bpy.app.timers.unregister(_remove_orphans_timer)


def remove_drivers(arm) -> None:
    """Removes the constraints (and their drivers) install() added to arm's bones."""
    for pb in arm.pose.bones:
        for con in [c for c in pb.constraints if c.name.startswith(PREFIX)]:
            _remove_constraint(pb, con)


def carry_artists_setup(src, dst) -> int:
    """What the artist added to the rig src, onto dst (a rig of the same bone names that
    replaces it, e.g. a rebuilt model's): each bone's own constraints (all but ours), appended
    after dst's in the same order with their settings, the objects parented to src (IK
    targets, poles, props; bone-parented ones keep their bone when dst has it), the pose (each
    bone's location, rotation and scale) and the pose keys (src's action; the bone names are
    the same, so its curves drive dst's bones). Constraint targets that were src become dst.
    Returns how many constraints were carried."""
    n = 0
    ad = src.animation_data
    if ad is not None and ad.action is not None:
        dst.animation_data_create().action = ad.action
    for pb in src.pose.bones:
        to = dst.pose.bones.get(pb.name)
        if to is None:
            continue
        to.rotation_mode = pb.rotation_mode
        for attr in ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale"):
            setattr(to, attr, getattr(pb, attr))
        for con in pb.constraints:
            if con.name.startswith(PREFIX):
                continue
            retarget(to.constraints.copy(con), src, dst)
            n += 1
    carry_children(src, dst)
    return n


def retarget(con, src, dst) -> None:
    """A constraint's targets (target, pole target, the Armature constraint's list) that are the
    rig src become the rig dst."""
    for attr in ("target", "pole_target"):
        if getattr(con, attr, None) == src:
            setattr(con, attr, dst)
    for tgt in getattr(con, "targets", ()):   # the Armature constraint's list
        if tgt.target == src:
            tgt.target = dst


def carry_children(src, dst, skip=()) -> int:
    """The objects parented to the rig src (IK targets, poles, props), re-parented to dst with the
    same parent inverse (so they keep their place relative to the rig); bone-parented ones keep
    their bone when dst has it. src's deform armature and the objects in skip stay. Returns how
    many moved."""
    moved = 0
    for child in list(src.children):
        if child.get(CONTROL_PROP) is not None or child in skip:
            continue   # src's own deform rig, or one the caller keeps
        M = child.matrix_parent_inverse.copy()
        kind, bone = child.parent_type, child.parent_bone
        child.parent = dst
        if kind == "BONE" and bone in dst.data.bones:
            child.parent_type, child.parent_bone = kind, bone
        child.matrix_parent_inverse = M
        moved += 1
    return moved


def _single_prop(drv, name, id_type, idb, path):
    v = drv.variables.new()
    v.name = name
    v.type = "SINGLE_PROP"
    t = v.targets[0]
    t.id_type = id_type
    t.id = idb
    t.data_path = path
    return v


DEFORM_SUFFIX = ".deform"
DEFORM_PROP = "bodymodel_deform_rig"     # on the control rig: its deform armature (an Object)
CONTROL_PROP = "bodymodel_control_rig"   # on the deform armature: its control rig
ORIGIN = "bm_origin"   # a bone of the deform armature that never moves: the offsets' source


def control_rig(arm):
    """The control rig (what the artist sees and poses) of arm: arm itself, or, when arm is a
    deform armature install() made, the rig it follows."""
    ctrl = arm.get(CONTROL_PROP) if arm is not None else None
    return ctrl if isinstance(ctrl, bpy.types.Object) and ctrl.type == "ARMATURE" else arm


def deform_rig(arm):
    """The deform armature of the control rig arm (None when it has none of its own)."""
    d = arm.get(DEFORM_PROP)
    if isinstance(d, bpy.types.Object) and d.type == "ARMATURE" and d.parent == arm \
            and d.get(CONTROL_PROP) == arm:
        return d
    return None


def remove_deform_rig(arm) -> None:
    d = deform_rig(arm)
    if d is not None:
        data = d.data
        bpy.data.objects.remove(d, do_unlink=True)
        if data.users == 0:
            bpy.data.armatures.remove(data)
    if DEFORM_PROP in arm:
        del arm[DEFORM_PROP]


def orphaned_deform_rigs(objects=None) -> list:
    """The deform armatures install() made whose control rig is gone: removed from the file, or
    deleted by the artist (bpy.ops.object.delete unlinks it from every scene; the deform rig's
    pointers keep it in bpy.data)."""
    out = []
    for d in (bpy.data.objects if objects is None else objects):
        if d.type != "ARMATURE" or CONTROL_PROP not in d:
            continue
        ctrl = d.get(CONTROL_PROP)
        if not isinstance(ctrl, bpy.types.Object) or not ctrl.users_scene:
            out.append(d)
    return out


def remove_orphaned_deform_rigs() -> int:
    """Removes the deform armatures whose control rig is gone (orphaned_deform_rigs), so none
    stays behind hidden in the scene, holding the body posed. The bodies they skinned keep their
    world placement: a body still parented to the deleted control rig is unparented, its Armature
    modifier loses its target (the body at rest, as with any deleted rig). Returns how many."""
    gone = orphaned_deform_rigs()
    for d in gone:
        ctrl = d.get(CONTROL_PROP)
        for o in bpy.data.objects:
            if o.type != "MESH":
                continue
            if isinstance(ctrl, bpy.types.Object) and o.parent == ctrl:
                M = o.matrix_world.copy()
                o.parent = None
                o.matrix_world = M
            for m in o.modifiers:
                if m.type == "ARMATURE" and m.object == d:
                    m.object = None
        data = d.data
        bpy.data.objects.remove(d, do_unlink=True)
        if data.users == 0:
            bpy.data.armatures.remove(data)
    return len(gone)


def may_have_deleted_objects(updates) -> bool:
    """Whether a depsgraph update (its .updates) can follow an object's deletion: deleting one
    updates the scene (Blender 3.4 to 5.x; no collection update comes)."""
    return any(isinstance(u.id, (bpy.types.Scene, bpy.types.Collection)) for u in updates)


def _remove_orphans_timer():
    remove_orphaned_deform_rigs()
    return None


def _ensure_deform_rig(obj, arm):
    """arm's deform armature: one parentless bone per control bone, same name, rest at the
    identity (head at the origin, along +Y, roll 0), and obj's Armature modifier pointing at it.
    Reused when its bones still match arm's; our constraints on it are cleared."""
    names = [b.name for b in arm.data.bones]
    d = deform_rig(arm)
    if d is not None and sorted(b.name for b in d.data.bones) != sorted(names + [ORIGIN]):
        remove_deform_rig(arm)
        d = None
    if d is None:
        data = bpy.data.armatures.new(arm.data.name + DEFORM_SUFFIX)
        d = bpy.data.objects.new(arm.name + DEFORM_SUFFIX, data)
        for coll in (arm.users_collection or [bpy.context.scene.collection]):
            coll.objects.link(d)
        d.parent = arm
        d.matrix_parent_inverse.identity()
        d.matrix_basis.identity()
        d[CONTROL_PROP] = arm
        arm[DEFORM_PROP] = d
        lengths = {b.name: max(b.length, 1e-6) for b in arm.data.bones}

        def edit(ebs):
            for n in names:
                e = ebs.new(n)
                e.head = (0.0, 0.0, 0.0)
                e.tail = (0.0, lengths[n], 0.0)
                e.roll = 0.0
                e.use_deform = True
            e = ebs.new(ORIGIN)
            e.tail = (0.0, min(lengths.values(), default=1.0), 0.0)
            e.use_deform = False
        _edit_rest(d, edit)
        d.hide_set(True)
        d.hide_select = True
        d.hide_render = True
    for pb in d.pose.bones:
        for con in [c for c in pb.constraints if not c.name.startswith(PREFIX)]:
            _remove_constraint(pb, con)
        pb.location = (0.0, 0.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)
        pb.rotation_mode = "QUATERNION"
    for mod in obj.modifiers:
        if mod.type == "ARMATURE" and mod.object in (arm, d):
            mod.object = d
    return d


def _remove_constraint(pb, con) -> None:
    for prop in ("offset", "to_min_x", "to_min_y", "to_min_z"):
        for c in ((0, 1, 2) if prop == "offset" else (-1,)):
            try:
                con.driver_remove(prop, c)
            except TypeError:
                pass
    pb.constraints.remove(con)


def _driven_offsets(pb, tag, C, const, keys, key_id, source) -> None:
    """Transformation constraints on pb (LOCAL space, location ADDED) that translate it by
    C b + const (C (3,t), const (3,), in the bone's local frame; b the PC key values): chunks of
    at most CHUNK PCs (Blender's 256-character expressions), each a SCRIPTED simple-expression
    driver per axis on to_min_x/y/z, mapped from the local X location of the deform armature's
    ORIGIN bone (always 0: nothing poses it)."""
    t = C.shape[1]
    used = [j for j in range(t) if np.any(C[:, j] != 0.0)]
    chunks = [used[i:i + CHUNK] for i in range(0, len(used), CHUNK)] or [[]]
    if not used and not np.any(const != 0.0):
        chunks = []
    if _update_offsets(pb, tag, C, const, chunks, keys):
        return   # the same drivers: only their coefficients changed (a refit of the rest)
    for con in [c for c in pb.constraints if c.name.startswith(PREFIX + tag)]:
        _remove_constraint(pb, con)
    for ci, chunk in enumerate(chunks):
        con = pb.constraints.new("TRANSFORM")
        con.name = f"{PREFIX}{tag}{ci}"
        con.show_expanded = False
        con.target = source
        con.subtarget = ORIGIN
        con.owner_space = "LOCAL"
        con.target_space = "LOCAL"
        con.map_from = "LOCATION"
        con.map_to = "LOCATION"
        con.map_to_x_from = con.map_to_y_from = con.map_to_z_from = "X"
        con.from_min_x, con.from_max_x = 0.0, 1.0
        con.mix_mode = "ADD"
        for c, axis in enumerate("xyz"):
            setattr(con, f"to_max_{axis}", 0.0)
            k0 = float(const[c]) if ci == 0 else 0.0
            terms = [j for j in chunk if C[c, j] != 0.0]
            if not terms:
                setattr(con, f"to_min_{axis}", k0)
                continue
            drv = con.driver_add(f"to_min_{axis}").driver
            drv.type = "SCRIPTED"
            parts = []
            for n, j in enumerate(terms):
                _single_prop(drv, f"a{n}", "KEY", key_id, f'key_blocks["{keys[j].name}"].value')
                parts.append(f"{_num(C[c, j])}*a{n}")
            if k0 != 0.0:
                parts.append(_num(k0))
            drv.expression = "+".join(parts).replace("+-", "-")


def _update_offsets(pb, tag, C, const, chunks, keys) -> bool:
    """Rewrites the expressions of pb's offset drivers for new coefficients when their layout
    (constraints, drivers and the keys each reads) is the one _driven_offsets would build;
    False (nothing changed) otherwise. A refit of the rest changes coefficients only, and
    rewriting a few hundred expressions is much cheaper than rebuilding the drivers."""
    ours = [c for c in pb.constraints if c.name.startswith(PREFIX + tag)]
    if [c.name for c in ours] != [f"{PREFIX}{tag}{ci}" for ci in range(len(chunks))]:
        return False
    ad = pb.id_data.animation_data
    plan = []
    for ci, (con, chunk) in enumerate(zip(ours, chunks)):
        for c, axis in enumerate("xyz"):
            terms = [j for j in chunk if C[c, j] != 0.0]
            fc = ad.drivers.find(con.path_from_id(f"to_min_{axis}")) if ad is not None else None
            if (fc is None) != (not terms):
                return False
            if fc is not None:
                paths = [v.targets[0].data_path for v in fc.driver.variables]
                if paths != [f'key_blocks["{keys[j].name}"].value' for j in terms]:
                    return False
            plan.append((con, axis, fc, terms, float(const[c]) if ci == 0 else 0.0, c))
    for con, axis, fc, terms, k0, c in plan:
        if fc is None:
            setattr(con, f"to_min_{axis}", k0)
            continue
        parts = [f"{_num(C[c, j])}*a{n}" for n, j in enumerate(terms)]
        if k0 != 0.0:
            parts.append(_num(k0))
        fc.driver.expression = "+".join(parts).replace("+-", "-")
    return True


def install(obj, arm, model=None, reg: core_joints.JointRegressor | None = None) -> core_joints.JointRegressor:
    """A control rig at J(b) that drives a deform rig, for obj's PC keys b (hand-set, keyframed
    or driven), as Rigify separates controls from deform bones:

    - arm (the control rig: what Blender draws, the artist poses and keys, props and IK targets
      follow, exporters read) keeps its rest at J(b0) and its bones' rolls; each bone gets, first
      in its stack, a driven translation in its local frame, B_k^T (d_k - d_parent) with
      d = J(b) - J(b0) (heads), so with the artist's pose every head sits at the posed J(b);
    - its deform armature (hidden, "<rig>.deform", a child of arm, the same bone names so the
      vertex groups hold; obj's Armature modifier points at it) has parentless bones at the
      identity rest; bone k's pose is the control bone's times Rest_k(b)^-1 = [B_k^T | -B_k^T
      head_k(b)] (its constant rotation, driven translation, then Copy Transforms "before
      original" in pose space), so its deform matrix is exactly the control bone's with a rest
      at J(b): linear-blend (or dual-quaternion) skinning with joints J(b), in every frame.
    Every driver is a simple expression (no Python): auto-run off, playback, renders and
    blender -b all evaluate it."""
    if obj.data.shape_keys is None:
        raise ValueError(f"'{obj.name}' has no shape keys, so its joints cannot follow them")
    arm = control_rig(arm)
    reg = reg or regressor(obj, arm, model)
    disconnect_bones(arm)
    deform = _ensure_deform_rig(obj, arm)
    for pb in arm.pose.bones:   # ours of another kind (the pivots of older files) go
        for con in [c for c in pb.constraints if c.name.startswith(PREFIX)
                    and not c.name.startswith(PREFIX + "c")]:
            _remove_constraint(pb, con)
    keys = meshdata.pc_keys(obj)
    key_id = obj.data.shape_keys
    t = reg.Q.shape[2]
    b0 = rest_coefficients(arm, t)
    bones = list(arm.data.bones)
    index = {b.name: i for i, b in enumerate(bones)}
    from mathutils import Matrix
    for bi, bone in enumerate(bones):
        B = np.array(bone.matrix_local, np.float64)[:3, :3]
        Qk = reg.Q[reg.rows[bi, 0]]
        Qp = reg.Q[reg.rows[index[bone.parent.name], 0]] if bone.parent else np.zeros_like(Qk)
        # the control bone: its head at J(b) relative to its (moved) parent, rest frame
        C = B.T @ (Qk - Qp)
        pb = arm.pose.bones[bone.name]
        _driven_offsets(pb, "c", C, -(C @ b0), keys, key_id, deform)
        ours = [c.name for c in pb.constraints if c.name.startswith(PREFIX)]
        for i, name in enumerate(ours):   # first in the stack: the user's act on the result
            at = [c.name for c in pb.constraints].index(name)
            if at != i:
                pb.constraints.move(at, i)
        # the deform bone: [B^T | -B^T head_k(b)], then the control bone's pose before it
        db = deform.pose.bones[bone.name]
        db.rotation_quaternion = Matrix(B.T.tolist()).to_quaternion()
        _driven_offsets(db, "d", -(B.T @ Qk), -(B.T @ reg.mean[reg.rows[bi, 0]]), keys, key_id,
                        deform)
        con = db.constraints.get(f"{PREFIX}copy")
        if con is not None and db.constraints[-1] != con:
            _remove_constraint(db, con)
            con = None
        if con is None:
            con = db.constraints.new("COPY_TRANSFORMS")
        con.name = f"{PREFIX}copy"
        con.target = arm
        con.subtarget = bone.name
        con.owner_space = con.target_space = "POSE"
        con.mix_mode = "BEFORE_FULL"
    store(arm, reg)
    return reg


def our_drivers(arm) -> list:
    """The drivers install() made, on the control rig arm and its deform armature."""
    out = []
    for a in (arm, deform_rig(arm)):
        ad = a.animation_data if a is not None else None
        if ad is not None:
            out += [fc for fc in ad.drivers if f'constraints["{PREFIX}' in fc.data_path]
    return out


def coefficients(obj) -> np.ndarray:
    return np.array([kb.value for kb in meshdata.pc_keys(obj)], np.float64)


def effective_joints(obj, arm, depsgraph=None) -> tuple[np.ndarray, np.ndarray]:
    """(heads (B,3), tails (B,3)) where the evaluated rig puts the joints of the current body and
    pose, in the armature's space: M_k(b) J_k(b) with M_k Blender's deform matrix of bone k (the
    deform armature's, when the rig has one)."""
    arm = control_rig(arm)
    reg = stored(arm)
    if reg is None:
        raise ValueError(f"'{arm.name}' has no joint regressor; run live_joints.install first")
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    ae = (deform_rig(arm) or arm).evaluated_get(depsgraph)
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


def tail_gaps(arm, depsgraph=None) -> tuple[list, np.ndarray]:
    """([(parent, child) names], (n,) distances): for each bone whose head is its parent's tail
    in the joint regressor (a connected pair of the layout), how far the parent's drawn tail is
    from the child's drawn head in the evaluated control rig (armature space). Zero for a rest
    fitted to the current shape (fit_rest_to_shape) with any rotation pose; with PC keys that
    move away from the rest's b0 the tails keep their rest direction and length, so the gap is
    the child's offset B_p^T (J_c(b) - J_p(b)) minus (0, L_p, 0)."""
    arm = control_rig(arm)
    reg = stored(arm)
    if reg is None:
        raise ValueError(f"'{arm.name}' has no joint regressor; run live_joints.install first")
    ae = arm.evaluated_get(depsgraph or bpy.context.evaluated_depsgraph_get())
    names = reg.bone_names
    pairs = [(names[p], n) for n, p, row in zip(names, reg.parents, reg.rows[:, 0])
             if p >= 0 and row == reg.rows[p, 1]]
    gaps = np.array([np.linalg.norm(np.array(ae.pose.bones[p].tail) - np.array(ae.pose.bones[c].head))
                     for p, c in pairs], np.float64)
    return pairs, gaps
