"""FBX and glTF exports at a chosen shape (issue 11): re-imported into Blender, the files give the
body Blender shows, at several (shape, pose) pairs.

The model: the 6-mannequin, 5-component model of test_joints. World-space vertex positions are
compared: the live BodyModel (keys b, rest at J(b), pose) against the re-imported file (its keys
set to b, the same local bone rotations).
"""
from __future__ import annotations

import bpy
import numpy as np
import pytest

from conftest import clear_scene
from test_joints import model_path  # noqa: F401

POSE = {"lower_arm_l": (0.8, 0.0, 0.3), "upper_arm_r": (0.2, 0.0, -0.6), "shin_r": (0.9, 0.0, 0.0),
        "thigh_l": (-0.5, 0.1, 0.0), "spine": (0.15, 0.1, 0.0)}
PAIRS = [(np.array([3.0, -1.0, 0.5, 0.0, -2.0]), POSE),
         (np.array([-3.0, 2.0, -1.5, 1.0, 3.0]), POSE),
         (np.array([0.0, 0.0, 0.0, 0.0, 0.0]), {})]


def _world_vertices(obj):
    from bodymodel.blender import meshdata
    dg = bpy.context.evaluated_depsgraph_get()
    co = meshdata.evaluated_vertices(obj, dg)
    M = np.array(obj.evaluated_get(dg).matrix_world, np.float64)
    return co @ M[:3, :3].T + M[:3, 3]


def _pose(arm, pose):
    for pb in arm.pose.bones:
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = pose.get(pb.name, (0.0, 0.0, 0.0))


def _live_body(model_path, b, pose):
    from bodymodel.blender import model_object
    from bodymodel.core.model_file import load_model
    from mathutils import Matrix
    clear_scene()
    obj = model_object.create_body_model(load_model(model_path),
                                         matrix_world=Matrix.Diagonal((0.001, 0.001, 0.001, 1.0)))
    for mod in obj.modifiers:
        if mod.type == "ARMATURE":
            mod.use_deform_preserve_volume = False  # engines skin linearly
    model_object.set_coefficients(obj, b)
    return obj


def _imported(kind):
    me = [o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys is not None]
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(me) == 1 and len(arms) == 1, (kind, [o.name for o in bpy.data.objects])
    return me[0], arms[0]


@pytest.mark.parametrize("kind", ["fbx", "gltf"])
def test_export_round_trip(model_path, tmp_path, monkeypatch, kind):  # noqa: F811
    from bodymodel.blender import fbx_export, gltf_export, live_joints
    if kind == "gltf" and not hasattr(np, "bool"):
        monkeypatch.setattr(np, "bool", bool, raising=False)  # Blender 3.4's glTF importer
    errs, scale = [], None
    for i, (b, pose) in enumerate(PAIRS):
        obj = _live_body(model_path, b, pose)
        arm = obj.parent
        path = tmp_path / f"body{i}.{'fbx' if kind == 'fbx' else 'glb'}"
        if kind == "fbx":
            fbx_export.export_fbx(obj, path, b)
        else:
            gltf_export.export_gltf(obj, path)
        assert np.allclose(live_joints.rest_coefficients(arm, len(b)), b)  # the rest was fitted
        _pose(arm, pose)
        bpy.context.view_layer.update()
        V0 = _world_vertices(obj)
        scale = float(np.ptp(V0, axis=0).max())
        clear_scene()
        if kind == "fbx":
            assert bpy.ops.import_scene.fbx(filepath=str(path)) == {"FINISHED"}
        else:
            assert bpy.ops.import_scene.gltf(filepath=str(path)) == {"FINISHED"}
        me, am = _imported(kind)
        keys = me.data.shape_keys.key_blocks
        if kind == "fbx":
            vals = fbx_export.split_values(b)
            for j in range(len(b)):
                plus, minus = fbx_export.split_key_names(f"PC{j + 1:02d}")
                assert keys[plus].value == pytest.approx(vals[j, 0], abs=1e-4)  # as written
                assert keys[minus].value == pytest.approx(vals[j, 1], abs=1e-4)
        else:
            for j, v in enumerate(b):
                kb = keys[f"PC{j + 1:02d}"]
                assert kb.value == pytest.approx(v, abs=1e-4)  # the morph weights: b itself
        _pose(am, pose)
        bpy.context.view_layer.update()
        V1 = _world_vertices(me)
        assert V1.shape == V0.shape
        errs.append(np.abs(V1 - V0).max())
    print(f"\n{kind} round trip over {len(PAIRS)} (shape, pose) pairs: max vertex difference "
          f"{max(errs) * 1000:.3f} mm (body {scale:.2f} m; Blender {bpy.app.version_string})")
    # float32 rounding of the files: 0.009 mm (Blender 3.4), 0.034 mm (bpy 4.5). The rig's weights
    # hold at most 4 bones a vertex (what a glTF skin holds), so the exporter drops nothing; with a
    # fifth bone it kept the 4 largest, and the glTF body differed by 0.66 / 0.67 mm
    assert max(errs) <= 5e-5 * scale, errs


def test_to_blend_fbx_at_a_shape(humanoid_model, tmp_path):
    """to-blend --shape ... --fbx: the .blend opens at that body with its rest at J(b); the FBX
    carries the split keys at that body's values and the bones at its joints."""
    from test_addon import _to_blend
    from bodymodel.blender import fbx_export, live_joints
    from bodymodel.core.model_file import BodyModelData, save_model
    m = humanoid_model
    path = tmp_path / "m.npz"
    save_model(path, BodyModelData(mean=m.mean, components=m.components, variances=m.variances,
                                   explained_ratio=m.explained_ratio, faces=m.faces,
                                   landmark_names=m.landmark_names,
                                   template_landmarks=m.template_landmarks, metadata={"units": "mm"}))
    tb = _to_blend()
    out, fbx = tmp_path / "out.blend", tmp_path / "out.fbx"
    b = [2.0, -1.5, 0.0, 3.0, -3.0]
    assert tb.main(["x", "--", "--model", str(path), "--out", str(out), "--shape", ",".join(map(str, b)),
                    "--fbx", str(fbx)]) == 0
    assert tb.main(["x", "--", "--model", str(path), "--out", str(out), "--shape", "9"]) == 1
    bpy.ops.wm.open_mainfile(filepath=str(out))
    obj, arm = bpy.data.objects["BodyModel"], bpy.data.objects["BodyModel.Rig"]
    assert np.allclose(live_joints.coefficients(obj), b) and np.allclose(live_joints.rest_coefficients(arm, 5), b)
    heads_world = {bn.name: np.array(arm.matrix_world @ bn.head_local) for bn in arm.data.bones}
    clear_scene()
    assert bpy.ops.import_scene.fbx(filepath=str(fbx)) == {"FINISHED"}
    me, am = _imported("fbx")
    vals = fbx_export.split_values(b)
    keys = me.data.shape_keys.key_blocks
    for j in range(5):
        plus, minus = fbx_export.split_key_names(f"PC{j + 1:02d}")
        assert (keys[plus].value, keys[minus].value) == pytest.approx(tuple(vals[j]), abs=1e-4)
    got = {bn.name: np.array(am.matrix_world @ bn.head_local) for bn in am.data.bones}
    assert set(got) == set(heads_world)
    assert max(np.abs(got[n] - heads_world[n]).max() for n in got) < 1e-5  # metres
    clear_scene()
