"""The add-on inside Blender: install, scans, landmarks, BodyModel, rig, save/reload, bad inputs."""
from __future__ import annotations

import math
import os
from pathlib import Path

import bpy
import numpy as np
import pytest

from conftest import ZIP, clear_scene


def _ev(obj):
    from bodymodel.blender import meshdata
    return meshdata.evaluated_vertices(obj)


def _select_only(obj):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    if obj is not None:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


# ------------------------------------------------------------------------------ install

def test_enabled_from_the_built_zip(addon):
    import bodymodel
    user_scripts = Path(os.environ["BLENDER_USER_SCRIPTS"]).resolve()
    assert Path(bodymodel.__file__).resolve().is_relative_to(user_scripts), bodymodel.__file__
    from conftest import EXTENSION_ZIP
    if EXTENSION_ZIP:  # Blender drops bl_info from extensions: the manifest names it
        assert 'name = "Body Model"' in (Path(bodymodel.__file__).parent / "blender_manifest.toml").read_text()
    else:
        assert bodymodel.bl_info["name"] == "Body Model"
    assert hasattr(bpy.types.Scene, "bodymodel") and hasattr(bpy.types.Object, "bodymodel")
    assert hasattr(bpy.ops.bodymodel, "import_scans")
    assert ZIP.is_file()


def test_native_module_loads_from_inside_the_package(addon):
    """Legacy zip: the module inside the package; extension: from its wheel, installed by Blender
    into the extensions' own site-packages (never the build tree's or a system copy)."""
    from bodymodel.core import native
    from conftest import EXTENSION_ZIP
    where = Path(native.lib.__file__)
    if EXTENSION_ZIP:
        assert where.parent.name == "site-packages" and ".local" in where.parts, where
        assert (where.parent / "bodymodel_native.libs").is_dir(), "the wheel's bundled libraries are missing"
    else:
        assert where.parent.name == "bodymodel", where


def test_compat_is_the_only_version_branch(addon):
    from bodymodel.blender import compat
    assert compat.VERSION == tuple(bpy.app.version)
    src = Path(compat.__file__).parent
    offenders = [p.name for p in src.glob("*.py") if p.name != "compat.py"
                 and "bpy.app.version" in p.read_text()]
    assert offenders == []


def test_internal_error_is_one_sentence_and_no_traceback_unless_debug(addon, capsys):
    from bodymodel.blender.common import BodyModelOperator

    class Op(BodyModelOperator):
        def __init__(self):
            self.reports = []

        def report(self, level, text):
            self.reports.append((level, text))

        def run(self, context):
            raise ZeroDivisionError("boom")

    op = Op()
    assert op.execute(bpy.context) == {"CANCELLED"}
    assert op.reports == [({"ERROR"}, "Body Model hit an internal error (ZeroDivisionError: boom.)")]
    assert "Traceback" not in capsys.readouterr().err
    if not bpy.app.debug:
        assert "Traceback" not in capsys.readouterr().out


def test_file_browsers_use_blenders_import_export_helpers(addon):
    from bpy_extras.io_utils import ExportHelper, ImportHelper
    from bodymodel.blender import ops_landmarks, ops_model, ops_scans
    for cls in (ops_scans.BODYMODEL_OT_import_scans, ops_landmarks.BODYMODEL_OT_landmarks_import,
                ops_model.BODYMODEL_OT_load_model):
        assert issubclass(cls, ImportHelper), cls
    for cls in (ops_landmarks.BODYMODEL_OT_landmarks_export, ops_model.BODYMODEL_OT_save_model):
        assert issubclass(cls, ExportHelper), cls
    for name in ("import_scans", "landmarks_import", "load_model", "landmarks_export", "save_model"):
        props = getattr(bpy.ops.bodymodel, name).get_rna_type().properties
        assert props["filepath"].subtype == "FILE_PATH" and props["filter_glob"].is_hidden, name
    src = Path(ops_scans.__file__).parent
    assert [p.name for p in src.glob("ops_*.py") if "fileselect_add" in p.read_text()] == []


# ------------------------------------------------------------------------------ scans

def test_import_folder_keeps_vertex_order_and_landmarks(scene, scan_dir):
    from bodymodel.core import mesh_io
    from bodymodel.blender import landmark_data, meshdata
    res = bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    assert res == {"FINISHED"}
    coll = bpy.data.collections["Scans"]
    names = sorted(o.name for o in coll.objects if o.bodymodel.role == "SCAN")
    assert names == [f"s{i:02d}" for i in range(5)]
    obj = bpy.data.objects["s01"]
    ref = mesh_io.read_mesh(scan_dir / "s01.ply")
    assert np.array_equal(meshdata.get_vertices(obj.data), ref.vertices.astype(np.float32).astype(np.float64))
    assert np.array_equal(meshdata.get_triangles(obj.data), ref.faces)
    assert len(obj.bodymodel.landmarks) == 25
    assert landmark_data.missing_landmarks(scene, obj) == []
    assert len(landmark_data.markers(obj)) == 25
    assert obj.bodymodel.status == "landmarks"
    assert tuple(obj.scale) == pytest.approx((0.001,) * 3)


def test_import_one_and_many_files(scene, scan_dir, bare_scan):
    assert bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply")) == {"FINISHED"}
    res = bpy.ops.bodymodel.import_scans(directory=str(scan_dir) + "/",
                                         files=[{"name": "s02.ply"}, {"name": "s03.ply"}])
    assert res == {"FINISHED"}
    assert bpy.ops.bodymodel.import_scans(filepath=str(bare_scan)) == {"FINISHED"}
    assert {"s00", "s02", "s03", "bare"} <= set(bpy.data.objects.keys())
    assert bpy.data.objects["bare"].bodymodel.status == "no landmarks"


def test_import_bad_file_is_a_report(scene, tmp_path):
    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n")
    with pytest.raises(RuntimeError, match="broken.ply"):
        bpy.ops.bodymodel.import_scans(filepath=str(bad))


