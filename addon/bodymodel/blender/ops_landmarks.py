"""Operators: the landmark set, placing (at a ray, or with the modal tool), mirror, import/export."""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy_extras.io_utils import ExportHelper, ImportHelper
import numpy as np
from bpy.props import FloatVectorProperty, IntProperty, StringProperty

from . import landmark_data, modal_job, scans
from ..core import placing
from .common import BodyModelOperator, UserError, active_mesh

class PlacingSession:
    """One object's surface for one placing run: the mesh is read once (edit-mode changes
    flushed first) into ONE native ray structure (bodymodel.core.placing.Surface), reused by every
    click and drag of the run and dropped with the session. Nothing outlives the run, so an edited,
    renamed or reloaded mesh is never answered from a stale copy."""

    def __init__(self, obj):
        self.obj_name = obj.name
        V, F = scans.object_mesh_arrays(obj)
        if len(F) == 0:
            raise UserError(f"'{obj.name}' has no faces to place landmarks on")
        self.surface = placing.Surface(V, F)

    def hit(self, obj, origin, direction):
        """The first hit (object-local point) of a world-space ray in front of its origin, or None."""
        o, d = ray_to_local(obj, origin, direction)
        return self.surface.raycast(o, d)


# the sessions of the running placing tools (normally one); emptied when a file is loaded
_SESSIONS: dict = {}


@bpy.app.handlers.persistent
def _drop_sessions_on_load(*_args):
    _SESSIONS.clear()


def register_handlers():
    if _drop_sessions_on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(_drop_sessions_on_load)


def unregister_handlers():
    _SESSIONS.clear()
    if _drop_sessions_on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_drop_sessions_on_load)


def ray_to_local(obj, origin, direction):
    inv = obj.matrix_world.inverted()
    o = inv @ _vec(origin)
    d = inv.to_3x3() @ _vec(direction)
    return np.array(o), np.array(d)


def _vec(v):
    from mathutils import Vector
    return Vector(tuple(float(c) for c in v))


def place_at_ray(context, obj, origin, direction, name: str | None = None, session=None) -> str:
    """Places `name` (default: the current landmark) where the world-space ray meets obj;
    returns the landmark placed and advances the current landmark to the next missing one.
    session: the tool run's PlacingSession (default: a one-off one)."""
    sp = context.scene.bodymodel
    order = landmark_data.landmark_order(context.scene)
    if not name:
        name = sp.current_landmark if sp.current_landmark in order else None
    if not name:
        name = placing.next_to_review(order, landmark_data.confirmed_landmarks(obj),
                                      landmark_data.predicted_confidence(obj), None)
    if not name:
        raise UserError(f"All landmarks of '{obj.name}' are placed; choose one to move")
    hit = (session or PlacingSession(obj)).hit(obj, origin, direction)
    if hit is None:
        raise UserError(f"The ray misses '{obj.name}'; aim at its surface")
    landmark_data.set_landmark(obj, name, hit.point)   # placed by hand: confirmed
    sp.current_landmark = placing.next_to_review(order, landmark_data.confirmed_landmarks(obj),
                                                 landmark_data.predicted_confidence(obj), name) or name
    return name


def confirm_current(context, obj, name: str | None = None) -> str:
    """Confirms a predicted landmark where it is (default: the current one) and advances the
    current landmark like a placement does; returns the name confirmed."""
    sp = context.scene.bodymodel
    name = name or sp.current_landmark
    if not landmark_data.confirm_landmark(obj, name):
        raise UserError(f"'{name}' on '{obj.name}' is not a predicted landmark; there is nothing to confirm")
    order = landmark_data.landmark_order(context.scene)
    sp.current_landmark = placing.next_to_review(order, landmark_data.confirmed_landmarks(obj),
                                                 landmark_data.predicted_confidence(obj), name) or name
    return name


