"""Measurement sliders of BodyModel: a thin adapter over core/measurements.py and core/person_fit.py.

store_measurement_model(obj, model) keeps the model's measurement Gaussian on the object (a JSON
custom property, so it survives save and reload) and fills obj.bodymodel.measurements; setting
one of them (its update callback) fits the PC keys to it, the locked ones held, the others filled
by the population's conditional (core/person_fit.fit_measurements); current_measurements(obj) measures
the body the keys make now. Values are shown in the scene's units: lengths through the object's
scale (model units mm, scale 0.001 -> metres), weight in kg.
"""
from __future__ import annotations

import json

import numpy as np

from ..core import measurements as core_m
from . import meshdata

SHORT = {"arm_length": "arm", "shoulder_breadth": "shoulder"}   # column-width names of the PC labels
PROP = "bodymodel_measurement_model"
NOTE = "bodymodel_measurement_note"
_busy = False                 # True while the adapter writes values (their callbacks do nothing)
_cache: dict = {}             # object name -> (key signature, model, MeasurementModel, measurer)
_measured: dict = {}          # object name -> (coefficient signature, {name: value})


def _model_scale(obj) -> float:
    s = obj.matrix_world.to_scale()
    return float(abs(s[0] * s[1] * s[2]) ** (1.0 / 3.0)) or 1.0


def store_measurement_model(obj, model) -> None:
    """Keep `model`'s measurement Gaussian (the file's, else the linearised prior) on `obj`."""
    _cache.pop(obj.name, None)
    _measured.pop(obj.name, None)
    obj.bodymodel.measurements.clear()
    try:
        mm = core_m.measurement_model(model)
        idx = core_m.landmark_vertex_indices(model)
    except ValueError as exc:
        obj[PROP] = ""
        obj[NOTE] = str(exc)
        return
    obj[PROP] = json.dumps({"names": list(mm.names), "mean": mm.mean.tolist(), "cov": mm.cov.tolist(),
                            "cross": mm.cross.tolist(), "variances": mm.variances.tolist(),
                            "low": mm.low.tolist(), "high": mm.high.tolist(), "density": mm.density,
                            "source": mm.source, "landmark_vertices": idx})
    obj[NOTE] = ""
    for n in mm.names:
        item = obj.bodymodel.measurements.add()
        item.name = n
    sync_values(obj)


def stored_extras(obj, landmark_names) -> dict:
    """The model-file extras of the measurement model kept on `obj` ({} when there is none), and
    the landmark vertices of `landmark_names` (the saved model's)."""
    if not has_measurements(obj):
        return {}
    d = json.loads(obj[PROP])
    mm = core_m.MeasurementModel(
        names=tuple(d["names"]), mean=np.array(d["mean"]), cov=np.array(d["cov"]), cross=np.array(d["cross"]),
        variances=np.array(d["variances"]), low=np.array(d["low"]), high=np.array(d["high"]),
        density=float(d["density"]), source=d["source"])
    out = mm.to_extras() if mm.source == "population" else {}
    names = list(landmark_names)
    lv = d["landmark_vertices"]
    if names and all(n in lv for n in names):
        out["landmark_vertices"] = np.array([lv[n] for n in names], np.int32)
    return out


def has_measurements(obj) -> bool:
    return bool(obj is not None and obj.get(PROP))


def _signature(obj):
    keys = meshdata.pc_keys(obj)
    return tuple(kb.name for kb in keys), len(obj.data.vertices)


def _state(obj):
    """(BodyModelData from the object, MeasurementModel, ModelBodyMeasurer), cached per object."""
    sig = _signature(obj)
    hit = _cache.get(obj.name)
    if hit is not None and hit[0] == sig:
        return hit[1:]
    from .model_object import model_from_object
    d = json.loads(obj[PROP])
    model = model_from_object(obj)
    mm = core_m.MeasurementModel(
        names=tuple(d["names"]), mean=np.array(d["mean"]), cov=np.array(d["cov"]), cross=np.array(d["cross"]),
        variances=np.array(d["variances"]), low=np.array(d["low"]), high=np.array(d["high"]),
        density=float(d["density"]), source=d["source"])
    measurer = core_m.ModelBodyMeasurer(model, {n: int(i) for n, i in d["landmark_vertices"].items()})
    _cache[obj.name] = (sig, model, mm, measurer)
    return model, mm, measurer


