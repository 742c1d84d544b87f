"""The add-on registers on the template prepared as the command line's default prepares it
(robust mode, Prepare Template on): a template with a hole gives registered meshes and a model
without it, the preparation is made once per template (cached in the .blend), paper mode and
Prepare Template off register on the template as it is."""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
import pytest

from conftest import clear_scene  # noqa: F401  (the scene fixture empties the file)


def _boundary_edges(me) -> int:
    """Edges of the mesh on its boundary loops (core template_prep.boundary_loops; 0 when closed)."""
    from bodymodel.blender import meshdata
    from bodymodel.core.template_prep import boundary_loops
    return sum(len(loop) for loop in boundary_loops(meshdata.get_triangles(me)))


@pytest.fixture(scope="module")
def holed_dir(sample_scans, tmp_path_factory) -> Path:
    """mq001..mq003 of the bundled mannequins beside 'holed': mq000 (one closed piece, 5.5k
    vertices) with the faces around its vertex farthest from every landmark removed (one hole,
    away from the landmarks), unused vertices dropped."""
    from bodymodel.core import landmarks as core_lm
    from bodymodel.core import mesh_io
    d = tmp_path_factory.mktemp("holed")
    src = Path(sample_scans)
    mesh = mesh_io.read_mesh(src / "mq000.ply")
    lms = core_lm.read_landmarks(src / "mq000.landmarks.json")
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces, np.int64)
    pts = np.array(list(lms.values()))
    far = int(np.argmax(np.min(np.linalg.norm(V[:, None] - pts[None], axis=2), axis=1)))
    ring = np.unique(F[np.any(F == far, axis=1)])
    F = F[~np.any(np.isin(F, ring), axis=1)]        # the 2-ring's faces go
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    mesh_io.write_mesh(d / "holed.ply", V[used], remap[F])
    core_lm.write_landmarks(d / "holed.landmarks.json", lms)
    for n in ("mq001", "mq002", "mq003"):
        (d / f"{n}.ply").symlink_to(src / f"{n}.ply")
        (d / f"{n}.landmarks.json").symlink_to(src / f"{n}.landmarks.json")
    return d


@pytest.fixture
def count_preparations(monkeypatch):
    """The calls of core pipeline.prepare_template (the one preparation) in this test."""
    from bodymodel.core import pipeline
    calls = []
    real = pipeline.prepare_template

    def counted(template, **kw):
        calls.append(template.vertex_count)
        return real(template, **kw)
    monkeypatch.setattr(pipeline, "prepare_template", counted)
    return calls


def _setup(scene, holed_dir):
    assert bpy.ops.bodymodel.import_scans(directory=str(holed_dir), folder=True) == {"FINISHED"}
    template = bpy.data.objects["holed"]
    scene.bodymodel.template = template
    return template


def _registered():
    from bodymodel.blender import scans
    return sorted(scans.registered_objects(), key=lambda o: o.name)


def test_a_template_with_a_hole_registers_and_models_without_it(scene, holed_dir, count_preparations):
    template = _setup(scene, holed_dir)
    assert _boundary_edges(template.data) > 0 and scene.bodymodel.prepare_template
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    prepared = template.bodymodel.prepared
    assert prepared is not None and prepared.bodymodel.role == "PREPARED"
    assert prepared.name == "holed.prepared" and _boundary_edges(prepared.data) == 0
    k = len(prepared.data.vertices)
    assert k > len(template.data.vertices)               # the hole's new vertices (no decimation at 5.5k)
    assert count_preparations == [len(template.data.vertices)]
    assert "prepared template 'holed.prepared'" in scene.bodymodel.job_status
    regs = _registered()
    assert len(regs) == 4
    for o in regs:
        assert len(o.data.vertices) == k and _boundary_edges(o.data) == 0
    # the re-snapped landmarks lie on the prepared mesh (the rig and the model's landmarks use them)
    assert set(prepared.bodymodel.landmarks.keys()) == set(template.bodymodel.landmarks.keys())
    scene.bodymodel.n_components = 3
    for o in regs:
        o.bodymodel.outlier = False
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}
    model = bpy.data.objects["BodyModel"]
    assert len(model.data.vertices) == k and _boundary_edges(model.data) == 0
    scene.bodymodel.prior_rounds, scene.bodymodel.prior_components = 1, 2
    assert bpy.ops.bodymodel.prior_rounds() == {"FINISHED"}   # it finds the 4 in the prepared topology
    assert "4 scans" in scene.bodymodel.job_status