class BODYMODEL_OT_landmark_confirm(BodyModelOperator, bpy.types.Operator):
    """Confirm a predicted landmark of the active mesh where it is (one undo step); with All, every predicted one"""
    bl_idname = "bodymodel.landmark_confirm"
    bl_label = "Confirm Landmark"
    bl_options = {"REGISTER", "UNDO"}

    landmark: StringProperty(name="Landmark", description="Empty: the current landmark")
    all: bpy.props.BoolProperty(name="All", default=False, description="Confirm every predicted landmark")

    def run(self, context):
        obj = active_mesh(context, "confirming landmarks")
        if self.all:
            names = list(landmark_data.predicted_confidence(obj))
            if not names:
                raise UserError(f"'{obj.name}' has no predicted landmarks to confirm")
            for n in names:
                landmark_data.confirm_landmark(obj, n)
            self.report({"INFO"}, f"Confirmed {len(names)} predicted landmarks of '{obj.name}'")
            return {"FINISHED"}
        name = confirm_current(context, obj, self.landmark or None)
        self.report({"INFO"}, f"Confirmed {name}")
        return {"FINISHED"}


class BODYMODEL_OT_landmark_place_ray(BodyModelOperator, bpy.types.Operator):
    """Place a landmark where a ray (world space) meets the active mesh, then advance to the next missing one"""
    bl_idname = "bodymodel.landmark_place_ray"
    bl_label = "Place Landmark at Ray"
    bl_options = {"REGISTER", "UNDO"}
    needs_native = True

    origin: FloatVectorProperty(size=3)
    direction: FloatVectorProperty(size=3, default=(0.0, 1.0, 0.0))
    landmark: StringProperty(name="Landmark", description="Empty: the current landmark")

    def run(self, context):
        obj = active_mesh(context, "placing a landmark")
        if self.landmark and self.landmark not in landmark_data.landmark_order(context.scene):
            raise UserError(f"'{self.landmark}' is not in the landmark set; add it first")
        name = place_at_ray(context, obj, self.origin, self.direction, self.landmark or None)
        self.report({"INFO"}, f"Placed {name} on {obj.name}")
        return {"FINISHED"}


class BODYMODEL_OT_landmark_delete(BodyModelOperator, bpy.types.Operator):
    """Delete a landmark of the active mesh (default: the current landmark)"""
    bl_idname = "bodymodel.landmark_delete"
    bl_label = "Delete Landmark"
    bl_options = {"REGISTER", "UNDO"}

    landmark: StringProperty(name="Landmark")

    def run(self, context):
        obj = active_mesh(context, "deleting a landmark")
        name = self.landmark or context.scene.bodymodel.current_landmark
        if not landmark_data.remove_landmark(obj, name):
            raise UserError(f"'{obj.name}' has no landmark '{name}'")
        context.scene.bodymodel.current_landmark = name
        return {"FINISHED"}


def mirror_landmark(context, obj, name: str, session=None) -> str:
    partner_of = landmark_data.partner_map(context.scene)
    surface = (session or PlacingSession(obj)).surface
    partner, pos = placing.mirror_partner_position(name, landmark_data.get_landmarks(obj), partner_of, surface)
    landmark_data.set_landmark(obj, partner, pos)
    return partner


class BODYMODEL_OT_landmark_mirror(BodyModelOperator, bpy.types.Operator):
    """Mirror a landmark onto its left/right partner (across the body's mid plane, snapped to the surface)"""
    bl_idname = "bodymodel.landmark_mirror"
    bl_label = "Mirror Landmark"
    bl_options = {"REGISTER", "UNDO"}
    needs_native = True

    landmark: StringProperty(name="Landmark")

    def run(self, context):
        obj = active_mesh(context, "mirroring a landmark")
        name = self.landmark or context.scene.bodymodel.current_landmark
        partner = mirror_landmark(context, obj, name)
        self.report({"INFO"}, f"Mirrored {name} to {partner}")
        return {"FINISHED"}