@pytest.mark.parametrize("text", ["{not json", '{"units": "mm", "landmarks": {"%s": [1, 2, 3]}}' % ("x" * 70)])
def test_bad_landmark_file_leaves_no_half_imported_scan(scene, scan_dir, tmp_path, text):
    import shutil
    shutil.copy(scan_dir / "s00.ply", tmp_path / "half.ply")
    (tmp_path / "half.landmarks.json").write_text(text)
    meshes_before = set(bpy.data.meshes.keys())
    with pytest.raises(RuntimeError, match="half"):
        bpy.ops.bodymodel.import_scans(filepath=str(tmp_path / "half.ply"))
    assert "half" not in bpy.data.objects and set(bpy.data.meshes.keys()) == meshes_before


# ------------------------------------------------------------------------------ landmarks

def test_place_landmark_at_ray_snaps_and_advances(scene, scan_dir):
    from bodymodel.blender import landmark_data, scans
    from bodymodel.core import placing
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    obj = bpy.data.objects["s00"]
    _select_only(obj)
    landmark_data.remove_landmark(obj, "pronasale")
    landmark_data.remove_landmark(obj, "cervicale")
    scene.bodymodel.current_landmark = "pronasale"
    V, F = scans.object_mesh_arrays(obj)
    local_o = np.array([0.0, -2000.0, 0.91 * 1700 + 5.0])
    mw = obj.matrix_world
    from mathutils import Vector
    origin = mw @ Vector(local_o)
    direction = mw.to_3x3() @ Vector((0.0, 1.0, 0.0))
    res = bpy.ops.bodymodel.landmark_place_ray(origin=origin, direction=direction)
    assert res == {"FINISHED"}
    expect = placing.raycast(local_o, (0, 1, 0), V, F).point
    got = np.array(obj.bodymodel.landmarks["pronasale"].co)
    assert np.allclose(got, expect, atol=1e-3)
    assert placing.closest_point(got, V, F).distance < 1e-3  # on the surface
    assert scene.bodymodel.current_landmark == "cervicale"  # the next missing one
    marker = landmark_data.markers(obj)["pronasale"]
    assert marker.show_name and np.allclose(np.array(marker.location), got, atol=1e-4)


def test_placing_reads_the_current_mesh_not_a_stale_copy(scene, scan_dir):
    """An edited mesh (same name, same counts; and unflushed edit-mode edits) is placed on as it
    is now: no cache outlives one placing run."""
    import bmesh
    from mathutils import Vector
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    obj = bpy.data.objects["s00"]
    _select_only(obj)
    mw = obj.matrix_world
    origin = mw @ Vector((0.0, -2000.0, 0.91 * 1700 + 5.0))
    direction = mw.to_3x3() @ Vector((0.0, 1.0, 0.0))
    bpy.ops.bodymodel.landmark_place_ray(origin=origin, direction=direction, landmark="pronasale")
    y0 = obj.bodymodel.landmarks["pronasale"].co[1]
    co = np.empty(len(obj.data.vertices) * 3)
    obj.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    co[:, 1] += 40.0
    obj.data.vertices.foreach_set("co", co.ravel())
    obj.data.update()
    bpy.ops.bodymodel.landmark_place_ray(origin=origin, direction=direction, landmark="pronasale")
    assert obj.bodymodel.landmarks["pronasale"].co[1] == pytest.approx(y0 + 40.0, abs=1e-2)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        bm = bmesh.from_edit_mesh(obj.data)
        for v in bm.verts:
            v.co.y += 25.0
        bmesh.update_edit_mesh(obj.data)
        bpy.ops.bodymodel.landmark_place_ray(origin=origin, direction=direction, landmark="pronasale")
        assert obj.bodymodel.landmarks["pronasale"].co[1] == pytest.approx(y0 + 65.0, abs=1e-2)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_one_placing_run_builds_one_ray_structure(scene, scan_dir, monkeypatch):
    """The placing tool's clicks and drags reuse the run's one native ray structure."""
    from mathutils import Vector
    from bodymodel.blender import ops_landmarks
    from bodymodel.core import placing
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    obj = bpy.data.objects["s00"]
    _select_only(obj)
    built = []
    real = placing.Surface

    class Counting(real):
        def __init__(self, V, F):
            built.append(len(F))
            super().__init__(V, F)

    monkeypatch.setattr(placing, "Surface", Counting)
    session = ops_landmarks.PlacingSession(obj)
    mw = obj.matrix_world
    direction = mw.to_3x3() @ Vector((0.0, 1.0, 0.0))
    for z in (1500.0, 1400.0, 1000.0):
        ops_landmarks.place_at_ray(bpy.context, obj, mw @ Vector((0.0, -2000.0, z)), direction,
                                   "pronasale", session=session)
        assert session.hit(obj, mw @ Vector((0.0, -2000.0, z + 3.0)), direction) is not None
    ops_landmarks.mirror_landmark(bpy.context, obj, "acromion_l", session=session)
    assert built == [len(obj.data.polygons)]  # one structure for all of it (triangles)


def test_place_ray_miss_and_non_mesh_are_reports(scene, scan_dir):
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    obj = bpy.data.objects["s00"]
    _select_only(obj)
    with pytest.raises(RuntimeError, match="misses"):
        bpy.ops.bodymodel.landmark_place_ray(origin=(50, 50, 50), direction=(0, 0, 1), landmark="vertex")
    empty = bpy.data.objects.new("NotAMesh", None)
    scene.collection.objects.link(empty)
    _select_only(empty)
    with pytest.raises(RuntimeError, match="not a mesh"):
        bpy.ops.bodymodel.landmark_place_ray(origin=(0, -5, 1), direction=(0, 1, 0))
    with pytest.raises(RuntimeError, match="not a mesh"):
        bpy.ops.bodymodel.set_template()


