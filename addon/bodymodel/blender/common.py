"""Shared operator plumbing: errors become one-sentence reports and {'CANCELLED'}."""
from __future__ import annotations

import traceback

import bpy

_native_problem: list = []


def sentence(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if isinstance(exc, KeyError) and text.startswith("'"):
        text = f"{text} was not found"
    return text if text.endswith((".", "!", "?")) else text + "."


def native_problem() -> str | None:
    """None when the compiled core loads, else the one sentence saying why it does not."""
    if not _native_problem:
        try:
            from ..core import native  # noqa: F401
            _native_problem.append(None)
        except ImportError as exc:
            _native_problem.append(sentence(exc))
    return _native_problem[0]


class UserError(ValueError):
    """A problem the artist can fix; reported as is."""


class BodyModelOperator:
    """Mixin: subclasses implement run(context); execute() turns any error into a report."""
    needs_native = False

    def execute(self, context):
        if self.needs_native:
            problem = native_problem()
            if problem:
                self.report({"ERROR"}, problem)
                return {"CANCELLED"}
        sp = getattr(context.scene, "bodymodel", None)
        if sp is not None and not getattr(self, "keeps_status", False):
            from .ops_register import job_running
            if not job_running():
                sp.job_status = ""      # a finished job's line does not outlive the next action
        try:
            return self.run(context)
        except (ValueError, OSError, ImportError, RuntimeError, KeyError, IndexError) as exc:
            self.report({"ERROR"}, sentence(exc))
            return {"CANCELLED"}
        except Exception as exc:  # last resort: never a traceback in the artist's face
            if bpy.app.debug:  # blender --debug: the developer's traceback on the console
                traceback.print_exc()
            self.report({"ERROR"}, f"Body Model hit an internal error ({type(exc).__name__}: {sentence(exc)})")
            return {"CANCELLED"}
        finally:
            if sp is not None:
                from .scans import keep_scan_row
                keep_scan_row(context.scene)   # objects added (Build Model, Register): the row stays put


def active_mesh(context, what: str = "this"):
    obj = context.active_object
    if obj is None:
        raise UserError(f"Select a mesh object first ({what} works on the active object)")
    if obj.type != "MESH":
        raise UserError(f"'{obj.name}' is a {obj.type.lower()}, not a mesh; select a mesh object")
    return obj


def find_model(context):
    obj = context.active_object
    if obj is not None and obj.type == "MESH" and obj.bodymodel.role == "MODEL":
        return obj
    if obj is not None and obj.type == "ARMATURE":
        for child in obj.children:
            if child.type == "MESH" and child.bodymodel.role == "MODEL":
                return child
    model = bpy.data.objects.get("BodyModel")
    if model is not None and model.type == "MESH":
        return model
    raise UserError("There is no BodyModel object; build or load a model first")


def redraw_ui(context=None):
    wm = bpy.context.window_manager
    for window in getattr(wm, "windows", []):
        for area in window.screen.areas:
            if area.type in {"VIEW_3D", "PROPERTIES"}:
                area.tag_redraw()