class BODYMODEL_OT_landmark_def_add(BodyModelOperator, bpy.types.Operator):
    """Add a landmark to the set (an artist's extra landmark)"""
    bl_idname = "bodymodel.landmark_def_add"
    bl_label = "Add Landmark"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Name", default="landmark")
    mirror: StringProperty(name="Mirror", description="Its left/right partner (optional)")
    description: StringProperty(name="Description")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def run(self, context):
        from ..core.landmarks import validate_landmark_names
        sp = context.scene.bodymodel
        names = landmark_data.landmark_order(context.scene)
        new = self.name.strip()
        validate_landmark_names(names + [new], source="the landmark set")
        item = sp.landmark_defs.add()
        item.name, item.mirror, item.description = new, self.mirror.strip(), self.description
        if item.mirror and sp.landmark_defs.get(item.mirror) is not None:
            sp.landmark_defs[item.mirror].mirror = new
        sp.landmark_defs_index = len(sp.landmark_defs) - 1
        sp.current_landmark = new
        return {"FINISHED"}


class BODYMODEL_OT_landmark_def_remove(BodyModelOperator, bpy.types.Operator):
    """Remove a landmark from the set (and from every object)"""
    bl_idname = "bodymodel.landmark_def_remove"
    bl_label = "Remove Landmark"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Name", description="Empty: the selected one in the list")

    def run(self, context):
        sp = context.scene.bodymodel
        landmark_data.ensure_landmark_defs(context.scene)
        name = self.name or (sp.landmark_defs[sp.landmark_defs_index].name
                             if 0 <= sp.landmark_defs_index < len(sp.landmark_defs) else "")
        i = sp.landmark_defs.find(name)
        if i < 0:
            raise UserError(f"'{name}' is not in the landmark set")
        sp.landmark_defs.remove(i)
        for d in sp.landmark_defs:
            if d.mirror == name:
                d.mirror = ""
        for obj in bpy.data.objects:
            if obj.type == "MESH" and obj.bodymodel.landmarks.get(name) is not None:
                landmark_data.remove_landmark(obj, name)
        sp.landmark_defs_index = min(sp.landmark_defs_index, len(sp.landmark_defs) - 1)
        return {"FINISHED"}


class BODYMODEL_OT_landmark_def_rename(BodyModelOperator, bpy.types.Operator):
    """Rename a landmark in the set and on every object"""
    bl_idname = "bodymodel.landmark_def_rename"
    bl_label = "Rename Landmark"
    bl_options = {"REGISTER", "UNDO"}

    old: StringProperty(name="Old name")
    new: StringProperty(name="New name")

    def invoke(self, context, event):
        sp = context.scene.bodymodel
        if 0 <= sp.landmark_defs_index < len(sp.landmark_defs):
            self.old = sp.landmark_defs[sp.landmark_defs_index].name
            self.new = self.old
        return context.window_manager.invoke_props_dialog(self)

    def run(self, context):
        from ..core.landmarks import validate_landmark_names
        sp = context.scene.bodymodel
        item = sp.landmark_defs.get(self.old)
        if item is None:
            raise UserError(f"'{self.old}' is not in the landmark set")
        new = self.new.strip()
        others = [d.name for d in sp.landmark_defs if d.name != self.old]
        validate_landmark_names(others + [new], source="the landmark set")
        for d in sp.landmark_defs:
            if d.mirror == self.old:
                d.mirror = new
        item.name = new
        landmark_data.rename_landmark_everywhere(self.old, new)
        if sp.current_landmark == self.old:
            sp.current_landmark = new
        return {"FINISHED"}


class BODYMODEL_OT_landmark_defs_reset(BodyModelOperator, bpy.types.Operator):
    """Reset the landmark set to the 25 default landmarks (placed positions are kept)"""
    bl_idname = "bodymodel.landmark_defs_reset"
    bl_label = "Default Landmark Set"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        landmark_data.reset_landmark_defs(context.scene)
        return {"FINISHED"}


class BODYMODEL_OT_landmarks_import(BodyModelOperator, ImportHelper, bpy.types.Operator):
    """Import landmarks (.landmarks.json or MeshLab .pp) onto the active mesh"""
    bl_idname = "bodymodel.landmarks_import"
    bl_label = "Import Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.json;*.pp", options={"HIDDEN"})

    def run(self, context):
        from ..core.landmarks import read_landmarks
        obj = active_mesh(context, "importing landmarks")
        lms = read_landmarks(bpy.path.abspath(self.filepath))
        landmark_data.set_landmarks(obj, lms, replace=True)
        unknown = [n for n in lms if n not in landmark_data.landmark_order(context.scene)]
        msg = f"Imported {len(lms)} landmarks onto {obj.name}"
        if unknown:
            self.report({"WARNING"}, msg + "; not in the landmark set: " + ", ".join(unknown))
        else:
            self.report({"INFO"}, msg)
        return {"FINISHED"}


