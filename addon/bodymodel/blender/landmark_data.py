"""Landmarks stored per object (PropertyGroup collection, object-local coordinates) and shown
in the viewport as named empties parented to the object (display only; the collection is the truth)."""
from __future__ import annotations

import bpy
import numpy as np



def ensure_landmark_defs(scene) -> None:
    """Fills the scene's landmark set with the 25 default landmarks when it is empty."""
    defs = scene.bodymodel.landmark_defs
    if len(defs):
        return
    from ..core.landmarks import DEFAULT_LANDMARKS
    for d in DEFAULT_LANDMARKS:
        item = defs.add()
        item.name = d.name
        item.description = d.description or ""
        item.mirror = d.mirror or ""


def reset_landmark_defs(scene) -> None:
    scene.bodymodel.landmark_defs.clear()
    ensure_landmark_defs(scene)


def landmark_order(scene) -> list[str]:
    ensure_landmark_defs(scene)
    return [d.name for d in scene.bodymodel.landmark_defs]


def partner_map(scene) -> dict[str, str | None]:
    ensure_landmark_defs(scene)
    return {d.name: (d.mirror or None) for d in scene.bodymodel.landmark_defs}


def get_landmarks(obj) -> dict[str, np.ndarray]:
    return {lm.name: np.array(lm.co, dtype=np.float64) for lm in obj.bodymodel.landmarks}


def missing_landmarks(scene, obj) -> list[str]:
    have = {lm.name for lm in obj.bodymodel.landmarks}
    return [n for n in landmark_order(scene) if n not in have]


def set_landmark(obj, name: str, co, *, sync: bool = True, predicted: bool = False,
                 confidence: float = 1.0) -> None:
    """Places (or moves) a landmark; by hand (predicted=False, the default) it is a confirmed one."""
    lms = obj.bodymodel.landmarks
    item = lms.get(name)
    if item is None:
        item = lms.add()
        item.name = name
    item.co = tuple(float(c) for c in np.asarray(co, dtype=np.float64).reshape(3))
    item.predicted = bool(predicted)
    item.confidence = float(confidence) if predicted else 1.0
    if sync:
        sync_markers(obj)


# --------------------------------------------------------------------------- predicted landmarks

def confirmed_landmarks(obj) -> dict[str, np.ndarray]:
    """The landmarks placed (or confirmed) by hand, not the predicted ones."""
    return {lm.name: np.array(lm.co, dtype=np.float64) for lm in obj.bodymodel.landmarks if not lm.predicted}


def predicted_confidence(obj) -> dict[str, float]:
    """{name: confidence} of obj's predicted, not yet confirmed landmarks."""
    return {lm.name: float(lm.confidence) for lm in obj.bodymodel.landmarks if lm.predicted}


def set_predicted_landmarks(obj, landmarks, confidence) -> int:
    """Stores a prediction: every landmark not confirmed by hand takes the predicted position and
    confidence; confirmed ones are kept. Returns how many were set as predicted."""
    keep = set(confirmed_landmarks(obj))
    n = 0
    for name, co in landmarks.items():
        if name in keep:
            continue
        set_landmark(obj, name, co, sync=False, predicted=True, confidence=confidence.get(name, 0.0))
        n += 1
    sync_markers(obj)
    return n


def confirm_landmark(obj, name: str) -> bool:
    """Makes a predicted landmark a confirmed one (where it is); False when it is not predicted."""
    item = obj.bodymodel.landmarks.get(name)
    if item is None or not item.predicted:
        return False
    item.predicted = False
    item.confidence = 1.0
    sync_markers(obj)
    return True


def set_landmarks(obj, landmarks, *, replace: bool = True) -> None:
    if replace:
        obj.bodymodel.landmarks.clear()
    for name, co in landmarks.items():
        set_landmark(obj, name, co, sync=False)
    sync_markers(obj)


def remove_landmark(obj, name: str) -> bool:
    lms = obj.bodymodel.landmarks
    i = lms.find(name)
    if i < 0:
        return False
    lms.remove(i)
    sync_markers(obj)
    return True


def rename_landmark_everywhere(old: str, new: str) -> None:
    """Renames a landmark on every object that has it (keeps positions)."""
    for obj in bpy.data.objects:
        pg = getattr(obj, "bodymodel", None)
        if pg is None:
            continue
        item = pg.landmarks.get(old)
        if item is not None and pg.landmarks.get(new) is None:
            item.name = new
            sync_markers(obj)


def markers(obj) -> dict[str, "bpy.types.Object"]:
    return {c.bodymodel.landmark_name: c for c in obj.children
            if c.type == "EMPTY" and c.bodymodel.role == "LANDMARK"}


def marker_size(obj) -> float:
    """The markers' display size in obj's own units (they are parented, so they share its scale):
    0.6 % of the mesh's largest extent, read from the vertices themselves. (obj.dimensions is the
    depsgraph's bounding box: on a just-imported scan it is not evaluated yet and mixes the file's
    units with the 0.001 object scale, giving 1 m markers.)"""
    me = obj.data if obj.type == "MESH" else None
    if me is not None and len(me.vertices):
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        extent = float(np.ptp(co.reshape(-1, 3), axis=0).max())
    else:
        scale = max(abs(s) for s in obj.matrix_world.to_scale()) or 1.0
        extent = 1.0 / scale  # 1 scene unit
    return max(extent * 0.006, 1e-6)


def sync_markers(obj) -> None:
    """Creates, moves and removes the named empties that show obj's landmarks."""
    existing = markers(obj)
    wanted = {lm.name: lm.co for lm in obj.bodymodel.landmarks}
    for name, marker in existing.items():
        if name not in wanted:
            bpy.data.objects.remove(marker, do_unlink=True)
    predicted = {lm.name for lm in obj.bodymodel.landmarks if lm.predicted}
    size = None
    for name, co in wanted.items():
        marker = existing.get(name)
        if marker is None:
            marker = bpy.data.objects.new(f"{name}.{obj.name}", None)  # shown: landmark first
            marker.empty_display_type = "SPHERE"
            size = size or marker_size(obj)
            marker.empty_display_size = size
            marker.show_name = True
            marker.show_in_front = True
            marker.hide_select = True
            marker.bodymodel.role = "LANDMARK"
            marker.bodymodel.landmark_name = name
            colls = obj.users_collection or (bpy.context.scene.collection,)
            for coll in colls:
                coll.objects.link(marker)
            marker.parent = obj
            marker.matrix_parent_inverse.identity()
        marker.location = co
        # predicted markers are drawn as crosses, confirmed (placed) ones as spheres
        style = "PLAIN_AXES" if name in predicted else "SPHERE"
        if marker.empty_display_type != style:
            marker.empty_display_type = style
