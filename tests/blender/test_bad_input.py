"""Bad input on the Blender side: each is a report (no traceback, no crash) and keeps the artist's
landmarks; a registration that fails QA is flagged in the scan list and left out of Build Model
unless the artist includes it."""
from __future__ import annotations

import time

import bpy
import numpy as np
import pytest

from conftest import clear_scene  # noqa: F401  (the scene fixture empties the file)


def _select_only(obj):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def _landmarks(obj):
    return {lm.name: tuple(lm.co) for lm in obj.bodymodel.landmarks}


def _import(scene, scan_dir):
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    scene.bodymodel.template = bpy.data.objects["s00"]
    return sorted((o for o in bpy.data.objects if o.bodymodel.role == "SCAN"), key=lambda o: o.name)


def _fold(obj):
    """Wrists and knees exchanged: every landmark still on the surface and on its side."""
    from bodymodel.blender import landmark_data
    lms = landmark_data.get_landmarks(obj)
    for side in "lr":
        a, b = f"radial_styloid_{side}", f"femoral_lateral_epicondyle_{side}"
        lms[a], lms[b] = lms[b], lms[a]
    landmark_data.set_landmarks(obj, lms)


# ------------------------------------------------------------------------------ the QA gate

def test_a_scan_that_fails_qa_is_flagged_and_left_out_of_build_model(scene, scan_dir):
    from bodymodel.blender import scans
    objs = _import(scene, scan_dir)
    victim = objs[3]
    _fold(victim)
    kept = _landmarks(victim)
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    assert victim.bodymodel.qa_failed and victim.bodymodel.outlier and victim.bodymodel.status == "failed QA"
    assert "failed QA" in victim.bodymodel.qa_reason and "rays hit" in victim.bodymodel.qa_reason
    assert not any(o.bodymodel.qa_failed for o in objs if o is not victim)
    assert _landmarks(victim) == kept                               # the artist's landmarks untouched
    reg = bpy.data.objects[f"{victim.name}.reg"]                    # kept to look at, flagged
    assert reg.bodymodel.qa_failed
    from bodymodel.blender.ops_model import build_model_data
    left_out = []
    model = build_model_data(bpy.context, left_out=left_out)
    assert model.metadata["n_scans"] == len(objs) - 1
    assert [n for n, _ in left_out] == [reg.name] and "failed QA" in left_out[0][1]
    victim.bodymodel.include_in_model = True                        # the artist takes it in
    left_out = []
    assert build_model_data(bpy.context, left_out=left_out).metadata["n_scans"] == len(objs)
    assert left_out == []
    victim.bodymodel.include_in_model = False
    scene.bodymodel.n_components = 2
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}          # a warning report, not an error
    model_obj = bpy.data.objects["BodyModel"]
    assert len(model_obj.data.shape_keys.key_blocks) == 3
    # the population judgement after the job does not clear the QA verdict
    scans.update_outliers(scene.bodymodel.outlier_threshold)
    assert victim.bodymodel.qa_failed and victim.bodymodel.outlier


def test_the_left_out_sentence_names_each_scan_and_what_to_do():
    from bodymodel.blender.ops_model import left_out_sentence
    text = left_out_sentence([("s03.reg", "failed QA: only 20 % of the template's rays hit the scan")])
    assert "s03.reg" in text and "20 %" in text and "Include anyway" in text
    assert left_out_sentence([]) == ""


def test_build_model_leaves_out_scans_registered_to_another_template(scene, scan_dir):
    from bodymodel.blender import scans
    from bodymodel.blender.ops_model import build_model_data
    objs = _import(scene, scan_dir)
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    other = objs[1]                          # another humanoid: another topology
    assert len(other.data.vertices) != len(objs[0].data.vertices)
    scene.bodymodel.template = other
    _select_only(objs[2])
    assert bpy.ops.bodymodel.register_scans(only_selected=True) == {"FINISHED"}
    scene.bodymodel.template = objs[0]
    left_out = []
    model = build_model_data(bpy.context, left_out=left_out)
    why = dict(left_out)[f"{objs[2].name}.reg"]
    assert f"registered to '{other.name}'" in why and f"template '{objs[0].name}'" in why
    assert model.metadata["n_scans"] == len(objs) - 1
    assert scans.same_template(scans.template_key(objs[0]), scans.template_key(objs[0]))
    assert not scans.same_template(scans.template_key(objs[0]), scans.template_key(other))
    scene.bodymodel.n_components = 2
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}


