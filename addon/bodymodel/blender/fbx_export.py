"""FBX export of BodyModel (Blender's FBX exporter): the armature at the chosen shape's joints,
the skin, and the PC keys in a form FBX importers keep.

FBX importers (Blender's among them) read shape-key values as 0..1 (0..100 %) and clamp them, so a
key holding +1 sigma cannot reach -3 sigma there. Each PC is written as two keys,

    PCnn_plus3sd  = mean + 3 sigma p     PCnn_minus3sd = mean - 3 sigma p

and a body b (standard deviations, within +-3) is PCnn_plus3sd = max(b, 0) / 3 and
PCnn_minus3sd = max(-b, 0) / 3: both in 0..1, exact (the keys are linear), the full +-3 sigma range.
The file's key values are the chosen shape's, the rest skeleton is J(b) (live_joints.fit_rest_to_shape),
the root stands on the floor at that shape, and the bind pose is the rest: the file imports as the
chosen body at rest with bones at its joints. The export works on temporary copies (no drivers or
pivots go to the file); the scene keeps its BodyModel, with the rest fitted to b.
"""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from . import live_joints, meshdata

SPREAD = 3.0


def split_key_names(name: str) -> tuple[str, str]:
    return f"{name}_plus3sd", f"{name}_minus3sd"


def split_values(b) -> np.ndarray:
    """(t,2): the (plus, minus) key values of body b, in 0..1."""
    b = np.clip(np.asarray(b, np.float64).reshape(-1), -SPREAD, SPREAD)
    return np.stack([np.maximum(b, 0.0), np.maximum(-b, 0.0)], axis=1) / SPREAD


def _export_copies(obj, arm, b):
    keys = obj.data.shape_keys.key_blocks
    basis = meshdata.get_shape_key(keys["Basis"]).astype(np.float64)
    pcs = meshdata.pc_keys(obj)
    me = obj.data.copy()
    copied_key = me.shape_keys.name if me.shape_keys is not None else None
    o = obj.copy()
    o.data = me
    o.shape_key_clear()
    orphan = bpy.data.shape_keys.get(copied_key) if copied_key else None
    if orphan is not None and orphan.user is None:
        bpy.data.batch_remove([orphan])  # else an ownerless Key stays in the file
    o.animation_data_clear()
    me.animation_data_clear()
    coll = obj.users_collection[0] if obj.users_collection else bpy.context.scene.collection
    coll.objects.link(o)
    a = arm.copy()
    a.data = arm.data.copy()
    a.animation_data_clear()
    coll.objects.link(a)
    dg = bpy.context.evaluated_depsgraph_get()
    a.location = arm.evaluated_get(dg).matrix_world.to_translation()  # the floor offset, baked
    a.delta_location = (0.0, 0.0, 0.0)
    for pb in a.pose.bones:
        for con in list(pb.constraints):
            pb.constraints.remove(con)
        pb.location = (0.0, 0.0, 0.0)
        pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
        pb.rotation_euler = (0.0, 0.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)
    for k in list(a.keys()):
        if k.startswith("bodymodel_"):
            del a[k]
    o.parent = a
    for mod in o.modifiers:
        if mod.type == "ARMATURE":
            mod.object = a
    kb0 = o.shape_key_add(name="Basis", from_mix=False)
    kb0.data.foreach_set("co", basis.astype(np.float32).ravel())
    vals = split_values(b)
    for j, kb in enumerate(pcs):
        off = meshdata.get_shape_key(kb).astype(np.float64) - basis
        for s, (name, sign) in enumerate(zip(split_key_names(kb.name), (1.0, -1.0))):
            nk = o.shape_key_add(name=name, from_mix=False)
            nk.data.foreach_set("co", (basis + sign * SPREAD * off).astype(np.float32).ravel())
            nk.slider_min, nk.slider_max = 0.0, 1.0
            nk.value = float(vals[j, s]) if j < len(vals) else 0.0
    return o, a


def export_fbx(obj, path, b=None) -> Path:
    """Writes path (.fbx) with obj at body b (default: its current PC values) and its rig at that
    body's joints; returns the path."""
    path = Path(path).resolve()
    if path.suffix.lower() != ".fbx":
        raise ValueError(f"{path}: the FBX export needs a .fbx file name")
    arm = obj.parent if obj.parent is not None and obj.parent.type == "ARMATURE" else None
    if arm is None or obj.data.shape_keys is None:
        raise ValueError(f"'{obj.name}' has no rig or no shape keys to export as an FBX skin")
    b = live_joints.coefficients(obj) if b is None else np.asarray(b, np.float64).reshape(-1)
    pcs = meshdata.pc_keys(obj)
    for kb, v in zip(pcs, b):
        kb.value = float(v)
    if live_joints.stored(arm) is not None:
        live_joints.fit_rest_to_shape(obj, arm, b)
    bpy.context.view_layer.update()
    path.parent.mkdir(parents=True, exist_ok=True)
    view_layer = bpy.context.view_layer
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    names = (obj.name, arm.name)
    o, a = _export_copies(obj, arm, b)
    tmp = path.with_name(path.stem + ".partial.fbx")
    try:
        obj.name, arm.name = names[0] + ".exporting", names[1] + ".exporting"
        o.name, a.name = names
        for x in view_layer.objects:
            x.select_set(False)
        o.select_set(True)
        a.select_set(True)
        view_layer.objects.active = a
        res = bpy.ops.export_scene.fbx(filepath=str(tmp), use_selection=True,
                                       object_types={"ARMATURE", "MESH"}, use_mesh_modifiers=False,
                                       add_leaf_bones=False, bake_anim=False,
                                       primary_bone_axis="Y", secondary_bone_axis="X",
                                       armature_nodetype="NULL")
        if res != {"FINISHED"} or not tmp.is_file():
            raise RuntimeError(f"Blender's FBX exporter did not write {path}")
        tmp.replace(path)  # atomic: no half-written file under the final name
    finally:
        if tmp.exists():
            tmp.unlink()
        adata, mdata = a.data, o.data
        bpy.data.objects.remove(o, do_unlink=True)
        bpy.data.objects.remove(a, do_unlink=True)
        bpy.data.meshes.remove(mdata)
        bpy.data.armatures.remove(adata)
        obj.name, arm.name = names
    return path
