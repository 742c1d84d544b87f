"""Does OpenBLAS earn its place in the native module? (issue 12)

The PCA of `build-model` (bodymodel::pca_fit, Gram route: the N x N Gram matrix of N shapes of D
coordinates, a SYRK of N^2 D flops, then two N x t x D products) is timed with
  eigen      Eigen's own kernels, compiled for plain x86-64 (SSE2), as with -DBODYMODEL_BLAS=NONE
  openblas   OpenBLAS's static archive (run-time CPU dispatch: AVX2/AVX-512 where present), as the
             module is built by default (-DBODYMODEL_BLAS=STATIC: no libgfortran, nothing to ship)
in one run, alternately, the same data: bench/pca_blas.cpp built twice (CMake targets
bodymodel_bench_pca_none / _static, on demand).

    ./bodymodel bench-blas [--shapes 1000] [--dim 40140] [--components 50] [--repeats 3]

Prints each time and the ratio eigen / openblas (wall and CPU, best of the repeats); writes
bench-output/blas.json. The default size is the README's build-model case: 1000 shapes of a
13 380-vertex template.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUILD = Path(os.environ.get("BODYMODEL_BUILD_DIR", ROOT / "build"))
VARIANTS = {"eigen": "bodymodel_bench_pca_none", "openblas": "bodymodel_bench_pca_static"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", type=int, default=1000)
    ap.add_argument("--dim", type=int, default=40140)
    ap.add_argument("--components", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "bench-output")
    a = ap.parse_args(argv)
    subprocess.run(["/usr/bin/cmake", "--build", str(BUILD), "-j", str(os.cpu_count() or 1), "--target",
                    *VARIANTS.values()], check=True, stdout=subprocess.DEVNULL)
    times = {k: [] for k in VARIANTS}
    for r in range(a.repeats):
        for name, target in (VARIANTS.items() if r % 2 == 0 else reversed(VARIANTS.items())):
            out = subprocess.run([str(BUILD / target), str(a.shapes), str(a.dim), str(a.components), "1"],
                                 capture_output=True, text=True, check=True)
            wall, cpu = map(float, out.stdout.split())
            times[name].append((wall, cpu))
            print(f"{name:9s} run {r + 1}: {wall:7.3f} s wall, {cpu:7.3f} s CPU", flush=True)
    best = {k: (min(w for w, _ in v), min(c for _, c in v)) for k, v in times.items()}
    ratio_wall = best["eigen"][0] / best["openblas"][0]
    ratio_cpu = best["eigen"][1] / best["openblas"][1]
    print(f"PCA of {a.shapes} x {a.dim} ({a.components} components), best of {a.repeats}: "
          f"eigen {best['eigen'][0]:.3f} s, openblas {best['openblas'][0]:.3f} s wall; "
          f"eigen / openblas = {ratio_wall:.2f}x wall, {ratio_cpu:.2f}x CPU")
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "blas.json").write_text(json.dumps({
        "shapes": a.shapes, "dim": a.dim, "components": a.components, "runs": times,
        "best": best, "ratio_eigen_over_openblas": {"wall": ratio_wall, "cpu": ratio_cpu}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
