"""mesh_io: round trips of every format, polygons, big-endian PLY, bad inputs, atomic write."""
from __future__ import annotations

import csv
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.mesh_io import Mesh, MeshFormatError, atomic_write, read_mesh, write_mesh


def tetra():
    # vertices with values that are not exact in float32 (double round trip must be exact)
    V = np.array([[0.0, 0.0, 0.0], [1.1, 0.0, 0.0], [0.0, 2.2, 0.0], [0.0, 0.0, 3.3]]) + 1e-9 * np.pi
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int32)
    return V, F


def ply_header(fmt, nv, nf, vprops, fprop="property list uchar int vertex_indices"):
    lines = ["ply", f"format {fmt} 1.0", "comment test", f"element vertex {nv}"]
    lines += [f"property {t} {n}" for t, n in vprops]
    lines += [f"element face {nf}", fprop, "end_header"]
    return ("\n".join(lines) + "\n").encode()


# ----------------------------------------------------------------------------- round trips

@pytest.mark.parametrize("suffix,kw", [
    (".ply", {}),
    (".ply", {"binary": False}),
    (".obj", {}),
])
def test_round_trip_exact_double(tmp_path, suffix, kw):
    V, F = tetra()
    p = tmp_path / f"m{suffix}"
    write_mesh(p, V, F, **kw)
    m = read_mesh(p)
    assert isinstance(m, Mesh)
    assert m.vertices.dtype == np.float64 and m.vertices.flags.c_contiguous
    assert m.faces.dtype == np.int32 and m.faces.flags.c_contiguous
    np.testing.assert_array_equal(m.vertices, V)
    np.testing.assert_array_equal(m.faces, F)


@pytest.mark.parametrize("suffix,kw", [
    (".ply", {"precision": "float"}),
    (".ply", {"precision": "float", "binary": False}),
    (".obj", {"precision": "float"}),
])
def test_round_trip_float_precision(tmp_path, suffix, kw):
    V, F = tetra()
    p = tmp_path / f"m{suffix}"
    write_mesh(p, V, F, **kw)
    m = read_mesh(p)
    V32 = V.astype(np.float32)
    if suffix == ".obj":  # text without a type: 9 significant digits, float32 on re-parsing
        np.testing.assert_array_equal(m.vertices.astype(np.float32), V32)
    else:
        np.testing.assert_array_equal(m.vertices, V32.astype(np.float64))
    np.testing.assert_array_equal(m.faces, F)


def test_float_ply_is_smaller(tmp_path):
    V, F = tetra()
    write_mesh(tmp_path / "d.ply", V, F)
    write_mesh(tmp_path / "f.ply", V, F, precision="float")
    assert (tmp_path / "d.ply").stat().st_size - (tmp_path / "f.ply").stat().st_size == 4 * 12 + 3  # + "double" vs "float" x3


@pytest.mark.parametrize("binary", [True, False])
def test_stl_round_trip_merges_vertices(tmp_path, binary):
    V, F = tetra()
    p = tmp_path / "m.stl"
    write_mesh(p, V, F, binary=binary)
    if not binary:
        assert p.read_bytes().startswith(b"solid")
    m = read_mesh(p)
    assert m.vertices.shape == (4, 3)  # 12 corners merged into 4 vertices
    # first-seen order: corners are 0 2 1 | 0 1 3 | ... -> vertices 0, 2, 1, 3
    order = [0, 2, 1, 3]
    np.testing.assert_array_equal(m.vertices, V[order].astype(np.float32).astype(np.float64))
    rank = np.argsort(order)
    np.testing.assert_array_equal(m.faces, rank[F])


def test_stl_merges_signed_zero_and_keeps_distinct_points(tmp_path):
    tri = np.zeros(2, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    tri["v"][0] = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    tri["v"][1] = [[-0.0, 0, 0], [0, 1, 0], [0, 1, 1e-7]]
    s = tmp_path / "z.stl"
    s.write_bytes(b"solid but actually binary".ljust(80) + struct.pack("<I", 2) + tri.tobytes())
    m = read_mesh(s)
    np.testing.assert_array_equal(m.vertices, np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 1e-7]],
                                                        dtype=np.float32).astype(np.float64))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3]])


