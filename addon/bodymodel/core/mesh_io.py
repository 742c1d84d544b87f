"""Mesh file I/O without bpy: PLY (binary LE/BE, ascii), OBJ and STL. The one reader and writer.

    mesh = read_mesh("scan.ply")          # Mesh(vertices (n,3) float64, faces (m,3) int32)
    write_mesh("out.ply", V, F)           # atomic; binary little-endian PLY, doubles
    poly = read_polygons("cage.obj")      # PolygonMesh: polygons kept as stored (quads stay quads)
    write_polygons("cage.ply", V, corners, counts)

Vertex order is always kept as in the file (STL has no shared vertices: exactly equal
corners are merged, in first-seen order). Polygons are fan-triangulated
(v0 v1 v2 v3 -> (v0 v1 v2), (v0 v2 v3)); faces with fewer than 3 corners are dropped.
Every problem with a file raises MeshFormatError (a ValueError) whose message names the
file and the problem. numpy + stdlib only (runs in Blender's embedded Python).
"""
from __future__ import annotations

import contextlib
import os
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional, Union

import numpy as np

from .mesh_geometry import unit_face_normals

__all__ = [
    "Mesh",
    "PolygonMesh",
    "MeshFormatError",
    "read_mesh",
    "read_polygons",
    "write_mesh",
    "write_polygons",
    "fan_triangulate",
    "atomic_write",
    "write_json",
    "SUPPORTED_SUFFIXES",
]

PathLike = Union[str, "os.PathLike[str]"]
SUPPORTED_SUFFIXES = (".ply", ".obj", ".stl")


class MeshFormatError(ValueError):
    """A mesh file that cannot be read (the message names the file and the problem)."""


