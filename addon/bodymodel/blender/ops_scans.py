"""Operators: import scans, choose the template."""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy_extras.io_utils import ImportHelper
from bpy.props import BoolProperty, CollectionProperty, FloatProperty, StringProperty

from . import landmark_data, scans
from .common import BodyModelOperator, UserError, active_mesh, redraw_ui, sentence


class ImportQueue:
    """Scans to import, one per step (the modal operator takes one per timer tick, so the UI
    stays live and ESC can stop it; headless, all at once). Every finished scan is kept."""

    def __init__(self, paths, scale: float):
        self.paths = list(paths)
        self.scale = scale
        self.next = 0
        self.done: list = []
        self.failed: list[str] = []

    @property
    def total(self) -> int:
        return len(self.paths)

    @property
    def finished(self) -> bool:
        return self.next >= len(self.paths)

    @property
    def progress(self) -> float:
        return self.next / len(self.paths) if self.paths else 1.0

    def status(self) -> str:
        if self.finished:
            return f"imported {len(self.done)} of {self.total}"
        return f"importing {self.paths[self.next].name} ({self.next + 1}/{self.total})"

    def step(self) -> None:
        p = self.paths[self.next]
        self.next += 1
        if p.suffix.lower() not in scans.MESH_SUFFIXES:
            self.failed.append(f"{p.name}: not a PLY, OBJ or STL file")
            return
        try:
            self.done.append(scans.import_scan(p, scale=self.scale))
        except (ValueError, OSError) as exc:
            self.failed.append(str(exc))


class BODYMODEL_OT_import_scans(BodyModelOperator, ImportHelper, bpy.types.Operator):
    """Import scans (PLY/OBJ/STL, vertex order kept) with the landmark file beside each; several
    scans import one by one with a progress bar, ESC stops after the one in hand (the others kept)"""
    bl_idname = "bodymodel.import_scans"
    bl_label = "Import Scans"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})  # as ImportHelper's, not saved
    directory: StringProperty(subtype="DIR_PATH", options={"SKIP_SAVE"})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.ply;*.obj;*.stl", options={"HIDDEN"})
    # SKIP_SAVE: each use starts unticked (Import Files after an Import Folder imports the files picked)
    folder: BoolProperty(name="Whole folder", default=False, options={"SKIP_SAVE"},
                         description="Import every PLY/OBJ/STL file of the folder")
    scale: FloatProperty(name="Scale", default=-1.0,
                         description="Object scale (0.001: files in mm, scene in m); -1: the scene setting")
    interactive: BoolProperty(default=False, options={"HIDDEN", "SKIP_SAVE"},
                              description="Import one scan per timer tick with progress and ESC (set when "
                                          "the file browser runs it; a script's call imports at once)")

    _queue = None
    _timer = None

    def _paths(self) -> list[Path]:
        if self.folder:
            folder = Path(bpy.path.abspath(self.directory or str(Path(self.filepath).parent)))
            paths = scans.scan_files_in(folder)
            if not paths:
                raise UserError(f"The folder '{folder}' has no PLY, OBJ or STL files")
            return paths
        names = [f.name for f in self.files if f.name]
        if names and self.directory:
            return [Path(bpy.path.abspath(self.directory)) / n for n in names]
        if self.filepath:
            return [Path(bpy.path.abspath(self.filepath))]
        raise UserError("No scan file given; choose one or more PLY, OBJ or STL files")

    def invoke(self, context, event):
        self.interactive = True
        return ImportHelper.invoke(self, context, event)

    def run(self, context):
        landmark_data.ensure_landmark_defs(context.scene)
        scale = self.scale if self.scale > 0 else context.scene.bodymodel.import_scale
        self._queue = ImportQueue(self._paths(), scale)
        if self.interactive and self._queue.total > 1 and context.window is not None and not bpy.app.background:
            sp = context.scene.bodymodel
            sp.job_progress, sp.job_status = 0.0, self._queue.status()
            wm = context.window_manager
            wm.progress_begin(0, self._queue.total)
            self._timer = wm.event_timer_add(0.02, window=context.window)
            wm.modal_handler_add(self)
            return {"RUNNING_MODAL"}
        while not self._queue.finished:
            self._queue.step()
        return self._finish(context, cancelled=False)

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            return self._finish(context, cancelled=True)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            self._queue.step()
        except Exception as exc:   # never leave the modal handler running on an error
            self._queue.failed.append(sentence(exc))
        sp = context.scene.bodymodel
        sp.job_progress, sp.job_status = self._queue.progress, self._queue.status()
        context.window_manager.progress_update(self._queue.next)
        redraw_ui(context)
        if self._queue.finished:
            return self._finish(context, cancelled=False)
        return {"RUNNING_MODAL"}

    def _finish(self, context, cancelled: bool):
        q = self._queue
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
        sp = context.scene.bodymodel
        done = [o for o in q.done if o.name in bpy.data.objects]
        if cancelled:
            sp.job_status = f"import cancelled: {len(done)} of {q.total} imported"
        else:
            sp.job_status = ""
        sp.job_progress = 0.0
        redraw_ui(context)
        if not done:
            self.report({"ERROR"} if not cancelled else {"WARNING"},
                        "No scan was imported" + (": " + "; ".join(q.failed) if q.failed else " (cancelled)"))
            return {"CANCELLED"}
        without = [o.name for o in done if not len(o.bodymodel.landmarks)]
        for o in context.view_layer.objects:
            o.select_set(False)
        for o in done:
            o.select_set(True)
        context.view_layer.objects.active = done[-1]
        select_scan_row(context, done[-1])
        msg = f"Imported {len(done)} scan(s)" + (f" of {q.total} (cancelled)" if cancelled else "")
        if without:
            msg += f"; {len(without)} without a landmark file ({', '.join(without[:5])})"
        if q.failed:
            self.report({"WARNING"}, msg + "; failed: " + "; ".join(q.failed))
        else:
            self.report({"INFO"}, msg)
        return {"FINISHED"}


def select_scan_row(context, obj) -> None:
    """Point the scan list's highlighted row at `obj` (the list runs over bpy.data.objects)."""
    sp = context.scene.bodymodel
    idx = bpy.data.objects.find(obj.name)
    if idx >= 0:
        sp.scans_active = obj.name
        sp["scans_index"] = idx       # the raw value: the selection made above is kept


class BODYMODEL_OT_set_template(BodyModelOperator, bpy.types.Operator):
    """Use the active mesh (a scan or an artist's mesh with the same landmarks) as the template"""
    bl_idname = "bodymodel.set_template"
    bl_label = "Set Template"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        obj = active_mesh(context, "Set Template")
        missing = landmark_data.missing_landmarks(context.scene, obj)
        context.scene.bodymodel.template = obj
        if missing:
            self.report({"WARNING"}, f"'{obj.name}' is the template but lacks {len(missing)} landmark(s): "
                        + ", ".join(missing[:8]))
        else:
            self.report({"INFO"}, f"'{obj.name}' is the template")
        return {"FINISHED"}


CLASSES = (BODYMODEL_OT_import_scans, BODYMODEL_OT_set_template)