def test_vertex_colors_round_trip(tmp_path):
    V, F = tetra()
    C = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]], dtype=np.uint8)
    for kw in ({}, {"binary": False}):
        write_mesh(tmp_path / "c.ply", V, F, vertex_colors=C, **kw)
        m = read_mesh(tmp_path / "c.ply")
        np.testing.assert_array_equal(m.vertices, V)
        np.testing.assert_array_equal(m.vertex_colors, C)
    Cf = np.array([[1.0, 0, 0, 0.5]] * 4)
    write_mesh(tmp_path / "c4.ply", V, F, vertex_colors=Cf)
    m = read_mesh(tmp_path / "c4.ply")
    np.testing.assert_array_equal(m.vertex_colors, [[255, 0, 0, 128]] * 4)
    write_mesh(tmp_path / "c.obj", V, F, vertex_colors=C)
    m = read_mesh(tmp_path / "c.obj")  # colours after xyz are skipped on read
    np.testing.assert_array_equal(m.vertices, V)
    with pytest.raises(ValueError, match="float vertex_colors must lie in 0..1"):
        write_mesh(tmp_path / "x.ply", V, F, vertex_colors=Cf * 2)
    with pytest.raises(ValueError, match="STL cannot store vertex colours"):
        write_mesh(tmp_path / "x.stl", V, F, vertex_colors=C)
    with pytest.raises(ValueError, match=r"vertex_colors must have shape \(4, 3 or 4\)"):
        write_mesh(tmp_path / "x.ply", V, F, vertex_colors=C[:3])


def test_write_default_suffix_is_ply(tmp_path):
    V, F = tetra()
    write_mesh(tmp_path / "noext", V, F)
    assert (tmp_path / "noext.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")


# ----------------------------------------------------------------------------- PLY variants

def test_big_endian_ply_with_extra_properties(tmp_path):
    # double x, float y, int z, an extra ushort property between; ushort count, uint indices
    V = np.array([[0.5, 0.0, 0], [1.0, 0.0, 0], [1.0, 1.0, 0], [0.0, 1.0, 5]])
    hdr = ply_header("binary_big_endian", 4, 1,
                     [("double", "x"), ("ushort", "quality"), ("float", "y"), ("int", "z"),
                      ("uchar", "flags")],
                     "property list ushort uint vertex_indices")
    body = b"".join(struct.pack(">dHfiB", v[0], 7, v[1], int(v[2]), 1) for v in V)
    body += struct.pack(">H4I", 4, 0, 1, 2, 3)
    p = tmp_path / "be.ply"
    p.write_bytes(hdr + body)
    m = read_mesh(p)
    np.testing.assert_array_equal(m.vertices, V)
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3]])


def test_big_endian_triangles_fast_path(tmp_path):
    V, F = tetra()
    hdr = ply_header("binary_big_endian", 4, 4, [("double", "x"), ("double", "y"), ("double", "z")],
                     "property list uchar int vertex_index")
    body = V.astype(">f8").tobytes() + b"".join(struct.pack(">B3i", 3, *f) for f in F)
    p = tmp_path / "be3.ply"
    p.write_bytes(hdr + body)
    m = read_mesh(p)
    np.testing.assert_array_equal(m.vertices, V)
    np.testing.assert_array_equal(m.faces, F)


def test_binary_polygons_and_extra_face_props(tmp_path):
    # triangle, quad, pentagon, a 2-gon (dropped); face has a list of texcoords + a scalar
    V = np.arange(18, dtype=np.float32).reshape(6, 3)
    hdr = ("ply\nformat binary_little_endian 1.0\nelement vertex 6\n"
           "property float x\nproperty float y\nproperty float z\n"
           "element face 4\nproperty uchar red\nproperty list uchar uint vertex_indices\n"
           "property list uchar float texcoord\nproperty short tag\n"
           "element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n").encode()
    polys = [[0, 1, 2], [0, 1, 2, 3], [1, 2, 3, 4, 5], [4, 5]]
    body = V.tobytes()
    for i, poly in enumerate(polys):
        body += struct.pack("<BB", 9, len(poly)) + struct.pack(f"<{len(poly)}I", *poly)
        body += struct.pack("<B2f", 2, 0.5, 0.25) + struct.pack("<h", i)
    body += struct.pack("<2i", 0, 1)
    p = tmp_path / "poly.ply"
    p.write_bytes(hdr + body)
    m = read_mesh(p)
    np.testing.assert_array_equal(m.vertices, V.astype(np.float64))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 1, 2], [0, 2, 3],
                                            [1, 2, 3], [1, 3, 4], [1, 4, 5]])


