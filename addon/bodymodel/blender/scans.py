"""Scans in the .blend: import from files (bodymodel.core.mesh_io: fast, keeps vertex order),
landmarks from the file beside each, the "Scans" and "Registered" collections."""
from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from . import compat, landmark_data, meshdata

SCANS_COLLECTION = "Scans"
REGISTERED_COLLECTION = "Registered"
MESH_SUFFIXES = (".ply", ".obj", ".stl")


def scan_files_in(directory) -> list[Path]:
    d = Path(directory)
    if not d.is_dir():
        raise ValueError(f"'{d}' is not a folder")
    return sorted(p for p in d.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file())


def import_scan(path, *, scale: float = 0.001, collection=None, with_landmarks: bool = True):
    """One scan file -> a mesh object in "Scans" (object scale `scale`, data in file units)."""
    from ..core import landmarks as core_lm
    from ..core import mesh_io
    path = Path(path)
    mesh = mesh_io.read_mesh(path)
    # read and check everything before creating anything: a bad landmark file leaves no half-imported scan
    lm_path = core_lm.find_landmark_file(path) if with_landmarks else None
    lms = core_lm.read_landmarks(lm_path) if lm_path is not None else None
    if lms is not None:
        core_lm.validate_landmark_names(list(lms), source=str(lm_path))
        for n, p in lms.items():
            if len(n.encode("utf-8")) > 63:
                raise ValueError(f"{lm_path}: landmark name '{n[:20]}...' is longer than Blender's "
                                 "63-byte names; shorten it")
            if not np.all(np.isfinite(np.asarray(p, float))):
                raise ValueError(f"{lm_path}: landmark '{n}' has a non-finite coordinate")
    collection = collection or meshdata.ensure_collection(SCANS_COLLECTION)
    name = path.name.split(".")[0]
    me = meshdata.new_mesh(name, mesh.vertices, mesh.faces)
    obj = meshdata.new_object(name, me, collection)
    obj.scale = (scale, scale, scale)
    pg = obj.bodymodel
    pg.role = "SCAN"
    pg.source_path = str(path)
    pg.status = "imported"
    if with_landmarks:
        if lms is not None:
            landmark_data.set_landmarks(obj, lms)
            pg.status = "landmarks"
        else:
            pg.status = "no landmarks"
    return obj


def scan_objects(scene=None) -> list:
    coll = bpy.data.collections.get(SCANS_COLLECTION)
    objs = coll.all_objects if coll is not None else (scene or bpy.context.scene).objects
    return [o for o in objs if o.type == "MESH" and o.bodymodel.role == "SCAN"]


def registered_objects() -> list:
    coll = bpy.data.collections.get(REGISTERED_COLLECTION)
    if coll is None:
        return []
    return [o for o in coll.all_objects if o.type == "MESH" and o.bodymodel.role == "REGISTERED"]


def object_mesh_arrays(obj):
    """(vertices (n,3) float64, faces (m,3) int32) of obj's mesh, object-local; in edit mode the
    edits are flushed to the mesh first (else obj.data still holds the state before editing)."""
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    return meshdata.get_vertices(obj.data), meshdata.get_triangles(obj.data)


def template_key(template_obj, faces=None) -> str:
    """"name|topology" of a template: registered meshes whose topology part differs from the
    current template's were registered to another template and cannot go into one model."""
    import zlib
    if faces is None:
        faces = meshdata.get_triangles(template_obj.data)
    f = np.ascontiguousarray(faces, dtype=np.int32)
    return f"{template_obj.name}|{len(template_obj.data.vertices)}v{zlib.crc32(f.tobytes()):08x}"


def same_template(key_a: str, key_b: str) -> bool:
    """Whether two template_key()s name the same topology (the name may have changed since)."""
    return bool(key_a) and bool(key_b) and key_a.split("|")[-1] == key_b.split("|")[-1]


