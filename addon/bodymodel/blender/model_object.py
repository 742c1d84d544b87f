"""BodyModel: the model as a mesh with PC shape keys on a rigged humanoid.

create_body_model(model, ...) takes a bodymodel.core.model_file.BodyModelData (or anything with
mean (k,3), components (t,k,3), variances (t,), explained_ratio (t,), faces (m,3),
landmark_names, template_landmarks (n,3), metadata) and builds:
- object "BodyModel": the mean mesh, key "Basis" = mean, keys PC01..PCnn where key j holds
  mean + sigma_j * p_j (sigma_j = sqrt(variance_j)), computed in float64 and stored as float32;
  slider -3..+3 so a value reads in standard deviations;
- an armature "BodyModel.Rig" (the rigged template's, carried over, or a humanoid placed from the
  landmarks and skinned with bodymodel.core.skinning), an Armature modifier, vertex groups; with
  live joints the rig is a control rig and the modifier deforms by its hidden deform armature
  "BodyModel.Rig.deform" (bodymodel.blender.live_joints).
"""
from __future__ import annotations

import math

import bpy
import numpy as np

from ..core import joints as core_joints
from ..core import rig_layout, skinning
from ..core.surface_points import SurfacePoints, closest_surface_points
from . import compat, live_joints, meshdata

MODEL_NAME = "BodyModel"
RIG_SUFFIX = ".Rig"
SLIDER_RANGE = 3.0
RIG_BLEND = 0.08  # skin-weight blend width, a fraction of the body's extent (core.skinning)
RIG_MAX_INFLUENCES = 4  # bones per vertex: what a glTF skin (and most engines) holds


def key_name(j: int, t: int) -> str:
    return f"PC{j + 1:0{max(2, len(str(t)))}d}"


def key_positions(mean, components, variances, j: int) -> np.ndarray:
    """(k,3) float32: mean + sigma_j * p_j, exactly what key j stores."""
    sigma = math.sqrt(max(float(variances[j]), 0.0))
    return (np.asarray(mean, np.float64) + sigma * np.asarray(components[j], np.float64)).astype(np.float32)


