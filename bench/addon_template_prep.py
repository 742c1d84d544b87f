"""Register Scans in Blender with a raw population scan as the template, before and after the
add-on prepared the template (tracker issue 10), in one run:

    /usr/bin/python3 bench/addon_template_prep.py [--scans N] [--before REV]

runs `blender -b` (Debian's 3.4) once with the add-on of REV (default: main, from `git archive`)
and once with this tree's, on the first N (default 5) scans of ../shared/bodies/population with
the first (mh000) as the template, and prints per variant: seconds per scan of Register Scans
(the whole operator: checks, the preparation where there is one, registration, storing), a
second run on the unchanged template (the cached preparation), the registered topology, and
the model's folded-face fraction at +-3 sigma of its first PCs (core model_quality.
shape_key_artifacts, the figure `evaluate` reports) and its open edges.
Inside Blender (this file given to --python) it measures one variant and prints
'TEMPLATE_PREP {json}'.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _open_edges(faces) -> int:
    from bodymodel.core.template_prep import boundary_loops
    return sum(len(loop) for loop in boundary_loops(faces))


def measure_in_blender(addon: Path, scans: Path, n: int) -> dict:
    import bpy
    build = Path(os.environ.get("BODYMODEL_BUILD_DIR", ROOT / "build")) / "python"
    sys.path[:0] = [str(addon), str(build)]
    import bodymodel
    bodymodel.register()
    from bodymodel.blender import ops_model, scans as scan_objects
    from bodymodel.core.model_quality import shape_key_artifacts
    names = sorted(p.name.split(".")[0] for p in scans.glob("mh0*.ply"))[:n]
    for name in names:
        assert bpy.ops.bodymodel.import_scans(filepath=str(scans / f"{name}.ply")) == {"FINISHED"}
    sp = bpy.context.scene.bodymodel
    sp.template = bpy.data.objects[names[0]]
    runs, status = [], []
    for _ in range(2):   # the second: the template unchanged
        t0 = time.perf_counter()
        assert bpy.ops.bodymodel.register_scans() == {"FINISHED"}
        runs.append(time.perf_counter() - t0)
        status.append(sp.job_status)
    regs = scan_objects.registered_objects()
    for o in regs:
        o.bodymodel.outlier = False   # every scan into the model, as the CLI's build-model takes them
    model = ops_model.build_model_data(bpy.context, skip_outliers=False)
    art = shape_key_artifacts(model.mean, model.components, model.variances, model.faces, n_components=3)
    return {"blender": bpy.app.version_string, "scans": len(names), "template": names[0],
            "template_vertices": len(sp.template.data.vertices),
            "registered_vertices": sorted({len(o.data.vertices) for o in regs}),
            "register_s": runs[0], "per_scan_s": runs[0] / len(names),
            "again_s": runs[1], "again_per_scan_s": runs[1] / len(names), "status": status,
            "model_folded_fraction": art["folded_fraction"], "model_open_edges": _open_edges(model.faces)}


def main() -> int:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scans", type=int, default=5)
    ap.add_argument("--before", default="main", help="the revision whose add-on is 'before'")
    a = ap.parse_args()
    scans = Path(os.environ.get("BODYMODEL_SHARED_BODIES", ROOT.parent / "shared" / "bodies")) / "population" / "scans"
    if not scans.is_dir():
        print(f"no population at {scans} (set BODYMODEL_SHARED_BODIES)", file=sys.stderr)
        return 77
    rows = []
    with tempfile.TemporaryDirectory(prefix="bodymodel-before-") as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", a.before, "addon"], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        for label, addon in (("before", Path(tmp) / "addon"), ("after", ROOT / "addon")):
            proc = subprocess.run(["blender", "-b", "--factory-startup", "--python-exit-code", "1", "--python",
                                   __file__, "--", str(addon), str(scans), str(a.scans)],
                                  capture_output=True, text=True)
            line = next((x for x in proc.stdout.splitlines() if x.startswith("TEMPLATE_PREP ")), None)
            if line is None:
                print(proc.stdout[-3000:], proc.stderr[-3000:], file=sys.stderr)
                return 1
            rows.append((label, json.loads(line.split(" ", 1)[1])))
    for label, r in rows:
        print(f"{label:<7} Blender {r['blender']}: {r['scans']} scans, template {r['template']} "
              f"({r['template_vertices']} vertices), registered {r['registered_vertices']} vertices: "
              f"{r['per_scan_s']:.2f} s per scan ({r['register_s']:.1f} s), again {r['again_per_scan_s']:.2f} s "
              f"per scan; model folded {100 * r['model_folded_fraction']:.3f} % of faces at +-3 sigma (PC1-3), "
              f"{r['model_open_edges']} open edges\n        status: {' | '.join(r['status'])}")
    return 0


if __name__ == "__main__":
    if "--" in sys.argv:   # inside Blender
        addon, scans, n = sys.argv[sys.argv.index("--") + 1:][:3]
        print("TEMPLATE_PREP " + json.dumps(measure_in_blender(Path(addon), Path(scans), int(n))), flush=True)
    else:
        sys.exit(main())
