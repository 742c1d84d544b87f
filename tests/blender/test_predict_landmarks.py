"""Predict Landmarks in Blender: the operator on the selected scans, predicted markers drawn apart
from confirmed ones, Confirm, the placing order, the scan list's count (bundled mannequins)."""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
import pytest


@pytest.fixture(scope="module")
def mannequin_model(sample_scans, tmp_path_factory):
    """A small model of five mannequins (core pipeline), and a sixth scan held out."""
    from bodymodel.core.model_building import build_model
    from bodymodel.core.pipeline import RegistrationOptions, load_template, register_directory
    scans = sorted(Path(sample_scans).glob("*.ply"))
    root = tmp_path_factory.mktemp("predict_model")
    summary = register_directory(load_template(scans[0]), scans[:5], root / "reg", RegistrationOptions(), jobs=1)
    assert not summary.failed
    build_model(root / "reg", root / "model.npz", components=4)
    return root / "model.npz", scans[-1]


def _import_bare(path):
    from bodymodel.blender import scans
    obj = scans.import_scan(path, with_landmarks=False)
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    return obj


def test_predict_confirm_and_review_order(scene, mannequin_model):
    from bodymodel.blender import landmark_data, ops_landmarks
    from bodymodel.core.landmarks import read_landmarks
    model_path, held_out = mannequin_model
    obj = _import_bare(held_out)
    assert len(obj.bodymodel.landmarks) == 0
    scene.bodymodel.predict_model = str(model_path)
    assert bpy.ops.bodymodel.predict_landmarks() == {"FINISHED"}
    lms = obj.bodymodel.landmarks
    assert len(lms) == 25 and all(lm.predicted for lm in lms)
    assert all(0.0 <= lm.confidence <= 1.0 for lm in lms)
    assert obj.bodymodel.status == "predicted" and "predicted on 1 of 1" in scene.bodymodel.job_status
    truth = read_landmarks(held_out.with_name(held_out.stem + ".landmarks.json"))
    err = np.mean([np.linalg.norm(np.array(lm.co) - truth[lm.name]) for lm in lms])
    assert err < 25.0, f"mean predicted landmark error {err:.1f} mm"
    markers = landmark_data.markers(obj)
    assert {m.empty_display_type for m in markers.values()} == {"PLAIN_AXES"}   # predicted: crosses

    # the placing tool's order: the least confident predicted landmark first
    conf = landmark_data.predicted_confidence(obj)
    scene.bodymodel.current_landmark = ""
    from bodymodel.core import placing
    first = placing.next_to_review(landmark_data.landmark_order(scene), {}, conf, None)
    assert conf[first] == min(conf.values())

    # confirming one is one operator call with UNDO: it becomes a placed landmark, drawn as a sphere
    assert "UNDO" in ops_landmarks.BODYMODEL_OT_landmark_confirm.bl_options
    scene.bodymodel.current_landmark = first
    before = np.array(lms[first].co)
    assert bpy.ops.bodymodel.landmark_confirm() == {"FINISHED"}
    assert not lms[first].predicted and np.allclose(lms[first].co, before)
    assert landmark_data.markers(obj)[first].empty_display_type == "SPHERE"
    assert scene.bodymodel.current_landmark != first            # advanced to the next to review
    with pytest.raises(RuntimeError, match="is not a predicted landmark"):   # an error report, headless
        bpy.ops.bodymodel.landmark_confirm(landmark=first)

    # moving one by hand confirms it too (the placing tool's drag uses set_landmark)
    other = scene.bodymodel.current_landmark
    landmark_data.set_landmark(obj, other, np.array(lms[other].co) + 1.0)
    assert not lms[other].predicted

    # a second prediction keeps the confirmed ones and uses them (>= 3 would guide the alignment)
    assert bpy.ops.bodymodel.predict_landmarks() == {"FINISHED"}
    assert not lms[first].predicted and np.allclose(lms[first].co, before)
    assert sum(lm.predicted for lm in lms) == 23

    # Confirm with All: every predicted landmark of the active scan at once
    assert bpy.ops.bodymodel.landmark_confirm(all=True) == {"FINISHED"}
    assert not any(lm.predicted for lm in lms)


def test_predict_needs_selected_scans_and_reports_a_bad_model(scene, mannequin_model, tmp_path):
    model_path, held_out = mannequin_model
    obj = _import_bare(held_out)
    obj.select_set(False)
    with pytest.raises(RuntimeError, match="Select the scans to predict landmarks on"):
        bpy.ops.bodymodel.predict_landmarks()
    obj.select_set(True)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    scene.bodymodel.predict_model = str(bad)
    with pytest.raises(RuntimeError, match="bad.npz: not a bodymodel model file"):
        bpy.ops.bodymodel.predict_landmarks()
    assert len(obj.bodymodel.landmarks) == 0
