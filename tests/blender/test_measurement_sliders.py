"""Measurement sliders of BodyModel (blender/measure.py over core/measurements.py and core/person_fit.py)."""
from __future__ import annotations

import bpy
import numpy as np
import pytest


def _population_model(n_components=4):
    """A model built like build-model does (model_from_shapes: the measurement Gaussian stored)
    from humanoids of several statures and girths (one topology)."""
    from bodymodel.core.model_building import model_from_shapes
    from humanoid import humanoid
    shapes = []
    for h, g, a in [(1600, 0.9, 1.0), (1700, 1.0, 0.95), (1800, 1.1, 1.05), (1650, 1.15, 1.0),
                    (1750, 0.95, 1.1), (1720, 1.05, 0.9)]:
        V, F, L = humanoid(height=h, girth=g, arm=a)
        shapes.append(V)
    V0, F0, L0 = humanoid()
    model, _ = model_from_shapes(np.stack(shapes), F0, components=n_components, align="none",
                                 template_vertices=V0, template_landmarks=L0)
    return model


def _body(scene, model):
    from bodymodel.blender import measure, model_object
    from mathutils import Matrix
    obj = model_object.create_body_model(model, matrix_world=Matrix.Diagonal((0.001, 0.001, 0.001, 1.0)),
                                         rig=False)
    measure.store_measurement_model(obj, model)
    return obj


def _item(obj, name):
    return obj.bodymodel.measurements[name]


def test_setting_a_measurement_moves_the_keys_and_holds_the_locked_ones(scene):
    from bodymodel.blender import measure
    model = _population_model()
    assert "measurement_mean" in model.extras
    obj = _body(scene, model)
    assert [m.name for m in obj.bodymodel.measurements] == list(__import__(
        "bodymodel.core.measurements", fromlist=["MEASUREMENTS"]).MEASUREMENTS)
    now = measure.current_measurements(obj)
    # the field shows the mean body's value in scene units (metres here: the object's scale 0.001)
    assert _item(obj, "stature").length == pytest.approx(now["stature"] * 0.001, rel=1e-6)
    target = now["stature"] * 1.04
    _item(obj, "stature").length = target * 0.001          # the update callback fits the keys
    keys = [kb.value for kb in obj.data.shape_keys.key_blocks[1:]]
    assert max(abs(v) for v in keys) > 0.05
    got = measure.current_measurements(obj)
    assert got["stature"] == pytest.approx(target, rel=0.01)
    assert _item(obj, "stature").length == pytest.approx(got["stature"] * 0.001, rel=1e-6)
    # hold the stature, ask a bigger waist: the stature stays, the waist follows
    _item(obj, "stature").locked = True
    waist = got["waist"] * 1.05
    _item(obj, "waist").length = waist * 0.001
    got2 = measure.current_measurements(obj)
    assert got2["waist"] == pytest.approx(waist, rel=0.01)
    assert got2["stature"] == pytest.approx(target, rel=0.01)
    assert _item(obj, "weight").mass == pytest.approx(got2["weight"], rel=1e-6)
    assert obj.get(measure.NOTE, "") == ""


def test_pc_labels_name_their_measurement_and_the_model_saves_with_it(scene, tmp_path):
    from bodymodel.blender import measure
    from bodymodel.core.model_file import load_model
    model = _population_model()
    obj = _body(scene, model)
    labels = measure.component_labels(obj)
    assert set(labels) == {kb.name for kb in obj.data.shape_keys.key_blocks[1:]}
    name, r = labels["PC01"].rsplit(" ", 1)
    assert name in {"stature", "weight", "chest", "waist", "hip", "inseam", "arm", "shoulder"}
    assert 0.5 < abs(float(r)) <= 1.0
    bpy.context.view_layer.objects.active = obj
    out = tmp_path / "m.npz"
    assert bpy.ops.bodymodel.save_model(filepath=str(out)) == {"FINISHED"}
    back = load_model(out)
    assert "measurement_cross_cov" in back.extras and "landmark_vertices" in back.extras
    np.testing.assert_allclose(back.extras["measurement_mean"], model.extras["measurement_mean"])


def test_a_model_without_stored_measurements_gets_the_linearised_prior(scene):
    """A model file written before measurements (no measurement_* extras) still gets sliders."""
    from bodymodel.blender import measure
    model = _population_model()
    model.extras = {k: v for k, v in model.extras.items() if not k.startswith("measurement_")}
    obj = _body(scene, model)
    assert measure.has_measurements(obj)
    assert "linearised" in obj[measure.PROP]
    # a value the keys reach: the body at PC01 = +1 sd, in the measurement PC01 changes most
    keys = obj.data.shape_keys.key_blocks
    m0 = measure.current_measurements(obj)
    keys["PC01"].value = 1.0
    m1 = measure.current_measurements(obj)
    keys["PC01"].value = 0.0
    name = max((n for n in m0 if n != "weight"), key=lambda n: abs(m1[n] / m0[n] - 1))
    assert abs(m1[name] / m0[name] - 1) > 0.005, (m0, m1)
    _item(obj, name).length = m1[name] * 0.001
    assert measure.current_measurements(obj)[name] == pytest.approx(m1[name], rel=0.01)
