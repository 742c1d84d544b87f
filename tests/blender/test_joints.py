"""Joints that follow the body shape, live (issue 5): Blender against a numpy skinning reference.

Model: 6 bundled mannequins registered with the pipeline (bpy-free) and a 5-component PCA.
"""
from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import bpy
import numpy as np
import pytest

from conftest import clear_scene

from bodymodel.core.joints import winding_numbers  # the generalised winding number

N_SCANS, N_COMPONENTS = 6, 5


@pytest.fixture(scope="module")
def model_path(tmp_path_factory, sample_scans):
    from bodymodel.core import model_building, pipeline
    scans = sorted(sample_scans.glob("*.ply"))[:N_SCANS]
    out = tmp_path_factory.mktemp("joints")
    template = pipeline.load_template(scans[0])
    pipeline.register_directory(template, scans, out / "registered")
    model_building.build_model(out / "registered", out / "model.npz", components=N_COMPONENTS)
    return out / "model.npz"


@pytest.fixture
def body(model_path):
    from bodymodel.blender import model_object
    from bodymodel.core.model_file import load_model
    clear_scene()
    model = load_model(model_path)
    obj = model_object.create_body_model(model)
    arm = obj.parent
    for mod in obj.modifiers:
        if mod.type == "ARMATURE":
            mod.use_deform_preserve_volume = False  # the reference is linear-blend skinning
    bpy.context.scene.frame_set(1)
    yield obj, arm, model
    clear_scene()


# --------------------------------------------------------------------------- the reference

def quat_matrix(q):
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def euler_xyz_matrix(e):
    a, b, c = e
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def rig_arrays(obj, arm):
    """Rest frames, parents and skin weights read once from Blender (no pose data)."""
    bones = list(arm.data.bones)
    names = [b.name for b in bones]
    rest = np.array([np.array(b.matrix_local, np.float64)[:3, :3] for b in bones])
    parents = [names.index(b.parent.name) if b.parent else -1 for b in bones]
    W = np.zeros((len(obj.data.vertices), len(bones)))
    gname = {vg.index: vg.name for vg in obj.vertex_groups}
    for v in obj.data.vertices:
        for g in v.groups:
            n = gname[g.group]
            if n in names and arm.data.bones[n].use_deform:
                W[v.index, names.index(n)] = g.weight
    return names, rest, parents, W


def local_rotation(pb):
    if pb.rotation_mode == "QUATERNION":
        return quat_matrix(tuple(pb.rotation_quaternion))
    assert pb.rotation_mode == "XYZ"
    return euler_xyz_matrix(tuple(pb.rotation_euler))


def reference_pose(obj, arm, reg, rig, b, orientations=None):
    """Pure numpy: V(b) from the keys, joints J(b) regressed from V(b), and per bone the
    armature-space transform x -> A_k x + t_k of the bones' own pose channels about those joints
    (rest orientations kept). orientations (B,3,3): each bone's posed orientation in armature
    space where something other than its channels sets it (an IK solution read from Blender);
    positions still come from J(b) and the channels' locations only.
    Returns (V, heads J(b) (B,3), A (B,3,3), t (B,3))."""
    from bodymodel.blender import meshdata
    names, rest, parents, W = rig
    keys = obj.data.shape_keys.key_blocks
    basis = meshdata.get_shape_key(keys["Basis"]).astype(np.float64)
    V = basis.copy()
    for j, kb in enumerate(k for k in keys if k.name.startswith("PC")):
        V += b[j] * (meshdata.get_shape_key(kb).astype(np.float64) - basis)
    heads, _ = reg.heads_tails(reg.regress(V))
    A = [None] * len(names)
    t = [None] * len(names)

    def solve(k):
        if A[k] is not None:
            return
        p = parents[k]
        loc = rest[k] @ np.array(arm.pose.bones[names[k]].location, np.float64)  # the user's
        if p < 0:
            Ap, P = np.eye(3), heads[k] + loc
        else:
            solve(p)
            Ap, P = A[p], A[p] @ (heads[k] + loc) + t[p]
        if orientations is not None:
            A[k] = orientations[k] @ rest[k].T
        else:
            A[k] = Ap @ rest[k] @ local_rotation(arm.pose.bones[names[k]]) @ rest[k].T
        t[k] = P - A[k] @ heads[k]

    for k in range(len(names)):
        solve(k)
    return V, heads, np.array(A), np.array(t)


