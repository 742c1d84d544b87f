"""Mutation fuzz of the Python readers (core/mesh_io.py, core/landmarks.py): files written by our
own writers (PLY binary and ascii, triangles and polygons, with colours; OBJ; STL binary and
ascii; .landmarks.json; MeshLab .pp) are damaged in seeded, deterministic ways (bits flipped,
bytes overwritten, cut short, spans deleted, repeated or inserted, numbers and counts replaced by
hostile ones) and read back. Every read must either give a well-formed result (finite (n,3)
vertices, faces in range; landmarks of 3 finite numbers) or fail with one of our own errors
(MeshFormatError / LandmarkError) whose message names the file: never a raw numpy, struct,
unicode or XML traceback, never a hang."""
from __future__ import annotations

import numpy as np
import pytest

from bodymodel.core.landmarks import LandmarkError, read_landmarks, write_landmarks
from bodymodel.core.mesh_io import MeshFormatError, read_mesh, read_polygons, write_mesh, write_polygons

ROUNDS = 300  # mutations per seed file (about 1 s each at these sizes)

HOSTILE_TOKENS = [b"nan", b"-nan", b"inf", b"-inf", b"1e309", b"-1", b"0", b"-2147483648", b"4294967295",
                  b"99999999999999999999", b"0x10", b"1,5", b"", b"\xff\xfe", b"\x00", b"[]", b"{}", b"null",
                  b"\"\"", b"1e-400", b"true"]
HOSTILE_WORDS = [0, 1, 0xFF, 0xFFFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0x7FF80000, 0x7F800000]


def _octahedron():
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float) * 100.0
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return V, F


def _cube_quads():
    V = np.array([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)], float) * 50.0
    Q = np.array([[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]])
    return V, Q


def _seed_files(folder):
    V, F = _octahedron()
    colors = (np.arange(18).reshape(6, 3) * 13 % 256).astype(np.uint8)
    seeds = []

    def mesh(name, **kw):
        p = folder / name
        write_mesh(p, V, F, **kw)
        seeds.append(p)
    mesh("binary.ply")
    mesh("ascii.ply", binary=False)
    mesh("colour.ply", vertex_colors=colors, precision="float")
    mesh("tri.obj")
    mesh("binary.stl")
    mesh("ascii.stl", binary=False)
    QV, Q = _cube_quads()
    for name, kw in (("quads.ply", {}), ("quads_ascii.ply", {"binary": False}), ("quads.obj", {})):
        p = folder / name
        write_polygons(p, QV, Q.reshape(-1), np.full(len(Q), 4), **kw)
        seeds.append(p)
    lms = {"vertex": [0.0, 0.0, 100.0], "sellion": [0.5, 20.25, 80.0], "ankle_l": [-10.0, 5.0, -100.0]}
    for name in ("body.landmarks.json", "body.pp"):
        p = folder / name
        write_landmarks(p, lms, mesh_name="body.ply")
        seeds.append(p)
    return seeds


def _mutate(data: bytes, rng) -> bytes:
    b = bytearray(data)
    n = len(b)
    kind = int(rng.integers(9))
    pos = int(rng.integers(n)) if n else 0
    if kind == 0 and n:                                  # flip 1-4 bits
        for _ in range(int(rng.integers(1, 5))):
            i = int(rng.integers(n))
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == 1 and n:                                # overwrite a few bytes
        k = int(rng.integers(1, 9))
        b[pos:pos + k] = bytes(rng.integers(0, 256, size=min(k, n - pos), dtype=np.uint8))
    elif kind == 2:                                      # cut short
        del b[pos:]
    elif kind == 3:                                      # insert random bytes
        b[pos:pos] = bytes(rng.integers(0, 256, size=int(rng.integers(1, 17)), dtype=np.uint8))
    elif kind == 4 and n:                                # delete a span
        del b[pos:pos + int(rng.integers(1, 33))]
    elif kind == 5 and n:                                # repeat a span
        span = bytes(b[pos:pos + int(rng.integers(1, 65))])
        b[pos:pos] = span * int(rng.integers(1, 4))
    elif kind == 6:                                      # a hostile token for a number/word in the text
        starts = [i for i in range(1, n) if chr(b[i - 1]) in " \n\t\"=[,>" and chr(b[i]) not in " \n\t"]
        if starts:
            i = starts[int(rng.integers(len(starts)))]
            j = i
            while j < n and chr(b[j]) not in " \n\t\",]<":
                j += 1
            b[i:j] = HOSTILE_TOKENS[int(rng.integers(len(HOSTILE_TOKENS)))]
    elif kind == 7 and n >= 4:                           # a hostile 32-bit word (counts, indices, floats)
        i = int(rng.integers(n - 3))
        word = HOSTILE_WORDS[int(rng.integers(len(HOSTILE_WORDS)))]
        b[i:i + 4] = int(word).to_bytes(4, "little" if rng.integers(2) else "big")
    else:                                                # two mutations at once
        return _mutate(_mutate(data, rng), rng)
    return bytes(b)