def test_mirror_landmark_onto_partner(scene, scan_dir):
    from bodymodel.blender import scans
    from bodymodel.core import placing
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    obj = bpy.data.objects["s00"]
    _select_only(obj)
    orig = np.array(obj.bodymodel.landmarks["acromion_r"].co)
    assert bpy.ops.bodymodel.landmark_mirror(landmark="acromion_l") == {"FINISHED"}
    got = np.array(obj.bodymodel.landmarks["acromion_r"].co)
    V, F = scans.object_mesh_arrays(obj)
    assert placing.closest_point(got, V, F).distance < 1e-3
    # the body is symmetric: the mirrored, snapped point is the partner's own snapped position
    assert np.linalg.norm(got - placing.closest_point(orig, V, F).point) < 1e-3


def test_landmark_set_add_rename_remove_and_io(scene, scan_dir, tmp_path):
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    obj = bpy.data.objects["s00"]
    _select_only(obj)
    sp = scene.bodymodel
    assert bpy.ops.bodymodel.landmark_def_add(name="navel") == {"FINISHED"}
    assert sp.landmark_defs.get("navel") is not None and len(sp.landmark_defs) == 26
    with pytest.raises(RuntimeError):
        bpy.ops.bodymodel.landmark_def_add(name="navel")  # duplicate
    assert bpy.ops.bodymodel.landmark_place_ray(origin=(0, -5, 0.6 * 1.7), direction=(0, 1, 0),
                                                landmark="navel") == {"FINISHED"}
    assert bpy.ops.bodymodel.landmark_def_rename(old="navel", new="omphalion") == {"FINISHED"}
    assert obj.bodymodel.landmarks.get("omphalion") is not None
    for suffix in (".landmarks.json", ".pp"):
        path = tmp_path / f"out{suffix}"
        assert bpy.ops.bodymodel.landmarks_export(filepath=str(path)) == {"FINISHED"}
        before = {lm.name: tuple(lm.co) for lm in obj.bodymodel.landmarks}
        obj.bodymodel.landmarks.clear()
        assert bpy.ops.bodymodel.landmarks_import(filepath=str(path)) == {"FINISHED"}
        after = {lm.name: tuple(lm.co) for lm in obj.bodymodel.landmarks}
        assert after.keys() == before.keys()
        assert all(np.allclose(after[k], before[k], atol=1e-4) for k in before)
    assert bpy.ops.bodymodel.landmark_def_remove(name="omphalion") == {"FINISHED"}
    assert obj.bodymodel.landmarks.get("omphalion") is None and len(sp.landmark_defs) == 25


# ------------------------------------------------------------------------------ BodyModel

def test_body_model_keys_names_ranges_exact(scene, humanoid_model):
    import time
    from bodymodel.blender import meshdata, model_object
    m = humanoid_model
    t0 = time.perf_counter()
    obj = model_object.create_body_model(m, rig=False)
    assert time.perf_counter() - t0 < 5.0
    keys = obj.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis"] + [f"PC{j:02d}" for j in range(1, 6)]
    for kb in keys[1:]:
        assert (kb.slider_min, kb.slider_max, kb.value) == (-3.0, 3.0, 0.0)
    assert np.array_equal(meshdata.get_shape_key(keys["Basis"]), m.mean.astype(np.float32))
    for j in range(5):
        expect = (m.mean + math.sqrt(m.variances[j]) * m.components[j]).astype(np.float32)
        assert np.array_equal(meshdata.get_shape_key(keys[j + 1]), expect)
    keys["PC01"].value = 1.0
    expect = (m.mean + math.sqrt(m.variances[0]) * m.components[0]).astype(np.float32)
    assert np.allclose(_ev(obj), expect, rtol=0, atol=1e-3)
    # what Blender evaluates: basis + value * (key - basis), in float32; a few ulp of the coordinates
    basis = meshdata.get_shape_key(keys["Basis"]).astype(np.float32)
    key = meshdata.get_shape_key(keys["PC01"]).astype(np.float32)
    blended = basis + np.float32(1.0) * (key - basis)
    ulp = np.spacing(np.maximum(np.abs(basis), np.abs(key)).astype(np.float32))
    assert np.all(np.abs(_ev(obj).astype(np.float32) - blended) <= 4 * ulp)
    keys["PC01"].value = -2.5
    blended = basis + np.float32(-2.5) * (key - basis)
    ulp = np.spacing(np.maximum(np.abs(basis), np.abs(blended)).astype(np.float32))
    assert np.all(np.abs(_ev(obj).astype(np.float32) - blended) <= 4 * ulp)
    keys["PC01"].value = 1.0
    comps = obj.bodymodel.components
    assert [c.name for c in comps] == [f"PC{j:02d}" for j in range(1, 6)]
    assert comps[0].explained == pytest.approx(m.explained_ratio[0], rel=1e-6)
    assert comps[0].sigma == pytest.approx(math.sqrt(m.variances[0]), rel=1e-6)


