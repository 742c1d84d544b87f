"""Writes the libFuzzer seed corpus (native/fuzz/corpus/<target>/*): small real meshes, landmarks
and options encoded in the input format of fuzz_arrays.hpp, so the fuzzer starts from inputs that
reach deep into each entry point and mutates from there. Deterministic; run it again after a
change of a target's decoding order:  /usr/bin/python3 native/fuzz/make_seeds.py"""
from __future__ import annotations

import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))


class Encoder:
    def __init__(self):
        self.out = bytearray()

    def byte(self, b):
        self.out.append(b & 0xFF)

    def count(self, n):
        self.byte(n)

    def flag(self, b):
        self.byte(1 if b else 0)

    def value(self, x):
        q = round(x * 64) if math.isfinite(x) else None
        if q is not None and q == x * 64 and -32768 <= q <= 32767:
            self.byte(0)
            self.out += struct.pack("<h", q)
        else:
            self.byte(0xF8)
            self.out += struct.pack("<d", x)

    def index(self, i):
        self.byte(0)
        self.out += struct.pack("<H", i)

    def points_exactly(self, P):
        for p in P:
            for x in p:
                self.value(x)

    def points(self, P):
        self.count(len(P))
        self.points_exactly(P)

    def faces(self, F):
        self.count(len(F))
        for f in F:
            for i in f:
                self.index(i)


