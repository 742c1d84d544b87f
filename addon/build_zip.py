#!/usr/bin/env python3
"""Builds the installable add-on zip: addon/bodymodel/** plus the compiled core.

  /usr/bin/python3 addon/build_zip.py [--build-dir build] [--out dist/bodymodel-addon.zip]
                                      [--layout addon|extension] [--allow-missing-native]

layout "addon" (default; Blender 3.x and 4.x "Install from Disk" as a legacy add-on):
  bodymodel/__init__.py ... bodymodel/_bodymodel_native.cpython-311-x86_64-linux-gnu.so
layout "extension" (4.2+ extension): the same files at the zip's root, blender_manifest.toml first.
The compiled module comes from <build-dir>/python/_bodymodel_native*.so (`./bodymodel build`).
Prints the zip's path.
"""
from __future__ import annotations

import argparse
import glob
import os
import sys
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
PKG = HERE / "bodymodel"


def build_zip(build_dir: Path, out: Path, layout: str = "addon", allow_missing_native=False) -> Path:
    natives = sorted(glob.glob(str(build_dir / "python" / "_bodymodel_native*.so")))
    if not natives and not allow_missing_native:
        raise SystemExit(f"build_zip: no compiled module _bodymodel_native*.so in {build_dir / 'python'}; "
                         "run './bodymodel build' first")
    prefix = "bodymodel/" if layout == "addon" else ""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    files = []
    for root, dirs, names in os.walk(PKG):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for n in sorted(names):
            if n.endswith((".pyc", ".so")):
                continue
            p = Path(root) / n
            files.append((p, prefix + p.relative_to(PKG).as_posix()))
    files.sort(key=lambda f: (not f[1].endswith("blender_manifest.toml"), f[1]))
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for p, arc in files:
            zf.write(p, arc)
        for so in natives:
            zf.write(so, prefix + Path(so).name)
    os.replace(tmp, out)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = HERE.parent
    ap.add_argument("--build-dir", type=Path, default=Path(os.environ.get("BODYMODEL_BUILD_DIR", root / "build")))
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--layout", choices=("addon", "extension"), default="addon")
    ap.add_argument("--allow-missing-native", action="store_true")
    a = ap.parse_args(argv)
    out = a.out or (a.build_dir / ("bodymodel-addon.zip" if a.layout == "addon" else "bodymodel-extension.zip"))
    print(build_zip(a.build_dir, out, a.layout, a.allow_missing_native))


if __name__ == "__main__":
    sys.exit(main())