def _check_mesh(path):
    for reader in (read_polygons, read_mesh):
        try:
            m = reader(path)
        except MeshFormatError as exc:
            assert str(path) in str(exc), f"{reader.__name__}: the error does not name the file: {exc}"
            continue
        V = m.vertices
        assert V.ndim == 2 and V.shape[1] == 3 and V.shape[0] > 0 and np.isfinite(V).all()
        idx = m.corners if reader is read_polygons else m.faces
        assert idx.size == 0 or (idx.min() >= 0 and idx.max() < V.shape[0]), "face index out of range"
        if reader is read_polygons:
            assert int(m.counts.sum()) == m.corners.size and (m.counts >= 3).all()
        else:
            assert m.faces.ndim == 2 and m.faces.shape[1] == 3


def _check_landmarks(path):
    try:
        lms = read_landmarks(path)
    except LandmarkError as exc:
        assert str(path) in str(exc), f"the error does not name the file: {exc}"
        return
    for name, p in lms.items():
        assert isinstance(name, str) and name.strip() == name and name
        assert p.shape == (3,) and np.isfinite(p).all()


def test_mutated_files_are_read_or_refused_with_an_error_naming_the_file(tmp_path):
    seeds = _seed_files(tmp_path)
    for k, seed in enumerate(seeds):
        data = seed.read_bytes()
        rng = np.random.default_rng(1000 + k)
        target = tmp_path / f"mutant{''.join(seed.suffixes)}"
        check = _check_landmarks if seed.suffix in (".json", ".pp") else _check_mesh
        check(seed)  # the seed itself reads
        for r in range(ROUNDS):
            mutant = _mutate(data, rng)
            target.write_bytes(mutant)
            try:
                check(target)
            except AssertionError:
                raise
            except Exception as exc:  # noqa: BLE001 - exactly what the test is about
                pytest.fail(f"{seed.name}, mutation {r}: {type(exc).__name__}: {exc}\n"
                            f"mutant bytes (first 400): {mutant[:400]!r}")


def test_mutation_fuzz_is_deterministic_and_mutates():
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    data = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1 2 3\n"
    a = [_mutate(data, rng_a) for _ in range(50)]
    b = [_mutate(data, rng_b) for _ in range(50)]
    assert a == b
    assert sum(m != data for m in a) >= 45


# ---- what the fuzz found, each as its own case (were raw ValueError / OverflowError / UnicodeDecodeError)

def test_found_ascii_ply_list_length_that_is_not_a_whole_number(tmp_path):
    V, F = _octahedron()
    for bad in (b"nan", b"inf", b"2.5", b"-1"):
        p = tmp_path / "a.ply"
        write_mesh(p, V, F, binary=False)
        text = p.read_bytes().replace(b"\n3 2 0 5\n", b"\n" + bad + b" 2 0 5\n")
        p.write_bytes(text)
        with pytest.raises(MeshFormatError, match=f"{p}: bad list length .* in element 'face'"):
            read_mesh(p)


def test_found_obj_face_index_beyond_any_mesh(tmp_path):
    p = tmp_path / "a.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n")
    with pytest.raises(MeshFormatError, match=f"{p}: line 4: face index 99999999999999999999 out of range"):
        read_mesh(p)


def test_found_ply_element_count_larger_than_the_file(tmp_path):
    V, F = _octahedron()
    p = tmp_path / "a.ply"
    write_mesh(p, V, F)
    p.write_bytes(p.read_bytes().replace(b"element face 8\n", b"element face 99999999999999999999\n"))
    with pytest.raises(MeshFormatError, match=f"{p}: PLY header line .* declares 99999999999999999999 'face' rows"):
        read_mesh(p)


def test_found_landmark_file_that_is_not_utf8(tmp_path):
    p = tmp_path / "a.landmarks.json"
    write_landmarks(p, {"vertex": [0.0, 0.0, 1.0]})
    p.write_bytes(p.read_bytes().replace(b"vertex", b"vert\xf7x"))
    with pytest.raises(LandmarkError, match=f"{p}: not a UTF-8 text file"):
        read_landmarks(p)


def test_found_signalling_nan_in_a_binary_stl_is_refused_without_a_warning(tmp_path):
    import warnings
    V, F = _octahedron()
    p = tmp_path / "a.stl"
    write_mesh(p, V, F)
    data = bytearray(p.read_bytes())
    data[84 + 12:84 + 16] = (0x7F818899).to_bytes(4, "little")  # triangle 0, corner 0, x: a signalling NaN
    p.write_bytes(bytes(data))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MeshFormatError, match=f"{p}: non-finite coordinate in triangle 0"):
            read_mesh(p)
