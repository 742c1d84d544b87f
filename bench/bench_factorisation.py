"""The surface fit's factorisation: supernodal against simplicial, in one run (issue 10's speed).

    ./bodymodel bench-factorisation [--repeats 7] [--vertices 12500] [--out bench-output]

The default registration's template (the scan of ../shared's mh000, or the first bundled
mannequin without ../shared) is prepared as `register` prepares it (core/template_prep.py: holes
closed, decimated to --vertices), and its coarse level (core/refine.py: CoarseLevel, a quarter of
the vertices) is taken too. For each level, the fit's normal equations at its finest stage there
(smoothing 0.009 and 0.025 of the diagonal; surface_fit.hpp) are factorised and solved (3
right-hand sides) by bodymodel::SupernodalCholesky, what the fit uses, and by Eigen's
SimplicialLDLT, what it used before, alternately, best of --repeats (bench/factorisation.cpp, CMake
target bodymodel_bench_factorisation, built on demand against the same core and BLAS as the module).
Prints the times and the ratios simplicial / supernodal; writes bench-output/factorisation.json.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BUILD = Path(os.environ.get("BODYMODEL_BUILD_DIR", ROOT / "build"))
TARGET = "bodymodel_bench_factorisation"
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_fixed_costs import landmarks_of, sources  # noqa: E402
from bodymodel.core.mesh_io import read_mesh  # noqa: E402
from bodymodel.core.refine import CoarseLevel  # noqa: E402
from bodymodel.core.template_prep import prepare_template_mesh  # noqa: E402


def run_level(name, V, F, smoothing, repeats, work: Path) -> dict:
    vb, fb = work / f"{name}.V.bin", work / f"{name}.F.bin"
    np.ascontiguousarray(V, "<f8").tofile(vb)
    np.ascontiguousarray(F, "<i4").tofile(fb)
    out = subprocess.run([str(BUILD / TARGET), str(vb), str(fb), str(smoothing), str(repeats)],
                         capture_output=True, text=True, check=True)
    r = json.loads(out.stdout)
    r.update(level=name, smoothing=smoothing)
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--vertices", type=int, default=12500)
    ap.add_argument("--out", type=Path, default=ROOT / "bench-output")
    a = ap.parse_args(argv)
    subprocess.run(["/usr/bin/cmake", "--build", str(BUILD), "-j", str(os.cpu_count() or 1), "--target", TARGET],
                   check=True, stdout=subprocess.DEVNULL)
    template_path, _, label = sources()
    mesh, _, _ = prepare_template_mesh(read_mesh(template_path), landmarks_of(template_path),
                                       target_vertices=a.vertices)
    coarse = CoarseLevel.of_template(mesh.vertices, mesh.faces)
    levels = [("template", mesh.vertices, mesh.faces, 0.009)]
    if coarse is not None:
        levels.append(("coarse", coarse.vertices, coarse.faces, 0.025))
    print(f"template: {label}, prepared to {len(mesh.vertices)} vertices; best of {a.repeats}, alternately", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, V, F, ell in levels:
            r = run_level(name, V, F, ell, a.repeats, Path(tmp))
            rows.append(r)
            fs, fn = r["factorise_s"]
            ss, sn = r["solve_s"]
            print(f"{name:9s} {r['vertices']:6d} vertices, nnz(L) simplicial {r['nonzeros_L_simplicial'] / 1e6:.2f} M, "
                  f"supernodal {r['entries_L_supernodal'] / 1e6:.2f} M in {r['supernodes']} supernodes\n"
                  f"          factorise: simplicial {fs * 1e3:7.1f} ms, supernodal {fn * 1e3:7.1f} ms "
                  f"(simplicial / supernodal = {fs / fn:.2f}x)\n"
                  f"          solve:     simplicial {ss * 1e3:7.1f} ms, supernodal {sn * 1e3:7.1f} ms ({ss / sn:.2f}x)\n"
                  f"          analyse (once per fit): simplicial {r['analyse_s'][0] * 1e3:.1f} ms, supernodal "
                  f"{r['analyse_s'][1] * 1e3:.1f} ms; solutions differ by {r['solution_difference']:.1e} (relative)",
                  flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "factorisation.json").write_text(json.dumps({"template": label, "levels": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