def reference_mesh(obj, arm, reg, rig, b, orientations=None):
    """Pure numpy: linear-blend skinning of V(b) with the joints J(b) (reference_pose)."""
    names, rest, parents, W = rig
    V, heads, A, t = reference_pose(obj, arm, reg, rig, b, orientations)
    out = np.zeros_like(V)
    for k in range(len(names)):
        out += W[:, k:k + 1] * (V @ A[k].T + t[k])
    s = W.sum(axis=1, keepdims=True)
    moved = s[:, 0] > 1e-4
    res = V.copy()
    res[moved] = out[moved] / s[moved]
    return res, heads


def random_pose(arm, rng, scale=0.6):
    poses = {}
    for i, pb in enumerate(arm.pose.bones):
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        ang = rng.uniform(-scale, scale)
        if i % 3 == 2:
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = tuple(rng.uniform(-scale, scale, 3))
        else:
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = (math.cos(ang / 2), *(math.sin(ang / 2) * axis))
        poses[pb.name] = pb.rotation_mode
        pb.location = tuple(rng.uniform(-20, 20, 3)) if i % 5 == 0 else (0.0, 0.0, 0.0)
    return poses


def _ev(obj):
    from bodymodel.blender import meshdata
    return meshdata.evaluated_vertices(obj)


# --------------------------------------------------------------------------- tests

def test_model_file_carries_the_regressor(model_path):
    from bodymodel.core import joints
    from bodymodel.core.model_file import load_model
    model = load_model(model_path)
    reg = joints.from_extras(model.extras)
    assert reg is not None and reg.Q.shape[2] == len(model.variances)
    rng = np.random.default_rng(3)
    b = rng.uniform(-3, 3, len(model.variances))
    V = model.mean + np.einsum("j,jkc->kc", b * np.sqrt(model.variances), model.components)
    assert np.abs(reg.regress(V) - reg.joints(b)).max() < 1e-9  # J(b) = J_mean + Q b exactly
    assert np.allclose(reg.weights.sum(axis=1), 1.0)


def test_drivers_are_simple_expressions(body):
    from bodymodel.blender import live_joints
    obj, arm, _ = body
    drivers = live_joints.our_drivers(arm)
    assert len(drivers) >= 3 * len(arm.data.bones)
    bad = [fc.data_path for fc in drivers if not fc.driver.is_simple_expression or not fc.driver.is_valid]
    assert bad == []
    assert not any(b.use_connect for b in arm.data.bones)


_PROBE_SCRIPT = """
import bpy, numpy as np, sys
out = sys.argv[sys.argv.index("--") + 1]
dg = bpy.context.evaluated_depsgraph_get()
obj, arm = bpy.data.objects["BodyModel"], bpy.data.objects["BodyModel.Rig"]
arm["probe"] = -1.0  # the Python driver would make it 3
arm.update_tag()
bpy.context.view_layer.update()
dg = bpy.context.evaluated_depsgraph_get()
me = obj.evaluated_get(dg).to_mesh()
co = np.empty(len(me.vertices) * 3, np.float32); me.vertices.foreach_get("co", co)
np.save(out, np.append(co.astype(np.float64), arm.evaluated_get(dg)["probe"]))
"""


def test_works_with_python_drivers_blocked(body, tmp_path):
    if not Path(bpy.app.binary_path or "python").name.startswith("blender"):
        pytest.skip("bpy as a module hangs at exit once a Python driver was evaluated; there the "
                    "proof is that every driver of ours is a simple expression (test above)")
    try:
        _python_drivers_blocked(body, tmp_path)
    finally:
        # a Python driver left in the file makes bpy 4.5 (the module) hang at exit
        arm = bpy.data.objects.get("BodyModel.Rig")
        if arm is not None and "probe" in arm:
            arm.driver_remove('["probe"]')
            del arm["probe"]
        bpy.context.view_layer.update()