def test_the_preparation_is_cached_per_template(scene, holed_dir, count_preparations):
    template = _setup(scene, holed_dir)
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    prepared, me = template.bodymodel.prepared, template.bodymodel.prepared.data
    first = {o.name: np.array([v.co for v in o.data.vertices]) for o in _registered()}
    assert len(count_preparations) == 1
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}      # unchanged: not prepared again
    assert len(count_preparations) == 1 and "prepared before" in scene.bodymodel.job_status
    assert template.bodymodel.prepared == prepared and prepared.data == me
    assert len([o for o in bpy.data.objects if o.bodymodel.role == "PREPARED"]) == 1
    for o in _registered():   # the same arrays as the first run's (the stored mesh both times)
        assert np.array_equal(np.array([v.co for v in o.data.vertices]), first[o.name])
    template.bodymodel.landmarks["vertex"].co[2] -= 1.0   # a landmark moved: prepared again, in place
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    assert len(count_preparations) == 2 and template.bodymodel.prepared == prepared
    assert prepared.data != me
    assert len([o for o in bpy.data.objects if o.bodymodel.role == "PREPARED"]) == 1


def test_paper_mode_and_prepare_off_register_on_the_template_as_it_is(scene, holed_dir, count_preparations):
    template = _setup(scene, holed_dir)
    n = len(template.data.vertices)
    for setting in ("paper", "off"):
        if setting == "paper":
            scene.bodymodel.mode = "paper"
        else:
            scene.bodymodel.mode, scene.bodymodel.prepare_template = "robust", False
        assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}, setting
        assert count_preparations == [] and template.bodymodel.prepared is None, setting
        for o in _registered():
            assert len(o.data.vertices) == n and _boundary_edges(o.data) == _boundary_edges(template.data) > 0
        for o in _registered():
            o.bodymodel.outlier = False
        assert bpy.ops.bodymodel.build_model() == {"FINISHED"}
        assert len(bpy.data.objects["BodyModel"].data.vertices) == n
    # back on: registered again on the prepared topology
    scene.bodymodel.prepare_template = True
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    k = len(template.bodymodel.prepared.data.vertices)
    assert k != n and all(len(o.data.vertices) == k for o in _registered())


def test_a_clean_template_is_used_as_it_is_and_remembered(scene, holed_dir, count_preparations):
    """A closed template within the size comes out of the preparation unchanged: registered as
    it is (its own topology, no prepared object), and not prepared again on the next run."""
    _setup(scene, holed_dir)
    template = bpy.data.objects["mq001"]
    scene.bodymodel.template = template
    for _ in range(2):
        assert bpy.ops.bodymodel.register_scans(only_selected=False) == {"FINISHED"}
    assert len(count_preparations) == 1 and template.bodymodel.prepared is None
    assert all(len(o.data.vertices) == len(template.data.vertices) for o in _registered())
    assert not any(o.bodymodel.role == "PREPARED" for o in bpy.data.objects)


def test_a_template_in_pieces_is_registered_as_it_is_and_says_why(scene, scan_dir, count_preparations):
    """The preparation keeps the largest piece only: the test humanoid (15 separate tubes, the
    landmarks on all of them) would lose its landmarks, so it is registered as it is, the status
    line says why, and the next run does not try again."""
    bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True)
    template = bpy.data.objects["s00"]
    scene.bodymodel.template = template
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    status = scene.bodymodel.job_status
    assert "as it is, not prepared: it is in pieces" in status, status
    assert "lacks the landmark(s)" in status
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    assert len(count_preparations) == 1 and template.bodymodel.prepared is None
    assert "not prepared: it is in pieces" in scene.bodymodel.job_status
    assert all(len(o.data.vertices) == len(template.data.vertices) for o in _registered())


def test_prepared_object_taken_away_during_the_job_is_stored_again(scene, holed_dir):
    """An undo while the job runs can take the prepared object away (it came with the first
    result's step): the next result stores it again, so results and object agree."""
    from bodymodel.blender import ops_register
    template = _setup(scene, holed_dir)
    template_obj, core_t, faces, jobs, options = ops_register.prepare(bpy.context, False)
    k = core_t.vertex_count
    assert core_t.preparation["key"] and len(faces) == len(template.bodymodel.prepared.data.polygons)
    bpy.data.objects.remove(template.bodymodel.prepared, do_unlink=True)
    assert template.bodymodel.prepared is None
    running = ops_register.RunningJob(ops_register.RegistrationJob(core_t, jobs[:2], options), template_obj.name,
                                      faces, core_t)
    running.job.run_here(lambda item: running.store(bpy.context, [item]))
    assert running.failed == [] and running.done == 2
    prepared = template.bodymodel.prepared
    assert prepared is not None and len(prepared.data.vertices) == k
    assert all(len(o.data.vertices) == k for o in _registered())


