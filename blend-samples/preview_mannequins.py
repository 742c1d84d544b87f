"""PNG contact sheet of the mannequin sample (front and side views, same scale), with render.py.

    PYTHONPATH=addon /usr/bin/python3 blend-samples/preview_mannequins.py \
        --samples blend-samples/mannequins --out mannequins.png
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

sys.path.append(str(Path(__file__).resolve().parents[1] / "addon"))
from bodymodel.core.render import render_mesh_grid  # noqa: E402


def read_ply(path: Path):
    """The sample layout only: binary LE, float32 xyz, `list uchar int` triangles."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii")
    nv = int(header.split("element vertex ")[1].split()[0])
    nf = int(header.split("element face ")[1].split()[0])
    V = np.frombuffer(data, "<f4", nv * 3, end).reshape(nv, 3).astype(np.float64)
    F = np.frombuffer(data, dtype=[("n", "u1"), ("v", "<i4", (3,))], count=nf, offset=end + nv * 12)["v"]
    return V, F.astype(np.int32)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", default=str(Path(__file__).resolve().parent / "mannequins"))
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--ids", nargs="*", help="subject ids (default: all)")
    ap.add_argument("--per-row", type=int, default=6)
    a = ap.parse_args(argv)
    samples = Path(a.samples)
    with open(samples / "subjects.csv", newline="") as fh:
        rows = {r["id"]: r for r in csv.DictReader(fh)}
    ids = a.ids or sorted(rows)
    meshes = [(i, *read_ply(samples / "scans" / f"{i}.ply")) for i in ids]
    grid = []
    for view in ("front", "side"):
        for k in range(0, len(meshes), a.per_row):
            chunk = meshes[k:k + a.per_row]
            grid.append((view, [(f"{i} {rows[i]['sex'][0]} {float(rows[i]['stature_mm']) / 10:.0f} cm "
                                 f"g{float(rows[i]['girth']):.2f}", V, F) for i, V, F in chunk]))
    # render_mesh_grid draws one view per call: do front and side rows separately, then stack
    import matplotlib.image as mpimg
    out = Path(a.out)
    parts = []
    for view in ("front", "side"):
        part = out.with_name(out.stem + f".{view}.png")
        render_mesh_grid(part, [g for g in grid if g[0] == view], None, view=view, panel_px=(400, 220),
                         title=f"bodymodel mannequins ({samples.name}), {view} view")
        parts.append(mpimg.imread(part))
        part.unlink()
    w = max(p.shape[1] for p in parts)
    parts = [np.pad(p, ((0, 0), (0, w - p.shape[1]), (0, 0)), constant_values=1.0) for p in parts]
    mpimg.imsave(out, np.concatenate(parts, axis=0))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