def _python_drivers_blocked(body, tmp_path):
    """With auto-run of scripts off a (non-"secure") Python driver is blocked, ours still give
    the reference deformation: in this session when it blocks them, else in the file opened by
    Blender with --disable-autoexec."""
    import shutil
    import subprocess
    from bodymodel.blender import live_joints, model_object
    obj, arm, _ = body
    arm["probe"] = 0.0
    drv = arm.driver_add('["probe"]').driver
    drv.type = "SCRIPTED"
    drv.expression = "'abc'.count('a')*3"  # attribute access: not a "secure" expression
    assert not drv.is_simple_expression
    model_object.set_coefficients(obj, [3.0, -2.0, 1.0, 2.5, -3.0])
    random_pose(arm, np.random.default_rng(2))
    bpy.context.view_layer.update()
    if arm.evaluated_get(bpy.context.evaluated_depsgraph_get())["probe"] != 3.0:
        # Python drivers are already blocked in this session (auto-run off): check here
        ref, _ = reference_mesh(obj, arm, live_joints.stored(arm), rig_arrays(obj, arm),
                                live_joints.coefficients(obj))
        err = np.abs(_ev(obj) - ref).max()
        print(f"\nPython driver blocked in this session; max |Blender - reference| {err:.2e} mm")
        assert err <= 0.1
        return
    binary = bpy.app.binary_path
    if not binary or "python" in Path(binary).name or not Path(binary).is_file():
        binary = shutil.which("blender")
    if not binary:
        pytest.skip("no Blender binary to start with --disable-autoexec (bpy module without blender)")
    path = tmp_path / "blocked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    script = tmp_path / "probe.py"
    script.write_text(_PROBE_SCRIPT)
    out = tmp_path / "probe.npy"
    proc = subprocess.run([binary, "-b", "--factory-startup", "--disable-autoexec", str(path),
                           "--python", str(script), "--", str(out)], capture_output=True, text=True,
                          timeout=120)
    assert out.is_file(), proc.stdout[-2000:] + proc.stderr[-2000:]
    res = np.load(out)
    blocked = res[-1] != 3.0
    V = res[:-1].reshape(-1, 3)
    ref, _ = reference_mesh(obj, arm, live_joints.stored(arm), rig_arrays(obj, arm),
                            live_joints.coefficients(obj))
    err = np.abs(V - ref).max()
    print(f"\n{Path(binary).name} --disable-autoexec: Python driver blocked {blocked}; "
          f"max |Blender - reference| {err:.2e} mm")
    assert blocked, proc.stdout[-2000:]
    assert err <= 0.1


def test_blender_matches_numpy_reference_20_pairs(body):
    obj, arm, _ = body
    from bodymodel.blender import live_joints, model_object
    reg = live_joints.stored(arm)
    rig = rig_arrays(obj, arm)
    assert np.allclose(np.array(obj.matrix_basis), np.eye(4)) and np.allclose(np.array(arm.matrix_world), np.eye(4))
    rng = np.random.default_rng(11)
    keys = model_object.model_keys(obj)
    errs = []
    stale = []
    scene = bpy.context.scene

    def measured(label, again):
        """The largest |Blender - numpy| of the mesh as evaluated now; on Blender 5.x a stale
        driver value (below) is evaluated once more (again()) and recorded."""
        ref, _ = reference_mesh(obj, arm, reg, rig, live_joints.coefficients(obj))
        err = np.abs(_ev(obj) - ref).max()
        if err > 0.1 and bpy.app.version >= (5, 0, 0):
            # Blender 5.x, seen under load (bpy 5.3.1, about 1 in 600 evaluations on a loaded host,
            # 1 in 10 with two test suites at once on 2 cores; never in 3.4 or 4.5): one bone's
            # offset driver keeps the value it had before, although the depsgraph has the relation
            # to it and the evaluated keys hold the new values; the same state evaluated again is
            # exact. A lag of our rig would show on every evaluation, not on a few.
            stale.append((label, float(err)))
            again()
            ref, _ = reference_mesh(obj, arm, reg, rig, live_joints.coefficients(obj))
            err = np.abs(_ev(obj) - ref).max()
        return err

    # 10 pairs set by hand
    for i in range(10):
        b = rng.uniform(-3, 3, len(keys))
        model_object.set_coefficients(obj, b)
        random_pose(arm, rng)
        bpy.context.view_layer.update()

        def again(b=b):
            model_object.set_coefficients(obj, b)
            bpy.context.view_layer.update()
        errs.append(measured(f"pair {i}", again))
    # 10 pairs from keyframed b (and keyframed rotations), evaluated with frame_set
    for f in (1, 10, 20):
        scene.frame_set(f)
        model_object.set_coefficients(obj, rng.uniform(-3, 3, len(keys)))
        for kb in keys:
            kb.keyframe_insert("value", frame=f)
        random_pose(arm, rng)
        for pb in arm.pose.bones:
            pb.keyframe_insert("rotation_quaternion" if pb.rotation_mode == "QUATERNION"
                               else "rotation_euler", frame=f)
    frames = (3, 20, 1, 7, 15, 10, 2, 18, 12, 5)
    for f in frames:
        scene.frame_set(f)
        errs.append(measured(f"frame {f}", lambda f=f: scene.frame_set(f)))
    # a lag of our rig shows on every evaluation (20 of 20); Blender's stale driver on a few (2 of 20
    # seen with two test suites running at once on 2 cores), each exact when evaluated again
    assert len(stale) <= 5, stale
    # a keyframed b really changes between frames
    scene.frame_set(1)
    b1 = live_joints.coefficients(obj)
    scene.frame_set(20)
    assert np.abs(live_joints.coefficients(obj) - b1).max() > 0.1
    print(f"\nmax |Blender - numpy LBS| over 20 (b, pose) pairs: {max(errs):.2e} mm "
          f"(Blender {bpy.app.version_string}, auto-run scripts "
          f"{bpy.context.preferences.filepaths.use_scripts_auto_execute})"
          + (f"; evaluated again after a stale driver: {stale}" if stale else ""))
    assert max(errs) <= 0.1, (max(errs), int(np.argmax(errs)), stale)