def test_fifty_keys_on_fifty_thousand_vertices(scene):
    """50 keys on 50k vertices, each exactly mean + sigma_j p_j in float32 (its speed: bench/bench_addon.py)."""
    from types import SimpleNamespace
    from bodymodel.blender import model_object
    rng = np.random.default_rng(1)
    k, t = 50000, 50
    mean = rng.standard_normal((k, 3))
    m = SimpleNamespace(mean=mean, components=rng.standard_normal((t, k, 3)) * 1e-3,
                        variances=np.linspace(2, 1, t), explained_ratio=np.full(t, 1 / t),
                        faces=np.arange(3 * (k // 3), dtype=np.int32).reshape(-1, 3),
                        landmark_names=[], template_landmarks=np.zeros((0, 3)), metadata={})
    obj = model_object.create_body_model(m, rig=False)
    keys = obj.data.shape_keys.key_blocks
    assert len(keys) == t + 1
    for j in (0, 24, 49):
        co = np.empty(3 * k, np.float32)
        keys[j + 1].data.foreach_get("co", co)
        expect = (mean + np.sqrt(m.variances[j]) * m.components[j]).astype(np.float32)
        np.testing.assert_array_equal(co.reshape(-1, 3), expect)


def test_random_and_reset(scene, humanoid_model):
    from bodymodel.blender import model_object
    obj = model_object.create_body_model(humanoid_model, rig=False)
    _select_only(obj)
    assert bpy.ops.bodymodel.random_body() == {"FINISHED"}
    vals = [kb.value for kb in model_object.model_keys(obj)]
    assert any(v != 0 for v in vals) and all(-3 <= v <= 3 for v in vals)
    assert bpy.ops.bodymodel.reset_body() == {"FINISHED"}
    assert all(kb.value == 0 for kb in model_object.model_keys(obj))


def test_rig_deforms_the_body_plausibly(scene, humanoid_model):
    from bodymodel.blender import model_object
    from bodymodel.core import rig_layout
    obj = model_object.create_body_model(humanoid_model)
    arm = obj.parent
    assert arm is not None and arm.type == "ARMATURE"
    assert set(rig_layout.BONE_NAMES) <= set(arm.data.bones.keys())
    mods = [m for m in obj.modifiers if m.type == "ARMATURE"]
    # the mesh deforms by the hidden deform rig the control rig drives (live_joints)
    from bodymodel.blender import live_joints
    assert len(mods) == 1 and mods[0].object == live_joints.deform_rig(arm) is not None
    assert set(rig_layout.BONE_NAMES) <= set(obj.vertex_groups.keys())
    rest = _ev(obj)
    assert np.allclose(rest, humanoid_model.mean, atol=1e-2)  # rest pose = the mean
    pb = arm.pose.bones["upper_arm_l"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (math.radians(60.0), 0.0, 0.0)  # about the bone's local X
    bpy.context.view_layer.update()
    posed = _ev(obj)
    moved = np.linalg.norm(posed - rest, axis=1)
    lm = dict(zip(humanoid_model.landmark_names, humanoid_model.template_landmarks))
    near = lambda p, r: np.linalg.norm(humanoid_model.mean - p, axis=1) < r  # noqa: E731
    assert moved[near(lm["dactylion_l"], 60)].min() > 100.0      # left hand swings
    assert moved[near(lm["dactylion_r"], 60)].max() < 1e-3       # right hand stays
    assert moved[near(lm["calcaneus_posterior_l"], 80)].max() < 1e-3  # feet stay
    pb.rotation_euler = (0, 0, 0)
    # shape keys and pose work together
    obj.data.shape_keys.key_blocks["PC01"].value = 2.0
    bpy.context.view_layer.update()
    assert not np.allclose(_ev(obj), rest)


def test_template_missing_a_landmark_is_a_report(scene, humanoid_model, tmp_path):
    from bodymodel.core.model_file import BodyModelData, save_model
    m = humanoid_model
    keep = [i for i, n in enumerate(m.landmark_names) if n != "olecranon_l"]
    data = BodyModelData(mean=m.mean, components=m.components, variances=m.variances,
                         explained_ratio=m.explained_ratio, faces=m.faces,
                         landmark_names=[m.landmark_names[i] for i in keep],
                         template_landmarks=m.template_landmarks[keep], metadata={"units": "mm"})
    path = tmp_path / "missing.npz"
    save_model(path, data)
    with pytest.raises(RuntimeError, match="olecranon_l"):
        bpy.ops.bodymodel.load_model(filepath=str(path))


def test_model_npz_roundtrip_and_load(scene, humanoid_model, tmp_path):
    from bodymodel.core.model_file import load_model
    from bodymodel.blender import model_object
    obj = model_object.create_body_model(humanoid_model)
    _select_only(obj)
    path = tmp_path / "m.npz"
    assert bpy.ops.bodymodel.save_model(filepath=str(path)) == {"FINISHED"}
    back = load_model(path)
    assert back.n_components == 5 and back.n_vertices == len(humanoid_model.mean)
    assert np.allclose(back.mean, humanoid_model.mean, atol=1e-3)
    assert np.allclose(back.variances, humanoid_model.variances, rtol=1e-6)
    assert back.landmark_names == humanoid_model.landmark_names
    clear_scene()
    assert bpy.ops.bodymodel.load_model(filepath=str(path)) == {"FINISHED"}
    new = bpy.data.objects["BodyModel"]
    assert len(new.data.shape_keys.key_blocks) == 6 and new.parent.type == "ARMATURE"


def test_rigged_template_rig_and_weights_carry_over(scene, humanoid_model):
    from bodymodel.blender import model_object
    first = model_object.create_body_model(humanoid_model, name="Template")
    first.vertex_groups["hand_l"].add([0], 0.25, "REPLACE")  # a recognisable weight
    model = humanoid_model
    obj = model_object.create_body_model(model, template_obj=first)
    assert obj.name == "BodyModel" and obj.parent is not None and obj.parent != first.parent
    assert set(obj.vertex_groups.keys()) == set(first.vertex_groups.keys())
    g = obj.vertex_groups["hand_l"].index
    assert any(e.group == g and abs(e.weight - 0.25) < 1e-6 for e in obj.data.vertices[0].groups)
    assert set(obj.parent.data.bones.keys()) == set(first.parent.data.bones.keys())


# ------------------------------------------------------------------------------ save / reload

def test_save_reload_keeps_landmarks_keys_and_rig(scene, scan_dir, humanoid_model, tmp_path):
    from bodymodel.blender import model_object
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    scan = bpy.data.objects["s00"]
    lms = {lm.name: tuple(lm.co) for lm in scan.bodymodel.landmarks}
    obj = model_object.create_body_model(humanoid_model)
    obj.data.shape_keys.key_blocks["PC02"].value = 1.5
    obj.data.shape_keys.key_blocks["PC02"].keyframe_insert("value", frame=1)
    pb = obj.parent.pose.bones["shin_l"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (0.7, 0.0, 0.0)
    pb.keyframe_insert("rotation_euler", frame=1)
    n_groups = len(obj.vertex_groups)
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    assert "BodyModel" not in bpy.data.objects
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scan = bpy.data.objects["s00"]
    assert {lm.name: tuple(lm.co) for lm in scan.bodymodel.landmarks} == lms
    assert len([c for c in scan.children if c.bodymodel.role == "LANDMARK"]) == 25
    obj = bpy.data.objects["BodyModel"]
    keys = obj.data.shape_keys.key_blocks
    assert [k.name for k in keys][1:] == [f"PC{j:02d}" for j in range(1, 6)]
    assert keys["PC02"].value == pytest.approx(1.5) and keys["PC02"].slider_min == -3.0
    assert obj.data.shape_keys.animation_data is not None
    assert obj.parent.type == "ARMATURE" and len(obj.vertex_groups) == n_groups
    assert obj.parent.animation_data is not None and obj.parent.animation_data.action is not None
    assert tuple(obj.parent.pose.bones["shin_l"].rotation_euler) == pytest.approx((0.7, 0.0, 0.0))
    bpy.context.scene.frame_set(1)
    assert not np.allclose(_ev(obj), humanoid_model.mean, atol=1.0)  # keyed shape + pose evaluate
    assert obj.bodymodel.components[0].explained == pytest.approx(humanoid_model.explained_ratio[0], rel=1e-6)


# ------------------------------------------------------------------------------ registration

def test_register_without_template_or_landmarks_is_a_report(scene, scan_dir, bare_scan):
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    with pytest.raises(RuntimeError, match="template"):
        bpy.ops.bodymodel.register_scans()
    scene.bodymodel.template = bpy.data.objects["s00"]
    bpy.ops.bodymodel.import_scans(filepath=str(bare_scan))
    with pytest.raises(RuntimeError, match="bare"):
        bpy.ops.bodymodel.register_scans()


def test_template_without_landmarks_is_a_report(scene, bare_scan):
    bpy.ops.bodymodel.import_scans(filepath=str(bare_scan))
    obj = bpy.data.objects["bare"]
    _select_only(obj)
    bpy.ops.bodymodel.set_template()
    with pytest.raises(RuntimeError, match="landmarks"):
        bpy.ops.bodymodel.register_scans()


def test_outliers_are_flagged_against_the_population(scene, scan_dir):
    from bodymodel.blender import scans
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    regs = sorted(scans.registered_objects(), key=lambda o: o.name)
    assert len(regs) == 5 and not any(o.bodymodel.outlier for o in regs)
    for i, o in enumerate(regs):  # a tight population, and one scan whose rays went 3x as far
        o.bodymodel.qa_hit, o.bodymodel.qa_distance = 0.95 + 0.002 * i, 1.0 + 0.01 * i
    regs[2].bodymodel.qa_distance = 3.0
    out = scans.update_outliers(0.8)
    assert [o.name for o in out] == [regs[2].name]
    assert regs[2].bodymodel.status == "outlier" and regs[2].bodymodel.scan.bodymodel.outlier
    regs[2].bodymodel.qa_distance = 1.0
    regs[4].bodymodel.qa_hit = 0.86  # above the absolute 0.8, far below the others
    assert [o.name for o in scans.update_outliers(0.8)] == [regs[4].name]
    assert regs[2].bodymodel.status == "registered" and not regs[2].bodymodel.outlier


def test_confidence_attribute_is_the_core_ramp(scene, scan_dir):
    from bodymodel.core.pipeline import confidence_colors
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s01.ply"))
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    scene.bodymodel.template = bpy.data.objects["s00"]
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    reg = bpy.data.objects["s01.reg"]
    attr = reg.data.color_attributes["confidence"]
    got = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", got)
    got = got.reshape(-1, 4)
    assert np.all(got[:, 3] == 1.0)
    # the ramp is the core's (the files' colours): green end and red end, same uint8 values
    rgb8 = np.round(got[:, :3] * 255.0).astype(np.uint8)
    assert {tuple(c) for c in rgb8} <= {tuple(c) for c in confidence_colors(np.linspace(0, 1, 100001))}
    assert rgb8[:, 1].mean() > rgb8[:, 0].mean()  # mostly confident hits: the green end


def test_build_model_needs_registered_scans(scene, scan_dir):
    bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / "s00.ply"))
    scene.bodymodel.template = bpy.data.objects["s00"]
    with pytest.raises(RuntimeError, match="registered"):
        bpy.ops.bodymodel.build_model()


def test_register_and_build_model(scene, scan_dir):
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    regs = [o for o in bpy.data.collections["Registered"].objects if o.bodymodel.role == "REGISTERED"]
    assert len(regs) == 5
    k = len(bpy.data.objects["s00"].data.vertices)
    for o in regs:
        assert len(o.data.vertices) == k
        assert o.data.color_attributes.get("confidence") is not None
        assert 0.0 <= o.bodymodel.qa_hit <= 1.0
    scene.bodymodel.n_components = 10
    for o in regs:
        o.bodymodel.outlier = False
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}
    model = bpy.data.objects["BodyModel"]
    names = [kb.name for kb in model.data.shape_keys.key_blocks]
    assert names == ["Basis", "PC01", "PC02", "PC03", "PC04"]  # N-1 = 4 components
    assert model.parent is not None and model.parent.type == "ARMATURE"


def test_register_with_each_refinement(scene, scan_dir):
    """The Refinement option reaches the core: the smooth fit (default) and NICP each move the
    registration off the plain rays', and differ from each other."""
    import numpy as np
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]

    def registered_vertices():
        regs = {o.name: o for o in bpy.data.collections["Registered"].objects if o.bodymodel.role == "REGISTERED"}
        obj = next(o for n, o in sorted(regs.items()) if "s01" in n)
        v = np.zeros(len(obj.data.vertices) * 3, np.float32)
        obj.data.vertices.foreach_get("co", v)
        return v.reshape(-1, 3).astype(np.float64)

    assert scene.bodymodel.refine == "smooth"
    results = {}
    for refine in ("none", "nicp", "smooth"):
        scene.bodymodel.refine = refine
        assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
        results[refine] = registered_vertices()
    rays = results["none"]
    diag = np.linalg.norm(rays.max(0) - rays.min(0))
    for refine in ("nicp", "smooth"):
        x = results[refine]
        assert x.shape == rays.shape and np.all(np.isfinite(x))
        moved = np.linalg.norm(x - rays, axis=1)
        assert moved.max() > 1e-4 * diag          # the refinement ran
        assert np.median(moved) < 0.05 * diag     # and stayed a registration of the same scan
    assert np.abs(results["smooth"] - results["nicp"]).max() > 1e-4 * diag


