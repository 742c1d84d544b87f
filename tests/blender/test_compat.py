"""Each version difference handled in bodymodel.blender.compat, checked in the Blender running the
tests (Debian's 3.4.1, bpy 4.5 LTS, bpy 5.3): the helper must give the same result everywhere."""
from __future__ import annotations

import sys
import warnings

import bpy
import numpy as np
import pytest


def test_compat_reads_this_blenders_version(addon):
    from bodymodel.blender import compat
    assert compat.VERSION == tuple(bpy.app.version)
    assert compat.HAS_EXTENSIONS == (bpy.app.version >= (4, 2, 0))
    assert compat.HAS_LAYERED_ACTIONS == (bpy.app.version >= (4, 4, 0))
    # the native module ships for the CPython this Blender embeds (3.11 up to 5.0, 3.13 from 5.1)
    from bodymodel.core import native
    assert f"{sys.version_info[0]}.{sys.version_info[1]}" in native.SUPPORTED_PYTHONS
    assert native.lib is not None


def test_animation_fcurves_of_a_keyed_shape_key_and_of_nothing(scene):
    """5.0 removed Action.fcurves (layered actions since 4.4): the helper finds the keys either way."""
    from bodymodel.blender import compat
    me = bpy.data.meshes.new("compat_keys")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("compat_keys", me)
    scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    kb = obj.shape_key_add(name="PC01")
    kb.slider_min, kb.slider_max = -3.0, 3.0
    assert compat.animation_fcurves(me.shape_keys) == []
    for f, v in ((1, -2.0), (11, 2.0)):
        kb.value = v
        kb.keyframe_insert("value", frame=f)
    curves = compat.animation_fcurves(me.shape_keys)
    assert [fc.data_path for fc in curves] == ['key_blocks["PC01"].value']
    assert [tuple(kp.co) for kp in curves[0].keyframe_points] == [(1.0, -2.0), (11.0, 2.0)]
    assert curves[0].evaluate(6) == pytest.approx(0.0, abs=1e-6)
    assert compat.animation_fcurves(obj) == []  # the object itself is not animated


def test_use_material_nodes_gives_a_principled_bsdf_without_deprecation(scene):
    """5.0 deprecated Material.use_nodes (always on); the helper sets it only where it means something."""
    from bodymodel.blender import compat
    mat = bpy.data.materials.new("compat_mat")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        compat.use_material_nodes(mat)
    assert mat.node_tree is not None and mat.node_tree.nodes.get("Principled BSDF") is not None
    if bpy.app.version < (5, 0, 0):
        assert mat.use_nodes
    bpy.data.materials.remove(mat)


def test_set_polygons_builds_the_same_faces_in_every_version(scene):
    from bodymodel.blender import compat
    me = bpy.data.meshes.new("compat_faces")
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], np.float32)
    loops = np.array([0, 1, 2, 3, 1, 4, 2], np.int32)
    me.vertices.add(len(V))
    me.vertices.foreach_set("co", V.ravel())
    me.loops.add(len(loops))
    me.loops.foreach_set("vertex_index", loops)
    compat.set_polygons(me, 2, np.array([0, 4], np.int32), np.array([4, 3], np.int32))
    me.update()
    assert me.validate() is False  # nothing to fix
    assert [tuple(p.vertices) for p in me.polygons] == [(0, 1, 2, 3), (1, 4, 2)]
    bpy.data.meshes.remove(me)


def test_bone_collection_or_layer_zero(scene):
    from bodymodel.blender import compat
    arm = bpy.data.armatures.new("compat_arm")
    obj = bpy.data.objects.new("compat_arm", arm)
    scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    b = arm.edit_bones.new("b1")
    b.tail = (0, 0, 1)
    bpy.ops.object.mode_set(mode="OBJECT")
    compat.assign_bones_to_collection(arm, "Deform", ["b1", "missing"])
    if compat.HAS_BONE_COLLECTIONS:
        assert [bone.name for bone in arm.collections["Deform"].bones] == ["b1"]
    else:
        assert arm.bones["b1"].layers[0]