def test_without_live_joints_the_reference_is_missed(model_path):
    """Sanity of the test itself: a rig whose joints stay at the mean's is off by far more."""
    from bodymodel.blender import live_joints, model_object
    from bodymodel.core.model_file import load_model
    clear_scene()
    model = load_model(model_path)
    obj = model_object.create_body_model(model, live_joints_enabled=False)
    arm = obj.parent
    for mod in obj.modifiers:
        if mod.type == "ARMATURE":
            mod.use_deform_preserve_volume = False
    reg = live_joints.regressor(obj, arm, model)
    b = np.zeros(len(model.variances))
    b[0] = 3.0
    model_object.set_coefficients(obj, b)
    random_pose(arm, np.random.default_rng(5))
    bpy.context.view_layer.update()
    ref, _ = reference_mesh(obj, arm, reg, rig_arrays(obj, arm), b)
    assert np.abs(_ev(obj) - ref).max() > 1.0
    clear_scene()


def test_joints_stay_inside_the_body_while_pc1_is_animated(body):
    from bodymodel.blender import live_joints, meshdata, model_object
    obj, arm, _ = body
    scene = bpy.context.scene
    kb = model_object.model_keys(obj)[0]
    for f, v in ((1, -3.0), (13, 3.0)):
        kb.value = v
        kb.keyframe_insert("value", frame=f)
    from bodymodel.blender import compat
    fc = compat.animation_fcurves(obj.data.shape_keys)[0]  # 5.0 removed Action.fcurves
    for kp in fc.keyframe_points:
        kp.interpolation = "LINEAR"
    # a pose too: knees and elbows bent
    for name, rot in (("shin_l", (0.9, 0, 0)), ("lower_arm_r", (0.8, 0, 0)), ("thigh_r", (-0.5, 0, 0))):
        pb = arm.pose.bones[name]
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = rot
    reg = live_joints.stored(arm)
    F = meshdata.get_triangles(obj.data)
    leaves = {b.name for b in arm.data.bones if not b.children}
    worst_w, worst_ratio, static_out = 1.0, 0.0, 0
    for f in range(1, 14):
        scene.frame_set(f)
        V = _ev(obj)
        heads, tails = live_joints.effective_joints(obj, arm)
        P = np.vstack([heads] + [tails[i][None] for i, n in enumerate(reg.bone_names) if n not in leaves])
        w = winding_numbers(P, V, F)
        # local limb radius: the joint's ring of vertices (its regressor) around it, posed
        b = live_joints.coefficients(obj)
        rows = np.concatenate([reg.rows[:, 0], [reg.rows[i, 1] for i, n in enumerate(reg.bone_names) if n not in leaves]])
        radius = np.array([np.linalg.norm(V[reg.indices[r]] - p, axis=1).mean() for r, p in zip(rows, P)])
        nearest = np.array([np.linalg.norm(V - p, axis=1).min() for p in P])
        worst_w = min(worst_w, w.min())
        worst_ratio = max(worst_ratio, (nearest / radius).max())
        # the mean's joints (no live joints) leave the body at the extremes
        Js = reg.heads_tails(reg.mean)[0]
        static_out += int((winding_numbers(Js, _ev_rest(obj, b), F) < 0.5).sum()) if f in (1, 13) else 0
        assert kb.value == pytest.approx(-3.0 + 0.5 * (f - 1), abs=1e-5)
    print(f"\nPC1 -3..+3: min winding number of the joints {worst_w:.3f}, max nearest-surface / "
          f"limb radius {worst_ratio:.2f}; mean-shape joints outside the body at +-3 sigma: {static_out}")
    assert worst_w > 0.5  # every joint inside the closed surface, every frame
    assert worst_ratio < 1.0


def _ev_rest(obj, b):
    from bodymodel.blender import meshdata
    keys = obj.data.shape_keys.key_blocks
    basis = meshdata.get_shape_key(keys["Basis"]).astype(np.float64)
    V = basis.copy()
    for j, kb in enumerate(k for k in keys if k.name.startswith("PC")):
        V += b[j] * (meshdata.get_shape_key(kb).astype(np.float64) - basis)
    return V


