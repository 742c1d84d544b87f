"""The ONE place that branches on `bpy.app.version` (Blender 3.4 ... 5.x).

Everything else in `bodymodel.blender` calls these helpers and stays version-agnostic.
Differences handled here (checked on Debian's Blender 3.4.1, PyPI's bpy 4.5 LTS and bpy 5.3; each
has a test in tests/blender/test_compat.py):
- 4.0: bone collections replace bone layers; `layout.progress()` exists.
- 4.1: auto smooth removed (we never use it; smooth shading is set per face).
- 4.2: add-ons may be extensions (`bl_ext.<repo>.bodymodel` package name, blender_manifest.toml,
  the native module from a wheel in the extension's site-packages).
- 4.4: layered actions (slots, channel bags); 5.0 removed the legacy `Action.fcurves`/`groups`:
  `animation_fcurves` reads an ID's F-curves either way.
- 5.0: `Material.use_nodes` is deprecated (node trees always on, removal in 6.0): `use_material_nodes`.
- 5.1: Blender embeds CPython 3.13 (the native module ships for 3.11 and 3.13).
"""
from __future__ import annotations

import bpy

VERSION = tuple(bpy.app.version)
HAS_BONE_COLLECTIONS = VERSION >= (4, 0, 0)
HAS_LAYOUT_PROGRESS = VERSION >= (4, 0, 0)
HAS_EXTENSIONS = VERSION >= (4, 2, 0)
HAS_LAYERED_ACTIONS = VERSION >= (4, 4, 0)
MATERIAL_NODES_ALWAYS_ON = VERSION >= (5, 0, 0)


def version_string() -> str:
    return ".".join(str(v) for v in VERSION)


def set_polygons(mesh, n_faces: int, loop_start, loop_total) -> None:
    """Adds n_faces polygons with the given flat int32 loop_start / loop_total arrays."""
    mesh.polygons.add(n_faces)
    mesh.polygons.foreach_set("loop_start", loop_start)
    if VERSION < (4, 0, 0):
        # 3.x needs loop_total; 4.x derives it from loop_start (and it is read-only there).
        mesh.polygons.foreach_set("loop_total", loop_total)


def add_point_color_attribute(mesh, name: str):
    """A per-vertex float colour attribute (`color_attributes` exists from 3.2 on)."""
    attr = mesh.color_attributes.get(name)
    if attr is not None:
        mesh.color_attributes.remove(attr)
    attr = mesh.color_attributes.new(name=name, type="FLOAT_COLOR", domain="POINT")
    try:
        mesh.color_attributes.active_color = attr
    except (AttributeError, TypeError):
        pass
    return attr


def assign_bones_to_collection(armature, collection_name: str, bone_names) -> None:
    """Groups deform bones: a bone collection (4.0+); on 3.x bones stay on layer 0."""
    if not HAS_BONE_COLLECTIONS:
        return
    coll = armature.collections.get(collection_name) or armature.collections.new(collection_name)
    for name in bone_names:
        bone = armature.bones.get(name)
        if bone is not None:
            coll.assign(bone)


def draw_progress(layout, factor: float, text: str, owner=None, prop: str = "") -> None:
    """A progress bar: `layout.progress` (4.0+), else a read-only slider of owner.prop."""
    if HAS_LAYOUT_PROGRESS:
        layout.progress(factor=factor, type="BAR", text=text)
    elif owner is not None and prop:
        row = layout.row()
        row.enabled = False
        row.prop(owner, prop, text=text, slider=True)
    else:
        layout.label(text=f"{text} ({100.0 * factor:.0f} %)")


def temp_override(context, **kwargs):
    """context.temp_override (3.2+) as a context manager."""
    return context.temp_override(**kwargs)


def animation_fcurves(id_data) -> list:
    """The F-curves animating id_data (keyframes, not drivers): its action's curves; from 4.4 on
    those of the action slot the ID uses (5.0 removed `Action.fcurves`)."""
    ad = getattr(id_data, "animation_data", None)
    if ad is None or ad.action is None:
        return []
    if not HAS_LAYERED_ACTIONS:
        return list(ad.action.fcurves)
    from bpy_extras import anim_utils
    channelbag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    return [] if channelbag is None else list(channelbag.fcurves)


def use_material_nodes(material) -> None:
    """A material with a node tree (Principled BSDF): `use_nodes = True` before 5.0, always so after."""
    if not MATERIAL_NODES_ALWAYS_ON:
        material.use_nodes = True