def test_model_prior_rounds_re_register_the_registered_scans(scene, scan_dir):
    import numpy as np
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]
    with pytest.raises(RuntimeError, match="at least 3 scans registered"):   # nothing registered yet
        bpy.ops.bodymodel.prior_rounds()
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    regs = sorted((o for o in bpy.data.collections["Registered"].objects if o.bodymodel.role == "REGISTERED"),
                  key=lambda o: o.name)

    def verts(o):
        v = np.zeros(len(o.data.vertices) * 3, np.float32)
        o.data.vertices.foreach_get("co", v)
        return v.reshape(-1, 3).astype(np.float64)

    before = [verts(o) for o in regs]
    scene.bodymodel.prior_rounds = 1
    scene.bodymodel.prior_components = 3
    assert bpy.ops.bodymodel.prior_rounds() == {"FINISHED"}
    after = [verts(o) for o in regs]
    assert "model-prior rounds done" in scene.bodymodel.job_status
    diag = np.linalg.norm(np.ptp(before[0], axis=0))
    moved = [np.linalg.norm(a - b, axis=1) for a, b in zip(after, before)]
    assert all(np.all(np.isfinite(a)) for a in after)
    assert max(m.max() for m in moved) > 1e-4 * diag          # the round changed the registrations
    assert max(float(np.median(m)) for m in moved) < 0.05 * diag   # and kept them on their scans


