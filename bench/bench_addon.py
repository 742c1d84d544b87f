"""Add-on figures of issue 3 in both Blenders: `./bodymodel bench-addon [--scans N]`.

BodyModel with 50 keys on 50k vertices (target < 1 s), importing 40 population scans, and the
longest main-thread tick while they register in the background (target < 0.1 s).

Issue 11's rig figures, with --rig-model MODEL.npz (a model of the shared population, in mm:
`./bodymodel register` + `build-model` on ../shared/bodies/population scans):
bench/rig_quality_in_blender.py in both Blenders -- bones at J(b) (rest and drawn heads), the
lowest point's spread over shapes (target <= 5 mm), and 60-degree limb turns at PC01 -3/0/+3
sigma with the core and Blender's bone-heat weights, linear blend (lbs) and preserve volume (dqs):
other bones' vertices moved > 30 mm (target <= 0.5 %) and faces stretched > 3x (target <= 0.2 %).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "bench" / "addon_timings_in_blender.py"
RIG_SCRIPT = ROOT / "bench" / "rig_quality_in_blender.py"


def population() -> Path | None:
    env = os.environ.get("BODYMODEL_SHARED_BODIES")
    for c in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "bodies", ROOT.parents[1] / "shared" / "bodies"]:
        if (c / "population" / "scans").is_dir():
            return c / "population" / "scans"
    return None


def run(cmd: list[str], tag: str = "ADDON_TIMINGS ") -> dict | None:
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PATH": "/usr/bin:" + os.environ["PATH"]})
    for line in proc.stdout.splitlines():
        if line.startswith(tag):
            return json.loads(line.split(" ", 1)[1])
    print(proc.stdout[-2000:], proc.stderr[-2000:], file=sys.stderr)
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scans", type=int, default=40)
    ap.add_argument("--rig-model", type=Path, help="model .npz for the rig figures (issue 11)")
    ap.add_argument("--rig-only", action="store_true", help="only the rig figures")
    a = ap.parse_args()
    blender = shutil.which("blender")
    venv_py = Path(os.environ.get("BODYMODEL_BPY_VENV", ROOT / ".venv-bpy")) / "bin" / "python"
    if a.rig_model:
        rig_rows = rig_figures(a.rig_model, blender, venv_py)
        if a.rig_only:
            return 0 if rig_rows else 1
    scans = population()
    extra = [str(scans), str(a.scans)] if scans else []
    if scans is None:
        print("../shared/bodies/population not found: only the shape-key figure is measured")
    rows = []
    if blender:
        rows.append(run([blender, "-b", "--factory-startup", "--python-exit-code", "1",
                         "--python", str(SCRIPT), "--", *extra]))
    if venv_py.exists():
        rows.append(run([str(venv_py), str(SCRIPT), "--", *extra]))
    rows = [r for r in rows if r]
    nan = float("nan")
    print(f"{'Blender':<10} {'50 keys x 50k':>14} {'import':>10} {'register':>10} {'in Blender':>11} "
          f"{'ratio':>6} {'longest tick':>13}")
    for r in rows:   # register: the worker process, ticked as the modal job is; in Blender: the baseline
        print(f"{r['blender']:<10} {r['keys_50x50k_s']:>12.3f} s "
              f"{r.get('import_s', nan):>8.2f} s {r.get('register_s', nan):>8.2f} s "
              f"{r.get('register_in_process_s', nan):>9.2f} s {r.get('worker_over_in_process', nan):>5.2f}x "
              f"{r.get('longest_tick_s', nan):>11.3f} s   ({r.get('scans', 0)} scans)")
    out = ROOT / "bench-output"
    out.mkdir(exist_ok=True)
    (out / "bench_addon.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if rows else 1


def rig_figures(model: Path, blender, venv_py) -> list:
    args = ["--", "--model", str(model.resolve())]
    rows = []
    if blender:
        rows.append(run([blender, "-b", "--factory-startup", "--python-exit-code", "1",
                         "--python", str(RIG_SCRIPT), *args], "RIG_QUALITY "))
    if venv_py.exists():
        rows.append(run([str(venv_py), str(RIG_SCRIPT), *args], "RIG_QUALITY "))
    rows = [r for r in rows if r]
    for r in rows:
        print(f"{r['blender']}: {r['model']} ({r['vertices']} vertices, {r['components']} PCs)")
        print(f"  joints: rest heads vs J(b) {r['rest_heads_vs_J_mm']:.1e} mm, drawn heads vs posed "
              f"J(b) {r['drawn_heads_vs_posed_J_mm']:.1e} mm, with keyframed PC keys "
              f"{r.get('animated_drawn_heads_vs_posed_J_mm', float('nan')):.1e} mm")
        print(f"  tails: parent tail vs child head {r.get('static_tail_vs_child_head_mm', float('nan')):.1e} mm "
              f"static, {r.get('animated_tail_vs_child_head_mm', float('nan')):.1f} mm with keyframed PC keys")
        print(f"  floor: lowest point spread over {r['floor_shapes']} shapes {r['floor_spread_mm']:.1f} mm "
              f"(target 5; {r['floor_spread_without_offset_mm']:.0f} mm without the root offset)")
        for w in ("core", "auto"):
            f = r.get(f"weights_{w}")
            if not f:
                continue
            for mode in ("lbs", "dqs"):
                x = f[mode]
                print(f"  weights {w:<4} {mode}: moved >30 mm worst {x['moved_worst_pct']:.2f} % "
                      f"(mean {x['moved_mean_pct']:.2f}), stretched >3x worst {x['stretched_worst_pct']:.2f} % "
                      f"(mean {x['stretched_mean_pct']:.2f}), creased >45 deg worst "
                      f"{x.get('creased_worst_pct', float('nan')):.2f} % (mean {x.get('creased_mean_pct', float('nan')):.2f}) "
                      f"over {x['turns']} turns")
    out = ROOT / "bench-output"
    out.mkdir(exist_ok=True)
    (out / "bench_addon_rig.json").write_text(json.dumps(rows, indent=1) + "\n")
    return rows


if __name__ == "__main__":
    sys.exit(main())
