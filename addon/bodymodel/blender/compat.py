"""The ONE place that branches on `bpy.app.version` (Blender 3.4 ... 4.5+).

Everything else in `bodymodel.blender` calls these helpers and stays version-agnostic.
Differences handled here (checked on Debian's Blender 3.4.1 and PyPI's bpy 4.5):
- 4.0: bone collections replace bone layers; `layout.progress()` exists.
- 4.1: auto smooth removed (we never use it; smooth shading is set per face).
- 4.2: add-ons may be extensions (`bl_ext.<repo>.bodymodel` package name, blender_manifest.toml).
"""
from __future__ import annotations

import bpy

VERSION = tuple(bpy.app.version)
HAS_BONE_COLLECTIONS = VERSION >= (4, 0, 0)
HAS_LAYOUT_PROGRESS = VERSION >= (4, 0, 0)
HAS_EXTENSIONS = VERSION >= (4, 2, 0)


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
