"""The rig figures of issue 11, run INSIDE Blender (bench/bench_addon.py starts it in Blender 3.4
and bpy 4.5) on a model file:

  1. joints: the rest heads against J(b) after the sliders moved (PC01 -3/+3 sigma, a random body)
     and the drawn (posed) heads against the posed J(b), also over 9 frames of keyframed PC keys;
     the largest gap between a connected parent's drawn tail and its child's drawn head, static
     (rest fitted) and animated (the tails keep the rest's direction and length);
  2. floor: the lowest point's height spread over shapes (each PC at +-3 sigma up to 10 PCs,
     10 random bodies), with and without the root offset;
  3. weights: each limb bone turned 60 degrees about its local X and Z, both signs, at PC01
     -3, 0, +3 sigma: the fraction of other bones' vertices moved > 30 mm and of faces stretched
     > 3x and of edges whose fold angle changed > 45 degrees (core.rig_quality), worst and mean over the turns, for the core weights and Blender's
     bone-heat weights, linear blend and preserve volume.
  --model MODEL.npz (in mm). Prints one JSON line 'RIG_QUALITY {...}'.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
build = Path(os.environ.get("BODYMODEL_BUILD_DIR", ROOT / "build")) / "python"
for p in (ROOT / "addon", build):
    if str(p) not in sys.path:
        sys.path.append(str(p))

import bpy  # noqa: E402
import numpy as np  # noqa: E402


def _world(obj):
    from bodymodel.blender import meshdata
    dg = bpy.context.evaluated_depsgraph_get()
    co = meshdata.evaluated_vertices(obj, dg)
    M = np.array(obj.evaluated_get(dg).matrix_world, np.float64)
    return co @ M[:3, :3].T + M[:3, 3]


def joints_and_floor(model) -> dict:
    from bodymodel.blender import live_joints, model_object
    obj = model_object.create_body_model(model)
    arm = obj.parent
    reg = live_joints.stored(arm)
    t = len(model_object.model_keys(obj))
    rng = np.random.default_rng(1)
    rest_err, drawn_err, static_gap = 0.0, 0.0, 0.0
    for b in (np.eye(t)[0] * -3.0, np.eye(t)[0] * 3.0, np.clip(rng.standard_normal(t), -3, 3)):
        model_object.set_coefficients(obj, b)
        live_joints.fit_rest_to_shape(obj, arm)
        H, _ = reg.heads_tails(reg.joints(b))
        heads = np.array([tuple(arm.data.bones[n].head_local) for n in reg.bone_names])
        rest_err = max(rest_err, float(np.abs(heads - H).max()))
        for pb in arm.pose.bones:
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = tuple(rng.uniform(-0.5, 0.5, 3))
        bpy.context.view_layer.update()
        eff, _ = live_joints.effective_joints(obj, arm)
        ae = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        drawn = np.array([tuple(ae.pose.bones[n].head) for n in reg.bone_names])
        drawn_err = max(drawn_err, float(np.abs(drawn - eff).max()))
        static_gap = max(static_gap, float(live_joints.tail_gaps(arm)[1].max()))
        for pb in arm.pose.bones:
            pb.rotation_euler = (0.0, 0.0, 0.0)
    # animated PC keys (PC01 -3 -> +3 sigma over 9 frames, a mixed body at the end), posed: the
    # drawn heads (control rig) against the posed J(b) of the deform rig, frame by frame
    keys = model_object.model_keys(obj)
    mix = np.clip(rng.standard_normal(t), -3, 3)
    for f, v in ((1, -3.0), (9, 3.0)):
        for j, kb in enumerate(keys):
            kb.value = v if j == 0 else (mix[j] if f == 9 else 0.0)
            kb.keyframe_insert("value", frame=f)
    for pb in arm.pose.bones:
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = tuple(rng.uniform(-0.5, 0.5, 3))
    animated_err, animated_gap = 0.0, 0.0
    for f in range(1, 10):
        bpy.context.scene.frame_set(f)
        eff, _ = live_joints.effective_joints(obj, arm)
        ae = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        drawn = np.array([tuple(ae.pose.bones[n].head) for n in reg.bone_names])
        animated_err = max(animated_err, float(np.abs(drawn - eff).max()))
        animated_gap = max(animated_gap, float(live_joints.tail_gaps(arm)[1].max()))
    obj.data.shape_keys.animation_data_clear()
    for pb in arm.pose.bones:
        pb.rotation_euler = (0.0, 0.0, 0.0)
    shapes = [np.zeros(t)] + [v * np.eye(t)[j] for j in range(min(t, 10)) for v in (-3.0, 3.0)] + \
        [np.clip(rng.standard_normal(t), -3, 3) for _ in range(10)]
    lows, raws = [], []
    for b in shapes:
        model_object.set_coefficients(obj, b)
        bpy.context.view_layer.update()
        low = live_joints.lowest_point(obj)
        lows.append(low)
        raws.append(low - arm.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world[2][3])
    return {"rest_heads_vs_J_mm": rest_err, "drawn_heads_vs_posed_J_mm": drawn_err,
            "animated_drawn_heads_vs_posed_J_mm": animated_err,
            "static_tail_vs_child_head_mm": static_gap, "animated_tail_vs_child_head_mm": animated_gap,
            "floor_shapes": len(shapes), "floor_spread_mm": float(np.ptp(lows)),
            "floor_spread_without_offset_mm": float(np.ptp(raws))}


def weight_figures(model, weights: str) -> dict:
    from bodymodel.blender import live_joints, meshdata, model_object
    from bodymodel.core import rig_quality
    t0 = time.perf_counter()
    obj = model_object.create_body_model(model, weights=weights)
    build_s = time.perf_counter() - t0
    arm = obj.parent
    names = [b.name for b in arm.data.bones]
    parents = [names.index(b.parent.name) if b.parent else -1 for b in arm.data.bones]
    F = meshdata.get_triangles(obj.data)
    mod = next(m for m in obj.modifiers if m.type == "ARMATURE")
    t = len(model_object.model_keys(obj))
    out = {}
    for preserve in (False, True):
        mod.use_deform_preserve_volume = preserve
        moved, stretched, creased = [], [], []
        for v in (-3.0, 0.0, 3.0):
            b = np.zeros(t)
            b[0] = v
            model_object.set_coefficients(obj, b)
            live_joints.fit_rest_to_shape(obj, arm)
            bpy.context.view_layer.update()
            rest = _world(obj) / obj.matrix_world.to_scale()[0]
            heads = np.array([tuple(x.head_local) for x in arm.data.bones])
            tails = np.array([tuple(x.tail_local) for x in arm.data.bones])
            owner = rig_quality.nearest_bone(meshdata.evaluated_vertices(obj), heads, tails)
            for bone in rig_quality.LIMB_BONES:
                if bone not in names:
                    continue
                chain = rig_quality.chain_of(names.index(bone), parents)
                pb = arm.pose.bones[bone]
                pb.rotation_mode = "XYZ"
                for axis in (0, 2):
                    for sgn in (-1.0, 1.0):
                        e = [0.0, 0.0, 0.0]
                        e[axis] = sgn * math.radians(60.0)
                        pb.rotation_euler = e
                        bpy.context.view_layer.update()
                        posed = _world(obj) / obj.matrix_world.to_scale()[0]
                        m, s = rig_quality.limb_pose_figures(rest, posed, F, owner, chain)
                        moved.append(m)
                        stretched.append(s)
                        creased.append(rig_quality.creased_fraction(rest, posed, F))
                pb.rotation_euler = (0.0, 0.0, 0.0)
        key = "dqs" if preserve else "lbs"
        out[key] = {"moved_worst_pct": 100 * max(moved), "moved_mean_pct": 100 * float(np.mean(moved)),
                    "stretched_worst_pct": 100 * max(stretched),
                    "stretched_mean_pct": 100 * float(np.mean(stretched)),
                    "creased_worst_pct": 100 * max(creased), "creased_mean_pct": 100 * float(np.mean(creased)),
                    "turns": len(moved)}
    out["build_s"] = build_s
    return out


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    path = Path(argv[argv.index("--model") + 1])
    weights = argv[argv.index("--weights") + 1].split(",") if "--weights" in argv else ["core", "auto"]
    import bodymodel
    from bodymodel.core.model_file import load_model
    if not hasattr(bpy.types.Scene, "bodymodel"):
        bodymodel.register()
    try:
        model = load_model(path)
        bpy.ops.wm.read_homefile(use_empty=True)
        res = {"blender": bpy.app.version_string.split()[0], "model": path.name,
               "vertices": int(len(model.mean)), "components": int(len(model.variances))}
        res.update(joints_and_floor(model))
        for w in weights:
            bpy.ops.wm.read_homefile(use_empty=True)
            res[f"weights_{w}"] = weight_figures(model, w)
        print("RIG_QUALITY " + json.dumps(res))
    finally:
        bodymodel.unregister()
    return 0


if __name__ == "__main__":
    sys.exit(main())