def coefficients(obj) -> np.ndarray:
    """b of the body the PC keys make now (key value x sigma)."""
    sig = {c.name: c.sigma for c in obj.bodymodel.components}
    return np.array([kb.value * sig.get(kb.name, 0.0) for kb in meshdata.pc_keys(obj)])


def current_measurements(obj) -> dict:
    """{name: value (mm, kg)} of the unposed body the keys make now (cached per key values)."""
    b = coefficients(obj)
    key = tuple(np.round(b, 9))
    hit = _measured.get(obj.name)
    if hit is not None and hit[0] == key:
        return hit[1]
    _, _, measurer = _state(obj)
    values = measurer(b[: len(measurer.model.variances)])
    _measured[obj.name] = (key, values)
    return values


def to_display(obj, name: str, value: float) -> float:
    """A measurement in model units (mm, kg) -> the property's value (Blender units, kg)."""
    return value if core_m.unit_of(name) == "kg" else value * _model_scale(obj)


def from_display(obj, name: str, value: float) -> float:
    return value if core_m.unit_of(name) == "kg" else value / _model_scale(obj)


def sync_values(obj) -> None:
    """Every measurement field set to the value measured on the current body."""
    global _busy
    values = current_measurements(obj)
    _busy = True
    try:
        for item in obj.bodymodel.measurements:
            v = values.get(item.name)
            if v is None or not np.isfinite(v):
                continue
            if core_m.unit_of(item.name) == "kg":
                item.mass = v
            else:
                item.length = to_display(obj, item.name, v)
    finally:
        _busy = False


def asked_values(obj, changed: str) -> dict:
    """The changed measurement and the locked ones, in model units."""
    out = {}
    for item in obj.bodymodel.measurements:
        if item.name == changed or item.locked:
            raw = item.mass if core_m.unit_of(item.name) == "kg" else item.length
            out[item.name] = from_display(obj, item.name, raw)
    return out


def fit_to_measurements(obj, asked: dict) -> dict:
    """Sets the PC keys to the body with the asked measurements (model units); returns the fit's
    residual (core/person_fit.fit_measurements)."""
    from ..core.person_fit import fit_measurements
    from .model_object import set_coefficients
    model, mm, _ = _state(obj)
    res = fit_measurements(model, asked, mmodel=mm)
    sigma = np.array([c.sigma for c in obj.bodymodel.components][: len(res.fit.b)])
    set_coefficients(obj, np.divide(res.fit.b, sigma, out=np.zeros_like(res.fit.b), where=sigma > 0))
    obj.data.update()
    sync_values(obj)
    return res.residual


def on_value_changed(item, context) -> None:
    """Update callback of a measurement field: fit the body to it (locked ones held)."""
    if _busy:
        return
    obj = item.id_data
    if not has_measurements(obj):
        return
    asked = asked_values(obj, item.name)
    try:
        fit_to_measurements(obj, asked)
    except ValueError as exc:
        obj[NOTE] = str(exc)
        return
    now = current_measurements(obj)
    missed = [n for n, v in asked.items() if not abs(now[n] / v - 1) <= 0.01]
    obj[NOTE] = ("not met within 1 %: " + ", ".join(missed) + " (outside what the model's +-3 sd keys reach)"
                 if missed else "")


def component_labels(obj) -> dict:
    """{PC key name: 'stature +0.99'}: each component's most correlated measurement in the population."""
    if not has_measurements(obj):
        return {}
    d = json.loads(obj[PROP])
    cross, var, cov = np.array(d["cross"]), np.array(d["variances"]), np.array(d["cov"])
    sd_m = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    r = cross / sd_m[:, None] / np.sqrt(np.maximum(var, 1e-300))[None, :]
    out = {}
    for j, kb in enumerate(meshdata.pc_keys(obj)[: r.shape[1]]):
        i = int(np.argmax(np.abs(r[:, j])))
        out[kb.name] = f"{SHORT.get(d['names'][i], d['names'][i])} {r[i, j]:+.2f}"
    return out
