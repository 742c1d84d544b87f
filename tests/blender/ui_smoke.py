"""UI smoke test for Blender with a window (run under Xvfb by `run_tests.sh ui`).

Installs the zip, imports scans (BODYMODEL_UI_SCANS, default: made here), invokes
Register Scans as the modal job from the 3D Viewport, sends ESC when CANCEL=1 (with UNDO=1: undo
and redo as the job starts, while it runs and after it, a save while it runs reopened at the end), builds the model,
and draws every Body Model panel (moved to the sidebar's default "Item" tab, as Blender 3.4 has no
API to switch tabs). Writes "OK" or the failure into $BODYMODEL_UI_RESULT and quits; a Python
error in a panel's draw() shows as a traceback in the log, which run_tests.sh checks.
Under Xvfb (software OpenGL) the event loop runs only about once a second, so this checks that
things work, not how responsive they are (tests/blender/test_addon.py measures the timer's ticks).
"""
import importlib
import os
import sys
import tempfile
import time
import traceback

import addon_utils
import bpy

RESULT = os.environ.get("BODYMODEL_UI_RESULT", os.path.join(tempfile.gettempdir(), "bodymodel-ui-result.txt"))


def _result(text):
    with open(RESULT, "w") as f:
        f.write(text + "\n")


bpy.ops.preferences.addon_install(filepath=os.environ["BODYMODEL_ADDON_ZIP"], overwrite=True)
addon_utils.modules_refresh()
if addon_utils.enable("bodymodel", default_set=True, handle_error=None) is None:
    _result("FAIL: the add-on did not enable")
    bpy.ops.wm.quit_blender()
ui = importlib.import_module("bodymodel.blender.ui")
for cls in ui.CLASSES:
    if hasattr(cls, "bl_category"):
        bpy.utils.unregister_class(cls)
for cls in ui.CLASSES:
    if hasattr(cls, "bl_category"):
        cls.bl_category = "Item"
        bpy.utils.register_class(cls)

SCANS = os.environ.get("BODYMODEL_UI_SCANS")
if not SCANS:
    sys.path.append(os.path.dirname(os.path.abspath(__file__)))
    from humanoid import humanoid
    from bodymodel.core import landmarks, mesh_io
    SCANS = tempfile.mkdtemp(prefix="bodymodel-ui-scans-")
    for i, (h, g) in enumerate([(1700, 1.0), (1800, 1.1), (1600, 0.9), (1750, 1.2)]):
        V, F, L = humanoid(height=h, girth=g, segments=16 + i)
        mesh_io.write_mesh(os.path.join(SCANS, f"u{i}.ply"), V, F)
        landmarks.write_landmarks(os.path.join(SCANS, f"u{i}.landmarks.json"), L)
CANCEL = os.environ.get("CANCEL") == "1"
UNDO = os.environ.get("UNDO") == "1"   # ed.undo / ed.redo while the job runs and after it
SHOT = os.environ.get("BODYMODEL_UI_SCREENSHOT")   # a PNG of the window once the panels are drawn
if SHOT:
    SHOT = SHOT.replace(".png", f"-{int(CANCEL)}.png")
state = {"t0": time.time(), "step": 0}


def _all_landmarks():
    """{scan: {landmark: (x, y, z)}} of every scan (fresh objects: undo replaces them all)."""
    return {o.name: {lm.name: tuple(round(c, 6) for c in lm.co) for lm in o.bodymodel.landmarks}
            for o in bpy.data.objects if o.bodymodel.role == "SCAN"}


def _n_registered():
    return len(bpy.data.collections["Registered"].objects) if "Registered" in bpy.data.collections else 0


def _judgement():
    """The job status line and each registration's outlier flag and reason."""
    from bodymodel.blender import scans
    sp = bpy.context.scene.bodymodel
    return sp.job_status, sorted((o.name, bool(o.bodymodel.outlier), scans.flagged_reason(o))
                                 for o in scans.registered_objects())