class BODYMODEL_OT_landmarks_export(BodyModelOperator, ExportHelper, bpy.types.Operator):
    """Export the active mesh's landmarks (.landmarks.json or MeshLab .pp, by the file's suffix)"""
    bl_idname = "bodymodel.landmarks_export"
    bl_label = "Export Landmarks"

    filename_ext = ".json"
    check_extension = None  # .json or .pp: the suffix the artist types decides the format
    filter_glob: StringProperty(default="*.json;*.pp", options={"HIDDEN"})

    def invoke(self, context, event):
        obj = context.active_object
        if not self.filepath and obj is not None:
            self.filepath = f"{obj.name}.landmarks.json"
        return ExportHelper.invoke(self, context, event)

    def run(self, context):
        from ..core.landmarks import write_landmarks
        obj = active_mesh(context, "exporting landmarks")
        lms = landmark_data.get_landmarks(obj)
        if not lms:
            raise UserError(f"'{obj.name}' has no landmarks to export")
        order = landmark_data.landmark_order(context.scene)
        lms = {n: lms[n] for n in order if n in lms} | {n: p for n, p in lms.items() if n not in order}
        path = bpy.path.abspath(self.filepath)
        write_landmarks(path, lms, mesh_name=Path(obj.bodymodel.source_path).name or obj.name)
        self.report({"INFO"}, f"Wrote {len(lms)} landmarks to {path}")
        return {"FINISHED"}


