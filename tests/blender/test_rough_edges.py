"""The add-on's rough edges of issue 15, where they can be checked headless: import, the scan
list, the job's progress and status line, tooltips, Build Model's explanations."""
from __future__ import annotations

import time
from pathlib import Path

import bpy
import pytest


def _scans(scene):
    return sorted(o.name for o in bpy.data.objects if o.bodymodel.role == "SCAN")


def test_import_files_after_import_folder_imports_only_the_files_picked(scene, scan_dir):
    assert bpy.ops.bodymodel.import_scans.get_rna_type().properties["folder"].is_skip_save
    n = len(list(Path(scan_dir).glob("*.ply")))
    assert bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True) == {"FINISHED"}
    assert len(_scans(scene)) == n
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    assert bpy.ops.bodymodel.import_scans(filepath=str(Path(scan_dir) / "s01.ply")) == {"FINISHED"}
    assert _scans(scene) == ["s01"]


def test_the_import_queue_goes_one_scan_a_step_and_keeps_what_it_did(scene, scan_dir):
    """What the modal import does per timer tick (ESC = stop taking steps): progress and status
    from the queue, every finished scan kept."""
    from bodymodel.blender.ops_scans import ImportQueue
    paths = sorted(Path(scan_dir).glob("*.ply"))
    q = ImportQueue(paths, 0.001)
    assert q.progress == 0.0 and q.status() == f"importing {paths[0].name} (1/{len(paths)})"
    q.step()
    q.step()
    assert q.progress == pytest.approx(2 / len(paths)) and len(q.done) == 2
    assert q.status().startswith(f"importing {paths[2].name} (3/")
    # stopping here (ESC) leaves the two imported scans in the file
    assert _scans(scene) == sorted(p.stem for p in paths[:2])


def test_clicking_a_scan_row_selects_the_scan_and_the_row_stays_when_objects_are_added(scene, scan_dir):
    from bodymodel.blender import scans
    assert bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True) == {"FINISHED"}
    sp = scene.bodymodel
    prop = type(sp).bl_rna.properties["scans_index"]
    assert prop.name == "Scan" and "select" in prop.description.lower()
    target = bpy.data.objects["s02"]
    sp.scans_index = bpy.data.objects.find("s02")            # what a click does
    assert bpy.context.view_layer.objects.active == target and target.select_get()
    assert not bpy.data.objects["s01"].select_get()
    # objects that sort before it are added (as Build Model does): the row follows the scan
    for name in ("AAA", "BodyModel", "BodyModel.Rig"):
        bpy.data.objects.new(name, None)
    assert bpy.data.objects[sp.scans_index].name != "s02"
    assert bpy.ops.bodymodel.landmark_defs_reset() == {"FINISHED"}   # any action of the add-on
    assert bpy.data.objects[sp.scans_index].name == "s02"
    scans.keep_scan_row(scene)
    assert bpy.data.objects[sp.scans_index].name == "s02"


def test_scan_list_cells_read_as_words():
    from types import SimpleNamespace
    from bodymodel.blender.ui import landmark_cell, status_cell
    assert landmark_cell(25, 0) == "all 25" and landmark_cell(25, 1) == "24 of 25"
    pg = SimpleNamespace(status="registered", qa_hit=0.934, outlier=False)
    assert status_cell(pg) == "93% hit"
    pg.outlier, pg.status = True, "outlier"
    assert status_cell(pg) == "93% hit, outlier"
    assert status_cell(SimpleNamespace(status="imported", qa_hit=0.0, outlier=False)) == "imported"


def test_a_finished_jobs_status_line_goes_with_the_next_action(scene):
    scene.bodymodel.job_status = "cancelled: 12 of 12 registered"
    assert bpy.ops.bodymodel.landmark_defs_reset() == {"FINISHED"}
    assert scene.bodymodel.job_status == ""


def test_registration_progress_counts_the_workers_scans_not_the_stored_ones():
    from bodymodel.blender.ops_register import RegistrationJob
    jobs = [(f"s{i}", None, None) for i in range(5)]
    job = RegistrationJob(None, jobs, None, "job_work:ok").start()
    job.join(10)
    assert job.received == 0 and job.worked == 5            # nothing stored yet, all registered
    frac, text = job.progress()
    assert frac == 1.0 and "storing" in text
    job.poll(float("inf"), max_items=2)
    assert job.received == 2 and job.progress()[0] == 1.0


def test_tooltips_say_what_an_option_does_not_the_papers_jargon():
    sp = bpy.types.Scene.bl_rna.properties["bodymodel"].fixed_type
    texts = []
    for prop in ("kernel", "refine", "align"):
        texts += [item.description for item in sp.bl_rna.properties[prop].enum_items]
    joined = " | ".join(texts)
    assert "The paper's kernel" not in joined and "Procrustes" not in joined
    assert "the rays' correspondence as it is" not in joined
    assert all(t for t in texts)


def test_build_model_says_which_registered_scans_it_cannot_use_and_why(scene, scan_dir):
    """After switching templates the registered meshes are in the old template's topology: the
    sentence says so, with their names, instead of 'there are 0'."""
    from bodymodel.blender import scans
    from bodymodel.blender.common import UserError
    from bodymodel.blender.ops_model import build_model_data
    assert bpy.ops.bodymodel.import_scans(directory=str(scan_dir), folder=True) == {"FINISHED"}
    old, new = bpy.data.objects["s00"], bpy.data.objects["s01"]
    assert len(old.data.vertices) != len(new.data.vertices)
    reg = old.copy()
    reg.data = old.data.copy()
    reg.name = "s03.registered"
    coll = bpy.data.collections.get(scans.REGISTERED_COLLECTION) or bpy.data.collections.new(scans.REGISTERED_COLLECTION)
    if coll.name not in bpy.context.scene.collection.children:
        bpy.context.scene.collection.children.link(coll)
    coll.objects.link(reg)
    reg.bodymodel.role = "REGISTERED"
    scene.bodymodel.template = new
    with pytest.raises(UserError) as err:
        build_model_data(bpy.context)
    text = str(err.value)
    assert "another template" in text and "s03.registered" in text and "there are 0" in text


def test_the_landmark_list_names_a_partner_only_where_the_names_do_not_say_it():
    from bodymodel.blender.ui import mirror_cell
    assert mirror_cell("femoral_lateral_epicondyle_l", "femoral_lateral_epicondyle_r") == ""  # the name says it
    assert mirror_cell("acromion_r", "acromion_l") == ""
    assert mirror_cell("left_ear", "right_ear") == "right_ear"   # not the _l/_r pattern: the partner's name