def test_ply_faces_before_vertices(tmp_path):
    hdr = (b"ply\nformat binary_little_endian 1.0\nelement face 1\n"
           b"property list uchar int vertex_indices\nelement vertex 3\nproperty float x\n"
           b"property float y\nproperty float z\nend_header\n")
    V = np.eye(3, dtype="<f4")
    p = tmp_path / "fv.ply"
    p.write_bytes(hdr + struct.pack("<B3i", 3, 2, 1, 0) + V.tobytes())
    m = read_mesh(p)
    np.testing.assert_array_equal(m.vertices, np.eye(3))
    np.testing.assert_array_equal(m.faces, [[2, 1, 0]])


def test_ascii_ply_polygons_and_types(tmp_path):
    text = ("ply\r\nformat ascii 1.0\r\ncomment crlf header\r\nelement vertex 5\r\n"
            "property int x\r\nproperty uchar nx\r\nproperty double y\r\nproperty float z\r\n"
            "element face 2\r\nproperty list uchar int vertex_indices\r\nend_header\r\n"
            "0 9 0 0\n1 9 0 0\n1 9 1 0\n0 9 1 0\n2 9 2 1.5\n"
            "4 0 1 2 3\n3 2 3 4\n")
    p = tmp_path / "a.ply"
    p.write_text(text)
    m = read_mesh(p)
    np.testing.assert_array_equal(m.vertices, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 2, 1.5]])
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [2, 3, 4]])


def test_ply_point_cloud_has_no_faces(tmp_path):
    p = tmp_path / "pc.ply"
    p.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\n"
                  b"property float y\nproperty float z\nend_header\n" + np.zeros(6, "<f4").tobytes())
    m = read_mesh(p)
    assert m.vertices.shape == (2, 3) and m.faces.shape == (0, 3)


# ----------------------------------------------------------------------------- OBJ variants

def test_obj_index_forms_negative_and_polygons(tmp_path):
    text = """# comment
mtllib x.mtl
o body
v 0 0 0
v 1 0 0
v 1 1 0 1.0
v 0 1 0 0.5 0.5 0.5
vt 0 0
vt 1 0
vn 0 0 1
g part
usemtl skin
s off
f 1 2 3
f 1/1 3/2 4/1
f 1//1 2//1 3//1 4//1
f -4/1/1 -3/2/1 -1/1/1
l 1 2
"""
    p = tmp_path / "m.obj"
    p.write_text(text)
    m = read_mesh(p)
    np.testing.assert_array_equal(m.vertices, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3], [0, 1, 3]])


# ----------------------------------------------------------------------------- bad inputs

def _msg(p: Path, exc) -> str:
    s = str(exc.value)
    assert str(p) in s, s  # every message names the file
    return s


def test_unsupported_format(tmp_path):
    p = tmp_path / "m.xyz"
    p.write_text("1 2 3\n")
    with pytest.raises(MeshFormatError, match=r"unsupported mesh format '\.xyz'; use one of \.ply, \.obj, \.stl") as e:
        read_mesh(p)
    _msg(p, e)
    with pytest.raises(ValueError, match="unsupported mesh format"):
        write_mesh(p, *tetra())


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="mesh file not found"):
        read_mesh(tmp_path / "nope.ply")