def test_a_failed_preparation_is_a_sentence_and_writes_nothing(scene, holed_dir, monkeypatch):
    from bodymodel.core import pipeline

    def fails(template, **kw):
        raise ValueError("decimate: the mesh collapsed")
    monkeypatch.setattr(pipeline, "prepare_template", fails)
    template = _setup(scene, holed_dir)
    with pytest.raises(RuntimeError, match="The template 'holed' could not be prepared .*collapsed.*Prepare Template"):
        bpy.ops.bodymodel.register_scans()
    assert template.bodymodel.prepared is None and template.bodymodel.prepared_key == ""
    assert _registered() == [] and not any(o.bodymodel.role == "PREPARED" for o in bpy.data.objects)


def test_a_rigged_template_is_registered_as_it_is_so_its_rig_carries(scene, holed_dir, count_preparations):
    """An artist's rigged mesh as the template (the holed mannequin with an armature and a vertex
    group): not prepared, the status says why, and the model built from the registrations has
    the template's topology and carries its rig's bones, also when the template had been
    prepared before it was rigged (that preparation is dropped)."""
    template = _setup(scene, holed_dir)
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}   # unrigged first: prepared
    assert template.bodymodel.prepared is not None
    count_preparations.clear()
    arm = bpy.data.objects.new("artist_rig", bpy.data.armatures.new("artist_rig"))
    scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    bone = arm.data.edit_bones.new("root")
    bone.head, bone.tail = (0.0, 0.0, 0.0), (0.0, 0.0, 0.5)
    bpy.ops.object.mode_set(mode="OBJECT")
    template.vertex_groups.new(name="root").add(list(range(len(template.data.vertices))), 1.0, "REPLACE")
    template.modifiers.new("Armature", "ARMATURE").object = arm
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    assert "not prepared: it is rigged" in scene.bodymodel.job_status, scene.bodymodel.job_status
    assert count_preparations == [] and template.bodymodel.prepared is None
    n = len(template.data.vertices)
    assert all(len(o.data.vertices) == n for o in _registered())
    for o in _registered():
        o.bodymodel.outlier = False
    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}
    body = bpy.data.objects["BodyModel"]
    assert len(body.data.vertices) == n and body.parent is not None
    assert [b.name for b in body.parent.data.bones] == ["root"]


def test_an_unwelded_template_is_welded_when_prepared_and_refused_as_it_is(scene, holed_dir, tmp_path):
    """The holed mannequin as a triangle soup (every face its own corners, as some exporters write
    it; imported among the scans, so it is registered too): prepared, the registrations are closed
    meshes on the welded surface; with Prepare Template off, Register Scans stops with the core's
    sentence saying what to do, and registers nothing."""
    from bodymodel.core import mesh_io
    mesh = mesh_io.read_mesh(holed_dir / "holed.ply")
    F = np.asarray(mesh.faces)
    mesh_io.write_mesh(tmp_path / "soup.ply", np.asarray(mesh.vertices)[F.reshape(-1)],
                       np.arange(F.size, dtype=np.int32).reshape(-1, 3))
    (tmp_path / "soup.landmarks.json").write_bytes((holed_dir / "holed.landmarks.json").read_bytes())
    for n in ("mq001", "mq002"):
        for suffix in (".ply", ".landmarks.json"):
            (tmp_path / f"{n}{suffix}").symlink_to(holed_dir / f"{n}{suffix}")
    assert bpy.ops.bodymodel.import_scans(directory=str(tmp_path), folder=True) == {"FINISHED"}
    template = bpy.data.objects["soup"]
    assert len(template.data.vertices) == F.size
    scene.bodymodel.template = template
    scene.bodymodel.mode, scene.bodymodel.prepare_template = "robust", False
    try:
        with pytest.raises(RuntimeError, match="The template 'soup': .* lie exactly on another one .*Merge by Distance"):
            bpy.ops.bodymodel.register_scans()
        assert _registered() == []
    finally:
        scene.bodymodel.prepare_template = True
    assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
    k = len(template.bodymodel.prepared.data.vertices)
    assert k < F.size and _boundary_edges(template.bodymodel.prepared.data) == 0
    regs = _registered()
    assert len(regs) == 3 and all(len(o.data.vertices) == k and _boundary_edges(o.data) == 0 for o in regs)