# ------------------------------------------------------------------------------ templates

def test_template_with_a_modifier_that_changes_its_mesh_is_a_report(scene, scan_dir):
    objs = _import(scene, scan_dir)
    t = objs[0]
    kept = _landmarks(t)
    mod = t.modifiers.new("Subdivision", "SUBSURF")
    mod.levels = 1
    with pytest.raises(RuntimeError, match="modifiers that change its mesh.*Subdivision"):
        bpy.ops.bodymodel.register_scans()
    assert _landmarks(t) == kept
    t.modifiers.remove(mod)
    t.modifiers.new("Smooth", "SMOOTH")   # keeps the vertex count: the registration uses the mesh as is
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}


def test_point_cloud_template_is_a_report(scene, scan_dir):
    from bodymodel.blender import landmark_data, meshdata
    objs = _import(scene, scan_dir)
    V = meshdata.get_vertices(objs[0].data)
    me = bpy.data.meshes.new("cloud")
    me.from_pydata([tuple(v) for v in V], [], [])
    cloud = bpy.data.objects.new("cloud", me)
    scene.collection.objects.link(cloud)
    landmark_data.set_landmarks(cloud, landmark_data.get_landmarks(objs[0]))
    scene.bodymodel.template = cloud
    with pytest.raises(RuntimeError, match="no faces.*point cloud"):
        bpy.ops.bodymodel.register_scans()


def test_template_landmarks_at_one_point_are_a_report_naming_the_template(scene, scan_dir):
    from bodymodel.blender import landmark_data
    objs = _import(scene, scan_dir)
    landmark_data.set_landmarks(objs[0], {n: (1.0, 2.0, 3.0) for n in landmark_data.get_landmarks(objs[0])})
    with pytest.raises(RuntimeError, match=r"template 's00'.*at one point"):
        bpy.ops.bodymodel.register_scans()


def test_quad_and_ngon_template_registers_in_its_own_topology(scene, scan_dir):
    objs = _import(scene, scan_dir)
    t = objs[0]
    _select_only(t)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.tris_convert_to_quads()
    bpy.ops.object.mode_set(mode="OBJECT")
    sizes = {len(p.vertices) for p in t.data.polygons}
    assert 4 in sizes
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    reg = bpy.data.objects[f"{objs[1].name}.reg"]
    assert len(reg.data.vertices) == len(t.data.vertices)
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}


def test_non_manifold_and_multi_piece_template_is_registered_or_reported(scene, scan_dir):
    """A fin sharing an edge with two faces (non-manifold) and a loose box far off (a second
    object joined in): a report either way, never a traceback; the landmarks stay."""
    objs = _import(scene, scan_dir)
    t = objs[0]
    kept = _landmarks(t)
    import bmesh
    bm = bmesh.new()
    bm.from_mesh(t.data)
    bm.edges.ensure_lookup_table()
    a, b = bm.edges[0].verts
    fin = bm.verts.new((a.co + b.co) / 2 + a.normal * 30.0)
    bm.faces.new((a, b, fin))                 # edge a-b now has three faces
    bm.to_mesh(t.data)
    bm.free()
    t.data.update()
    bpy.ops.mesh.primitive_cube_add(size=100.0, location=(3000.0, 0.0, 0.0))
    cube = bpy.context.active_object
    _select_only(t)
    cube.select_set(True)
    bpy.context.view_layer.objects.active = t
    bpy.ops.object.join()
    try:
        result = bpy.ops.bodymodel.register_scans()
        assert result in ({"FINISHED"}, {"CANCELLED"})
    except RuntimeError as exc:   # a report: one sentence that names the template
        assert "Traceback" not in str(exc) and "s00" in str(exc)
    assert _landmarks(t) == kept


