"""The statistical body model file: a NumPy .npz archive, no pickle, FORMAT_VERSION = 1.

    save_model("body_model.npz", model)        # atomic
    model = load_model("body_model.npz")       # validated BodyModelData

Archive members (all plain arrays; read with np.load(allow_pickle=False)):
    format_version       () int64                 FORMAT_VERSION
    mean                 (k,3) float64            mean shape
    components           (t,k,3) float64          principal components (orthonormal when flattened)
    variances            (t,) float64 >= 0        PCA variances (1/N normalisation)
    explained_ratio      (t,) float64             variance / total variance
    faces                (m,3) int32              template triangles, indices < k
    landmark_names       (n,) unicode             template landmark names
    template_landmarks   (n,3) float64            their positions on the template
    metadata_json        () unicode               JSON object (units, subjects, options, ...)
    extra.<name>         any non-object array     optional extras, e.g. extra.joint_regressor
Extras build-model writes (a file without them still loads; readers fall back, see each module):
    extra.landmark_vertices      (n,) int        the template's vertex nearest each landmark
    extra.measurement_names      (m,) unicode    core/measurements.py: the joint Gaussian of the
    extra.measurement_mean       (m,)            population's measurements and coefficients b
    extra.measurement_cov        (m,m)           (b: mean 0, covariance diag(variances));
    extra.measurement_cross_cov  (m,t)           Cov(measurements, b); range = population min/max;
    extra.measurement_range      (2,m)           density = kg/m³ of the weight. Without them,
    extra.measurement_density    ()              measurement_model() linearises the model's prior.
numpy + stdlib only.
"""
from __future__ import annotations

import json
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Union

import numpy as np

from .mesh_io import atomic_write

__all__ = ["BodyModelData", "ModelFileError", "FORMAT_VERSION", "save_model", "load_model"]

PathLike = Union[str, "os.PathLike[str]"]
FORMAT_VERSION = 1
_EXTRA_PREFIX = "extra."
_EXTRA_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_REQUIRED = ("format_version", "mean", "components", "variances", "explained_ratio", "faces",
             "landmark_names", "template_landmarks", "metadata_json")


class ModelFileError(ValueError):
    """A model file (or model) that cannot be read or written; the message names the file."""


@dataclass
class BodyModelData:
    """A statistical body model (see the module docstring for shapes)."""

    mean: np.ndarray
    components: np.ndarray
    variances: np.ndarray
    explained_ratio: np.ndarray
    faces: np.ndarray
    landmark_names: List[str]
    template_landmarks: np.ndarray
    metadata: Dict[str, Any] = field(default_factory=dict)
    extras: Dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_components(self) -> int:
        return int(np.shape(self.components)[0])

    @property
    def n_vertices(self) -> int:
        return int(np.shape(self.mean)[0])

    def reconstruct(self, coefficients) -> np.ndarray:
        """mean + sum_i b_i * components_i -> (k,3); `coefficients` (<= t,) (missing = 0)."""
        b = np.asarray(coefficients, dtype=np.float64).reshape(-1)
        if b.size > self.n_components:
            raise ValueError(f"got {b.size} coefficients for a model with {self.n_components} components")
        return self.mean + np.tensordot(b, np.asarray(self.components)[: b.size], axes=1)