class BODYMODEL_OT_landmark_tool(bpy.types.Operator):
    """Place landmarks on the active mesh: click places the current one (snapped) and advances,
    drag moves a landmark, X deletes, M mirrors to the L/R partner, Tab/Shift+Tab next/previous,
    Esc or right click ends"""
    bl_idname = "bodymodel.landmark_tool"
    bl_label = "Place Landmarks"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        return context.area is not None and context.area.type == "VIEW_3D"

    def invoke(self, context, event):
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            self.report({"ERROR"}, "Select a mesh object first (the placing tool works on the active object).")
            return {"CANCELLED"}
        self._obj_name = obj.name
        self._drag = None
        sp = context.scene.bodymodel
        order = landmark_data.landmark_order(context.scene)
        if not sp.current_landmark or sp.current_landmark not in order:
            # the missing ones first, then the predicted ones, least confident first
            sp.current_landmark = placing.next_to_review(order, landmark_data.confirmed_landmarks(obj),
                                                         landmark_data.predicted_confidence(obj), None) or order[0]
        from .common import native_problem
        problem = native_problem()
        if problem:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        try:
            _SESSIONS[id(self)] = PlacingSession(obj)  # one ray structure for the whole run
        except (ValueError, RuntimeError) as exc:
            from .common import sentence
            self.report({"ERROR"}, sentence(exc))
            return {"CANCELLED"}
        context.window_manager.modal_handler_add(self)
        self._header(context)
        return {"RUNNING_MODAL"}

    def _header(self, context, extra=""):
        sp = context.scene.bodymodel
        context.area.header_text_set(
            f"Landmark: {sp.current_landmark}   click: place / drag: move   C: confirm predicted   "
            f"X: delete   M: mirror   Tab: next   Esc: done {extra}")

    def _ray(self, context, event):
        from bpy_extras import view3d_utils
        region, rv3d = context.region, context.region_data
        co = (event.mouse_region_x, event.mouse_region_y)
        origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, co)
        direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, co)
        return origin, direction

    def _pick(self, context, event, obj):
        """The landmark whose marker dot the click is on, or None (the click places instead)."""
        from bpy_extras import view3d_utils
        region, rv3d = context.region, context.region_data
        mw = obj.matrix_world
        # the markers' drawn radius in world units: their display size, in obj's (parented) scale
        size = landmark_data.marker_size(obj) * max(abs(c) for c in mw.to_scale())
        side = rv3d.view_rotation @ _vec((size, 0.0, 0.0))
        names, points, radii = [], [], []
        for lm in obj.bodymodel.landmarks:
            w = mw @ _vec(lm.co)
            p = view3d_utils.location_3d_to_region_2d(region, rv3d, w)
            q = view3d_utils.location_3d_to_region_2d(region, rv3d, w + side)
            names.append(lm.name)
            points.append((p.x, p.y) if p is not None else (float("nan"), float("nan")))
            radii.append(((q.x - p.x) ** 2 + (q.y - p.y) ** 2) ** 0.5 if p is not None and q is not None else 0.0)
        hit = placing.marker_under_click((event.mouse_region_x, event.mouse_region_y), points, radii)
        return None if hit is None else names[hit]

    def _finish(self, context):
        _SESSIONS.pop(id(self), None)
        if context.area is not None:
            context.area.header_text_set(None)
        return {"FINISHED"}

    def cancel(self, context):
        self._finish(context)

    def modal(self, context, event):
        obj = bpy.data.objects.get(self._obj_name)
        session = _SESSIONS.get(id(self))
        if obj is None or session is None or session.obj_name != obj.name:
            return self._finish(context)
        sp = context.scene.bodymodel
        order = landmark_data.landmark_order(context.scene)
        try:
            if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
                return self._finish(context)
            inside = (0 <= event.mouse_region_x < context.region.width
                      and 0 <= event.mouse_region_y < context.region.height)
            if event.type == "LEFTMOUSE" and event.value == "PRESS" and not inside:
                return {"PASS_THROUGH"}  # a click on the sidebar or header: not a placement
            if event.type == "LEFTMOUSE" and event.value == "PRESS":
                picked = self._pick(context, event, obj)
                if picked:
                    self._drag = picked
                    sp.current_landmark = picked
                else:
                    o, d = self._ray(context, event)
                    name = place_at_ray(context, obj, o, d, session=session)
                    bpy.ops.ed.undo_push(message=f"Place landmark {name}")
                self._header(context)
                return {"RUNNING_MODAL"}
            if event.type == "MOUSEMOVE" and self._drag:
                o, d = self._ray(context, event)
                hit = session.hit(obj, o, d)
                if hit is not None:
                    landmark_data.set_landmark(obj, self._drag, hit.point)
                return {"RUNNING_MODAL"}
            if event.type == "LEFTMOUSE" and event.value == "RELEASE" and self._drag:
                bpy.ops.ed.undo_push(message=f"Move landmark {self._drag}")
                self._drag = None
                return {"RUNNING_MODAL"}
            if event.type in {"X", "DEL"} and event.value == "PRESS":
                if landmark_data.remove_landmark(obj, sp.current_landmark):
                    bpy.ops.ed.undo_push(message=f"Delete landmark {sp.current_landmark}")
                self._header(context)
                return {"RUNNING_MODAL"}
            if event.type == "C" and event.value == "PRESS":
                name = confirm_current(context, obj)
                bpy.ops.ed.undo_push(message=f"Confirm landmark {name}")
                self._header(context, f"(confirmed {name})")
                return {"RUNNING_MODAL"}
            if event.type == "M" and event.value == "PRESS":
                partner = mirror_landmark(context, obj, sp.current_landmark, session=session)
                bpy.ops.ed.undo_push(message=f"Mirror landmark to {partner}")
                self._header(context, f"(mirrored to {partner})")
                return {"RUNNING_MODAL"}
            if event.type == "TAB" and event.value == "PRESS" and order:
                i = order.index(sp.current_landmark) if sp.current_landmark in order else -1
                sp.current_landmark = order[(i + (-1 if event.shift else 1)) % len(order)]
                self._header(context)
                return {"RUNNING_MODAL"}
        except (ValueError, RuntimeError) as exc:
            from .common import sentence
            self.report({"WARNING"}, sentence(exc))
            return {"RUNNING_MODAL"}
        return {"PASS_THROUGH"}


# --------------------------------------------------------------------------- Predict Landmarks