# ------------------------------------------------------------------------------ the modal job

def _drive(running, context, timeout=300):
    t0 = time.time()
    while not running.tick(context):
        assert time.time() - t0 < timeout
        time.sleep(0.02)


def test_scan_renamed_or_deleted_while_the_job_runs(scene, scan_dir):
    """The worker keeps arrays only; the main thread finds a renamed scan again by its session id
    and reports a deleted one by name, storing every other result."""
    from bodymodel.blender import ops_register
    objs = _import(scene, scan_dir)
    template, core_t, faces, jobs, options = ops_register.prepare(bpy.context, False)
    job = ops_register.RegistrationJob(core_t, jobs, options)
    running = ops_register.RunningJob(job, template.name, faces)
    renamed, deleted = objs[1], objs[2]
    deleted_name = deleted.name
    kept = _landmarks(renamed)
    job.start()
    renamed.name = "renamed_scan"
    bpy.data.objects.remove(deleted, do_unlink=True)
    _drive(running, bpy.context)
    job.join(10)
    assert "renamed_scan.reg" in bpy.data.objects
    assert _landmarks(bpy.data.objects["renamed_scan"]) == kept
    assert any(deleted_name in f and "deleted" in f for f in running.failed), running.failed
    assert running.done == len(objs) - 1
    level, text = ops_register.summary(running.done, job.total, running.failed, False)
    assert level == "WARNING" and deleted_name in text


def test_template_renamed_while_the_job_runs_is_still_found(scene, scan_dir):
    from bodymodel.blender import ops_register
    _import(scene, scan_dir)
    template, core_t, faces, jobs, options = ops_register.prepare(bpy.context, False)
    job = ops_register.RegistrationJob(core_t, jobs[:2], options)
    running = ops_register.RunningJob(job, template.name, faces)
    job.start()
    template.name = "my_template"
    _drive(running, bpy.context)
    job.join(10)
    assert running.failed == [] and running.done == 2


# ------------------------------------------------------------------------------ models and files

def test_load_model_whose_vertex_count_is_not_the_rigged_templates(scene, scan_dir, tmp_path):
    from bodymodel.blender import model_object
    from bodymodel.core.model_file import save_model
    _import(scene, scan_dir)
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    scene.bodymodel.n_components = 2
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}
    body = bpy.data.objects["BodyModel"]
    assert model_object.is_rigged(body)
    # a model of another topology (the humanoid at another resolution)
    from humanoid import humanoid, synthetic_model
    V, F, L = humanoid(segments=12, rings=8)
    path = tmp_path / "other.npz"
    save_model(path, synthetic_model(V, F, L, n_components=3))
    scene.bodymodel.template = body                # a rigged template with another vertex count
    assert len(body.data.vertices) != len(V)
    assert bpy.ops.bodymodel.load_model(filepath=str(path)) == {"FINISHED"}
    loaded = bpy.context.active_object
    assert loaded is not None and len(loaded.data.vertices) == len(V)


def test_save_and_reopen_mid_workflow_keeps_landmarks_and_qa_flags(scene, scan_dir, tmp_path):
    objs = _import(scene, scan_dir)
    victim = objs[2]
    _fold(victim)
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    victim.bodymodel.include_in_model = False
    victim_name = victim.name                     # the objects are new ones after reopening
    marks = {o.name: _landmarks(o) for o in objs}
    path = tmp_path / "mid.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    for name, lms in marks.items():
        assert _landmarks(bpy.data.objects[name]) == lms
    v = bpy.data.objects[victim_name]
    assert v.bodymodel.qa_failed and "failed QA" in v.bodymodel.qa_reason
    assert scene.bodymodel.template is not None and scene.bodymodel.template.name == "s00"
    from bodymodel.blender.ops_model import build_model_data
    left_out = []
    build_model_data(bpy.context, left_out=left_out)
    assert [n for n, _ in left_out] == [f"{victim_name}.reg"]
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}    # the workflow goes on after reopening