def _undo_redo(when, landmarks_kept_by_undo=True, job_end_kept_by_redo=False):
    """Ctrl+Z then Shift+Ctrl+Z: after the redo everything is as before (landmarks, registrations);
    after the undo too where the last undo step is a registration (the job pushes one per result)."""
    before, n, judged = _all_landmarks(), _n_registered(), _judgement()
    assert bpy.ops.ed.undo() == {"FINISHED"}
    after_undo, n_undo = _all_landmarks(), _n_registered()
    assert bpy.ops.ed.redo() == {"FINISHED"}
    after_redo, n_redo = _all_landmarks(), _n_registered()
    if job_end_kept_by_redo:   # the job's end (outlier flags judged again, the status line) too
        assert _judgement() == judged, f"redo {when}: {_judgement()} != {judged}"
    print(f"UI: undo/redo {when}: registered {n} -> undo {n_undo} -> redo {n_redo}; "
          f"landmarks after undo {'unchanged' if after_undo == before else 'changed'}")
    if landmarks_kept_by_undo:
        assert after_undo == before, f"undo {when} changed the landmarks"
    assert after_redo == before, f"redo {when} changed the landmarks"
    return n, n_undo, n_redo


def _ctx():
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return win, area, region


def step():
    win, area, region = _ctx()
    sp = bpy.context.scene.bodymodel
    s = state["step"]
    try:
        with bpy.context.temp_override(window=win, area=area, region=region):
            if s == 0:
                area.spaces[0].show_region_ui = True
                # as the file browser runs it: one scan per timer tick, progress in the panel
                r = bpy.ops.bodymodel.import_scans(directory=SCANS, folder=True, interactive=True)
                assert r == {"RUNNING_MODAL"}, r
            elif s == 1:
                scans = sorted((o for o in bpy.data.objects if o.bodymodel.role == "SCAN"), key=lambda o: o.name)
                if len(scans) < 4 or sp.job_status.startswith("importing"):
                    return 0.1 if time.time() - state["t0"] < 120 else _fail("the modal import never ended")
                print(f"UI: imported {len(scans)} scans one per tick")
                sp.template = scans[0]
                state["step"] += 1
                return 0.2
            elif s == 2:
                # the placing tool: look at the chest from the front, click in the middle
                obj = sp.template
                for o in bpy.context.view_layer.objects:
                    o.select_set(False)
                obj.select_set(True)
                bpy.context.view_layer.objects.active = obj
                from mathutils import Quaternion, Vector
                rv3d = area.spaces[0].region_3d
                rv3d.view_perspective = "ORTHO"
                rv3d.view_rotation = Quaternion((0.7071068, 0.7071068, 0.0, 0.0))  # front view
                rv3d.view_location = obj.matrix_world @ Vector(tuple(obj.bodymodel.landmarks["suprasternale"].co)) \
                    + Vector((0.0, 0.0, -0.15))
                rv3d.view_distance = 2.0
                state["lm_before"] = tuple(obj.bodymodel.landmarks["suprasternale"].co)
                obj.bodymodel.landmarks.remove(obj.bodymodel.landmarks.find("suprasternale"))
                sp.current_landmark = "suprasternale"
                assert bpy.ops.bodymodel.landmark_tool("INVOKE_DEFAULT") == {"RUNNING_MODAL"}
                x, y = region.x + region.width // 2, region.y + region.height // 2
                win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
                win.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
                win.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)
                win.event_simulate(type="ESC", value="PRESS", x=x, y=y)
                win.event_simulate(type="ESC", value="RELEASE", x=x, y=y)
            elif s == 3:
                obj = sp.template
                lm = obj.bodymodel.landmarks.get("suprasternale")
                assert lm is not None, "the placing tool did not place the landmark"
                print(f"UI: placed suprasternale at {tuple(round(c, 1) for c in lm.co)}, "
                      f"next: {sp.current_landmark}")
                want = state["lm_before"][2] - 150.0  # the view centre: 0.15 m below the old position
                assert abs(lm.co[2] - want) < 5.0 and lm.co[1] < state["lm_before"][1] + 30.0, tuple(lm.co)
                state["t0"] = time.time()   # the job's own 120 s from here
                r = bpy.ops.bodymodel.register_scans("INVOKE_DEFAULT")
                assert r == {"RUNNING_MODAL"}, r
                if CANCEL:
                    win.event_simulate(type="ESC", value="PRESS")
                    win.event_simulate(type="ESC", value="RELEASE")
                if UNDO:
                    # before the job stored anything: the undo takes back the artist's last step
                    # (placing suprasternale) and the tags the job gave the scans; the redo restores it
                    n, n_undo, n_redo = _undo_redo("as the job starts", landmarks_kept_by_undo=False)
                    assert n == n_undo == n_redo == 0, (n, n_undo, n_redo)
            elif s == 4:
                from bodymodel.blender.ops_register import job_running
                if job_running():
                    if UNDO and "undo_during" not in state and _n_registered() >= 1:
                        state["undo_during"] = n, n_undo, n_redo = _undo_redo("while the job runs")
                        assert n_undo == n - 1 and n_redo == n, (n, n_undo, n_redo)
                    elif UNDO and "saved" not in state and "undo_during" in state:
                        # a save while the job runs holds what is stored so far and no running job
                        path = os.path.join(tempfile.mkdtemp(prefix="bodymodel-ui-"), "mid-job.blend")
                        assert bpy.ops.wm.save_as_mainfile(filepath=path, copy=True) == {"FINISHED"}
                        state["saved"] = path, _all_landmarks(), _n_registered()
                        print(f"UI: saved while the job runs, {state['saved'][2]} registered")
                    return 0.1 if time.time() - state["t0"] < 120 else _fail("the job never ended")
                n = _n_registered()
                print(f"UI: job '{sp.job_status}', {n} registered")
                if UNDO:
                    assert "undo_during" in state, "the job ended before undo could be tried while it ran"
                    n, n_undo, n_redo = _undo_redo("after the job", job_end_kept_by_redo=True)
                    assert n == 4 and n_undo == 3 and n_redo == 4, (n, n_undo, n_redo)
                    sp = bpy.context.scene.bodymodel   # the old one is stale after an undo
                    assert "failed" not in sp.job_status, sp.job_status
                if CANCEL:
                    # the status says what happened: cancelled with scans left, or all done when
                    # the worker finished before the key came ("cancelled: 4 of 4" before)
                    assert ("cancelled" in sp.job_status and n < 4) or \
                        (n == 4 and sp.job_status.startswith("done: 4 of 4")), (sp.job_status, n)
                else:
                    assert n == 4, n
                    assert bpy.ops.bodymodel.build_model() == {"FINISHED"}
                    assert bpy.ops.bodymodel.random_body() == {"FINISHED"}
            elif s == 5:
                area.tag_redraw()  # draw the panels once more with BodyModel present
            elif s == 6 and SHOT:
                # the sidebar at Blender's default width, for a person to look at
                bpy.ops.screen.screenshot(filepath=SHOT)
                print(f"UI: screenshot {SHOT}")
            else:
                if UNDO:   # reopen the file saved while the job ran: landmarks and what was stored
                    path, marks, n = state["saved"]
                    bpy.ops.wm.open_mainfile(filepath=path)
                    from bodymodel.blender.ops_register import job_running
                    assert not job_running()
                    assert _all_landmarks() == marks, "the file saved while the job ran lost landmarks"
                    assert _n_registered() == n, (_n_registered(), n)
                    print(f"UI: reopened the file saved while the job ran: landmarks and {n} registered")
                    # Blender drops this timer with the file it ran in, and quitting in the same call
                    # as open_mainfile crashes Blender 3.4 (with or without the add-on): quit from a
                    # timer that outlives the load
                    bpy.app.timers.register(_quit_ok, first_interval=0.2, persistent=True)
                    return None
                return _quit_ok()
    except Exception as exc:
        traceback.print_exc()
        return _fail(f"step {s}: {exc}")
    state["step"] += 1
    return 0.2


def _quit_ok():
    _result("OK")
    bpy.ops.wm.quit_blender()
    return None


def _fail(msg):
    _result("FAIL: " + msg)
    bpy.ops.wm.quit_blender()
    return None


bpy.app.timers.register(step, first_interval=1.0)
