"""Operators: import scans, choose the template."""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy_extras.io_utils import ImportHelper
from bpy.props import BoolProperty, CollectionProperty, FloatProperty, StringProperty

from . import landmark_data, scans
from .common import BodyModelOperator, UserError, active_mesh


class BODYMODEL_OT_import_scans(BodyModelOperator, ImportHelper, bpy.types.Operator):
    """Import scans (PLY/OBJ/STL, vertex order kept) with the landmark file beside each"""
    bl_idname = "bodymodel.import_scans"
    bl_label = "Import Scans"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})  # as ImportHelper's, not saved
    directory: StringProperty(subtype="DIR_PATH", options={"SKIP_SAVE"})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.ply;*.obj;*.stl", options={"HIDDEN"})
    folder: BoolProperty(name="Whole folder", default=False,
                         description="Import every PLY/OBJ/STL file of the folder")
    scale: FloatProperty(name="Scale", default=-1.0,
                         description="Object scale (0.001: files in mm, scene in m); -1: the scene setting")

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

    def run(self, context):
        landmark_data.ensure_landmark_defs(context.scene)
        scale = self.scale if self.scale > 0 else context.scene.bodymodel.import_scale
        paths = self._paths()
        done, failed = [], []
        wm = context.window_manager
        wm.progress_begin(0, len(paths))
        try:
            for i, p in enumerate(paths):
                if p.suffix.lower() not in scans.MESH_SUFFIXES:
                    failed.append(f"{p.name}: not a PLY, OBJ or STL file")
                    continue
                try:
                    done.append(scans.import_scan(p, scale=scale))
                except (ValueError, OSError) as exc:
                    failed.append(str(exc))
                wm.progress_update(i + 1)
        finally:
            wm.progress_end()
        if not done:
            raise UserError("No scan was imported: " + "; ".join(failed))
        without = [o.name for o in done if not len(o.bodymodel.landmarks)]
        for o in context.view_layer.objects:
            o.select_set(False)
        for o in done:
            o.select_set(True)
        context.view_layer.objects.active = done[-1]
        msg = f"Imported {len(done)} scan(s)"
        if without:
            msg += f"; {len(without)} without a landmark file ({', '.join(without[:5])})"
        if failed:
            self.report({"WARNING"}, msg + "; failed: " + "; ".join(failed))
        else:
            self.report({"INFO"}, msg)
        return {"FINISHED"}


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