def test_face_index_out_of_range_ply(tmp_path):
    V = np.zeros((100, 3))
    hdr = ply_header("binary_little_endian", 100, 1, [("double", "x"), ("double", "y"), ("double", "z")])
    p = tmp_path / "bad.ply"
    p.write_bytes(hdr + V.tobytes() + struct.pack("<B3i", 3, 0, 1234, 2))
    with pytest.raises(MeshFormatError, match="face index 1234 out of range for 100 vertices") as e:
        read_mesh(p)
    _msg(p, e)
    # ascii and polygon paths too
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
                 "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n4 0 1 2 -1\n")
    with pytest.raises(MeshFormatError, match="face index -1 out of range for 3 vertices"):
        read_mesh(p)


def test_face_index_out_of_range_obj(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    with pytest.raises(MeshFormatError, match="face index 4 out of range for 3 vertices") as e:
        read_mesh(p)
    _msg(p, e)
    p.write_text("v 0 0 0\nf 1 -2 1\nv 1 0 0\n")
    with pytest.raises(MeshFormatError, match="line 2: face index -2 out of range for 1 vertices defined before it"):
        read_mesh(p)
    p.write_text("v 0 0 0\nf 0 1 1\n")
    with pytest.raises(MeshFormatError, match=r"line 2: face index 0 is invalid \(OBJ indices start at 1\)"):
        read_mesh(p)
    p.write_text("v 0 0\n")
    with pytest.raises(MeshFormatError, match="line 1: a vertex needs 3 coordinates"):
        read_mesh(p)
    p.write_text("v 0 0 zero\n")
    with pytest.raises(MeshFormatError, match="a vertex coordinate is not a number"):
        read_mesh(p)


def test_truncated_binary_ply(tmp_path):
    V, F = tetra()
    p = tmp_path / "t.ply"
    write_mesh(p, V, F)
    data = p.read_bytes()
    for cut in (10, 50):
        p.write_bytes(data[:-cut])
        with pytest.raises(MeshFormatError, match=r"truncated file: the data ends inside element 'face' "
                                                  r"\(the header declares 4 of them\)") as e:
            read_mesh(p)
        _msg(p, e)
    hdr_end = data.index(b"end_header\n") + len(b"end_header\n")
    p.write_bytes(data[:hdr_end + 40])
    with pytest.raises(MeshFormatError, match="truncated file: the data ends inside element 'vertex'"):
        read_mesh(p)
    p.write_bytes(data[:hdr_end - 15])
    with pytest.raises(MeshFormatError, match="'end_header' not found"):
        read_mesh(p)


def test_truncated_polygon_ply(tmp_path):
    hdr = ply_header("binary_little_endian", 4, 2, [("float", "x"), ("float", "y"), ("float", "z")])
    body = np.zeros(12, "<f4").tobytes() + struct.pack("<B4i", 4, 0, 1, 2, 3) + struct.pack("<B2i", 3, 0, 1)
    p = tmp_path / "t.ply"
    p.write_bytes(hdr + body)
    with pytest.raises(MeshFormatError, match="truncated file: the data ends inside element 'face'"):
        read_mesh(p)


def test_truncated_ascii_ply(tmp_path):
    p = tmp_path / "t.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                 "0 0 0\n1 0 0\n0 1\n")
    with pytest.raises(MeshFormatError, match="truncated file: the data ends inside element 'vertex'"):
        read_mesh(p)


def test_bad_ply_headers(tmp_path):
    p = tmp_path / "h.ply"
    p.write_bytes(b"PLY?\n")
    with pytest.raises(MeshFormatError, match=r"not a PLY file \(it does not start with 'ply'\)"):
        read_mesh(p)
    p.write_bytes(b"ply\nformat binary_middle_endian 1.0\nend_header\n")
    with pytest.raises(MeshFormatError, match="unsupported PLY format line"):
        read_mesh(p)
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n")
    with pytest.raises(MeshFormatError, match="the PLY vertex element has no z property"):
        read_mesh(p)
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n0\n")
    with pytest.raises(MeshFormatError, match="unknown PLY property type in header line 4"):
        read_mesh(p)
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                  b"property float z\nelement face 1\nproperty list uchar int corners\nend_header\n0 0 0\n3 0 0 0\n")
    with pytest.raises(MeshFormatError, match="the PLY face element has no 'vertex_indices' or 'vertex_index' list"):
        read_mesh(p)
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                  b"property float z\nend_header\n0 0 zero\n")
    with pytest.raises(MeshFormatError, match="contains a value that is not a number"):
        read_mesh(p)