# ------------------------------------------------------------------------------ to-blend

def _to_blend():
    import importlib.util
    from conftest import REPO
    spec = importlib.util.spec_from_file_location("bodymodel_to_blend", REPO / "addon" / "to_blend.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_to_blend_builds_and_saves_the_rigged_model(scene, humanoid_model, tmp_path):
    from bodymodel.core.model_file import BodyModelData, save_model
    m = humanoid_model
    path = tmp_path / "m.npz"
    save_model(path, BodyModelData(mean=m.mean, components=m.components, variances=m.variances,
                                   explained_ratio=m.explained_ratio, faces=m.faces,
                                   landmark_names=m.landmark_names,
                                   template_landmarks=m.template_landmarks, metadata={"units": "mm"}))
    tb = _to_blend()
    out = tmp_path / "out.blend"
    assert tb.main(["x", "--", "--model", str(path), "--out", str(out)]) == 0
    out2 = tmp_path / "out2.blend"
    assert tb.main(["x", "--", "--model", str(path), "--out", str(out2), "--template-blend", str(out)]) == 0
    bpy.ops.wm.open_mainfile(filepath=str(out2))
    obj = bpy.data.objects["BodyModel"]
    assert len(obj.data.shape_keys.key_blocks) == 6 and obj.parent.name == "BodyModel.Rig"
    # the template's objects are gone; the rig's hidden deform armature stays (live_joints)
    assert sorted(o.name for o in bpy.data.objects) == ["BodyModel", "BodyModel.Rig", "BodyModel.Rig.deform"]
    assert obj.modifiers["Armature"].object == bpy.data.objects["BodyModel.Rig.deform"]
    assert tb.main(["x", "--", "--model", str(tmp_path / "none.npz"), "--out", str(out)]) == 1


# ------------------------------------------------------------------------------ the job

def test_registration_job_cancel_keeps_finished_work(addon, tmp_path):
    import time
    from bodymodel.blender.ops_register import RegistrationJob
    job = RegistrationJob(str(tmp_path), [("a", None, {}), ("b", None, {}), ("c", None, {})], ("b",),
                          "job_work:upper_gated").start()
    got = []
    t_end = time.time() + 20
    while not got and time.time() < t_end:
        got += job.poll()
        time.sleep(0.01)
    assert [g[1] for g in got] == ["A"]
    while not (tmp_path / "started-b").exists() and time.time() < t_end:
        time.sleep(0.01)
    job.cancel()   # b in flight: dropped; c never starts
    (tmp_path / "open").touch()
    job.join(5)
    got += job.poll()
    assert [g[1] for g in got] == ["A"] and job.finished and not (tmp_path / "started-c").exists()


def test_registration_job_keeps_the_timer_ticks_short(scene, scan_dir):
    import time
    from bodymodel.blender import ops_register
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]
    template, core_t, faces, jobs, options = ops_register.prepare(bpy.context, False)
    job = ops_register.RegistrationJob(core_t, jobs * 3, options).start()
    running = ops_register.RunningJob(job, template.name, faces)
    worst, ticks = 0.0, 0
    while True:  # what the modal operator does on each 0.1 s timer event: poll AND store
        t0 = time.perf_counter()
        finished = running.tick(bpy.context)
        worst, ticks = max(worst, time.perf_counter() - t0), ticks + 1
        if finished:
            break
        time.sleep(0.005)
    assert job.received == 15 and running.failed == [] and running.done == 15
    print(f"\nlongest timer tick (poll + store): {worst:.3f} s (measured in bench/bench_addon.py)")
    assert ticks >= 15  # one stored result per tick at most
    assert len(bpy.data.collections["Registered"].objects) == 5  # the same 5 scans, stored again