def create_registered(scan_obj, template_obj, vertices, faces, confidence=None, stats=None,
                      outlier_threshold: float = 0.8):
    """A registered mesh (template topology) in "Registered", with a "confidence" attribute.
    A registration the QA gate fails (stats["qa"], bodymodel.core.registration_qa) is kept to look at, flagged
    (qa_failed, the reason in qa_reason) and left out of Build Model unless the artist includes it."""
    coll = meshdata.ensure_collection(REGISTERED_COLLECTION)
    name = f"{scan_obj.name}.reg"
    old = bpy.data.objects.get(name)
    if old is not None:
        bpy.data.objects.remove(old, do_unlink=True)
    tme = template_obj.data if template_obj is not None and template_obj.type == "MESH" else None
    if tme is not None and tme.shape_keys is None and len(tme.vertices) == len(vertices):
        # same topology: copying the template's mesh is ~15x faster than building one (main thread)
        me = tme.copy()
        me.name = name
        for attr in [a for a in me.color_attributes]:
            me.color_attributes.remove(attr)
        meshdata.set_vertices(me, vertices)
    else:
        me = meshdata.new_mesh(name, vertices, faces)
    meshdata.set_smooth(me)
    obj = meshdata.new_object(name, me, coll)
    if len(obj.vertex_groups):
        obj.vertex_groups.clear()
    obj.matrix_world = scan_obj.matrix_world.copy()
    pg = obj.bodymodel
    pg.role = "REGISTERED"
    pg.scan = scan_obj
    pg.source_path = scan_obj.bodymodel.source_path
    if confidence is not None:
        attr = compat.add_point_color_attribute(me, "confidence")
        from ..core.pipeline import confidence_colors_rgba
        attr.data.foreach_set("color", confidence_colors_rgba(confidence).ravel())
        pg.qa_confidence = float(np.mean(confidence))
    stats = stats or {}  # the core's RegistrationResult.stats
    hit = (stats.get("fractions") or {}).get("hit")
    if hit is not None:
        pg.qa_hit = float(hit)
    dist = stats.get("hit_distance_median")
    if dist is not None:
        pg.qa_distance = float(dist)
    from ..core.registration_qa import QaVerdict
    verdict = QaVerdict.from_stats(stats)
    pg.template_key = template_key(template_obj, faces) if template_obj is not None else ""
    pg.qa_failed = not verdict.passed
    low_hit = hit is not None and float(hit) < outlier_threshold
    pg.outlier = pg.qa_failed or low_hit
    pg.qa_reason = (f"failed QA: {verdict.summary()}" if pg.qa_failed else
                    f"only {100 * float(hit):.0f} % hit (below {100 * outlier_threshold:.0f} %)" if low_hit else "")
    pg.status = _status(pg)
    _copy_flags(pg, scan_obj.bodymodel)
    return obj


def _status(pg) -> str:
    return "failed QA" if pg.qa_failed else "outlier" if pg.outlier else "registered"


def _copy_flags(reg_pg, scan_pg) -> None:
    """The registered mesh's QA onto its scan (the scan list shows the scans)."""
    scan_pg.qa_hit, scan_pg.qa_confidence, scan_pg.qa_distance = reg_pg.qa_hit, reg_pg.qa_confidence, reg_pg.qa_distance
    scan_pg.outlier, scan_pg.qa_failed, scan_pg.qa_reason = reg_pg.outlier, reg_pg.qa_failed, reg_pg.qa_reason
    scan_pg.status = reg_pg.status


def flagged_reason(obj) -> str:
    """Why a registered mesh (or its scan) is flagged, '' when it is not."""
    pg = obj.bodymodel
    return (pg.qa_reason or "an outlier of its population") if (pg.outlier or pg.qa_failed) else ""


def include_flagged(reg_obj) -> bool:
    """Whether the artist takes this flagged registration into the model all the same (the tick
    is on the registered mesh or on its scan)."""
    pg = reg_obj.bodymodel
    return pg.include_in_model or (pg.scan is not None and pg.scan.bodymodel.include_in_model)


def update_outliers(outlier_threshold: float = 0.8) -> list:
    """Flags the registered scans against their population (bodymodel.core.registration_qa: QA distance or
    miss fraction above median + 3 MAD) and below the absolute hit fraction outlier_threshold;
    returns the outlier objects. Run after every registration job (the population changed)."""
    from ..core.registration_qa import population_outliers
    regs = registered_objects()
    if not regs:
        return []
    d = np.array([o.bodymodel.qa_distance for o in regs], np.float64)
    h = np.array([o.bodymodel.qa_hit for o in regs], np.float64)
    population = population_outliers(d, h)
    low = h < outlier_threshold
    failed = np.array([o.bodymodel.qa_failed for o in regs], bool)   # the QA gate's, kept
    flags = population | low | failed
    for o, flag, pop, lo in zip(regs, flags, population, low):
        pg = o.bodymodel
        pg.outlier = bool(flag)
        if not pg.qa_failed:
            pg.qa_reason = (f"only {100 * pg.qa_hit:.0f} % hit (below {100 * outlier_threshold:.0f} %)" if lo else
                            "an outlier: its ray distance or miss fraction is far from the other scans'" if pop
                            else "")
        pg.status = _status(pg)
        if pg.scan is not None:
            _copy_flags(pg, pg.scan.bodymodel)
    return [o for o, flag in zip(regs, flags) if flag]


# ---------------------------------------------------------------------------- the scan list
def on_scan_row_clicked(sp, context) -> None:
    """The scan list's row changed (a click): select that scan and make it active."""
    objs = bpy.data.objects
    if not 0 <= sp.scans_index < len(objs):
        return
    obj = objs[sp.scans_index]
    if sp.scans_active != obj.name:
        sp.scans_active = obj.name
    view_layer = context.view_layer if context is not None else None
    if view_layer is None or obj.name not in view_layer.objects:
        return
    for o in view_layer.objects:
        if o.select_get() and o != obj:
            o.select_set(False)
    obj.select_set(True)
    view_layer.objects.active = obj


def keep_scan_row(scene) -> None:
    """Objects were added or removed (bpy.data.objects is sorted by name): put the highlighted row
    back on the scan it stood for."""
    sp = scene.bodymodel
    if not sp.scans_active:
        return
    idx = bpy.data.objects.find(sp.scans_active)
    if idx >= 0 and idx != sp.scans_index:
        sp["scans_index"] = idx          # the raw value: no click, so the selection is left alone
