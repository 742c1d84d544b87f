"""Blender mesh <-> numpy arrays, in bulk (foreach_get/foreach_set with flat float32/int32).

The Blender layer turns Blender objects into arrays and back, and nothing else.
"""
from __future__ import annotations

import bpy
import numpy as np

from . import compat


def new_mesh(name: str, vertices, faces) -> "bpy.types.Mesh":
    """A triangle mesh: vertices (n,3) float, faces (m,3) int; vertex order is kept."""
    F = np.ascontiguousarray(faces, dtype=np.int32).reshape(-1, 3)
    return new_polygon_mesh(name, vertices, F.ravel(), np.full(len(F), 3, dtype=np.int32))


def new_polygon_mesh(name: str, vertices, face_vertices, face_counts) -> "bpy.types.Mesh":
    """A polygon mesh (a quad cage, say): face f = face_vertices[sum(counts[:f]):][:counts[f]]."""
    V = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    FV = np.ascontiguousarray(face_vertices, dtype=np.int32).ravel()
    FC = np.ascontiguousarray(face_counts, dtype=np.int32).ravel()
    if FV.size and (FV.min() < 0 or FV.max() >= len(V)):
        raise ValueError(f"mesh '{name}' has face indices outside 0..{len(V) - 1}")
    if int(FC.sum()) != FV.size or (FC.size and FC.min() < 3):
        raise ValueError(f"mesh '{name}': face sizes must be >= 3 and add up to the {FV.size} indices")
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(V))
    me.vertices.foreach_set("co", V.ravel())
    me.loops.add(FV.size)
    me.loops.foreach_set("vertex_index", FV)
    starts = np.concatenate([[0], np.cumsum(FC)[:-1]]).astype(np.int32) if FC.size else FC
    compat.set_polygons(me, len(FC), starts, FC)
    me.update(calc_edges=True)
    return me


def set_smooth(me, smooth: bool = True) -> None:
    me.polygons.foreach_set("use_smooth", np.full(len(me.polygons), smooth, dtype=bool))


def get_vertices(me) -> np.ndarray:
    """(n,3) float64 copy of the mesh's (undeformed) vertex positions."""
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def set_vertices(me, vertices) -> None:
    me.vertices.foreach_set("co", np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    me.update()


def get_triangles(me) -> np.ndarray:
    """(m,3) int32 triangles; polygons with more than 3 corners are fan-triangulated."""
    n_loops = len(me.loops)
    loop_vi = np.empty(n_loops, dtype=np.int32)
    me.loops.foreach_get("vertex_index", loop_vi)
    n_poly = len(me.polygons)
    start = np.empty(n_poly, dtype=np.int32)
    total = np.empty(n_poly, dtype=np.int32)
    me.polygons.foreach_get("loop_start", start)
    me.polygons.foreach_get("loop_total", total)
    if n_poly and np.all(total == 3):
        return loop_vi.reshape(-1, 3).copy() if np.array_equal(start, np.arange(0, n_loops, 3)) \
            else np.stack([loop_vi[start], loop_vi[start + 1], loop_vi[start + 2]], axis=1)
    tris = []
    for k in range(1, int(total.max(initial=0)) - 1):
        sel = total > k + 1
        s = start[sel]
        tris.append(np.stack([loop_vi[s], loop_vi[s + k], loop_vi[s + k + 1]], axis=1))
    return np.concatenate(tris).astype(np.int32) if tris else np.zeros((0, 3), np.int32)


def get_shape_key(key_block) -> np.ndarray:
    co = np.empty(len(key_block.data) * 3, dtype=np.float32)
    key_block.data.foreach_get("co", co)
    return co.reshape(-1, 3)


def evaluated_vertices(obj, depsgraph=None) -> np.ndarray:
    """(n,3) float64 positions after modifiers and shape keys, object space."""
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    me = ev.to_mesh()
    try:
        return get_vertices(me)
    finally:
        ev.to_mesh_clear()


def ensure_collection(name: str, parent=None):
    coll = bpy.data.collections.get(name)
    if coll is None:
        coll = bpy.data.collections.new(name)
    parent = parent or bpy.context.scene.collection
    if coll.name not in parent.children and parent.children.get(coll.name) is None:
        try:
            parent.children.link(coll)
        except RuntimeError:
            pass
    return coll


def new_object(name: str, data, collection=None):
    obj = bpy.data.objects.new(name, data)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def pc_keys(obj) -> list:
    """The model's principal-component shape keys (PC01…PCnn) of a mesh object, in order."""
    keys = obj.data.shape_keys
    if keys is None:
        return []
    return [kb for kb in keys.key_blocks if kb.name.startswith("PC")]