def test_remove_floor_on_the_panel_reaches_the_registration(scene, scan_dir):
    from bodymodel.blender import ops_register
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]
    sp = scene.bodymodel
    assert sp.remove_floor and sp.mode == "robust"   # on by default, as on the command line
    assert ops_register.prepare(bpy.context, False)[4].floor == "remove"
    try:   # the scene's settings outlive the test (clear_scene empties the file, not them)
        sp.remove_floor = False
        assert ops_register.prepare(bpy.context, False)[4].floor == "keep"
        sp.remove_floor, sp.mode = True, "paper"   # greyed out there: the paper's chain
        assert ops_register.prepare(bpy.context, False)[4].floor == "keep"
    finally:
        sp.remove_floor, sp.mode = True, "robust"


def _prepared_results(scene, scan_dir):
    from bodymodel.blender import ops_register
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]
    template, core_t, faces, jobs, options = ops_register.prepare(bpy.context, False)
    from bodymodel.core.pipeline import register_for_job
    done = {name: register_for_job(core_t, options, name, mesh, lms) for name, mesh, lms in jobs[:3]}
    return template, faces, jobs, done


def test_esc_stores_the_results_already_finished(scene, scan_dir, tmp_path):
    import time
    from bodymodel.blender import ops_register
    template, faces, jobs, done = _prepared_results(scene, scan_dir)
    gate = tmp_path / "gate"
    gate.mkdir()
    job = ops_register.RegistrationJob(done, jobs, str(gate), "job_work:from_done").start()
    running = ops_register.RunningJob(job, template.name, faces)
    t_end = time.time() + 20
    while job._run.finished_count() < 3 and time.time() < t_end:
        time.sleep(0.01)
    assert running.tick(bpy.context) is False and running.done == 1  # one stored per tick
    running.cancel_and_drain(bpy.context)  # ESC: the two finished but not yet stored are kept
    (gate / "open").touch()
    job.join(5)
    assert running.done == 3 and running.failed == []
    assert sorted(o.name for o in bpy.data.collections["Registered"].objects) == sorted(f"{n}.reg" for n in done)
    level, text = ops_register.summary(running.done, job.total, running.failed, cancelled=True)
    assert level == "INFO" and "cancelled: 3 of 5 registered" in text


def test_template_deleted_during_the_job_is_a_failure_sentence(scene, scan_dir):
    import time
    from bodymodel.blender import ops_register
    template, faces, jobs, done = _prepared_results(scene, scan_dir)
    job = ops_register.RegistrationJob(done, jobs[:3], None, "job_work:from_done").start()
    running = ops_register.RunningJob(job, template.name, faces)
    bpy.data.objects.remove(template, do_unlink=True)
    t_end = time.time() + 10
    while not running.tick(bpy.context) and time.time() < t_end:
        time.sleep(0.01)
    assert running.done == 0 and len(running.failed) == 3
    assert all("template 's00' was deleted" in f for f in running.failed)
    level, text = ops_register.summary(0, 3, running.failed, cancelled=False)
    assert level == "ERROR" and text.startswith("No scan was registered: s00: the template")
    assert ops_register.summary(0, 3, [], cancelled=False) == ("ERROR", "No scan was registered.")


def test_a_running_job_is_not_saved_in_the_blend(scene):
    from bodymodel.blender import ops_register
    assert "job_running" not in scene.bodymodel.bl_rna.properties.keys()
    assert ops_register.job_running() is False


# ------------------------------------------------------------------------------ no native module

_NO_NATIVE_SCRIPT = r'''
import os, sys
import bpy, addon_utils
bpy.ops.preferences.addon_install(filepath=os.environ["ZIP"], overwrite=True)
addon_utils.modules_refresh()
mod = addon_utils.enable("bodymodel", default_set=True, handle_error=None)
print("ENABLED", mod is not None)
try:
    bpy.ops.bodymodel.register_scans()
    print("MSG none")
except RuntimeError as exc:
    print("MSG", str(exc).strip())
addon_utils.disable("bodymodel", default_set=True)
'''


def test_missing_native_module_is_one_sentence(addon, tmp_path):
    import importlib.util
    import subprocess
    import sys
    from conftest import REPO
    spec = importlib.util.spec_from_file_location("build_zip", REPO / "addon" / "build_zip.py")
    bz = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bz)
    zip_path = bz.build_zip(tmp_path / "nobuild", tmp_path / "nonative.zip", allow_missing_native=True)
    script = tmp_path / "s.py"
    script.write_text(_NO_NATIVE_SCRIPT)
    if bpy.app.binary_path and "python" not in Path(bpy.app.binary_path).name:
        cmd = [bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1",
               "--python", str(script)]
    else:
        cmd = [sys.executable, str(script)]
    # its own user resources too: a Blender 4.2+ starting on this session's would sync the extension
    # wheels to its own (none enabled) and remove the native module this session loaded
    env = dict(os.environ, ZIP=str(zip_path), BLENDER_USER_SCRIPTS=str(tmp_path / "user"),
               BLENDER_USER_RESOURCES=str(tmp_path / "res"))
    env.pop("PYTHONPATH", None)
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "ENABLED True" in out.stdout
    msg = next(line for line in out.stdout.splitlines() if line.startswith("MSG"))
    assert "native module could not be loaded" in msg and "Traceback" not in out.stdout + out.stderr


# ------------------------------------------------------------------------------ sample data