def _validated(model: BodyModelData, where: str) -> BodyModelData:
    """Check shapes/values and return a copy with canonical dtypes; raise ModelFileError."""

    def fail(msg: str) -> ModelFileError:
        return ModelFileError(f"{where}: {msg}")

    def floats(name, value, ndim):
        try:
            a = np.ascontiguousarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise fail(f"{name} is not a numeric array") from None
        if a.ndim != ndim:
            raise fail(f"{name} must have {ndim} dimensions, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise fail(f"{name} contains a non-finite value (NaN or inf)")
        return a

    mean = floats("mean", model.mean, 2)
    if mean.shape[1] != 3 or mean.shape[0] == 0:
        raise fail(f"mean must have shape (k, 3) with k > 0, got {mean.shape}")
    k = mean.shape[0]
    comps = floats("components", model.components, 3)
    if comps.shape[1:] != (k, 3):
        raise fail(f"components has shape {comps.shape} but the mean has {k} vertices; "
                   f"expected (t, {k}, 3)")
    t = comps.shape[0]
    var = floats("variances", model.variances, 1)
    if var.shape[0] != t:
        raise fail(f"variances has length {var.shape[0]} but there are {t} components")
    if (var < 0).any():
        raise fail(f"variances must be >= 0; variance {int(np.argmax(var < 0))} is {float(var.min())}")
    ratio = floats("explained_ratio", model.explained_ratio, 1)
    if ratio.shape[0] != t:
        raise fail(f"explained_ratio has length {ratio.shape[0]} but there are {t} components")
    faces = np.asarray(model.faces)
    if faces.size == 0:
        faces = faces.reshape(0, 3)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise fail(f"faces must have shape (m, 3), got {faces.shape}")
    if faces.size and faces.dtype.kind not in "iu":
        raise fail(f"faces must be integer vertex indices, got dtype {faces.dtype}")
    if faces.size and (faces.min() < 0 or faces.max() >= k):
        bad = faces[(faces < 0) | (faces >= k)].reshape(-1)[0]
        raise fail(f"face index {int(bad)} out of range for {k} vertices")
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    names = [str(n) if isinstance(n, np.str_) else n for n in list(model.landmark_names)]
    seen = set()
    for n in names:
        if not isinstance(n, str) or not n.strip():
            raise fail(f"landmark name {n!r} is not a non-empty string")
        if n in seen:
            raise fail(f"landmark name {n!r} appears more than once")
        seen.add(n)
    tl = np.asarray(model.template_landmarks, dtype=np.float64)
    if tl.size == 0:
        tl = tl.reshape(0, 3)
    tl = floats("template_landmarks", tl, 2)
    if tl.shape != (len(names), 3):
        raise fail(f"template_landmarks has shape {tl.shape} but there are {len(names)} "
                   f"landmark names; expected ({len(names)}, 3)")
    if not isinstance(model.metadata, dict):
        raise fail(f"metadata must be a dict, got {type(model.metadata).__name__}")
    extras = {}
    for name, value in dict(model.extras).items():
        if not isinstance(name, str) or not _EXTRA_NAME.match(name):
            raise fail(f"extra array name {name!r} must use letters, digits, '_', '.' or '-'")
        a = np.asarray(value)
        if a.dtype.kind == "O":
            raise fail(f"extra array {name!r} has dtype object, which cannot be stored without pickle")
        extras[name] = a
    return BodyModelData(mean, comps, var, ratio, faces, names, tl, dict(model.metadata), extras)


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def save_model(path: PathLike, model: BodyModelData) -> None:
    """Validate `model` and write it atomically as an uncompressed .npz (no pickle)."""
    path = Path(path)
    m = _validated(model, f"cannot save model to {path}")
    try:
        meta = json.dumps(m.metadata, default=_json_default, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"cannot save model to {path}: metadata is not JSON serialisable ({exc})") from None
    arrays = {
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "mean": m.mean,
        "components": m.components,
        "variances": m.variances,
        "explained_ratio": m.explained_ratio,
        "faces": m.faces,
        "landmark_names": np.array(m.landmark_names, dtype=np.str_).reshape(-1),
        "template_landmarks": m.template_landmarks,
        "metadata_json": np.array(meta, dtype=np.str_),
    }
    for name, a in m.extras.items():
        arrays[_EXTRA_PREFIX + name] = a
    with atomic_write(path, "wb") as f:
        np.savez(f, **arrays)


def load_model(path: PathLike) -> BodyModelData:
    """Read and validate a model file written by save_model; raises ModelFileError naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    if not zipfile.is_zipfile(path):
        raise ModelFileError(f"{path}: not a bodymodel model file, or truncated "
                             f"(not a complete .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ModelFileError(f"{path}: not a bodymodel model file (a single .npy array, not an .npz archive)")
            keys = set(z.files)
            missing = [k for k in _REQUIRED if k not in keys]
            if missing:
                raise ModelFileError(f"{path}: not a bodymodel model file or damaged: "
                                     f"it lacks {', '.join(missing)}")
            arrays = {k: z[k] for k in z.files}
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise ModelFileError(f"{path}: not a bodymodel model file or damaged "
                             f"(not a readable .npz archive: {exc})") from None
    except ValueError as exc:  # includes "Object arrays cannot be loaded when allow_pickle=False"
        raise ModelFileError(f"{path}: cannot be read safely ({exc})") from None
    fv = arrays["format_version"]
    if fv.shape != () or fv.dtype.kind not in "iu":
        raise ModelFileError(f"{path}: format_version must be an integer scalar")
    version = int(fv)
    if version > FORMAT_VERSION:
        raise ModelFileError(f"{path}: written in model format version {version}; this bodymodel "
                             f"reads version {FORMAT_VERSION} — update bodymodel")
    if version < 1:
        raise ModelFileError(f"{path}: invalid model format version {version}")
    names = arrays["landmark_names"]
    if names.dtype.kind != "U" or names.ndim != 1:
        raise ModelFileError(f"{path}: landmark_names must be a 1-D unicode array")
    mj = arrays["metadata_json"]
    if mj.dtype.kind != "U" or mj.shape != ():
        raise ModelFileError(f"{path}: metadata_json must be a unicode scalar")
    try:
        metadata = json.loads(str(mj))
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: metadata_json is not valid JSON ({exc.msg})") from None
    if not isinstance(metadata, dict):
        raise ModelFileError(f"{path}: metadata_json must hold a JSON object")
    extras = {k[len(_EXTRA_PREFIX):]: v for k, v in arrays.items() if k.startswith(_EXTRA_PREFIX)}
    model = BodyModelData(
        mean=arrays["mean"], components=arrays["components"], variances=arrays["variances"],
        explained_ratio=arrays["explained_ratio"], faces=arrays["faces"],
        landmark_names=[str(n) for n in names], template_landmarks=arrays["template_landmarks"],
        metadata=metadata, extras=extras)
    return _validated(model, str(path))
