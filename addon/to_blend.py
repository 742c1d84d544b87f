"""Headless: model file (.npz) -> a .blend with the rigged, shape-keyed BodyModel.

  blender -b --factory-startup --python-exit-code 1 --python addon/to_blend.py -- \
      --model MODEL.npz --out FILE.blend [--template-blend RIGGED.blend [--template-object NAME]]
      [--weights core|auto] [--pose] [--render PNG] [--render-joints PNG] [--gltf FILE.glb]
      [--fbx FILE.fbx] [--shape B1,B2,...]

Runs in Debian's Blender 3.4 (`blender -b`) and under a Python with PyPI's bpy 4.5
(`.venv-bpy/bin/python addon/to_blend.py --model ... --out ...`). The add-on is taken from the
source tree beside this script (addon/) and the compiled module from $BODYMODEL_BUILD_DIR/python
(appended to sys.path; not needed for this command). With --template-blend, the file's rigged mesh
of the model's topology gives the rig and weights (and the file's other content is kept);
without it a humanoid rig is placed from the model's landmarks. Errors: one sentence, exit 1.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _args(argv):
    argv = argv[argv.index("--") + 1:] if "--" in argv else argv[1:]
    ap = argparse.ArgumentParser(prog="to-blend", description="model .npz -> .blend with BodyModel")
    ap.add_argument("--model", required=True, type=Path)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--template-blend", type=Path)
    ap.add_argument("--template-object", help="the rigged mesh in --template-blend (default: found)")
    ap.add_argument("--weights", choices=("core", "auto"), default="core")
    ap.add_argument("--keep-template", action="store_true",
                    help="keep the template mesh and its rig in the output (default: removed)")
    ap.add_argument("--pose", action="store_true", help="also key a demo pose (frame 1 rest, frame 20 posed)")
    ap.add_argument("--render", type=Path, help="also render a PNG (Cycles, CPU) of BodyModel at "
                    "PC01 -3/0/+3 sigma, unposed and posed (the .blend is saved before, unchanged)")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples for --render")
    ap.add_argument("--render-joints", type=Path, help="also render a PNG strip: one pose at PC01 "
                    "-3/0/+3 sigma, body see-through, the skeleton (the rig's effective joints) drawn")
    ap.add_argument("--gltf", type=Path, help="also export BodyModel as glTF 2.0 (.glb or .gltf: "
                    "skin + PC morph targets) and the joint matrix Q as <name>.joints.json")
    ap.add_argument("--fbx", type=Path, help="also export BodyModel as FBX (Blender's exporter): "
                    "the rig at the shape's joints, the skin, each PC as two keys PCnn_plus3sd / "
                    "PCnn_minus3sd in 0..1 (FBX importers clamp key values to 0..1)")
    ap.add_argument("--shape", help="the body the .blend opens with and the exports carry: PC values "
                    "in standard deviations, comma-separated (PC01,PC02,...; default the mean); the "
                    "rig's rest sits at its joints")
    return ap.parse_args(argv)


def _shape(text, n):
    if not text:
        return None
    try:
        b = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--shape '{text}' is not a comma-separated list of numbers") from None
    if len(b) > n:
        raise ValueError(f"--shape gives {len(b)} values but the model has {n} PCs")
    if any(abs(v) > 3.0 for v in b):
        raise ValueError(f"--shape '{text}' leaves the sliders' range: each value must be within "
                         "+-3 standard deviations")
    return b + [0.0] * (n - len(b))


def _setup_paths():
    build = Path(os.environ.get("BODYMODEL_BUILD_DIR", HERE.parent / "build")) / "python"
    for p in (HERE, build):
        if str(p) not in sys.path:
            sys.path.append(str(p))


def _find_template(bpy, model, name):
    from bodymodel.blender import model_object
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "MESH":
            raise ValueError(f"the template file has no mesh object named '{name}'")
        return obj
    k = int(model.mean.shape[0])
    cands = [o for o in bpy.data.objects if o.type == "MESH" and len(o.data.vertices) == k
             and model_object.is_rigged(o)]
    if not cands:
        raise ValueError(f"the template file has no rigged mesh with the model's {k} vertices "
                         "(an Armature modifier and vertex groups are needed)")
    return cands[0]


def main(argv) -> int:
    a = _args(argv)
    _setup_paths()
    import bpy
    import bodymodel
    from bodymodel.blender import model_object
    from bodymodel.core.model_file import load_model
    t0 = time.perf_counter()
    registered_here = not hasattr(bpy.types.Scene, "bodymodel")
    if registered_here:
        bodymodel.register()
    try:
        return _run(a, bpy, t0)
    finally:
        if registered_here:
            # bpy 4.5 as a module can hang at exit when add-on classes are still registered
            bodymodel.unregister()


def _run(a, bpy, t0) -> int:
    from bodymodel.blender import model_object
    from bodymodel.core.model_file import load_model
    try:
        model = load_model(a.model)
        if a.template_blend:
            if not a.template_blend.is_file():
                raise ValueError(f"the template file {a.template_blend} does not exist")
            bpy.ops.wm.open_mainfile(filepath=str(a.template_blend))
            template = _find_template(bpy, model, a.template_object)
            obj = model_object.create_body_model(model, template_obj=template, weights=a.weights)
            if not a.keep_template:
                _remove_template(bpy, template, obj)
        else:
            bpy.ops.wm.read_homefile(use_empty=True)
            from mathutils import Matrix
            units = str((model.metadata or {}).get("units", "mm")).lower()
            s = 0.001 if units == "mm" else 1.0
            obj = model_object.create_body_model(model, matrix_world=Matrix.Diagonal((s, s, s, 1.0)),
                                                 weights=a.weights)
        obj.bodymodel.source_path = str(a.model.resolve())
        from bodymodel.blender import measure
        measure.store_measurement_model(obj, model)   # the measurement sliders (issue 15)
        shape = _shape(a.shape, len(model_object.model_keys(obj)))
        if shape is not None:
            from bodymodel.blender import live_joints
            model_object.set_coefficients(obj, shape)
            if obj.parent is not None and live_joints.stored(obj.parent) is not None:
                live_joints.fit_rest_to_shape(obj, obj.parent)
        if a.pose:
            _demo_pose(obj)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(a.out.resolve()))
        if a.gltf:
            from bodymodel.blender import gltf_export
            q = gltf_export.export_gltf(obj, a.gltf)
            print(f"to-blend: wrote {a.gltf} and {q}")
        if a.fbx:
            from bodymodel.blender import fbx_export
            fbx_export.export_fbx(obj, a.fbx)
            print(f"to-blend: wrote {a.fbx}")
        if a.render:
            render_variants(bpy, obj, a.render, a.samples)
            print(f"to-blend: rendered {a.render}")
        if a.render_joints:
            if a.render:  # a fresh scene state: the variants above are not in this strip
                bpy.ops.wm.open_mainfile(filepath=str(a.out.resolve()))
                obj = bpy.data.objects[model_object.MODEL_NAME]
            render_joints(bpy, obj, a.render_joints, a.samples)
            print(f"to-blend: rendered {a.render_joints}")
    except (ValueError, OSError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"to-blend: {msg}", file=sys.stderr)
        return 1
    print(f"to-blend: wrote {a.out} (BodyModel: {len(model_object.model_keys(obj))} keys, "
          f"{len(obj.data.vertices)} vertices, rig '{obj.parent.name if obj.parent else '-'}') "
          f"in {time.perf_counter() - t0:.2f} s")
    return 0


DEMO_POSE = (("upper_arm_l", (0.0, 0.0, -0.6)), ("upper_arm_r", (0.0, 0.0, 0.6)),
             ("lower_arm_l", (-0.9, 0.0, 0.0)), ("thigh_l", (-0.3, 0.0, -0.45)), ("shin_l", (0.9, 0.0, 0.0)))


def render_variants(bpy, obj, png: Path, samples: int = 16):
    """Six copies of BodyModel in a row: PC01 at -3, 0, +3 sigma, unposed then posed; Cycles CPU."""
    import math
    from mathutils import Vector
    from bodymodel.blender import model_object
    scene = bpy.context.scene
    arm = obj.parent
    dims = Vector(obj.dimensions)
    width = max(dims.x, 1e-6) * 1.25
    copies = []
    for i, (value, posed) in enumerate([(-3, False), (0, False), (3, False), (-3, True), (0, True), (3, True)]):
        o = obj.copy()
        o.data = obj.data.copy()
        if o.data.shape_keys is not None:
            o.data.shape_keys.animation_data_clear()  # keyed PC values would override this copy's
        scene.collection.objects.link(o)
        a = None
        if arm is not None:
            a = arm.copy()
            a.data = arm.data.copy()  # its own: the copy's floor drivers read the copy's keys
            a.animation_data_clear()  # the pose of this copy is set below, not by keyframes
            scene.collection.objects.link(a)
            o.parent = a
            for mod in o.modifiers:
                if mod.type == "ARMATURE":
                    mod.object = a
            _relink_live_joints(o, a, arm)  # after the modifier: it points at a's deform rig
            a.location = arm.location + Vector(((i - 2.5) * width, 0.0, 0.0))
            for pb in a.pose.bones:  # start from the rest pose, whatever frame the original is at
                pb.location = (0.0, 0.0, 0.0)
                pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
                pb.rotation_euler = (0.0, 0.0, 0.0)
                pb.scale = (1.0, 1.0, 1.0)
            if posed:
                for name, rot in DEMO_POSE:
                    pb = a.pose.bones.get(name)
                    if pb is not None:
                        pb.rotation_mode = "XYZ"
                        pb.rotation_euler = rot
        else:
            o.location = obj.location + Vector(((i - 2.5) * width, 0.0, 0.0))
        keys = model_object.model_keys(o)
        for kb in keys:
            kb.value = 0.0
        if keys:
            keys[0].value = float(value)
        copies.append((o, a))
    obj.hide_render = True
    bpy.context.view_layer.update()
    # Frame all six as deformed (the -3 sigma body can be much larger than the mean).
    depsgraph = bpy.context.evaluated_depsgraph_get()
    corners = [o.evaluated_get(depsgraph).matrix_world @ Vector(c)
               for o, _ in copies for c in o.evaluated_get(depsgraph).bound_box]
    render_front(bpy, corners, png, samples, width_px=1800, margin_x=1.04, grey=0.8)


def _relink_live_joints(o, a, arm):
    """The copy's joints and floor offset follow the copy's keys (the drivers were cleared with
    its animation). a has its own armature data (the floor drivers live there)."""
    from bodymodel.blender import live_joints
    reg = live_joints.stored(arm)
    if reg is not None and o.data.shape_keys is not None:
        live_joints.install(o, a, reg=reg)
    if live_joints.FLOOR_PROP in arm.data and o.data.shape_keys is not None:
        live_joints.install_floor_offset(o, a)


def _copy_posed(bpy, obj, arm, offset, value, pose):
    from mathutils import Vector
    from bodymodel.blender import model_object
    o = obj.copy()
    o.data = obj.data.copy()
    if o.data.shape_keys is not None:
        o.data.shape_keys.animation_data_clear()
    bpy.context.scene.collection.objects.link(o)
    a = arm.copy()
    a.data = arm.data.copy()  # its own: the copy's floor drivers read the copy's keys
    a.animation_data_clear()
    bpy.context.scene.collection.objects.link(a)
    o.parent = a
    for mod in o.modifiers:
        if mod.type == "ARMATURE":
            mod.object = a
    a.location = arm.location + Vector(offset)
    _relink_live_joints(o, a, arm)
    for pb in a.pose.bones:
        pb.location = (0.0, 0.0, 0.0)
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = pose.get(pb.name, (0.0, 0.0, 0.0))
        pb.scale = (1.0, 1.0, 1.0)
    keys = model_object.model_keys(o)
    for kb in keys:
        kb.value = 0.0
    if keys:
        keys[0].value = float(value)
    return o, a


JOINTS_POSE = {"upper_arm_l": (0.0, 0.0, -0.9), "upper_arm_r": (0.0, 0.0, 0.9),
               "lower_arm_l": (0.0, 0.0, -1.1), "lower_arm_r": (0.0, 0.0, 1.1),
               "thigh_l": (-0.6, 0.0, -0.35), "shin_l": (1.3, 0.0, 0.0),
               "thigh_r": (-0.2, 0.0, 0.2), "shin_r": (0.5, 0.0, 0.0)}


def _skeleton_mesh(heads, tails, radius):
    """Arrays of thin cylinders head->tail and spheres at the heads (numpy)."""
    import numpy as np
    V, F = [], []

    def add(v, f):
        F.append(np.asarray(f) + sum(len(x) for x in V))
        V.append(np.asarray(v))

    seg = 10
    ang = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    for h, t in zip(heads, tails):
        d = t - h
        L = np.linalg.norm(d)
        if L <= 0:
            continue
        u = d / L
        e1 = np.cross(u, [1.0, 0, 0] if abs(u[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        ring = radius * 0.45 * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
        v = np.vstack([h + ring, t + ring])
        f = [[i, (i + 1) % seg, seg + (i + 1) % seg] for i in range(seg)] + \
            [[i, seg + (i + 1) % seg, seg + i] for i in range(seg)]
        add(v, f)
    # spheres (lat-long) at every joint
    nlat, nlon = 6, 10
    th = np.linspace(0, np.pi, nlat + 1)
    ph = np.linspace(0, 2 * np.pi, nlon, endpoint=False)
    unit = np.array([[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)] for a in th for b in ph])
    fs = []
    for i in range(nlat):
        for j in range(nlon):
            p, q = i * nlon + j, i * nlon + (j + 1) % nlon
            fs += [[p, q, q + nlon], [p, q + nlon, p + nlon]]
    for c in np.vstack([heads, tails]):
        add(c + radius * unit, fs)
    return np.vstack(V), np.vstack(F).astype(np.int32)


def render_joints(bpy, obj, png: Path, samples: int = 16):
    """One pose (knees and elbows bent) at PC01 -3, 0, +3 sigma side by side; the body
    see-through and the effective skeleton (live_joints.effective_joints) drawn inside."""
    import math
    import numpy as np
    from mathutils import Matrix, Vector
    from bodymodel.blender import live_joints, meshdata
    scene = bpy.context.scene
    arm = obj.parent
    if arm is None or live_joints.stored(arm) is None:
        raise ValueError("BodyModel has no rig with live joints to draw")
    width = max(Vector(obj.dimensions).x, 1e-6) * 1.6
    copies = [_copy_posed(bpy, obj, arm, ((i - 1) * width, 0.0, 0.0), v, JOINTS_POSE)
              for i, v in enumerate((-3.0, 0.0, 3.0))]
    for _, a in copies:  # three-quarter view: the bent knees and elbows show
        a.rotation_euler = (0.0, 0.0, math.radians(-40.0))
    obj.hide_render = True
    for o in scene.objects:
        if o.type == "EMPTY":
            o.hide_render = True  # landmark markers
    from bodymodel.blender import compat
    glass = bpy.data.materials.new("BodySeeThrough")
    compat.use_material_nodes(glass)
    bsdf = glass.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (0.8, 0.7, 0.6, 1.0)
    bsdf.inputs["Alpha"].default_value = 0.45
    bone_mat = bpy.data.materials.new("Skeleton")
    compat.use_material_nodes(bone_mat)
    bsdf2 = bone_mat.node_tree.nodes.get("Principled BSDF")
    bsdf2.inputs["Base Color"].default_value = (0.8, 0.05, 0.02, 1.0)
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    radius = 0.012 * Vector(obj.dimensions).z / max(obj.matrix_world.to_scale().z, 1e-12)
    corners = []
    for i, (o, a) in enumerate(copies):
        o.data.materials.clear()
        o.data.materials.append(glass)
        heads, tails = live_joints.effective_joints(o, a, dg)
        V, F = _skeleton_mesh(heads, tails, radius)
        me = meshdata.new_mesh(f"Skeleton{i}", V, F)
        me.materials.append(bone_mat)
        sk = meshdata.new_object(f"Skeleton{i}", me, scene.collection)
        sk.matrix_world = a.matrix_world.copy()
        corners += [o.evaluated_get(dg).matrix_world @ Vector(c) for c in o.evaluated_get(dg).bound_box]
    render_front(bpy, corners, png, samples, width_px=1500, margin_x=1.06, grey=0.9)



def render_front(bpy, corners, png: Path, samples: int, *, width_px: int, margin_x: float, grey: float):
    """Cycles (CPU) render of everything inside `corners` (world points), seen from the front
    (along +Y) by an orthographic camera, lit by a sun; writes `png`."""
    import math
    from mathutils import Vector
    scene = bpy.context.scene
    lo = Vector((min(v.x for v in corners), min(v.y for v in corners), min(v.z for v in corners)))
    hi = Vector((max(v.x for v in corners), max(v.y for v in corners), max(v.z for v in corners)))
    span_x, span_z = (hi.x - lo.x) * margin_x, (hi.z - lo.z) * 1.08
    cam_data = bpy.data.cameras.new("FrontCamera")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = max(span_x, span_z)
    cam_data.clip_end = 30.0 * span_z
    cam = bpy.data.objects.new("FrontCamera", cam_data)
    scene.collection.objects.link(cam)
    centre = (lo + hi) * 0.5
    cam.location = Vector((centre.x, lo.y - 10.0 * span_z, centre.z))
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)  # looks along +Y: the body's front
    scene.camera = cam
    sun_data = bpy.data.lights.new("FrontSun", type="SUN")
    sun_data.energy = 3.0
    sun = bpy.data.objects.new("FrontSun", sun_data)
    sun.rotation_euler = (math.radians(60), 0.0, math.radians(-30))
    scene.collection.objects.link(sun)
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = (grey, grey, grey)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    if hasattr(scene.cycles, "use_denoising"):
        scene.cycles.use_denoising = False
    scene.render.resolution_x = width_px
    scene.render.resolution_y = max(200, int(width_px * span_z / span_x))
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = "PNG"
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    scene.render.filepath = str(png)
    bpy.ops.render.render(write_still=True)

def _remove_template(bpy, template, obj):
    from bodymodel.blender import model_object
    arm = model_object._find_armature(template)
    if arm is not None and arm != obj.parent:
        from bodymodel.blender import live_joints
        live_joints.remove_deform_rig(arm)
    for o in [template] + ([arm] if arm is not None and arm != obj.parent else []):
        for child in list(o.children):
            if child != obj and child.bodymodel.role == "LANDMARK":
                bpy.data.objects.remove(child, do_unlink=True)
        data = o.data
        bpy.data.objects.remove(o, do_unlink=True)
        if data is not None and data.users == 0:
            if getattr(data, "shape_keys", None) is not None:
                data.shape_keys.animation_data_clear()
            (bpy.data.meshes if o_type(data) == "MESH" else bpy.data.armatures).remove(data)


def o_type(data):
    import bpy
    return "MESH" if isinstance(data, bpy.types.Mesh) else "ARMATURE"


def _demo_pose(obj):
    import math
    arm = obj.parent
    if arm is None:
        return
    for frame, angle in ((1, 0.0), (20, 1.0)):
        for name, rot in (("upper_arm_l", (0.0, 0.0, -0.6)), ("upper_arm_r", (0.0, 0.0, 0.6)),
                          ("thigh_l", (-0.5, 0.0, 0.0)), ("shin_l", (0.8, 0.0, 0.0))):
            pb = arm.pose.bones.get(name)
            if pb is None:
                continue
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = tuple(angle * r for r in rot)
            pb.keyframe_insert("rotation_euler", frame=frame)
        for kb in model_object_keys(obj)[:1]:
            kb.value = 3.0 * angle * math.copysign(1.0, 1.0)
            kb.keyframe_insert("value", frame=frame)


def model_object_keys(obj):
    from bodymodel.blender import model_object
    return model_object.model_keys(obj)


if __name__ == "__main__":
    sys.exit(main(sys.argv))