def test_orientations_and_rolls_unchanged_and_user_rotation_keys_work(body):
    from bodymodel.blender import model_object
    obj, arm, _ = body
    scene = bpy.context.scene
    rest = {b.name: (np.array(b.matrix_local), b.head_local.copy(), b.tail_local.copy()) for b in arm.data.bones}
    kb = model_object.model_keys(obj)[0]
    pb = arm.pose.bones["lower_arm_l"]
    pb.rotation_mode = "QUATERNION"
    for f, v, ang in ((1, -3.0, 0.0), (21, 3.0, 1.2)):
        kb.value = v
        kb.keyframe_insert("value", frame=f)
        pb.rotation_quaternion = (math.cos(ang / 2), math.sin(ang / 2), 0.0, 0.0)
        pb.keyframe_insert("rotation_quaternion", frame=f)
    rots = {}
    for f in (1, 11, 21):
        scene.frame_set(f)
        dg = bpy.context.evaluated_depsgraph_get()
        ae = arm.evaluated_get(dg)
        # the user's rotation keys drive the bone
        q = np.array(ae.pose.bones["lower_arm_l"].rotation_quaternion)
        ang = 2 * math.atan2(np.linalg.norm(q[1:]), q[0])
        assert ang == pytest.approx(1.2 * (f - 1) / 20, abs=0.2 if f == 11 else 1e-4)
        rots[f] = {p.name: np.array(p.matrix)[:3, :3] for p in ae.pose.bones}
        for name, (M, h, t) in rest.items():
            bone = arm.data.bones[name]
            assert np.allclose(np.array(bone.matrix_local), M)  # rest (incl. roll) untouched
            assert (bone.head_local - h).length < 1e-9 and (bone.tail_local - t).length < 1e-9
        if f in (1, 21):
            for p in ae.pose.bones:
                if p.name not in ("lower_arm_l", "hand_l"):
                    # unposed bones keep their rest orientation and roll whatever the shape
                    assert np.allclose(rots[f][p.name], np.array(p.bone.matrix_local)[:3, :3], atol=1e-6)
    # same pose at -3 and +3 sigma: the same orientation of every bone
    pb.keyframe_insert("rotation_quaternion", frame=30)  # = frame 21's rotation
    kb.value = -3.0
    kb.keyframe_insert("value", frame=30)
    scene.frame_set(30)
    ae = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
    for p in ae.pose.bones:
        assert np.allclose(np.array(p.matrix)[:3, :3], rots[21][p.name], atol=1e-6), p.name


def _glb_json(path):
    data = path.read_bytes()
    assert data[:4] == b"glTF"
    length, ctype = struct.unpack_from("<II", data, 12)
    assert ctype == 0x4E4F534A
    return json.loads(data[20:20 + length])


def test_gltf_round_trip(body, tmp_path, monkeypatch):
    from bodymodel.blender import gltf_export, model_object
    obj, arm, _ = body
    t, nb = len(model_object.model_keys(obj)), len(arm.data.bones)
    out = tmp_path / "body.glb"
    joints_json = gltf_export.export_gltf(obj, out)
    doc = _glb_json(out)
    meshes = [m for m in doc["meshes"] if m["primitives"][0].get("targets")]
    assert len(meshes) == 1 and len(meshes[0]["primitives"][0]["targets"]) == t
    assert len(doc["skins"]) == 1 and len(doc["skins"][0]["joints"]) == nb
    q = json.loads(joints_json.read_text())
    assert len(q["bones"]) == nb and q["n_components"] == t
    assert len(q["bones"][0]["head_Q"]) == 3 and len(q["bones"][0]["head_Q"][0]) == t
    clear_scene()
    if not hasattr(np, "bool"):
        # Blender 3.4's glTF importer uses np.bool, gone from numpy 1.24 (Debian's numpy is
        # 1.24): the exporter is fine, only the importer needs the alias back
        monkeypatch.setattr(np, "bool", bool, raising=False)
    assert bpy.ops.import_scene.gltf(filepath=str(out)) == {"FINISHED"}
    # (Blender 4.5's importer also adds a hidden Icosphere as the bones' display shape)
    me = [o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys is not None]
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(me) == 1 and any(m.type == "ARMATURE" and m.object == arms[0] for m in me[0].modifiers)
    assert len(me[0].data.shape_keys.key_blocks) == t + 1
    assert len(arms) == 1 and len(arms[0].data.bones) == nb