def _check_model(model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    mean = np.asarray(model.mean, np.float64)
    comps = np.asarray(model.components, np.float64)
    var = np.asarray(model.variances, np.float64).reshape(-1)
    faces = np.asarray(model.faces, np.int32)
    if mean.ndim != 2 or mean.shape[1] != 3:
        raise ValueError(f"the model's mean must be (k,3), got {mean.shape}")
    if comps.ndim != 3 or comps.shape[1:] != mean.shape:
        raise ValueError(f"the model's components must be (t,{mean.shape[0]},3), got {comps.shape}")
    if var.shape[0] != comps.shape[0]:
        raise ValueError(f"the model has {comps.shape[0]} components but {var.shape[0]} variances")
    return mean, comps, var, faces


def _find_armature(obj):
    """obj's rig: the control rig when its Armature modifier points at a live-joints deform rig."""
    for mod in obj.modifiers:
        if mod.type == "ARMATURE" and mod.object is not None:
            return live_joints.control_rig(mod.object)
    if obj.parent is not None and obj.parent.type == "ARMATURE":
        return obj.parent
    return None


def is_rigged(obj) -> bool:
    return obj is not None and obj.type == "MESH" and _find_armature(obj) is not None \
        and len(obj.vertex_groups) > 0


def _same_topology(me, faces: np.ndarray, n_vertices: int) -> bool:
    if len(me.vertices) != n_vertices:
        return False
    try:
        F = meshdata.get_triangles(me)
    except Exception:
        return False
    return F.shape == faces.shape and np.array_equal(F, faces)


def _remove_existing(name: str, keep=None):
    """Removes the BodyModel `name` (or keeps it renamed when it is the template `keep`). Its rig
    is not removed but handed back, renamed, without its deform rig, so the artist's constraints
    and the objects parented to it can move to the new rig (live_joints.carry_artists_setup); the
    caller removes it."""
    old = bpy.data.objects.get(name)
    if old is None:
        return None
    if keep is not None and old == keep:
        # the template is an earlier BodyModel: keep it (renamed), it gives the rig and weights
        keep.name = name + ".template"
        arm = _find_armature(keep)
        if arm is not None and arm.name == name + RIG_SUFFIX:
            arm.name = keep.name + RIG_SUFFIX
            deform = live_joints.deform_rig(arm)
            if deform is not None:   # the new rig's deform armature takes the plain name
                deform.name = arm.name + live_joints.DEFORM_SUFFIX
        return None
    arm = _find_armature(old) if old.type == "MESH" else None
    for child in list(old.children):
        bpy.data.objects.remove(child, do_unlink=True)
    bpy.data.objects.remove(old, do_unlink=True)
    if arm is not None and arm.name == name + RIG_SUFFIX:
        live_joints.remove_deform_rig(arm)
        arm.name = name + RIG_SUFFIX + ".replaced"   # the new rig takes the plain name
        return arm
    return None


def create_body_model(model, *, name: str = MODEL_NAME, template_obj=None, collection=None,
                      matrix_world=None, rig: bool = True, weights: str = "core",
                      live_joints_enabled: bool = True, feet_on_floor: bool = True):
    """Builds (replacing an older one) the BodyModel object; returns it.

    template_obj: a mesh of the same topology; when rigged, its rig and weights carry over and
    its transform is used. weights: "core" (bodymodel.core.skinning) or "auto" (Blender's
    automatic weights, falling back to "core" when bone heat fails). live_joints_enabled: the
    rig's joints follow the PC keys (bodymodel.blender.live_joints; drivers, no Python).
    feet_on_floor: a driven root offset keeps the lowest point at the mean's height for any
    shape (live_joints.install_floor_offset). A BodyModel this one replaces hands its rig's
    additions by the artist (bone constraints such as IK, objects parented to the rig) to the
    new rig (live_joints.carry_artists_setup).
    """
    arrays = _check_model(model)   # before anything is removed
    replaced = _remove_existing(name, keep=template_obj)
    try:
        obj = _new_body_model(model, arrays, name, template_obj, collection, matrix_world, rig, weights,
                              live_joints_enabled, feet_on_floor)
        arm = _find_armature(obj)
        if replaced is not None and arm is not None:
            # a rebuild keeps what the artist added to the rig it replaces (IK, targets, props)
            live_joints.carry_artists_setup(replaced, arm)
    finally:
        if replaced is not None:
            bpy.data.objects.remove(replaced, do_unlink=True)
    return obj


def _new_body_model(model, arrays, name, template_obj, collection, matrix_world, rig, weights,
                    live_joints_enabled, feet_on_floor):
    mean, comps, var, faces = arrays
    k, t = mean.shape[0], comps.shape[0]
    live_joints.remove_orphaned_deform_rigs()  # one an artist's deleted control rig left behind
    collection = collection or bpy.context.scene.collection
    carry = template_obj is not None and is_rigged(template_obj) and \
        _same_topology(template_obj.data, faces, k)

    from ..core.subdivision import model_cage
    cage = model_cage(model)  # a cage model: the keys live on the quad cage, shown through Subsurf
    if cage is not None:
        me = meshdata.new_polygon_mesh(name, mean, cage[0].face_vertices, cage[0].face_counts)
    else:
        me = meshdata.new_mesh(name, mean, faces)
    meshdata.set_smooth(me)
    obj = meshdata.new_object(name, me, collection)
    if carry:
        copy_vertex_groups(template_obj, obj)
        copy_uvs_and_materials(template_obj.data, me)
    if matrix_world is not None:
        obj.matrix_world = matrix_world
    elif template_obj is not None:
        obj.matrix_world = template_obj.matrix_world.copy()

    obj.bodymodel.role = "MODEL"
    basis = obj.shape_key_add(name="Basis", from_mix=False)
    basis.data.foreach_set("co", mean.astype(np.float32).ravel())
    comps_pg = obj.bodymodel.components
    comps_pg.clear()
    expl = np.asarray(getattr(model, "explained_ratio", np.zeros(t)), np.float64).reshape(-1)
    for j in range(t):
        kn = key_name(j, t)
        kb = obj.shape_key_add(name=kn, from_mix=False)
        kb.data.foreach_set("co", key_positions(mean, comps, var, j).ravel())
        kb.slider_min = -SLIDER_RANGE
        kb.slider_max = SLIDER_RANGE
        kb.value = 0.0
        c = comps_pg.add()
        c.name = kn
        c.variance = float(var[j])
        c.sigma = math.sqrt(max(float(var[j]), 0.0))
        c.explained = float(expl[j]) if j < len(expl) else 0.0
    obj.bodymodel.total_variance = float(getattr(model, "total_variance", 0.0) or
                                         (model.metadata.get("total_variance", 0.0)
                                          if isinstance(getattr(model, "metadata", None), dict) else 0.0))
    names = list(getattr(model, "landmark_names", []) or [])
    obj["bodymodel_landmark_names"] = names
    tl = np.asarray(getattr(model, "template_landmarks", np.zeros((0, 3))), np.float64).reshape(-1, 3)
    if len(tl) == len(names):
        from .landmark_data import set_landmark
        for n, p in zip(names, tl):
            set_landmark(obj, n, p, sync=False)  # kept for saving the model back to .npz
    me.update()

    if rig:
        if carry:
            _carry_rig(obj, template_obj)
        else:
            tv = None
            if template_obj is not None and len(template_obj.data.vertices) == k:
                tv = meshdata.get_vertices(template_obj.data)
            landmarks = model_landmarks_on_mean(model, mean, faces, tv)
            build_rig(obj, landmarks, weights=weights)
        if live_joints_enabled and t > 0:
            arm = _find_armature(obj)
            if arm is not None:
                live_joints.install(obj, arm, model)
    if feet_on_floor and t > 0:
        live_joints.install_floor_offset(obj, _find_armature(obj) if rig else None)
    if cage is not None:
        add_subdivision_modifier(obj, cage[2])
    return obj


def add_subdivision_modifier(obj, settings: dict):
    """Subdivision Surface last in the stack (shape keys -> armature -> subsurf), with the settings
    the native refinement used (bodymodel.core.subdivision.model_cage), so what Blender shows is
    what was fitted to the scans."""
    mod = obj.modifiers.new("Subdivision", "SUBSURF")
    for key in ("subdivision_type", "levels", "render_levels", "use_limit_surface",
                "boundary_smooth", "use_creases"):
        if key in settings and hasattr(mod, key):
            setattr(mod, key, settings[key])
    return mod


def model_landmarks_on_mean(model, mean, faces, template_vertices=None) -> dict[str, np.ndarray]:
    """The template landmarks carried onto the mean shape (same surface coordinates)."""
    names = list(getattr(model, "landmark_names", []) or [])
    P = np.asarray(getattr(model, "template_landmarks", np.zeros((0, 3))), np.float64).reshape(-1, 3)
    if not names or len(names) != len(P):
        raise ValueError("the model has no template landmarks, so the rig cannot be placed; "
                         "give a rigged template or a model with landmarks")
    meta = getattr(model, "metadata", {}) or {}
    extras = getattr(model, "extras", {}) or {}
    lv = extras.get("landmark_vertices")
    if lv is not None and len(lv) == len(names):
        idx = np.asarray(lv, np.int64)
        if idx.min() >= 0 and idx.max() < len(mean):
            return {n: mean[idx[i]].copy() for i, n in enumerate(names)}
    if "landmark_faces" in extras and "landmark_barycentric" in extras:
        where = SurfacePoints(extras["landmark_faces"], extras["landmark_barycentric"])
    else:
        # The template landmarks sit on the template surface; the mean lies near it. Embed them in
        # the nearest template-topology face of the mean and read them back from the mean.
        on = mean if template_vertices is None else template_vertices
        where, _ = closest_surface_points(P, on, faces)
    Q = where.positions(mean, faces)
    return {n: Q[i] for i, n in enumerate(names)}


def copy_vertex_groups(src, dst) -> None:
    """Vertex groups and weights of src onto dst (same vertex order)."""
    names = [vg.name for vg in src.vertex_groups]
    per_group: dict[int, dict[float, list[int]]] = {}
    for v in src.data.vertices:
        for g in v.groups:
            if g.weight > 0:
                per_group.setdefault(g.group, {}).setdefault(round(g.weight, 6), []).append(v.index)
    for gi, name in enumerate(names):
        vg = dst.vertex_groups.get(name) or dst.vertex_groups.new(name=name)
        for w, idx in per_group.get(gi, {}).items():
            vg.add(idx, w, "REPLACE")


def copy_uvs_and_materials(src_me, dst_me) -> None:
    """Materials always; UV maps when src is all triangles in the same order (loops match)."""
    for mat in src_me.materials:
        dst_me.materials.append(mat)
    if len(src_me.loops) != len(dst_me.loops):
        return
    for uv in src_me.uv_layers:
        data = np.empty(len(src_me.loops) * 2, np.float32)
        uv.data.foreach_get("uv", data)
        new = dst_me.uv_layers.new(name=uv.name)
        new.data.foreach_set("uv", data)


def _carry_rig(obj, template_obj) -> None:
    src_arm = _find_armature(template_obj)
    arm = src_arm.copy()
    arm.data = src_arm.data.copy()
    arm.name = obj.name + RIG_SUFFIX
    ad = src_arm.animation_data
    pose_keys = ad.action if ad is not None else None
    arm.animation_data_clear()
    live_joints.remove_drivers(arm)   # a BodyModel template's: they drove the template's rig
    if pose_keys is not None:   # the artist's pose keys stay (the drivers were the template's)
        arm.animation_data_create().action = pose_keys
    arm.pop(live_joints.DEFORM_PROP, None)
    for pb in arm.pose.bones:   # a constraint aimed at the template's rig aims at the copy
        for con in pb.constraints:
            live_joints.retarget(con, src_arm, arm)
    for coll in obj.users_collection:
        coll.objects.link(arm)
    if template_obj.bodymodel.role == "MODEL":
        # a rebuild from the old BodyModel: the artist's IK targets, poles and props parented to its
        # rig go with the new body (the kept template's rig is only the template's)
        live_joints.carry_children(src_arm, arm, skip={template_obj})
    arm.bodymodel.role = "RIG"
    src_mod = next(m for m in template_obj.modifiers if m.type == "ARMATURE") \
        if any(m.type == "ARMATURE" for m in template_obj.modifiers) else None
    _attach(obj, arm, preserve_volume=bool(src_mod and src_mod.use_deform_preserve_volume))


def _attach(obj, arm, preserve_volume: bool = True) -> None:
    mw = obj.matrix_world.copy()
    mod = obj.modifiers.new(name="Armature", type="ARMATURE")
    mod.object = arm
    mod.use_vertex_groups = True
    mod.use_deform_preserve_volume = preserve_volume
    obj.parent = arm
    # identity parent inverse: the mesh's local transform is relative to the rig (identity when
    # both stand in the same place), so copies re-parented to a copied rig stay put
    obj.matrix_parent_inverse.identity()
    obj.matrix_basis = arm.matrix_world.inverted() @ mw


def build_rig(obj, landmarks, *, weights: str = "core"):
    """A humanoid armature placed from landmarks (object-local), every joint inside obj's body
    (core joints.joints_inside: the same bones as the model's joint regressor), skinned onto obj."""
    bones = core_joints.joints_inside(rig_layout.joints_from_landmarks(landmarks),
                                      meshdata.get_vertices(obj.data), meshdata.get_triangles(obj.data))
    arm_data = bpy.data.armatures.new(obj.name + RIG_SUFFIX)
    arm = bpy.data.objects.new(obj.name + RIG_SUFFIX, arm_data)
    for coll in obj.users_collection:
        coll.objects.link(arm)
    arm.matrix_world = obj.matrix_world.copy()
    arm.bodymodel.role = "RIG"
    arm.show_in_front = True
    _edit_bones(arm, bones)
    compat.assign_bones_to_collection(arm_data, "Deform", [b.name for b in bones])
    done = False
    if weights == "auto":
        done = _automatic_weights(obj, arm)
    if not done:
        V = meshdata.get_vertices(obj.data)
        F = meshdata.get_triangles(obj.data)
        heads = np.array([b.head for b in bones])
        tails = np.array([b.tail for b in bones])
        order = {b.name: i for i, b in enumerate(bones)}
        parents = [order[b.parent] if b.parent else -1 for b in bones]
        # one-sided, wider blends: a raised arm or thigh leaves the torso in place (issue 11)
        W = skinning.bone_weights(V, F, heads, tails, blend=RIG_BLEND, max_iterations=400,
                                  parents=parents, max_influences=RIG_MAX_INFLUENCES)
        set_vertex_group_weights(obj, [b.name for b in bones], W)
        _attach(obj, arm)
    return arm


def _edit_bones(arm, bones) -> None:
    view_layer = bpy.context.view_layer
    prev_active = view_layer.objects.active
    prev_mode = bpy.context.object.mode if bpy.context.object else "OBJECT"
    if prev_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        eb = arm.data.edit_bones
        for b in bones:
            e = eb.new(b.name)
            e.head = tuple(b.head)
            e.tail = tuple(b.tail)
            e.use_deform = True
        for b in bones:
            if b.parent:
                e = eb[b.name]
                e.parent = eb[b.parent]
                e.use_connect = bool(b.connected) and \
                    np.allclose(np.array(eb[b.parent].tail), np.array(e.head))
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = prev_active


def set_vertex_group_weights(obj, names, W, quantum: float = 1.0 / 1000.0) -> None:
    """Writes W (n,B) into vertex groups `names` (few vg.add calls: weights quantised)."""
    W = np.asarray(W, np.float64)
    for b, name in enumerate(names):
        vg = obj.vertex_groups.get(name) or obj.vertex_groups.new(name=name)
        col = W[:, b]
        nz = np.flatnonzero(col > 0)
        if len(nz) == 0:
            continue
        q = np.maximum(np.round(col[nz] / quantum).astype(np.int64), 1)
        order = np.argsort(q, kind="stable")
        qs, idx = q[order], nz[order]
        cuts = np.flatnonzero(np.diff(qs)) + 1
        for grp_q, grp in zip(np.split(qs, cuts), np.split(idx, cuts)):
            vg.add(grp.tolist(), float(min(grp_q[0] * quantum, 1.0)), "REPLACE")


def _automatic_weights(obj, arm) -> bool:
    """Blender's bone-heat weights (parent_set ARMATURE_AUTO); False when it fails."""
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    arm.select_set(True)
    view_layer.objects.active = arm
    mw = obj.matrix_world.copy()
    try:
        bpy.ops.object.parent_set(type="ARMATURE_AUTO")
    except RuntimeError:
        return False
    obj.matrix_parent_inverse.identity()  # as _attach: local transform relative to the rig
    obj.matrix_basis = arm.matrix_world.inverted() @ mw
    groups = {vg.index for vg in obj.vertex_groups}
    if not groups:
        return False
    # bone heat can leave vertices unweighted: count them
    unweighted = sum(1 for v in obj.data.vertices if not any(g.weight > 0 for g in v.groups))
    if unweighted > 0.01 * len(obj.data.vertices):
        for mod in [m for m in obj.modifiers if m.type == "ARMATURE"]:
            obj.modifiers.remove(mod)
        obj.vertex_groups.clear()
        obj.parent = None
        obj.matrix_world = mw
        return False
    return True


# ---------------------------------------------------------------------------- model use

model_keys = meshdata.pc_keys  # the PC01…PCnn keys of a BodyModel


def set_coefficients(obj, values) -> None:
    for kb, v in zip(model_keys(obj), values):
        kb.value = float(np.clip(v, kb.slider_min, kb.slider_max))


def random_body(obj, spread: float = 1.0, seed: int | None = None) -> np.ndarray:
    keys = model_keys(obj)
    rng = np.random.default_rng(seed)
    b = np.clip(rng.standard_normal(len(keys)) * spread, -SLIDER_RANGE, SLIDER_RANGE)
    set_coefficients(obj, b)
    return b


def reset_body(obj) -> None:
    set_coefficients(obj, np.zeros(len(model_keys(obj))))


def model_from_object(obj):
    """BodyModelData read back from a BodyModel object (float32 precision of the keys)."""
    from ..core.model_file import BodyModelData
    keys = obj.data.shape_keys
    if keys is None or "Basis" not in keys.key_blocks:
        raise ValueError(f"'{obj.name}' has no Basis shape key, so it is not a body model")
    mean = meshdata.get_shape_key(keys.key_blocks["Basis"]).astype(np.float64)
    comps, var, expl = [], [], []
    for c in obj.bodymodel.components:
        kb = keys.key_blocks.get(c.name)
        if kb is None or c.sigma <= 0:
            continue
        comps.append((meshdata.get_shape_key(kb).astype(np.float64) - mean) / c.sigma)
        var.append(c.variance)
        expl.append(c.explained)
    if not comps:
        raise ValueError(f"'{obj.name}' has no principal-component keys")
    names = list(obj.get("bodymodel_landmark_names", []))
    stored = {lm.name: tuple(lm.co) for lm in obj.bodymodel.landmarks}
    names = [n for n in names if n in stored]
    tl = np.array([stored[n] for n in names], np.float64).reshape(-1, 3)
    return BodyModelData(mean=mean, components=np.stack(comps), variances=np.array(var),
                         explained_ratio=np.array(expl), faces=meshdata.get_triangles(obj.data),
                         landmark_names=names, template_landmarks=tl,
                         metadata={"source": "blender", "object": obj.name})