def icosahedron(r, levels=0):
    t = (1 + 5 ** 0.5) / 2
    V = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    F = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
         (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    V = [tuple(c / math.sqrt(sum(x * x for x in v)) for c in v) for v in V]
    for _ in range(levels):
        mid, G = {}, []

        def m(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = [(x + y) / 2 for x, y in zip(V[a], V[b])]
                n = math.sqrt(sum(x * x for x in p))
                V.append(tuple(x / n for x in p))
                mid[key] = len(V) - 1
            return mid[key]
        for a, b, c in F:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            G += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        F = G
    # coordinates on the format's 1/64 grid, so that they encode in 3 bytes each
    return [tuple(round(x * r * 64) / 64 for x in v) for v in V], F


def box(h):
    V = [((h if i & 1 else -h), (h if i & 2 else -h), (h if i & 4 else -h)) for i in range(8)]
    F = [(0, 2, 1), (1, 2, 3), (4, 5, 6), (5, 7, 6), (0, 1, 4), (1, 5, 4), (2, 6, 3), (3, 6, 7), (0, 4, 2),
         (2, 4, 6), (1, 3, 5), (3, 7, 5)]
    return V, F


def open_grid(n, h):  # an n x n quad sheet split into triangles: a mesh with a boundary
    V = [(i * h, j * h, ((i * j) % 3) * h / 8) for j in range(n) for i in range(n)]
    F = []
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i
            F += [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
    return V, F


def scaled(V, s, shift=(0, 0, 0)):
    return [tuple(round((x * s + d) * 64) / 64 for x, d in zip(v, shift)) for v in V]


def seeds_tps():
    cube = [(x, y, z) for x in (-8, 8) for y in (-8, 8) for z in (-8, 8)] + [(0, 0, 0), (2, 3, -1)]
    for kernel_r, smoothing, s in ((False, 0.0, 1.25), (True, 1.0, 0.75), (False, 0.5, 2.0)):
        e = Encoder()
        e.flag(kernel_r)
        e.value(smoothing)
        e.points(cube)
        e.flag(False)
        e.points_exactly([(x * s + 1, y * s - z / 4, z * s) for x, y, z in cube])
        e.points([(1, 1, 1), (-3, 2, 7), (20, -20, 5)])
        yield e.out


def correspondence_options(e, paper, fill):
    e.flag(paper)
    e.value(0.0)      # max_distance: auto
    e.value(60.0)     # max_normal_angle_deg
    e.flag(True)      # fallback_closest
    e.value(30.0)     # fallback_cone_deg
    e.flag(fill)
    e.flag(False)     # mean normals
    e.count(1)        # threads


def seeds_correspondence():
    for (V, F), s, paper in ((icosahedron(100), 0.9, False), (box(50), 1.1, True), (open_grid(5, 10), 1.0, False)):
        e = Encoder()
        e.points(V)
        e.faces(F)
        e.points(scaled(V, s, (1, 0, 0)))
        e.faces(F)
        correspondence_options(e, paper, True)
        e.points([(0, 0, 0), (10, 5, 3)])
        e.points_exactly([(1, 0, 0), (0, 0, 1)])
        e.value(math.inf)
        yield e.out


def seeds_surface_fit():
    for (V, F), icp in ((icosahedron(100), False), (icosahedron(100), True), (open_grid(5, 10), False)):
        e = Encoder()
        e.points(V)
        e.faces(F)
        e.points(scaled(V, 0.9))
        e.faces(F)
        e.count(3)
        for f in (0, 5, 10):
            e.index(f)
        e.flag(False)
        e.points_exactly([(1 / 3, 1 / 3, 1 / 3), (0.5, 0.25, 0.25), (1, 0, 0)])
        e.points_exactly([V[F[f][0]] for f in (0, 5, 10)])
        e.flag(icp)
        if not icp:
            e.flag(True)
            e.count(2)
            e.value(0.08)
            e.value(0.025)
            e.count(2)
            e.value(0.021)
            e.value(0.008)
            e.count(2)        # iterations_per_stage
            e.value(60.0)     # max_normal_angle_deg
            e.value(1.0)      # reverse_weight
            e.count(0)        # reverse_samples: all
            e.value(3e-3)     # landmark_weight
            e.value(2.0)      # landmark_decay
            e.flag(True)      # reject_boundary
        else:
            e.flag(True)
            e.count(2)
            e.value(10.0)
            e.value(2.0)
            e.count(1)        # iterations_per_stage
            e.value(2e-4)     # tolerance
            e.value(1.0)      # gamma
            e.value(10.0)     # landmark_weight
            e.value(0.5)      # landmark_decay
            e.value(0.0)      # max_distance: auto
            e.value(30.0)     # max_normal_angle_deg
            e.flag(True)      # reject_boundary
            e.value(45.0)     # cone_deg
            e.value(0.0)      # cone_min_distance: auto
            e.count(0)        # initial_target_stages
            for _ in range(4):
                e.flag(True)  # no rest shape, prior weights, initial targets or weights
        yield e.out


def seeds_pca():
    for rows, cols, ncomp, svd in ((5, 36, 3, False), (8, 12, 0, True), (3, 9, 2, False)):
        e = Encoder()
        e.count(rows)
        e.count(cols)
        for i in range(rows):
            for j in range(cols):
                e.value(((i * 7 + j * 3) % 11 - 5) / 4 + (j % 3) * 2)
        e.count(ncomp)
        e.flag(svd)
        shape = [(x, y, z) for x, y, z in icosahedron(10)[0]][:8]
        e.count(3)
        e.points([tuple(c + k for c in p) for k in range(3) for p in shape])
        e.flag(svd)
        e.count(30)
        e.value(1e-10)
        e.flag(svd)
        e.flag(False)
        e.points_exactly([(y, -x, z + 1) for k in range(3) for x, y, z in shape])
        yield e.out


def seeds_subdivision():
    cube = [(x, y, z) for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)]
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    for faces, level, corner in ((quads, 2, False), (quads[:5], 1, True), ([(0, 1, 3), (0, 3, 2)] + quads[2:], 3, False)):
        e = Encoder()
        e.count(8)
        e.count(len(faces))
        for f in faces:
            e.count(len(f))
            for i in f:
                e.index(i)
        e.count(level)
        e.flag(corner)
        e.flag(True)
        e.points_exactly(cube)
        e.value(0.01)
        yield e.out


def seeds_decimate():
    for (V, F), target in ((icosahedron(100, 1), 20 + 4), (open_grid(6, 10), 12 + 4), (box(10), 6 + 4)):
        e = Encoder()
        e.points(V)
        e.faces(F)
        e.count(target)
        e.value(100.0)
        e.value(60.0)
        e.value(0.05)
        e.flag(False)
        yield e.out


def main():
    for name, gen in (("tps", seeds_tps), ("correspondence", seeds_correspondence),
                      ("surface_fit", seeds_surface_fit), ("pca", seeds_pca),
                      ("subdivision", seeds_subdivision), ("decimate", seeds_decimate)):
        folder = os.path.join(HERE, "corpus", name)
        os.makedirs(folder, exist_ok=True)
        for old in os.listdir(folder):
            os.remove(os.path.join(folder, old))
        for i, data in enumerate(gen()):
            with open(os.path.join(folder, f"seed-{i}"), "wb") as f:
                f.write(bytes(data))


if __name__ == "__main__":
    main()
