"""Landmark prediction on held-out scans (issue 16): `./bodymodel bench-predict_landmarks [--quick]`.

A model is built from 20 population subjects (the even ids: 10 women, 10 men; registered with the
default pipeline, template = mh000's scan), cached in bench-output/predict_landmarks/. Each of the
other 20 scans is placed anew: any rotation about the vertical, a tilt of up to 5 deg, a random
translation of up to 2 m, +Z or +Y up, mm or m (the variants cycle over the scans), and its 25
landmarks are predicted with no clicks (`predict_landmarks`), then with 4 given by hand (the
scan's own given vertex, acromion_l/_r and lateral_malleolus_l). Errors are measured in the
scan's original frame, mm, against the scan's given landmarks (placement noise ~2.5 mm) and the
ground truth (truth/<id>.npy at truth/landmark_vertices.json). Prints every figure and writes
bench-output/predict_landmarks.json.

--test-population DIR predicts on every scan of DIR instead (e.g. one made by
`./bodymodel bench-posed_population --out DIR`: other postures, with their own truth), with the
same A-pose model, and writes bench-output/predict_landmarks.<DIR name>.json.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from population import default_population  # noqa: E402

from bodymodel.core.landmarks import read_landmarks  # noqa: E402
from bodymodel.core.mesh_io import Mesh, read_mesh  # noqa: E402
from bodymodel.core.model_file import load_model  # noqa: E402
from bodymodel.core.predict_landmarks import PredictionError, predict_landmarks  # noqa: E402

FEW_CLICKS = ("vertex", "acromion_l", "acromion_r", "lateral_malleolus_l")


def build_training_model(population: Path, train: list, cache: Path) -> Path:
    from bodymodel.core.model_building import build_model
    from bodymodel.core.pipeline import RegistrationOptions, load_template, register_directory

    model_path = cache / "model.npz"
    stamp = cache / "subjects.json"
    if model_path.is_file() and stamp.is_file() and json.loads(stamp.read_text()) == train:
        return model_path
    scans = [population / "scans" / f"{s}.ply" for s in train]
    t0 = time.perf_counter()
    template = load_template(scans[0])
    summary = register_directory(template, scans, cache / "register", RegistrationOptions(), jobs=2)
    if summary.failed:
        raise SystemExit(f"registration of the training scans failed: {summary.failed[0].error}")
    build_model(cache / "register", model_path, components=19, align="rigid")
    stamp.write_text(json.dumps(train))
    print(f"training model: {len(train)} subjects registered and built in {time.perf_counter() - t0:.1f} s "
          f"-> {model_path}")
    return model_path


class RegistrationCheck:
    """Registers a held-out scan with the default pipeline (the training template) from the given
    landmarks and from the predicted ones; dense error against the truth (mm)."""

    def __init__(self, population: Path, cache: Path, template_id: str):
        from bodymodel.core import correspondence_error as ev
        from bodymodel.core.pipeline import Template
        tmesh = read_mesh(cache / "register" / "template.ply")
        self.template = Template(mesh=tmesh, landmarks=read_landmarks(cache / "register" / "template.landmarks.json"),
                                 source="template")
        self.truth_faces = np.load(population / "truth" / "faces.npy")
        truth0 = np.load(population / "truth" / f"{template_id}.npy").astype(np.float64)
        self.face, self.bary = ev.carry_template_to_truth(tmesh.vertices, truth0, self.truth_faces)[:2]

    def error(self, scan, landmarks, truth_v) -> float:
        from bodymodel.core import correspondence_error as ev
        from bodymodel.core.pipeline import register_scan
        res = register_scan(self.template, scan, landmarks)
        return ev.correspondence_errors(res.vertices, truth_v, self.truth_faces, self.face, self.bary)


def rotation(axis, deg):
    from bodymodel.core.articulate import axis_rotation
    return axis_rotation(axis, deg)


def placement(rng, variant):
    """(A (3,3), t (3,), scale, label): original mm, +Z-up frame -> the test frame x' = scale (A x + t)."""
    yaw = rng.uniform(0, 360)
    tilt_axis = rng.normal(size=3)
    tilt_axis[2] = 0.0
    tilt = rng.uniform(-5, 5)
    A = rotation(tilt_axis, tilt) @ rotation([0, 0, 1], yaw)
    up_y = variant in (1, 3)
    if up_y:   # +Z up -> +Y up (x, y, z) -> (x, z, -y)
        A = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]) @ A
    t = rng.uniform(-2000, 2000, size=3)
    metres = variant in (2, 3)
    return A, t, (0.001 if metres else 1.0), (f"yaw {yaw:.0f} tilt {tilt:+.1f} " + ("+Y" if up_y else "+Z")
                                               + (" m" if metres else " mm"))


def errors(pred: dict, ref: dict) -> dict:
    return {n: float(np.linalg.norm(pred[n] - ref[n])) for n in pred if n in ref}