@dataclass
class Mesh:
    """A triangle mesh.

    vertices      (n,3) float64, C-contiguous
    faces         (m,3) int32, C-contiguous, indices into vertices
    vertex_colors (n,3) or (n,4) uint8, or None (read from PLY red/green/blue[/alpha])
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_colors: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        faces = np.asarray(self.faces)
        if faces.size == 0:
            faces = faces.reshape(0, 3)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"mesh vertices must have shape (n, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(f"mesh faces must have shape (m, 3), got {self.faces.shape}")
        if self.vertex_colors is not None:
            c = np.ascontiguousarray(self.vertex_colors, dtype=np.uint8)
            if c.ndim != 2 or c.shape[0] != self.vertices.shape[0] or c.shape[1] not in (3, 4):
                raise ValueError(
                    f"vertex colours must have shape ({self.vertices.shape[0]}, 3 or 4), got {c.shape}")
            self.vertex_colors = c

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


@dataclass
class PolygonMesh:
    """A polygon mesh as a file stores it: polygon p = corners[offsets[p]:offsets[p+1]].

    vertices      (n,3) float64
    corners       (sum of counts,) int32, the polygons' vertex indices, concatenated
    counts        (P,) int32, corners per polygon, each >= 3 (smaller ones are dropped on reading)
    vertex_colors (n,3|4) uint8 or None
    """

    vertices: np.ndarray
    corners: np.ndarray
    counts: np.ndarray
    vertex_colors: Optional[np.ndarray] = None

    @property
    def offsets(self) -> np.ndarray:
        o = np.zeros(self.counts.size + 1, dtype=np.int64)
        np.cumsum(self.counts, out=o[1:])
        return o

    def triangles(self) -> np.ndarray:
        """(T,3) int32 fan triangulation: (v0 v1 v2 v3) -> (v0 v1 v2), (v0 v2 v3)."""
        return np.ascontiguousarray(fan_triangulate(self.corners, self.counts), dtype=np.int32)


# --------------------------------------------------------------------------- atomic write

def _current_umask() -> int:
    try:
        mask = os.umask(0)
        os.umask(mask)
        return mask
    except Exception:  # pragma: no cover - platforms without umask
        return 0o022


_UMASK = _current_umask()


@contextlib.contextmanager
def atomic_write(path: PathLike, mode: str = "wb", *, encoding: str = "utf-8") -> Iterator:
    """Open a temporary file next to `path`; on success fsync it and os.replace() it onto `path`.

    On any exception inside the block the temporary file is removed and `path` is untouched,
    so a reader never sees a half-written file. `mode` is "wb" (default) or "w" (text, utf-8).
    """
    if mode not in ("w", "wb", "wt"):
        raise ValueError(f"atomic_write mode must be 'w', 'wt' or 'wb', got {mode!r}")
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    tmp = Path(tmp_name)
    try:
        if "b" in mode:
            f = os.fdopen(fd, "wb")
        else:
            f = os.fdopen(fd, "w", encoding=encoding, newline="\n")
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    try:
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        try:
            if path.exists():
                os.chmod(tmp, path.stat().st_mode & 0o7777)
            else:
                os.chmod(tmp, 0o666 & ~_UMASK)
        except OSError:  # pragma: no cover - e.g. filesystems without permissions
            pass
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if hasattr(os, "O_DIRECTORY"):  # make the rename durable too (POSIX); best effort
        try:
            dfd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:  # pragma: no cover
            pass


def write_json(path: PathLike, payload) -> None:
    """payload as indented JSON (one space, a final newline), written atomically."""
    import json
    with atomic_write(path, "w") as fh:
        json.dump(payload, fh, indent=1)
        fh.write("\n")


# --------------------------------------------------------------------------- shared helpers

def _err(path: Path, problem: str) -> MeshFormatError:
    return MeshFormatError(f"{path}: {problem}")


def fan_triangulate(flat: np.ndarray, counts) -> np.ndarray:
    """Polygons -> (T,3) triangles, in polygon order; polygons with < 3 corners give none.

    Either `flat` is (P,c) with every polygon of `c` = `counts` (an int) corners, or `flat` is
    the concatenated corner indices and `counts` the (P,) corner counts.
    """
    if isinstance(counts, (int, np.integer)):
        c = int(counts)
        P = np.asarray(flat).reshape(-1, c) if c > 0 else np.zeros((0, 0), np.int64)
        if c == 3:
            return P
        if c < 3 or P.shape[0] == 0:
            return np.zeros((0, 3), dtype=np.int64)
        j = np.arange(1, c - 1)
        return np.stack([np.repeat(P[:, :1], c - 2, axis=1), P[:, j], P[:, j + 1]], axis=2).reshape(-1, 3)
    counts = np.asarray(counts, dtype=np.int64)
    flat = np.asarray(flat).reshape(-1)
    if counts.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if np.all(counts == 3):
        return flat.reshape(-1, 3)
    starts = np.zeros(counts.size, dtype=np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    ntri = np.maximum(counts - 2, 0)
    total = int(ntri.sum())
    if total == 0:
        return np.zeros((0, 3), dtype=np.int64)
    poly = np.repeat(np.arange(counts.size), ntri)
    first_tri = np.zeros(counts.size, dtype=np.int64)
    np.cumsum(ntri[:-1], out=first_tri[1:])
    j = np.arange(total, dtype=np.int64) - first_tri[poly] + 1  # 1 .. n-2 within each polygon
    s = starts[poly]
    return np.stack([flat[s], flat[s + j], flat[s + j + 1]], axis=1)


def _check_indices(path: Path, idx: np.ndarray, n_vertices: int) -> None:
    if idx.size == 0:
        return
    if idx.dtype.kind == "f":  # ascii PLY parses as float
        if not np.isfinite(idx).all() or not np.all(idx == np.round(idx)):
            raise _err(path, "a face index is not an integer")
    if idx.min() < 0 or idx.max() >= n_vertices:
        flat = idx.reshape(-1)
        bad = (flat < 0) | (flat >= n_vertices)
        raise _err(path, f"face index {int(flat[np.argmax(bad)])} out of range for {n_vertices} vertices")


def _check_vertices(path: Path, vertices: np.ndarray) -> None:
    if vertices.shape[0] == 0:
        raise _err(path, "empty mesh: the file contains no vertices")
    if not np.isfinite(vertices).all():
        i = int(np.argmin(np.isfinite(vertices).all(axis=1)))
        x, y, z = (float(c) for c in vertices[i])
        raise _err(path, f"non-finite coordinate in vertex {i} ({x}, {y}, {z})")


def _finish(path: Path, vertices: np.ndarray, flat: np.ndarray, counts,
            colors: Optional[np.ndarray] = None) -> PolygonMesh:
    """Check and assemble; `flat`/`counts` as in fan_triangulate (counts None = triangles).
    Polygons with fewer than 3 corners are dropped."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    _check_vertices(path, vertices)
    flat = np.asarray(flat)
    if flat.dtype.kind in "iu" and flat.dtype.itemsize <= 4 and flat.dtype != np.uint32:
        flat = np.ascontiguousarray(flat, dtype=np.int32)  # lossless; the check runs on contiguous data
    _check_indices(path, flat, vertices.shape[0])
    flat = flat.reshape(-1)
    if counts is None or isinstance(counts, (int, np.integer)):
        c = 3 if counts is None else int(counts)
        n_poly = flat.size // c if c > 0 else 0
        counts = np.full(n_poly, c, dtype=np.int32)
    counts = np.asarray(counts, dtype=np.int64)
    small = counts < 3
    if small.any():
        row = np.repeat(np.arange(counts.size), counts)
        flat, counts = flat[~small[row]], counts[~small]
    return PolygonMesh(vertices, np.ascontiguousarray(flat, dtype=np.int32),
                       counts.astype(np.int32), colors)


# --------------------------------------------------------------------------- PLY

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


@dataclass
class _PlyProp:
    name: str
    dtype: str                      # item type code ("f4", ...)
    count_dtype: Optional[str] = None  # set for list properties

    @property
    def is_list(self) -> bool:
        return self.count_dtype is not None


@dataclass
class _PlyElement:
    name: str
    count: int
    props: list


