"""glTF 2.0 export of BodyModel: mesh + skin + the PC keys as morph targets (Blender's exporter),
and the joint matrix Q beside it as JSON (<file>.joints.json) so an engine can move the joints:
joint(b) = mean + Q b with b the morph-target weights (standard deviations)."""
from __future__ import annotations

import json
from pathlib import Path

import bpy
import numpy as np

from . import live_joints, meshdata

# Blender +Z up -> glTF +Y up (what the exporter does with export_yup)
_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def joints_json(obj, arm) -> dict:
    reg = live_joints.stored(arm) or live_joints.regressor(obj, arm)
    doc = reg.to_json()
    M = np.array(arm.matrix_world, np.float64)
    L, T = _YUP @ M[:3, :3], _YUP @ M[:3, 3]
    for b in doc["bones"]:
        for k in ("head_mean", "tail_mean"):
            b[k] = (L @ np.array(b[k]) + T).tolist()
        for k in ("head_Q", "tail_Q"):
            b[k] = (L @ np.array(b[k])).tolist()
    doc["frame"] = "glTF scene (+Y up, the exporter's axes), model units times the rig's world scale"
    doc["morph_targets"] = [kb.name for kb in meshdata.pc_keys(obj)]
    return doc


def export_gltf(obj, path, *, animations: bool = False, b=None) -> Path:
    """Writes path (.glb or .gltf) with obj at body b (default: its current PC values; the morph
    weights) and its rig at that body's joints (live_joints.fit_rest_to_shape); returns the path
    of the joints JSON."""
    path = Path(path).resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    arm = obj.parent if obj.parent is not None and obj.parent.type == "ARMATURE" else None
    if arm is None:
        raise ValueError(f"'{obj.name}' has no rig to export as a glTF skin")
    if b is not None:
        for kb, v in zip(meshdata.pc_keys(obj), np.asarray(b, np.float64).reshape(-1)):
            kb.value = float(v)
    if live_joints.stored(arm) is not None:
        live_joints.fit_rest_to_shape(obj, arm)
        bpy.context.view_layer.update()
    view_layer = bpy.context.view_layer
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    for o in view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    arm.select_set(True)
    view_layer.objects.active = obj
    fmt = "GLB" if path.suffix.lower() == ".glb" else "GLTF_SEPARATE"
    # the skin is the control rig's (its rest is J(b) now): the hidden deform rig, which gives
    # the same deformation in Blender, stays out of the file
    deform = live_joints.deform_rig(arm)
    mods = [m for m in obj.modifiers if m.type == "ARMATURE" and deform is not None and m.object == deform]
    for m in mods:
        m.object = arm
    try:
        bpy.ops.export_scene.gltf(filepath=str(path), export_format=fmt, use_selection=True,
                                  export_apply=False, export_skins=True, export_morph=True,
                                  export_morph_normal=False, export_animations=animations,
                                  export_yup=True)
    finally:
        for m in mods:
            m.object = deform
    out = path.with_suffix(".joints.json")
    from ..core.mesh_io import atomic_write
    with atomic_write(out, "w") as fh:
        fh.write(json.dumps(joints_json(obj, arm), indent=1))
    return out