def prediction_jobs(context):
    """(model, jobs [(name, Mesh, confirmed landmarks)]) for the selected scans (main thread)."""
    from ..core import mesh_io
    from ..core.model_file import load_model
    from ..core.predict_landmarks import default_model_path
    objs = [o for o in scans.scan_objects(context.scene) if o.select_get()]
    if not objs:
        raise UserError("Select the scans to predict landmarks on (in the 'Scans' collection)")
    path = bpy.path.abspath(context.scene.bodymodel.predict_model) if context.scene.bodymodel.predict_model else None
    model = load_model(path or default_model_path())
    jobs = []
    for o in objs:
        V, F = scans.object_mesh_arrays(o)
        jobs.append((o.name, mesh_io.Mesh(vertices=V, faces=F), landmark_data.confirmed_landmarks(o)))
    return model, jobs


def store_prediction(name, prediction) -> int:
    """Writes one scan's prediction into its landmarks (confirmed ones kept); returns how many were
    predicted, or -1 when the scan was deleted meanwhile."""
    obj = bpy.data.objects.get(name)
    if obj is None:
        return -1
    n = landmark_data.set_predicted_landmarks(obj, prediction.landmarks, prediction.confidence)
    obj.bodymodel.status = "predicted"
    return n


def _store_one_prediction(_context, name, prediction):
    """modal_job.ResultStore's step: None, or why the prediction could not be stored."""
    return "the scan was deleted while the job ran." if store_prediction(name, prediction) < 0 else None


class BODYMODEL_OT_predict_landmarks(modal_job.ModalJobOperator, BodyModelOperator, bpy.types.Operator):
    """Predict the landmarks of the selected scans from a body model (no clicks; a scan's confirmed landmarks, 3 or more, guide the alignment); ESC cancels and keeps the finished scans"""
    bl_idname = "bodymodel.predict_landmarks"
    bl_label = "Predict Landmarks"
    bl_options = {"REGISTER", "UNDO"}
    needs_native = True
    job_kind = "predict"

    def run(self, context):
        if modal_job.running() is not None:
            raise UserError("A job is already running; wait for it or press Esc")
        model, jobs = prediction_jobs(context)
        from ..core.predict_landmarks import PredictOptions
        options = PredictOptions()
        job = modal_job.WorkerJob(jobs, ".core.predict_landmarks:predict_for_job", common=(model, options),
                                  verb="predicting landmarks of")
        return self.start_job(context, modal_job.ResultStore(job, _store_one_prediction))

    def finish(self, context, done, total, failed, cancelled):
        sp = context.scene.bodymodel
        word = "cancelled" if cancelled else "done"
        sp.job_status = f"{word}: landmarks predicted on {done} of {total} scans" + (
            f", {len(failed)} failed" if failed else "")
        if done == 0 and not cancelled:
            self.report({"ERROR"}, "No scan's landmarks were predicted" + (": " + "; ".join(failed) if failed else "."))
            return {"CANCELLED"}
        self.report({"WARNING"} if failed else {"INFO"}, sp.job_status + (": " + "; ".join(failed) if failed else ""))
        return {"CANCELLED"} if cancelled and not done else {"FINISHED"}


class BODYMODEL_OT_landmark_set_current(bpy.types.Operator):
    """Make this the landmark the placing tool places next"""
    bl_idname = "bodymodel.landmark_set_current"
    bl_label = "Set Current Landmark"
    bl_options = {"INTERNAL"}

    landmark: StringProperty()

    def execute(self, context):
        context.scene.bodymodel.current_landmark = self.landmark
        return {"FINISHED"}


CLASSES = (BODYMODEL_OT_landmark_place_ray, BODYMODEL_OT_landmark_confirm, BODYMODEL_OT_predict_landmarks, BODYMODEL_OT_landmark_delete, BODYMODEL_OT_landmark_mirror,
           BODYMODEL_OT_landmark_def_add, BODYMODEL_OT_landmark_def_remove,
           BODYMODEL_OT_landmark_def_rename, BODYMODEL_OT_landmark_defs_reset,
           BODYMODEL_OT_landmarks_import, BODYMODEL_OT_landmarks_export,
           BODYMODEL_OT_landmark_tool, BODYMODEL_OT_landmark_set_current)