def _end_to_end(scene, folder, names, n_components=10):
    import time
    from bodymodel.core import rig_layout
    for n in names:
        assert bpy.ops.bodymodel.import_scans(filepath=str(folder / f"{n}.ply")) == {"FINISHED"}
    scene.bodymodel.template = bpy.data.objects[names[0]]
    t0 = time.perf_counter()
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    t_reg = time.perf_counter() - t0
    regs = [o for o in bpy.data.collections["Registered"].objects]
    assert len(regs) == len(names)
    hits = [o.bodymodel.qa_hit for o in regs]
    assert min(hits) > 0.5, hits
    for o in regs:
        o.bodymodel.outlier = False
    scene.bodymodel.n_components = n_components
    t0 = time.perf_counter()
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}
    t_build = time.perf_counter() - t0
    model = bpy.data.objects["BodyModel"]
    t = min(n_components, len(names) - 1)
    assert len(model.data.shape_keys.key_blocks) == t + 1
    arm = model.parent
    assert set(rig_layout.BONE_NAMES) <= set(arm.data.bones.keys())
    rest = _ev(model)
    pb = arm.pose.bones["lower_arm_r"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (math.radians(70), 0, 0)
    bpy.context.view_layer.update()
    moved = np.linalg.norm(_ev(model) - rest, axis=1)
    lms = {lm.name: np.array(lm.co) for lm in model.bodymodel.landmarks}
    Vm = np.array([v.co for v in model.data.vertices])
    near = lambda p, r: np.linalg.norm(Vm - p, axis=1) < r  # noqa: E731
    assert moved[near(lms["dactylion_r"], 40)].min() > 50.0  # mm: the right hand swings
    assert moved[near(lms["dactylion_l"], 40)].max() < 1.0
    assert moved[near(lms["vertex"], 60)].max() < 1.0
    print(f"\n{len(names)} scans ({len(scene.bodymodel.template.data.vertices)} template vertices): "
          f"register {t_reg:.2f} s, build {t_build:.2f} s on Blender {bpy.app.version_string}")


def test_sample_population_end_to_end(scene, sample_scans):
    names = sorted(p.name.split(".")[0] for p in sample_scans.glob("*.ply"))[:5]
    _end_to_end(scene, sample_scans, names)


def test_shared_population_end_to_end(scene, shared_scans):
    _end_to_end(scene, shared_scans, ["mh000", "mh001", "mh002", "mh003"])


_EXTENSION_SCRIPT = r'''
import os, sys, importlib
import bpy, addon_utils
r = bpy.ops.extensions.package_install_files(filepath=os.environ["ZIP"], repo="user_default",
                                              enable_on_install=True)
names = [k for k in bpy.context.preferences.addons.keys() if k.endswith(".bodymodel")]
print("ENABLED", names)
common = importlib.import_module(names[0] + ".blender.common")
print("NATIVE", common.native_problem())
addon_utils.disable(names[0])
'''


@pytest.mark.skipif(tuple(bpy.app.version) < (4, 2, 0), reason="extensions exist from Blender 4.2 on")
def test_installs_as_a_4x_extension(addon, tmp_path):
    import subprocess
    import sys
    from conftest import REPO
    import importlib.util
    spec = importlib.util.spec_from_file_location("build_zip", REPO / "addon" / "build_zip.py")
    bz = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bz)
    build = Path(os.environ.get("BODYMODEL_BUILD_DIR", REPO / "build"))
    zip_path = bz.build_zip(build, tmp_path / "ext.zip", layout="extension")
    script = tmp_path / "s.py"
    script.write_text(_EXTENSION_SCRIPT)
    cmd = ([bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(script)]
           if bpy.app.binary_path and "python" not in Path(bpy.app.binary_path).name
           else [sys.executable, str(script)])
    env = dict(os.environ, ZIP=str(zip_path), BLENDER_USER_RESOURCES=str(tmp_path / "res"),
               BLENDER_USER_SCRIPTS=str(tmp_path / "scripts"))  # no legacy copy on sys.path
    env.pop("PYTHONPATH", None)
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "ENABLED ['bl_ext.user_default.bodymodel']" in out.stdout, out.stdout + out.stderr
    native = next(line for line in out.stdout.splitlines() if line.startswith("NATIVE"))
    assert native == "NATIVE None", native  # the compiled module loads inside bl_ext.user_default.bodymodel


def test_automatic_weights_or_fallback_deform(scene, humanoid_model):
    from bodymodel.blender import model_object
    obj = model_object.create_body_model(humanoid_model, weights="auto")
    arm = obj.parent
    assert arm is not None and len(obj.vertex_groups) >= 21
    assert all(any(g.weight > 0 for g in v.groups) for v in obj.data.vertices)
    rest = _ev(obj)
    assert np.allclose(rest, humanoid_model.mean, atol=1e-2)
    pb = arm.pose.bones["thigh_r"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (math.radians(45), 0, 0)
    bpy.context.view_layer.update()
    moved = np.linalg.norm(_ev(obj) - rest, axis=1)
    lm = dict(zip(humanoid_model.landmark_names, humanoid_model.template_landmarks))
    near = np.linalg.norm(humanoid_model.mean - lm["calcaneus_posterior_r"], axis=1) < 60
    assert moved[near].min() > 100.0


def test_to_blend_render_writes_a_picture(scene, humanoid_model, tmp_path):
    from bodymodel.core.model_file import BodyModelData, save_model
    m = humanoid_model
    path = tmp_path / "m.npz"
    save_model(path, BodyModelData(mean=m.mean, components=m.components, variances=m.variances,
                                   explained_ratio=m.explained_ratio, faces=m.faces,
                                   landmark_names=m.landmark_names,
                                   template_landmarks=m.template_landmarks, metadata={"units": "mm"}))
    png = tmp_path / "pic.png"
    assert _to_blend().main(["x", "--", "--model", str(path), "--out", str(tmp_path / "o.blend"),
                             "--render", str(png), "--samples", "1"]) == 0
    assert png.is_file() and png.stat().st_size > 1000


def test_a_failing_scan_is_reported_and_the_others_kept(scene, scan_dir):
    from bodymodel.blender import landmark_data
    for n in ("s00", "s01", "s02"):
        bpy.ops.bodymodel.import_scans(filepath=str(scan_dir / f"{n}.ply"))
    bad = bpy.data.objects["s01"]
    landmark_data.set_landmarks(bad, {lm.name: (1.0, 2.0, 3.0) for lm in bad.bodymodel.landmarks})
    scene.bodymodel.template = bpy.data.objects["s00"]
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    assert bad.bodymodel.status == "failed"
    assert "2 of 3 registered, 1 failed" in scene.bodymodel.job_status
    assert {o.name for o in bpy.data.collections["Registered"].objects} == {"s00.reg", "s02.reg"}
