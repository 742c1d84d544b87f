"""A population whose scans keep what a raw scan keeps: a floor, a wall, floating fragments.

    ./bodymodel bench-floor_population --out DIR [--population DIR] [--parts floor,discs]
    ./bodymodel bench-peer --population DIR ...        # then: ours and the peer on those scans

The shared population's scans (../shared/bodies/population, or --population) are copied with, for
every subject but the first (the template subject, kept clean), the parts named by --parts added
to the scan mesh; the truth and the landmarks are those of the source (symlinked), so every
figure is scored as on the clean scans. Body axis: the principal axis of the scan's vertices,
pointing to its 'vertex' landmark (the top of the head); front: the subject faces -Y within
the simulator's +-15 degrees of yaw.

    floor   a 0.9 m square, 12 mm grid, 1 mm below the scan's lowest point along the axis,
            0.5 mm of noise, facing up (a separate piece)
    touch   a 1 m square, 8 mm grid, 2 mm ABOVE the lowest point: through the rims of the soles
    wall    a 1.8 m square, 15 mm grid, 15 mm behind the back, facing the body
    discs   12 flat discs, radius 10-25 mm, 20-120 mm off the surface along a face normal,
            random orientations (fragments a scanner leaves in the air)

Deterministic: each subject's parts come from a generator seeded with its number (mhNNN -> NNN).
bench/ACCURACY.md ("A floor left in the scan") has the figures of --parts floor,discs (its set A)
and touch,wall,discs (B).
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "addon")]

from bench_posed_population import shared_bodies  # noqa: E402
from bodymodel.core.mesh_io import read_mesh, write_mesh  # noqa: E402

PARTS = ("floor", "touch", "wall", "discs")


def grid(centre, u, v, half: float, step: float, rng, noise: float = 0.5):
    """A square of triangles in the plane of unit u, v about centre, facing u x v, with noise along it."""
    s = np.linspace(-half, half, int(round(2 * half / step)) + 1)
    a, b = np.meshgrid(s, s, indexing="ij")
    P = centre + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v
    P = P + rng.normal(0.0, noise, (len(P), 1)) * np.cross(u, v)
    n = len(s)
    idx = np.arange(n * n).reshape(n, n)
    q = np.stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()], 1)
    return P, np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def disc(centre, normal, radius: float, rng):
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    P, G = grid(centre, u, np.cross(normal, u), radius, 4.0, rng, noise=0.3)
    inside = np.linalg.norm(P - centre, axis=1) <= radius
    remap = -np.ones(len(P), int)
    remap[inside] = np.arange(inside.sum())
    return P[inside], remap[G[inside[G].all(axis=1)]]


def with_parts(V: np.ndarray, F: np.ndarray, landmarks: dict, parts, rng):
    c = V.mean(axis=0)
    up = np.linalg.svd(V - c, full_matrices=False)[2][0]
    if np.dot(np.asarray(landmarks["vertex"]) - c, up) < 0:
        up = -up
    h = (V - c) @ up
    low = V[h < h.min() + 30.0].mean(axis=0)
    below = (low - c) - ((low - c) @ up) * up     # under the feet, across the axis
    u = np.cross(up, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(up, u)
    out_V, out_F, off = [V], [F], len(V)

    def add(P, G):
        nonlocal off
        out_V.append(P)
        out_F.append(G + off)
        off += len(P)

    if "floor" in parts:
        add(*grid(c + (h.min() - 1.0) * up + below, u, v, 450.0, 12.0, rng))
    if "touch" in parts:
        add(*grid(c + (h.min() + 2.0) * up + below, u, v, 500.0, 8.0, rng))
    if "wall" in parts:
        back = np.array([0.0, 1.0, 0.0]) - up[1] * up
        back /= np.linalg.norm(back)
        centre = c + (((V - c) @ back).max() + 15.0) * back
        add(*grid(centre, up, np.cross(up, back), 900.0, 15.0, rng))   # faces -back: the body
    if "discs" in parts:
        for _ in range(12):
            f = F[rng.integers(len(F))]
            a, b, cc = V[f]
            n = np.cross(b - a, cc - a)
            n /= np.linalg.norm(n)
            d = rng.normal(size=3)
            add(*disc(a + rng.uniform(20.0, 120.0) * n, d / np.linalg.norm(d), rng.uniform(10.0, 25.0), rng))
    return np.concatenate(out_V), np.concatenate(out_F).astype(np.int32)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--population", type=Path, default=None, help="default: ../shared/bodies/population")
    ap.add_argument("--parts", default="floor,discs", help=f"comma-separated, of {', '.join(PARTS)}")
    a = ap.parse_args(argv)
    parts = [p.strip() for p in a.parts.split(",") if p.strip()]
    bad = [p for p in parts if p not in PARTS]
    if bad:
        ap.error(f"unknown part(s) {', '.join(bad)}; use {', '.join(PARTS)}")
    src = a.population or shared_bodies() / "population"
    scans = sorted((src / "scans").glob("*.ply"))
    if not scans:
        raise SystemExit(f"bench_floor_population: no scans in {src / 'scans'}")
    a.out.mkdir(parents=True, exist_ok=True)
    for p in src.iterdir():
        if p.name != "scans" and not (a.out / p.name).exists():
            (a.out / p.name).symlink_to(p.resolve())
    (a.out / "scans").mkdir(exist_ok=True)
    for i, scan in enumerate(scans):
        lm = scan.with_name(f"{scan.stem}.landmarks.json")
        shutil.copy(lm, a.out / "scans" / lm.name)
        if i == 0:   # the template subject
            shutil.copy(scan, a.out / "scans" / scan.name)
            continue
        m = read_mesh(scan)
        seed = int("".join(ch for ch in scan.stem if ch.isdigit()) or 0)
        V, F = with_parts(np.asarray(m.vertices, np.float64), np.asarray(m.faces), json.loads(lm.read_text())["landmarks"],
                          parts, np.random.default_rng(seed + 100))
        write_mesh(a.out / "scans" / scan.name, V, F)
    print(f"bench_floor_population: {len(scans)} scans ({', '.join(parts)} added to all but {scans[0].stem}) in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