def stats(values) -> dict:
    a = np.asarray(values, np.float64)
    return {"n": int(a.size), "mean": float(a.mean()), "median": float(np.median(a)),
            "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def fmt(s: dict) -> str:
    return f"mean {s['mean']:.2f}  median {s['median']:.2f}  p95 {s['p95']:.2f}  max {s['max']:.1f} mm (n={s['n']})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--population", default=str(default_population()))
    ap.add_argument("--quick", action="store_true", help="6 test scans")
    ap.add_argument("--n", type=int, default=0, help="only every k-th held-out scan, n of them (0: all 20)")
    ap.add_argument("--out", default="bench-output")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--test-population", default="",
                    help="predict on every scan of this folder (same layout, e.g. one made by "
                         "bench-posed_population) instead of the held-out subjects")
    args = ap.parse_args(argv)
    pop = Path(args.population)
    if not (pop / "scans").is_dir():
        print(f"skipped: no population at {pop}")
        return 0
    ids = sorted(p.stem for p in (pop / "scans").glob("*.ply"))
    train, test = ids[0::2], ids[1::2]
    tpop = Path(args.test_population) if args.test_population else pop
    if args.test_population:
        test = sorted(p.stem for p in (tpop / "scans").glob("*.ply"))
    if args.quick:
        test = test[::3][:6] if len(test) > 6 else test
    elif args.n:
        test = test[::max(1, len(test) // args.n)][:args.n]
    out = Path(args.out)
    model = load_model(build_training_model(pop, train, out / "predict_landmarks"))
    lv = json.loads((tpop / "truth" / "landmark_vertices.json").read_text())
    rng = np.random.default_rng(args.seed)
    check = RegistrationCheck(pop, out / "predict_landmarks", train[0])
    reg_given, reg_pred = [], []
    rows, few_rows = [], []
    err_given, err_truth, err_few_truth, conf_err, err_model_truth = [], [], [], [], []
    articulations: dict = {}
    per_lm: dict = {}
    seconds, cpu = [], []
    stage_cpu: dict = {}
    detected_ok = {"units": 0, "up": 0, "n": 0}
    failures = []
    for i, sid in enumerate(test):
        scan = read_mesh(tpop / "scans" / f"{sid}.ply")
        given = read_landmarks(tpop / "scans" / f"{sid}.landmarks.json")
        truth_v = np.load(tpop / "truth" / f"{sid}.npy").astype(np.float64)
        truth = {n: truth_v[j] for n, j in lv.items()}
        A, t, s, label = placement(rng, i % 4)
        moved = Mesh(s * (scan.vertices @ A.T + t), scan.faces)
        back = lambda p: (np.asarray(p) / s - t) @ A     # noqa: E731  test frame -> original mm
        try:
            t0 = time.perf_counter()
            pred = predict_landmarks(model, moved, scan_label=sid)
            seconds.append(time.perf_counter() - t0)
            cpu.append(pred.seconds["cpu_s"])
            for k, v in pred.seconds.items():
                if k.endswith("_cpu_s"):
                    stage_cpu.setdefault(k[:-len("_cpu_s")], []).append(v)
        except PredictionError as exc:
            failures.append(str(exc))
            print(f"{sid} [{label}]: FAILED {exc}")
            continue
        lms = {n: back(p) for n, p in pred.landmarks.items()}
        eg, et = errors(lms, given), errors(lms, truth)
        em = errors({n: back(p) for n, p in pred.model_landmarks.items()}, truth)
        err_model_truth += list(em.values())
        err_given += list(eg.values())
        err_truth += list(et.values())
        for n, e in et.items():
            per_lm.setdefault(n, []).append(e)
            conf_err.append((pred.confidence[n], e))
        want_up = "+Y" if i % 4 in (1, 3) else "+Z"
        want_units = "m" if i % 4 in (2, 3) else "mm"
        articulations[pred.articulation] = articulations.get(pred.articulation, 0) + 1
        detected_ok["n"] += 1
        detected_ok["units"] += pred.units == want_units
        detected_ok["up"] += pred.up_axis == want_up
        rows.append({"id": sid, "placement": label, "units": pred.units, "up": pred.up_axis,
                     "tilt_deg": pred.tilt_deg, "seconds": seconds[-1], "fit_distance_mm": pred.fit_distance_mm,
                     "given_mean": float(np.mean(list(eg.values()))), "truth_mean": float(np.mean(list(et.values())))})
        print(f"{sid} [{label}]: detected {pred.units}, {pred.up_axis} up (tilt {pred.tilt_deg:.1f}); "
              f"error vs given {rows[-1]['given_mean']:.1f} mm, vs truth {rows[-1]['truth_mean']:.1f} mm; "
              f"{seconds[-1]:.2f} s ({cpu[-1]:.2f} CPU s)", flush=True)
        # registration of the scan (in its original frame) from the given and from the predicted landmarks
        rg, rp = check.error(scan, given, truth_v), check.error(scan, lms, truth_v)
        reg_given.append(rg)
        reg_pred.append(rp)
        print(f"    registration vs truth: from given landmarks {rg.mean():.2f} mm, from predicted {rp.mean():.2f} mm",
              flush=True)
        # few clicks: 4 of the given landmarks placed by hand
        few = {n: (given[n] @ A.T + t) * s for n in FEW_CLICKS if n in given}
        try:
            pf = predict_landmarks(model, moved, given=few, scan_label=sid)
        except PredictionError as exc:
            failures.append(f"(4 given) {exc}")
            continue
        ef = errors({n: back(p) for n, p in pf.landmarks.items() if n not in few}, truth)
        err_few_truth += list(ef.values())
        few_rows.append({"id": sid, "truth_mean": float(np.mean(list(ef.values())))})
    result = {"train": train, "test": test, "failures": failures}
    if err_given:
        c = np.array(conf_err)
        hi, lo = c[c[:, 0] >= 0.5, 1], c[c[:, 0] < 0.5, 1]
        result.update({
            "no_clicks_vs_given": stats(err_given), "no_clicks_vs_truth": stats(err_truth),
            "registration_from_given": stats(np.concatenate(reg_given)),
            "registration_from_predicted": stats(np.concatenate(reg_pred)),
            "model_fit_only_vs_truth": stats(err_model_truth), "articulation": articulations,
            "four_given_vs_truth": stats(err_few_truth) if err_few_truth else None,
            "per_landmark_truth_mean": {n: float(np.mean(v)) for n, v in per_lm.items()},
            "confidence_high": stats(hi) if len(hi) else None, "confidence_low": stats(lo) if len(lo) else None,
            "confidence_error_spearman": float(_spearman(c[:, 0], c[:, 1])),
            "seconds_per_scan": stats(seconds), "cpu_seconds_per_scan": stats(cpu),
            "cpu_seconds_per_stage": {k: float(np.mean(v)) for k, v in stage_cpu.items()},
            "detected": detected_ok, "rows": rows})
        print()
        print(f"model from {len(train)} subjects ({train[0]}..{train[-1]}, even ids); {len(rows)} held-out scans "
              f"predicted, {len(failures)} failed")
        print(f"no clicks, vs the scans' given landmarks: {fmt(result['no_clicks_vs_given'])}")
        print(f"no clicks, vs ground truth:               {fmt(result['no_clicks_vs_truth'])}")
        print(f"  (the model fit alone, before the refinement, vs truth: {fmt(result['model_fit_only_vs_truth'])}; "
              f"pose kept: {articulations})")
        if err_few_truth:
            print(f"4 given ({', '.join(FEW_CLICKS)}), the other 21 vs truth: {fmt(result['four_given_vs_truth'])}")
        a, b = result["registration_from_given"], result["registration_from_predicted"]
        print(f"registration (default pipeline) vs truth, from the given landmarks: {fmt(a)}")
        print(f"                                         from the predicted ones:  {fmt(b)}")
        print(f"  ratio predicted / given: mean {b['mean'] / a['mean']:.3f}, p95 {b['p95'] / a['p95']:.3f} (target <= 1.1)")
        print(f"units detected right {detected_ok['units']}/{detected_ok['n']}, up axis {detected_ok['up']}/{detected_ok['n']}")
        if len(hi) and len(lo):
            print(f"confidence >= 0.5: mean error {hi.mean():.2f} mm (n={len(hi)}); < 0.5: {lo.mean():.2f} mm "
                  f"(n={len(lo)}); Spearman(confidence, error) {result['confidence_error_spearman']:+.2f}")
        worst = sorted(result["per_landmark_truth_mean"].items(), key=lambda kv: -kv[1])[:5]
        print("worst landmarks (mean vs truth): " + ", ".join(f"{n} {e:.1f}" for n, e in worst))
        print(f"seconds per scan (wall, on a shared machine): {fmt(result['seconds_per_scan']).replace(' mm', ' s')}")
        print(f"CPU seconds per scan (both cores counted):   {fmt(result['cpu_seconds_per_scan']).replace(' mm', ' s')}")
        if stage_cpu:
            print("  mean CPU s per stage: " + ", ".join(f"{k} {np.mean(v):.2f}" for k, v in stage_cpu.items()))
    out.mkdir(parents=True, exist_ok=True)
    (out / ("predict_landmarks.json" if not args.test_population else
            f"predict_landmarks.{tpop.name}.json")).write_text(json.dumps(result, indent=1) + "\n")
    return 1 if failures else 0


def _spearman(a, b):
    ra = np.argsort(np.argsort(a))
    rb = np.argsort(np.argsort(b))
    return np.corrcoef(ra, rb)[0, 1]


if __name__ == "__main__":
    sys.exit(main())