def _parse_ply_header(path: Path, data: bytes):
    if not data.startswith(b"ply"):
        raise _err(path, "not a PLY file (it does not start with 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise _err(path, "truncated or damaged PLY header: 'end_header' not found")
    nl = data.find(b"\n", end)
    if nl < 0:
        raise _err(path, "truncated file: nothing follows 'end_header'")
    body_offset = nl + 1
    lines = data[:end].decode("latin-1").replace("\r", "").split("\n")
    fmt = None
    elements: list = []
    for lineno, raw in enumerate(lines[1:], start=2):
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        if key == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise _err(path, f"unsupported PLY format line {raw.strip()!r}")
            fmt = words[1]
        elif key == "element":
            if len(words) != 3:
                raise _err(path, f"bad PLY header line {lineno}: {raw.strip()!r}")
            try:
                count = int(words[2])
            except ValueError:
                raise _err(path, f"bad element count in PLY header line {lineno}: {raw.strip()!r}") from None
            if count < 0:
                raise _err(path, f"negative element count in PLY header line {lineno}")
            if count > len(data):  # every row takes at least a byte
                raise _err(path, f"PLY header line {lineno} declares {count} '{words[1]}' rows, more than "
                                 f"the file's {len(data)} bytes can hold (truncated or damaged)")
            elements.append(_PlyElement(words[1], count, []))
        elif key == "property":
            if not elements:
                raise _err(path, f"PLY header line {lineno} declares a property before any element")
            if len(words) == 5 and words[1] == "list":
                ct, it = words[2], words[3]
                if ct not in _PLY_TYPES or it not in _PLY_TYPES:
                    raise _err(path, f"unknown PLY property type in header line {lineno}: {raw.strip()!r}")
                if _PLY_TYPES[ct][0] == "f":
                    raise _err(path, f"PLY list count type must be an integer type (line {lineno})")
                elements[-1].props.append(_PlyProp(words[4], _PLY_TYPES[it], _PLY_TYPES[ct]))
            elif len(words) == 3:
                if words[1] not in _PLY_TYPES:
                    raise _err(path, f"unknown PLY property type in header line {lineno}: {raw.strip()!r}")
                elements[-1].props.append(_PlyProp(words[2], _PLY_TYPES[words[1]]))
            else:
                raise _err(path, f"bad PLY property line {lineno}: {raw.strip()!r}")
        else:
            raise _err(path, f"unexpected PLY header line {lineno}: {raw.strip()!r}")
    if fmt is None:
        raise _err(path, "PLY header has no 'format' line")
    return fmt, elements, body_offset


def _truncated(path: Path, el: _PlyElement) -> MeshFormatError:
    return _err(path, f"truncated file: the data ends inside element '{el.name}' "
                      f"(the header declares {el.count} of them)")


def _read_binary_element(path: Path, data: bytes, buf: np.ndarray, offset: int,
                         el: _PlyElement, endian: str):
    """-> ({prop name: array (scalar) or (flat, counts) (list)}, new offset)."""
    props = el.props
    out: dict = {}
    if el.count == 0:
        for p in props:
            out[p.name] = (np.zeros(0, endian + p.dtype), np.zeros(0, np.int64)) if p.is_list \
                else np.zeros(0, endian + p.dtype)
        return out, offset
    if not any(p.is_list for p in props):
        dt = np.dtype([(f"f{i}", endian + p.dtype) for i, p in enumerate(props)])
        nbytes = dt.itemsize * el.count
        if offset + nbytes > len(data):
            raise _truncated(path, el)
        arr = np.frombuffer(data, dtype=dt, count=el.count, offset=offset)
        for i, p in enumerate(props):
            out[p.name] = arr[f"f{i}"]
        return out, offset + nbytes

    # Fast path: every row has the same list lengths as the first row (e.g. all triangles).
    fields = []
    pos = offset
    uniform_ok = True
    for i, p in enumerate(props):
        if p.is_list:
            cdt = np.dtype(endian + p.count_dtype)
            if pos + cdt.itemsize > len(data):
                raise _truncated(path, el)
            c0 = int(np.frombuffer(data, cdt, 1, pos)[0])
            if c0 <= 0:
                uniform_ok = False
                break
            fields.append((f"c{i}", cdt))
            fields.append((f"f{i}", np.dtype(endian + p.dtype), (c0,)))
            pos += cdt.itemsize + c0 * np.dtype(p.dtype).itemsize
        else:
            fields.append((f"f{i}", np.dtype(endian + p.dtype)))
            pos += np.dtype(p.dtype).itemsize
    if uniform_ok:
        dt = np.dtype(fields)
        nbytes = dt.itemsize * el.count
        if offset + nbytes <= len(data):
            arr = np.frombuffer(data, dtype=dt, count=el.count, offset=offset)
            c_ok = all(np.all(arr[f"c{i}"] == dt[f"f{i}"].shape[0])
                       for i, p in enumerate(props) if p.is_list)
            if c_ok:
                for i, p in enumerate(props):
                    if p.is_list:
                        vals = arr[f"f{i}"]
                        out[p.name] = (vals, int(vals.shape[1]))  # (count, c): uniform rows
                    else:
                        out[p.name] = arr[f"f{i}"]
                return out, offset + nbytes

    # General path: walk the rows once to find where each property starts (the only Python
    # loop), then gather all values with vectorised fancy indexing.
    nprops = len(props)
    sizes = [np.dtype(p.dtype).itemsize for p in props]
    list_idx = [j for j, p in enumerate(props) if p.is_list]
    n = len(data)
    pos = offset
    if len(list_idx) == 1:
        # one list per row (the usual face element): a tight loop over row starts only
        L = list_idx[0]
        cdt = np.dtype(props[L].count_dtype)
        csz = cdt.itemsize
        pre = sum(sizes[:L])
        fixed = sum(sizes) - sizes[L] + csz
        isz = sizes[L]
        row_start = [0] * el.count
        try:
            if props[L].count_dtype == "u1":
                for r in range(el.count):
                    row_start[r] = pos
                    pos += fixed + data[pos + pre] * isz
            else:
                unpack = struct.Struct(("<" if endian == "<" else ">") + cdt.char).unpack_from
                for r in range(el.count):
                    row_start[r] = pos
                    c = unpack(data, pos + pre)[0]
                    if c < 0:
                        raise _err(path, f"negative list length in element '{el.name}' row {r}")
                    pos += fixed + c * isz
        except (IndexError, struct.error):
            raise _truncated(path, el) from None
        rs = np.array(row_start, dtype=np.int64)
        cidx = (rs + pre)[:, None] + np.arange(csz)
        cnt = buf[cidx.reshape(-1)].view(endian + props[L].count_dtype).astype(np.int64)
        counts = np.zeros((el.count, nprops), dtype=np.int64)
        counts[:, L] = cnt
        starts = np.empty((el.count, nprops), dtype=np.int64)
        acc = 0
        for j in range(nprops):
            if j < L:
                starts[:, j] = rs + acc
                acc += sizes[j]
            elif j == L:
                acc += csz
                starts[:, j] = rs + acc
            else:
                starts[:, j] = rs + acc + cnt * isz
                acc += sizes[j]
    else:
        starts = np.empty((el.count, nprops), dtype=np.int64)
        counts = np.zeros((el.count, nprops), dtype=np.int64)
        steps = []
        for p in props:
            if p.is_list:
                cs = struct.Struct(("<" if endian == "<" else ">") + np.dtype(p.count_dtype).char)
                steps.append((True, cs, np.dtype(p.dtype).itemsize))
            else:
                steps.append((False, None, np.dtype(p.dtype).itemsize))
        try:
            for r in range(el.count):
                srow = starts[r]
                for j, (is_list, cs, isz) in enumerate(steps):
                    if is_list:
                        c = cs.unpack_from(data, pos)[0]
                        pos += cs.size
                        srow[j] = pos
                        if c < 0:
                            raise _err(path, f"negative list length in element '{el.name}' row {r}")
                        counts[r, j] = c
                        pos += c * isz
                    else:
                        srow[j] = pos
                        pos += isz
        except struct.error:
            raise _truncated(path, el) from None
    if pos > n:
        raise _truncated(path, el)
    for j, p in enumerate(props):
        isz = np.dtype(p.dtype).itemsize
        if p.is_list:
            cnt = counts[:, j]
            nb = cnt * isz
            total = int(nb.sum())
            first = np.zeros(el.count, np.int64)
            np.cumsum(nb[:-1], out=first[1:])
            row = np.repeat(np.arange(el.count), nb)
            idx = starts[row, j] + (np.arange(total, dtype=np.int64) - first[row])
            vals = buf[idx].view(endian + p.dtype)
            out[p.name] = (vals, cnt)
        else:
            idx = starts[:, j, None] + np.arange(isz)
            out[p.name] = buf[idx.reshape(-1)].view(endian + p.dtype)
    return out, pos


def _ascii_list_length(path: Path, el: _PlyElement, value: float) -> int:
    """A list length read as text: a whole number >= 0 (nan, inf, 2.5 or -1 are damage)."""
    if not (np.isfinite(value) and value == int(value) and value >= 0):
        raise _err(path, f"bad list length {value!r} in element '{el.name}' (not a whole number >= 0)")
    return int(value)


def _read_ascii_elements(path: Path, data: bytes, offset: int, elements: list) -> dict:
    try:
        vals = np.array(data[offset:].split(), dtype=np.float64)
    except ValueError:
        raise _err(path, "the ascii PLY data contains a value that is not a number") from None
    pos = 0
    result = {}
    for el in elements:
        out = {}
        props = el.props
        if el.count == 0:
            for p in props:
                out[p.name] = (np.zeros(0), np.zeros(0, np.int64)) if p.is_list else np.zeros(0)
            result[el.name] = out
            continue
        if not any(p.is_list for p in props):
            n = el.count * len(props)
            if pos + n > vals.size:
                raise _truncated(path, el)
            block = vals[pos:pos + n].reshape(el.count, len(props))
            for i, p in enumerate(props):
                out[p.name] = block[:, i]
            pos += n
            result[el.name] = out
            continue
        # uniform rows (lengths of the first row) -> one reshape
        layout = []
        q = pos
        for p in props:
            if q >= vals.size:
                raise _truncated(path, el)
            if p.is_list:
                c = _ascii_list_length(path, el, vals[q])
                layout.append((q - pos, c))
                q += 1 + c
            else:
                layout.append((q - pos, None))
                q += 1
        rowlen = q - pos
        done = False
        if pos + rowlen * el.count <= vals.size and all(c is None or c > 0 for _, c in layout):
            block = vals[pos:pos + rowlen * el.count].reshape(el.count, rowlen)
            if all(np.all(block[:, k] == c) for k, c in layout if c is not None):
                for (k, c), p in zip(layout, props):
                    if c is None:
                        out[p.name] = block[:, k]
                    else:
                        out[p.name] = (block[:, k + 1:k + 1 + c], int(c))
                pos += rowlen * el.count
                done = True
        if not done:
            lists = {p.name: ([], []) for p in props if p.is_list}
            scal = {p.name: [] for p in props if not p.is_list}
            for r in range(el.count):
                for p in props:
                    if pos >= vals.size:
                        raise _truncated(path, el)
                    if p.is_list:
                        c = _ascii_list_length(path, el, vals[pos])
                        if pos + 1 + c > vals.size:
                            raise _truncated(path, el)
                        lists[p.name][0].append(vals[pos + 1:pos + 1 + c])
                        lists[p.name][1].append(c)
                        pos += 1 + c
                    else:
                        scal[p.name].append(vals[pos])
                        pos += 1
            for p in props:
                if p.is_list:
                    chunks, cnts = lists[p.name]
                    out[p.name] = (np.concatenate(chunks) if chunks else np.zeros(0),
                                   np.array(cnts, np.int64))
                else:
                    out[p.name] = np.array(scal[p.name])
        result[el.name] = out
    return result


def _read_ply(path: Path) -> PolygonMesh:
    data = path.read_bytes()
    fmt, elements, offset = _parse_ply_header(path, data)
    vertex_el = next((e for e in elements if e.name == "vertex"), None)
    if vertex_el is None:
        raise _err(path, "the PLY header declares no 'vertex' element")
    names = {p.name for p in vertex_el.props}
    missing = [c for c in ("x", "y", "z") if c not in names]
    if missing:
        raise _err(path, f"the PLY vertex element has no {', '.join(missing)} property")
    if vertex_el.count == 0:
        raise _err(path, "empty mesh: the file contains no vertices")
    face_el = next((e for e in elements if e.name == "face"), None)
    face_prop = None
    if face_el is not None:
        for p in face_el.props:
            if p.is_list and p.name in ("vertex_indices", "vertex_index"):
                face_prop = p
                break
        if face_prop is None and face_el.count > 0:
            raise _err(path, "the PLY face element has no 'vertex_indices' or 'vertex_index' list")
        if face_prop is not None and face_prop.dtype[0] == "f":
            raise _err(path, "PLY face indices must have an integer type")
    if fmt == "ascii":
        res = _read_ascii_elements(path, data, offset, elements)
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        buf = np.frombuffer(data, dtype=np.uint8)
        res = {}
        for el in elements:
            if el.name in res:  # duplicate element names: keep the first
                _, offset = _read_binary_element(path, data, buf, offset, el, endian)
                continue
            res[el.name], offset = _read_binary_element(path, data, buf, offset, el, endian)
            if "vertex" in res and (face_el is None or "face" in res):
                break  # nothing after the vertices and faces is needed
    v = res["vertex"]
    vertices = np.empty((vertex_el.count, 3), dtype=np.float64)
    for i, c in enumerate("xyz"):
        col = v[c]
        if isinstance(col, tuple):
            raise _err(path, f"PLY vertex property '{c}' is a list, not a number")
        if fmt == "ascii":  # text holds the declared type's value (e.g. 9 digits of a float32)
            with np.errstate(over="ignore", invalid="ignore"):  # overflow -> inf, reported below
                col = np.asarray(col).astype(next(q.dtype for q in vertex_el.props if q.name == c))
        vertices[:, i] = col
    colors = None
    if all(c in names for c in ("red", "green", "blue")):
        chans = [c for c in ("red", "green", "blue", "alpha") if c in names]
        cols = [v[c] for c in chans]
        if not any(isinstance(c, tuple) for c in cols):
            arr = np.stack([np.asarray(c, dtype=np.float64) for c in cols], axis=1)
            kinds = {np.dtype(p.dtype).kind for p in vertex_el.props if p.name in chans}
            if "f" in kinds:
                arr = np.clip(arr, 0.0, 1.0) * 255.0
            colors = np.clip(np.round(arr), 0, 255).astype(np.uint8)
    if face_prop is None or face_el.count == 0:
        return _finish(path, vertices, np.zeros(0, np.int64), None, colors)
    flat, counts = res["face"][face_prop.name]
    return _finish(path, vertices, flat, counts, colors)


# --------------------------------------------------------------------------- OBJ

def _read_obj(path: Path) -> PolygonMesh:
    text = path.read_bytes().decode("utf-8", errors="replace")
    vert_tokens: list = []
    flat: list = []
    counts: list = []
    nv = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line or line[0] not in "vf":
            continue
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            if len(parts) < 4:
                raise _err(path, f"line {lineno}: a vertex needs 3 coordinates: {line.strip()!r}")
            vert_tokens.extend(parts[1:4])
            nv += 1
        elif key == "f":
            n0 = len(flat)
            for tok in parts[1:]:
                s = tok.split("/", 1)[0]
                try:
                    i = int(s)
                except ValueError:
                    raise _err(path, f"line {lineno}: bad face index {tok!r}") from None
                if abs(i) >= 2 ** 31:  # no mesh has that many vertices (and it would not fit an int64 array)
                    raise _err(path, f"line {lineno}: face index {i} out of range")
                if i > 0:  # may refer forward; checked against the final count below
                    flat.append(i - 1)
                elif i < 0:
                    if -i > nv:
                        raise _err(path, f"line {lineno}: face index {i} out of range for {nv} "
                                         f"vertices defined before it")
                    flat.append(nv + i)
                else:
                    raise _err(path, f"line {lineno}: face index 0 is invalid (OBJ indices start at 1)")
            counts.append(len(flat) - n0)
    try:
        vertices = np.array(vert_tokens, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise _err(path, "a vertex coordinate is not a number") from None
    flat_a = np.array(flat, dtype=np.int64)
    if vertices.shape[0] and flat_a.size:
        bad = flat_a >= vertices.shape[0]
        if bad.any():  # report the index as written in the file (1-based)
            raise _err(path, f"face index {int(flat_a[np.argmax(bad)]) + 1} out of range for "
                             f"{vertices.shape[0]} vertices")
    return _finish(path, vertices, flat_a, np.array(counts, dtype=np.int64))


# --------------------------------------------------------------------------- STL

_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _merge_corners(path: Path, corners: np.ndarray) -> PolygonMesh:
    """(3T,3) triangle corners -> triangles with exactly equal corners merged, first-seen order."""
    with np.errstate(invalid="ignore"):  # a signalling NaN in the file: refused just below, no warning
        corners = np.asarray(corners, dtype=np.float64)
    if corners.shape[0] == 0:
        raise _err(path, "empty mesh: the file contains no triangles")
    _check_finite_corners(path, corners)
    # each corner a vertex of its own, then equal ones merged: the first-seen corner keeps its place
    vertices, faces, _ = merge_coincident_vertices(corners, np.arange(corners.shape[0]).reshape(-1, 3))
    faces = np.asarray(faces, np.int32).reshape(-1)
    return PolygonMesh(vertices, faces, np.full(faces.size // 3, 3, dtype=np.int32))


def merge_coincident_vertices(vertices, faces) -> tuple[np.ndarray, np.ndarray, int]:
    """(V, F) with the vertices at exactly the same position made one: the surface's own
    connectivity where a file repeats its vertices (a triangle soup, split texture seams), as STL
    files are read. -> (vertices, faces, how many vertices were merged away). Each position keeps
    its first vertex, in V's order: a mesh without repeats comes back as it is. Finite coordinates
    expected (check_mesh's)."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.shape[0] < 2:
        return V, F, 0
    o = np.lexsort((V[:, 2], V[:, 1], V[:, 0]))   # stable: the first vertex of a position leads its run
    srt = V[o]
    new = np.empty(V.shape[0], dtype=bool)
    new[0] = True
    np.any(srt[1:] != srt[:-1], axis=1, out=new[1:])  # -0.0 == 0.0 here; NaN is refused by the callers' checks
    if new.all():
        return V, F, 0
    first = o[new][np.cumsum(new) - 1]            # each sorted vertex's first vertex at its position
    canonical = np.empty(V.shape[0], dtype=np.int64)
    canonical[o] = first
    keep = canonical == np.arange(V.shape[0])
    index = np.cumsum(keep) - 1
    return V[keep], index[canonical][F].astype(np.int32), int(V.shape[0] - keep.sum())


def _check_finite_corners(path: Path, corners: np.ndarray) -> None:
    if not np.isfinite(corners).all():
        i = int(np.argmin(np.isfinite(corners).all(axis=1)))
        raise _err(path, f"non-finite coordinate in triangle {i // 3} ({', '.join(str(float(c)) for c in corners[i])})")


def _read_stl(path: Path) -> PolygonMesh:
    data = path.read_bytes()
    if len(data) >= 84:
        n = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if 84 + 50 * n == len(data):
            tris = np.frombuffer(data, _STL_DTYPE, n, 84)
            return _merge_corners(path, tris["v"].reshape(-1, 3))
    if data.lstrip()[:5].lower() == b"solid":
        return _read_stl_ascii(path, data)
    if len(data) < 84:
        raise _err(path, "truncated file: too short for a binary STL header")
    raise _err(path, f"truncated or damaged binary STL: the header declares {n} triangles "
                     f"({84 + 50 * n} bytes) but the file has {len(data)} bytes")


def _read_stl_ascii(path: Path, data: bytes) -> PolygonMesh:
    tokens = data.lower().split()
    idx = [i for i, t in enumerate(tokens) if t == b"vertex"]
    if not idx:
        raise _err(path, "empty mesh: the ascii STL contains no vertices")
    if b"endsolid" not in tokens[-2:]:
        raise _err(path, "truncated file: the ascii STL does not end with 'endsolid'")
    if len(idx) % 3:
        raise _err(path, f"the ascii STL has {len(idx)} vertices, not a multiple of 3 "
                         f"(only triangles are allowed)")
    try:
        ii = np.asarray(idx)[:, None] + np.arange(1, 4)
        corners = np.array(np.array(tokens, dtype=object)[ii.reshape(-1)].tolist(),
                           dtype=np.float64).reshape(-1, 3)
        with np.errstate(over="ignore"):  # STL coordinates are float32 (inf on overflow, caught later)
            corners = corners.astype(np.float32).astype(np.float64)
    except (ValueError, IndexError):
        raise _err(path, "a vertex coordinate in the ascii STL is not a number") from None
    return _merge_corners(path, corners)


# --------------------------------------------------------------------------- public read

def read_polygons(path: PathLike) -> PolygonMesh:
    """Read a .ply, .obj or .stl mesh keeping its polygons as stored (vertex order kept).

    Raises FileNotFoundError for a missing file and MeshFormatError (ValueError) for an
    unsupported, damaged, empty or inconsistent one.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise _err(path, f"unsupported mesh format {path.suffix or '(no suffix)'!r}; "
                         f"use one of {', '.join(SUPPORTED_SUFFIXES)}")
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    if suffix == ".ply":
        return _read_ply(path)
    if suffix == ".obj":
        return _read_obj(path)
    return _read_stl(path)


def read_mesh(path: PathLike) -> Mesh:
    """Read a .ply, .obj or .stl triangle mesh (polygons fan-triangulated, vertex order kept).

    Raises FileNotFoundError for a missing file and MeshFormatError (ValueError) for an
    unsupported, damaged, empty or inconsistent one.
    """
    poly = read_polygons(path)
    return Mesh(poly.vertices, poly.triangles(), poly.vertex_colors)


# --------------------------------------------------------------------------- write

def _prepare(vertices, vertex_colors):
    V = np.asarray(vertices, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices must have shape (n, 3), got {V.shape}")
    if not np.isfinite(V).all():
        raise ValueError("vertices contain a non-finite coordinate (NaN or inf); the file would be unreadable")
    C = None
    if vertex_colors is not None:
        C = np.asarray(vertex_colors)
        if C.ndim != 2 or C.shape[0] != V.shape[0] or C.shape[1] not in (3, 4):
            raise ValueError(f"vertex_colors must have shape ({V.shape[0]}, 3 or 4), got {C.shape}")
        if C.dtype == np.uint8:
            pass
        elif C.dtype.kind == "f":
            if not np.isfinite(C).all() or C.min() < 0.0 or C.max() > 1.0:
                raise ValueError("float vertex_colors must lie in 0..1")
            C = np.round(C * 255.0).astype(np.uint8)
        elif C.dtype.kind in "iu":
            if C.min() < 0 or C.max() > 255:
                raise ValueError("integer vertex_colors must lie in 0..255")
            C = C.astype(np.uint8)
        else:
            raise ValueError(f"vertex_colors must be uint8 or float 0..1, got dtype {C.dtype}")
    return V, C


def _check_corner_indices(corners: np.ndarray, n_vertices: int) -> np.ndarray:
    if corners.size and corners.dtype.kind not in "iu":
        if not np.all(corners == np.round(corners)):
            raise ValueError("faces must contain integer vertex indices")
    corners = corners.astype(np.int64)
    if corners.size and (corners.min() < 0 or corners.max() >= n_vertices):
        bad = corners[(corners < 0) | (corners >= n_vertices)][0]
        raise ValueError(f"face index {int(bad)} out of range for {n_vertices} vertices")
    return corners


def _target(path: PathLike, allowed) -> tuple:
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".ply")
    suffix = path.suffix.lower()
    if suffix not in allowed:
        raise ValueError(f"cannot write {path}: unsupported mesh format {path.suffix!r}; "
                         f"use one of {', '.join(allowed)}")
    return path, suffix


def write_mesh(path: PathLike, vertices, faces, *, vertex_colors=None, binary: bool = True,
               precision: str = "double") -> None:
    """Write a triangle mesh atomically; the format follows the suffix (.ply default, .obj, .stl).

    vertices (n,3), faces (m,3) integer, vertex_colors (n,3|4) uint8 or float 0..1 (PLY, OBJ).
    binary: PLY binary little-endian / STL binary (OBJ is always text).
    precision: "double" (PLY float64, text with 17 significant digits: exact round trip) or
    "float" (PLY float32, text with 9 digits). STL always stores float32.
    """
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    path, suffix = _target(path, SUPPORTED_SUFFIXES)
    V, C = _prepare(vertices, vertex_colors)
    F = np.asarray(faces)
    if F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {F.shape}")
    F = _check_corner_indices(F, V.shape[0])
    if suffix == ".stl":
        if C is not None:
            raise ValueError(f"cannot write {path}: STL cannot store vertex colours; use .ply or .obj")
        _write_stl(path, V, F, binary)
        return
    counts = np.full(F.shape[0], 3, dtype=np.int64)
    (_write_ply if suffix == ".ply" else _write_obj)(path, V, F.reshape(-1), counts, C, binary, precision)


def write_polygons(path: PathLike, vertices, corners, counts, *, vertex_colors=None,
                   binary: bool = True, precision: str = "double") -> None:
    """Write a polygon mesh atomically, polygons kept (.ply default, .obj): polygon p is
    corners[sum(counts[:p]) : sum(counts[:p+1])]. Options as in write_mesh."""
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    path, suffix = _target(path, (".ply", ".obj"))
    V, C = _prepare(vertices, vertex_colors)
    corners = _check_corner_indices(np.asarray(corners).reshape(-1), V.shape[0])
    counts = np.asarray(counts, dtype=np.int64).reshape(-1)
    if counts.size and (counts.min() < 3 or counts.max() > 255):
        raise ValueError("every polygon needs 3 to 255 corners")
    if int(counts.sum()) != corners.size:
        raise ValueError(f"the polygons' corner counts add up to {int(counts.sum())} but "
                         f"{corners.size} corner indices were given")
    (_write_ply if suffix == ".ply" else _write_obj)(path, V, corners, counts, C, binary, precision)


def _polygon_rows(corners: np.ndarray, counts: np.ndarray):
    """Yields (corner count, (P_c, c) index rows, polygon positions) per distinct count."""
    offsets = np.zeros(counts.size + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    for c in np.unique(counts):
        which = np.flatnonzero(counts == c)
        rows = corners[offsets[which][:, None] + np.arange(c)]
        yield int(c), rows, which


def _write_ply(path, V, corners, counts, C, binary, precision):
    ftype = "double" if precision == "double" else "float"
    fcode = "f8" if precision == "double" else "f4"
    fmt = "binary_little_endian" if binary else "ascii"
    lines = ["ply", f"format {fmt} 1.0", "comment written by bodymodel",
             f"element vertex {V.shape[0]}", f"property {ftype} x", f"property {ftype} y",
             f"property {ftype} z"]
    chans = ("red", "green", "blue", "alpha")
    if C is not None:
        lines += [f"property uchar {c}" for c in chans[:C.shape[1]]]
    lines += [f"element face {counts.size}", "property list uchar int vertex_indices", "end_header"]
    header = ("\n".join(lines) + "\n").encode("ascii")
    with atomic_write(path, "wb") as f:
        f.write(header)
        if binary:
            fields = [("x", "<" + fcode), ("y", "<" + fcode), ("z", "<" + fcode)]
            if C is not None:
                fields += [(c, "u1") for c in chans[:C.shape[1]]]
            varr = np.empty(V.shape[0], dtype=np.dtype(fields))
            varr["x"], varr["y"], varr["z"] = V[:, 0], V[:, 1], V[:, 2]
            if C is not None:
                for i, c in enumerate(chans[:C.shape[1]]):
                    varr[c] = C[:, i]
            f.write(varr.tobytes())
            # each polygon: one count byte, then its corners as little-endian int32
            if counts.size and np.all(counts == counts[0]):  # all triangles, all quads, ...
                c = int(counts[0])
                farr = np.empty(counts.size, dtype=np.dtype([("n", "u1"), ("i", "<i4", (c,))]))
                farr["n"] = c
                farr["i"] = corners.reshape(-1, c)
                f.write(farr.tobytes())
                return
            first = np.zeros(counts.size, dtype=np.int64)       # first corner of each polygon
            if counts.size:
                np.cumsum(counts[:-1], out=first[1:])
            starts = np.arange(counts.size, dtype=np.int64) + 4 * first   # its count byte
            out = np.empty(counts.size + 4 * corners.size, dtype=np.uint8)
            out[starts] = counts
            row = np.repeat(np.arange(counts.size), counts)
            pos = starts[row] + 1 + 4 * (np.arange(corners.size, dtype=np.int64) - first[row])
            out[pos[:, None] + np.arange(4)] = corners.astype("<i4").view(np.uint8).reshape(-1, 4)
            f.write(out.tobytes())
        else:
            num = "%.17g" if precision == "double" else "%.9g"
            if precision == "float":
                V = V.astype(np.float32).astype(np.float64)
            if V.shape[0]:
                if C is None:
                    np.savetxt(f, V, fmt=num)
                else:
                    cols = np.hstack([V, C.astype(np.float64)])
                    np.savetxt(f, cols, fmt=[num] * 3 + ["%d"] * C.shape[1])
            text = [""] * counts.size
            for c, rows, which in _polygon_rows(corners, counts):
                for i, r in zip(which, rows):
                    text[i] = f"{c} " + " ".join(map(str, r))
            if text:
                f.write(("\n".join(text) + "\n").encode("ascii"))


def _write_obj(path, V, corners, counts, C, binary, precision):
    del binary  # OBJ is always text
    num = "%.17g" if precision == "double" else "%.9g"
    if precision == "float":
        V = V.astype(np.float32).astype(np.float64)
    with atomic_write(path, "wb") as f:
        f.write(b"# written by bodymodel\n")
        if V.shape[0]:
            if C is None:
                np.savetxt(f, V, fmt="v " + " ".join([num] * 3))
            else:
                rgb = C[:, :3].astype(np.float64) / 255.0
                np.savetxt(f, np.hstack([V, rgb]), fmt="v " + " ".join([num] * 3 + ["%.6g"] * 3))
        if np.all(counts == 3):
            if counts.size:
                np.savetxt(f, corners.reshape(-1, 3) + 1, fmt="f %d %d %d")
        else:
            text = [""] * counts.size
            for c, rows, which in _polygon_rows(corners, counts):
                for i, r in zip(which, rows + 1):
                    text[i] = "f " + " ".join(map(str, r))
            f.write(("\n".join(text) + "\n").encode("ascii"))


def _write_stl(path, V, F, binary):
    tri = V[F]  # (m,3,3)
    n = unit_face_normals(V, F)
    with atomic_write(path, "wb") as f:
        if binary:
            header = b"binary STL written by bodymodel".ljust(80, b" ")
            f.write(header)
            f.write(struct.pack("<I", F.shape[0]))
            arr = np.zeros(F.shape[0], dtype=_STL_DTYPE)
            arr["normal"] = n
            arr["v"] = tri
            f.write(arr.tobytes())
        else:
            t32 = tri.astype(np.float32).astype(np.float64)
            out = ["solid bodymodel"]
            for k in range(F.shape[0]):
                out.append("  facet normal %.9g %.9g %.9g" % tuple(n[k]))
                out.append("    outer loop")
                for c in range(3):
                    out.append("      vertex %.9g %.9g %.9g" % tuple(t32[k, c]))
                out.append("    endloop")
                out.append("  endfacet")
            out.append("endsolid bodymodel")
            f.write(("\n".join(out) + "\n").encode("ascii"))