def test_empty_meshes(tmp_path):
    p = tmp_path / "e.ply"
    write_mesh(p, np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(MeshFormatError, match="empty mesh: the file contains no vertices") as e:
        read_mesh(p)
    _msg(p, e)
    q = tmp_path / "e.obj"
    q.write_text("# nothing\n")
    with pytest.raises(MeshFormatError, match="empty mesh"):
        read_mesh(q)
    s = tmp_path / "e.stl"
    s.write_bytes(b"\0" * 80 + struct.pack("<I", 0))
    with pytest.raises(MeshFormatError, match="empty mesh: the file contains no triangles"):
        read_mesh(s)
    s.write_text("solid x\nendsolid x\n")
    with pytest.raises(MeshFormatError, match="empty mesh: the ascii STL contains no vertices"):
        read_mesh(s)


def test_non_finite_coordinates(tmp_path):
    V, F = tetra()
    V = V.copy()
    V[2, 1] = np.nan
    p = tmp_path / "n.ply"
    hdr = ply_header("binary_little_endian", 4, 4, [("double", "x"), ("double", "y"), ("double", "z")])
    p.write_bytes(hdr + V.tobytes() + b"".join(struct.pack("<B3i", 3, *f) for f in F))
    with pytest.raises(MeshFormatError, match=r"non-finite coordinate in vertex 2 \([^,]+, nan, [^)]+\)") as e:
        read_mesh(p)
    _msg(p, e)
    o = tmp_path / "n.obj"
    o.write_text("v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(MeshFormatError, match=r"non-finite coordinate in vertex 1 \(inf, 0\.0, 0\.0\)"):
        read_mesh(o)
    s = tmp_path / "n.stl"
    tri = np.zeros(1, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    tri["v"][0, 1, 2] = np.inf
    s.write_bytes(b"\0" * 80 + struct.pack("<I", 1) + tri.tobytes())
    with pytest.raises(MeshFormatError, match=r"non-finite coordinate in triangle 0"):
        read_mesh(s)
    with pytest.raises(ValueError, match="non-finite coordinate"):
        write_mesh(tmp_path / "w.ply", V, F)


def test_bad_stl(tmp_path):
    V, F = tetra()
    s = tmp_path / "b.stl"
    write_mesh(s, V, F)
    data = s.read_bytes()
    s.write_bytes(data[:-7])
    with pytest.raises(MeshFormatError, match=r"truncated or damaged binary STL: the header declares 4 triangles "
                                              r"\(284 bytes\) but the file has 277 bytes") as e:
        read_mesh(s)
    _msg(s, e)
    s.write_bytes(b"abc")
    with pytest.raises(MeshFormatError, match="too short for a binary STL header"):
        read_mesh(s)
    write_mesh(s, V, F, binary=False)
    text = s.read_text()
    s.write_text(text[: len(text) // 2])
    with pytest.raises(MeshFormatError, match="truncated file: the ascii STL does not end with 'endsolid'"):
        read_mesh(s)


def test_write_argument_checks(tmp_path):
    V, F = tetra()
    with pytest.raises(ValueError, match=r"vertices must have shape \(n, 3\), got \(4, 2\)"):
        write_mesh(tmp_path / "x.ply", V[:, :2], F)
    with pytest.raises(ValueError, match="face index 4 out of range for 4 vertices"):
        write_mesh(tmp_path / "x.ply", V, F + 1)
    with pytest.raises(ValueError, match="precision must be 'double' or 'float'"):
        write_mesh(tmp_path / "x.ply", V, F, precision="half")
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- atomic write

def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    with pytest.raises(RuntimeError):
        with atomic_write(target) as f:
            f.write(b"half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(target, "w") as f:
            f.write("new")
            raise KeyboardInterrupt
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]
    with atomic_write(target, "w") as f:
        f.write("néw\n")
    assert target.read_text(encoding="utf-8") == "néw\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_atomic_write_mode_and_permissions(tmp_path):
    with pytest.raises(ValueError, match="atomic_write mode must be"):
        with atomic_write(tmp_path / "x", "ab"):
            pass
    target = tmp_path / "perm.bin"
    with atomic_write(target) as f:
        f.write(b"x")
    import os
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_write_mesh_failure_keeps_old_file(tmp_path, monkeypatch):
    V, F = tetra()
    p = tmp_path / "keep.ply"
    write_mesh(p, V, F)
    before = p.read_bytes()
    import bodymodel.core.mesh_io as mio

    def failing_savetxt(f, *a, **k):  # a write that fails half-way (disk full)
        f.write(b"partial")
        raise OSError("disk full")
    with monkeypatch.context() as mp:
        mp.setattr(mio.np, "savetxt", failing_savetxt)
        with pytest.raises(OSError, match="disk full"):
            write_mesh(p, V * 2, F, binary=False)
    assert p.read_bytes() == before
    assert [q.name for q in tmp_path.iterdir()] == ["keep.ply"]


# ----------------------------------------------------------------------------- real scan

def test_real_population_scan(shared_bodies):
    pop = shared_bodies / "population"
    with open(pop / "subjects.csv", newline="") as f:
        row = next(csv.DictReader(f))
    path = pop / "scans" / f"{row['id']}.ply"
    read_mesh(path)  # warm the page cache
    t0 = time.perf_counter()
    m = read_mesh(path)
    dt = time.perf_counter() - t0
    assert m.vertices.shape == (int(row["scan_vertices"]), 3)
    assert m.faces.shape == (int(row["scan_faces"]), 3)
    assert m.faces.min() >= 0 and m.faces.max() < m.n_vertices
    print(f"\nread {path.name}: {m.n_vertices} vertices, {m.n_faces} faces in {dt * 1e3:.1f} ms")


# ----------------------------------------------------------------------------- polygons kept

def mixed_polygons():
    """A triangle, a quad and a pentagon sharing vertices, in a deliberately mixed order."""
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0], [3, 0.5, 0],
                  [1.5, 2, 0]], dtype=np.float64) + 1e-9 * np.e
    corners = np.array([0, 1, 2, 3,  1, 4, 6, 5, 2,  2, 5, 7], dtype=np.int32)
    counts = np.array([4, 5, 3], dtype=np.int32)
    return V, corners, counts


@pytest.mark.parametrize("suffix,kw", [(".ply", {}), (".ply", {"binary": False}), (".obj", {})])
def test_polygons_round_trip_keeps_each_polygon(tmp_path, suffix, kw):
    from bodymodel.core.mesh_io import read_polygons, write_polygons

    V, corners, counts = mixed_polygons()
    p = tmp_path / f"poly{suffix}"
    write_polygons(p, V, corners, counts, **kw)
    back = read_polygons(p)
    np.testing.assert_array_equal(back.vertices, V)
    np.testing.assert_array_equal(back.counts, counts)
    np.testing.assert_array_equal(back.corners, corners)
    # read_mesh gives the same polygons, fan-triangulated in polygon order
    tri = read_mesh(p).faces
    np.testing.assert_array_equal(tri, [[0, 1, 2], [0, 2, 3], [1, 4, 6], [1, 6, 5], [1, 5, 2], [2, 5, 7]])
    np.testing.assert_array_equal(tri, back.triangles())


def test_polygons_with_fewer_than_three_corners_are_dropped(tmp_path):
    from bodymodel.core.mesh_io import read_polygons

    p = tmp_path / "edge.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2\nf 1 2 3 4\n")
    back = read_polygons(p)
    np.testing.assert_array_equal(back.counts, [4])
    np.testing.assert_array_equal(back.corners, [0, 1, 2, 3])


def test_write_polygons_refuses_inconsistent_counts(tmp_path):
    from bodymodel.core.mesh_io import write_polygons

    V, corners, counts = mixed_polygons()
    with pytest.raises(ValueError, match="add up to 11 but 12"):
        write_polygons(tmp_path / "bad.ply", V, corners, [4, 4, 3])
    with pytest.raises(ValueError, match="3 to 255 corners"):
        write_polygons(tmp_path / "bad.ply", V, corners[:2], [2])
    assert not (tmp_path / "bad.ply").exists()
