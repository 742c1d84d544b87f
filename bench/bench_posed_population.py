"""A population in varied postures: the shared MakeHuman bodies re-posed before the scan simulation.

    ./bodymodel bench-posed_population --out DIR [--n 12] [--seed 5] [--pose-scale 1.0]
                                            [scan simulation options of scansim.py]

The shared population (../shared/bodies) keeps every body in MakeHuman's base A-pose; scans of
real people differ in posture too (arms raised or lowered, elbows and knees bent, a turned head,
a twisted trunk). This tool samples subjects exactly as ../shared/bodies/make_population.py does
(its sampling, MakeHuman synthesis and scan simulation are imported from there, unchanged) and,
between synthesis and scan simulation, poses each body by linear blend skinning with bodymodel's
own rig and weights (core/rig_layout.py from the body's landmark vertices, core/skinning.py):

    bone           rotation (uniform in +-range x pose-scale, degrees)
    upper arms     abduction +-15 about the forward axis, flexion +-12 about the lateral axis
    forearms       elbow flexion 0..25 about the lateral axis (forward)
    thighs         abduction +-6, flexion +-8
    shins          knee flexion 0..10
    spine / chest  twist +-5 about the vertical each
    neck / head    turn +-8, nod +-6 each

The ground truth is the posed body's vertices (same topology, scan frame), so the dense truth
still holds; the landmarks come from the posed vertices as in the shared data. Output: the layout
of ../shared/bodies/population (scans/, truth/, landmarks.json, subjects.csv with the pose angles).
Needs ../shared/bodies (or $BODYMODEL_SHARED_BODIES) and Blender, like make_population.py.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

from bodymodel.core.articulate import LimbRig, axis_rotation  # noqa: E402

# (bone, axis in the body frame (x lateral to the subject's left, y backward, z up), low, high)
POSE_RANGES = [
    ("upper_arm_l", "y", -15, 15), ("upper_arm_l", "x", -12, 12),
    ("upper_arm_r", "y", -15, 15), ("upper_arm_r", "x", -12, 12),
    ("lower_arm_l", "x", -25, 0), ("lower_arm_r", "x", -25, 0),     # negative: the forearm comes forward
    ("thigh_l", "y", -6, 6), ("thigh_l", "x", -8, 8),
    ("thigh_r", "y", -6, 6), ("thigh_r", "x", -8, 8),
    ("shin_l", "x", 0, 10), ("shin_r", "x", 0, 10),
    ("spine", "z", -5, 5), ("chest", "z", -5, 5),
    ("neck", "z", -8, 8), ("neck", "x", -6, 6), ("head", "z", -8, 8), ("head", "x", -6, 6),
]
AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


def shared_bodies() -> Path:
    env = os.environ.get("BODYMODEL_SHARED_BODIES")
    if env:
        p = Path(env)
        return p.parent if p.name == "population" else p
    for base in (HERE.parent, *HERE.parents):
        p = base.parent / "shared" / "bodies"
        if (p / "make_population.py").is_file():
            return p
    raise SystemExit("bench_posed_population: ../shared/bodies (make_population.py, scansim.py) not found; "
                     "set BODYMODEL_SHARED_BODIES")


def pose_body(P: np.ndarray, faces: np.ndarray, landmark_vertices: dict, angles: dict) -> np.ndarray:
    """P (n,3) in the body frame (mm, +Z up, facing -Y) -> the posed vertices: bodymodel's rig and
    skin weights (articulate.LimbRig), each bone's rotation about its head composed down the
    hierarchy, linear blend skinning."""
    rig = LimbRig.from_template(P, faces, {n: P[i] for n, i in landmark_vertices.items()})
    local = {}
    for bone, turns in angles.items():
        R = np.eye(3)
        for axis, deg in turns:
            R = axis_rotation(AXES[axis], deg) @ R
        local[bone] = R
    return rig.pose(*rig.transforms_from_local(local))


def sample_pose(rng: np.random.Generator, scale: float) -> dict:
    angles: dict[str, list] = {}
    for bone, axis, lo, hi in POSE_RANGES:
        angles.setdefault(bone, []).append((axis, float(rng.uniform(lo, hi)) * scale))
    return angles


def main(argv=None) -> int:
    root = shared_bodies()
    sys.path.insert(0, str(root))
    import landmark_defs  # noqa: E402
    import make_population as mp  # noqa: E402
    import mhmodel  # noqa: E402
    import scansim  # noqa: E402

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--pose-scale", type=float, default=1.0, help="multiplies every pose range (0 = A-pose)")
    ap.add_argument("--arm-drop", type=float, default=0.0,
                    help="degrees both upper arms are lowered towards the sides (adduction about the forward "
                         "axis) on top of the sampled pose: MakeHuman's A-pose arms hang ~45 deg out, 35 brings "
                         "them to the sides")
    ap.add_argument("--batch", type=int, default=6, help="meshes per Blender process")
    scansim.add_param_args(ap)
    a = ap.parse_args(argv)
    t0 = time.time()
    model = mhmodel.MakeHumanModel(mhmodel.DEFAULT_NPZ)
    lmf = json.loads((root / "makehuman" / "landmarks_makehuman.json").read_text())
    lv, hc = lmf["landmarks"], lmf["hole_centres"]
    params = scansim.params_from_args(a)
    a.out.mkdir(parents=True, exist_ok=True)
    landmark_defs.write_landmarks_json(str(a.out / "landmarks.json"))
    rng = np.random.default_rng(a.seed + 7919)
    subs = mp.sample_subjects(a.n, a.seed)
    items, poses = [], []
    for i, s in enumerate(subs):
        mpar = dict(gender=s["gender"], age=mhmodel.age_years_to_value(s["age_years"]), muscle=s["muscle"],
                    weight=s["weight"], proportions=s["proportions"], ethnic=s["ethnic"], measures=s["measures"])
        h = mp.solve_height(model, s["target_height_mm"], mpar)
        V = model.synthesize(height=h, **mpar)                       # metres, +Y up, facing +Z
        P = 1000.0 * np.column_stack([V[:, 0], -V[:, 2], V[:, 1]])   # mm, +Z up, facing -Y
        angles = sample_pose(rng, a.pose_scale)
        if a.arm_drop:      # + about y (backward) lowers the left arm (+X side), - the right one
            angles["upper_arm_l"].append(("y", a.arm_drop))
            angles["upper_arm_r"].append(("y", -a.arm_drop))
        Q = pose_body(P, model.faces, lv, angles)
        Vp = np.column_stack([Q[:, 0], Q[:, 2], -Q[:, 1]]) / 1000.0  # back to MakeHuman's frame
        s.update(id=f"mp{i:03d}", height_param=h, seed=a.seed * 100000 + i)
        items.append(dict(V_m=Vp, F=model.faces, seed=s["seed"], landmark_vertices=lv, hole_centres=hc, params=params))
        pose: dict = {}
        for b, lst in angles.items():       # turns about the same axis add up (e.g. --arm-drop)
            for ax, d in lst:
                pose[f"pose_{b}_{ax}"] = pose.get(f"pose_{b}_{ax}", 0.0) + d
        poses.append({k: round(d, 2) for k, d in pose.items()})
    print(f"synthesised and posed {len(items)} bodies in {time.time() - t0:.1f} s", flush=True)
    rows = []
    for b in range(0, len(items), a.batch):
        res = scansim.simulate_batch(items[b:b + a.batch], landmark_names=landmark_defs.NAMES)
        for s, pose, (V, F, lms, truth, rec) in zip(subs[b:b + a.batch], poses[b:b + a.batch], res):
            scansim.write_subject(str(a.out), s["id"], V, F, lms, truth,
                                  model.faces if not rows else None, lv if not rows else None)
            rows.append(dict(id=s["id"], sex=s["sex"], height_mm=rec.pop("height_mm"),
                             age_years=round(s["age_years"], 1), **pose, seed=s["seed"], **rec))
        print(f"{len(rows)}/{len(items)} subjects simulated, {time.time() - t0:.1f} s", flush=True)
    with open(a.out / "subjects.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {len(rows)} posed subjects to {a.out} in {time.time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
