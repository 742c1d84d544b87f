"""Add-on figures of issue 3 in both Blenders: `./bodymodel bench-addon [--scans N]`.

BodyModel with 50 keys on 50k vertices (target < 1 s), importing 40 population scans, and the
longest main-thread tick while they register in the background (target < 0.1 s).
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


def population() -> Path | None:
    env = os.environ.get("BODYMODEL_SHARED_BODIES")
    for c in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "bodies", ROOT.parents[1] / "shared" / "bodies"]:
        if (c / "population" / "scans").is_dir():
            return c / "population" / "scans"
    return None


def run(cmd: list[str]) -> dict | None:
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PATH": "/usr/bin:" + os.environ["PATH"]})
    for line in proc.stdout.splitlines():
        if line.startswith("ADDON_TIMINGS "):
            return json.loads(line.split(" ", 1)[1])
    print(proc.stdout[-2000:], proc.stderr[-2000:], file=sys.stderr)
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scans", type=int, default=40)
    a = ap.parse_args()
    scans = population()
    extra = [str(scans), str(a.scans)] if scans else []
    if scans is None:
        print("../shared/bodies/population not found: only the shape-key figure is measured")
    rows = []
    blender = shutil.which("blender")
    if blender:
        rows.append(run([blender, "-b", "--factory-startup", "--python-exit-code", "1",
                         "--python", str(SCRIPT), "--", *extra]))
    venv_py = Path(os.environ.get("BODYMODEL_BPY_VENV", ROOT / ".venv-bpy")) / "bin" / "python"
    if venv_py.exists():
        rows.append(run([str(venv_py), str(SCRIPT), "--", *extra]))
    rows = [r for r in rows if r]
    print(f"{'Blender':<10} {'50 keys x 50k':>14} {'import':>10} {'register':>10} {'longest tick':>13}")
    for r in rows:
        print(f"{r['blender']:<10} {r['keys_50x50k_s']:>12.3f} s "
              f"{r.get('import_s', float('nan')):>8.2f} s {r.get('register_s', float('nan')):>8.2f} s "
              f"{r.get('longest_tick_s', float('nan')):>11.3f} s   ({r.get('scans', 0)} scans)")
    out = ROOT / "bench-output"
    out.mkdir(exist_ok=True)
    (out / "bench_addon.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
