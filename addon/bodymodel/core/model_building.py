"""Model building (bpy-free): the registered shapes of a `register` output -> PCA -> model file.

    stems, shapes, faces, info = load_registered(OUT)        # every shape in the template topology
    model, pca = model_from_shapes(shapes, faces, components=20, template_vertices=..., ...)
    model, b, stems = build_model(OUT, "model.npz")           # both, and the file (build-model)

With alignment the shapes are Procrustes-aligned first and the mean placed where the template
stood; the model file also carries the landmarks, the joint regressor of the rig and, for a
cage template, the cage.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .mesh_io import read_mesh
from .model_file import FORMAT_VERSION, BodyModelData, save_model
from .pca import fit_pca, rigid_transform
from .pipeline import RegistrationError
from .registration_folder import RegistrationFolder
from .subdivision import Cage

__all__ = ["ALIGNMENTS", "load_registered", "model_from_shapes", "build_model", "coefficients_of",
           "nearest_vertices"]

ALIGNMENTS = ("none", "rigid", "similarity")


def load_registered(registered: str | os.PathLike) -> tuple[list[str], np.ndarray, np.ndarray, dict]:
    """Reads every registered shape of a `register` output (OUT or OUT/registered); all must share
    the template topology.

    Returns (stems, shapes (N,k,3), faces (m,3), info) where info has the template landmarks
    and the registration options read from the per-scan reports.
    """
    root = Path(registered)
    run = RegistrationFolder.containing(root)
    if not run.registered_dir.is_dir():
        raise RegistrationError(f"registered folder {root} does not exist")
    paths = run.registered_shapes()
    if not paths:
        raise RegistrationError(f"{run.registered_dir} holds no registered .ply shapes; run 'register' first")
    template = run.read_template_polygons()      # read once: vertices, triangles, and the cage
    reference_faces = template.triangles() if template is not None else None
    shapes, stems = [], []
    for p in paths:
        mesh = read_mesh(p)
        if reference_faces is None:
            reference_faces = mesh.faces
        if mesh.faces.shape != reference_faces.shape or not np.array_equal(mesh.faces, reference_faces):
            raise RegistrationError(
                f"{p} does not have the template's faces ({reference_faces.shape[0]} triangles); "
                "every registered shape must come from the same template")
        if shapes and mesh.vertices.shape != shapes[0].shape:
            raise RegistrationError(f"{p} has {mesh.vertices.shape[0]} vertices, the others "
                                    f"{shapes[0].shape[0]}")
        shapes.append(mesh.vertices)
        stems.append(p.stem)
    info: dict = {"template_landmarks": run.read_template_landmarks(),
                  "options": (run.read_report(stems[0]) or {}).get("options", {})}
    if template is not None:
        info["template_vertices"] = template.vertices
        subdivision = run.read_subdivision()
        if subdivision is not None:
            info["subdivision"] = subdivision
            info["cage"] = Cage(template.vertices, template.corners, template.counts)
    return stems, np.stack(shapes), np.ascontiguousarray(reference_faces, dtype=np.int32), info


def nearest_vertices(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Index of the nearest vertex to each point (brute force; a few dozen points)."""
    d = ((vertices[None, :, :] - points[:, None, :]) ** 2).sum(axis=2)
    return np.argmin(d, axis=1).astype(np.int32)


def model_from_shapes(shapes: np.ndarray, faces: np.ndarray, *, components: int, align: str = "rigid",
                      template_vertices: np.ndarray | None = None,
                      template_landmarks: dict[str, np.ndarray] | None = None,
                      metadata: dict | None = None, extras: dict | None = None):
    """PCA of registered shapes (N,k,3) in one topology → (BodyModelData, PcaResult).

    With alignment, the shapes are Procrustes-aligned first and the model is then rigidly placed
    on `template_vertices` (when given), so the mean stands where the template stood. Used by
    `build-model` and by the add-on's Build Model alike.
    """
    if align not in ALIGNMENTS:
        raise ValueError(f"unknown alignment {align!r}; use one of {', '.join(ALIGNMENTS)}")
    if components < 1:
        raise ValueError(f"the number of components must be at least 1, got {components}")
    if shapes.shape[0] < 2:
        raise RegistrationError(f"a model needs at least 2 registered shapes, got {shapes.shape[0]}")
    pca = fit_pca(shapes, min(components, shapes.shape[0] - 1), align=align)
    mean, comps = pca.mean, pca.components
    if align != "none" and template_vertices is not None:
        r, t, _ = rigid_transform(mean, template_vertices)
        mean = mean @ r.T + t
        comps = comps @ r.T
    template_landmarks = template_landmarks or {}
    names = list(template_landmarks.keys())
    template_lms = (np.array([template_landmarks[n] for n in names], dtype=np.float64)
                    if names else np.zeros((0, 3)))
    extras = dict(extras or {})
    if names:
        base = template_vertices if template_vertices is not None else mean
        extras["landmark_vertices"] = nearest_vertices(base, template_lms)
    meta = {"format_version": FORMAT_VERSION, "alignment": align, "variance_normalisation": "1/N",
            "n_scans": int(shapes.shape[0]), "total_variance": float(pca.total_variance),
            **(metadata or {})}
    model = BodyModelData(
        mean=np.ascontiguousarray(mean), components=np.ascontiguousarray(comps),
        variances=np.asarray(pca.variances, dtype=np.float64),
        explained_ratio=np.asarray(pca.explained_ratio, dtype=np.float64),
        faces=np.ascontiguousarray(faces, dtype=np.int32), landmark_names=names,
        template_landmarks=template_lms, metadata=meta, extras=extras)
    if "cage_face_vertices" not in extras:
        # the joint regressor of the landmark-placed humanoid rig: J(b) = J_mean + Q b
        from .joints import regressor_from_landmark_rig
        try:
            reg = regressor_from_landmark_rig(model)
        except ValueError:
            reg = None
        if reg is not None:
            model.extras.update(reg.to_extras())
        # measurements -> shape: the population's joint Gaussian of measurements and b (core/measurements.py)
        from .measurements import population_measurement_model
        try:
            model.extras.update(population_measurement_model(model, coefficients_of(pca, shapes)).to_extras())
        except ValueError:   # the template lacks a landmark the measurements need: no measurement model
            pass
    return model, pca


def build_model(registered: str | os.PathLike, out_path: str | os.PathLike, *,
                components: int = 20, align: str = "rigid") -> tuple[BodyModelData, np.ndarray, list[str]]:
    """PCA of a `register` output folder → model file. Returns (model, coefficients (N,t), stems)."""
    stems, shapes, faces, info = load_registered(registered)
    opts = info.get("options", {})
    metadata = {"kernel": opts.get("kernel"), "mode": opts.get("mode"), "scans": stems,
                "created_by": "bodymodel build-model"}
    extras = {}
    if "subdivision" in info:  # a cage model: shape keys live on the cage, shown through Subsurf at level L
        metadata["subdivision"] = info["subdivision"]
        extras["subdivision_level"] = np.array(int(info["subdivision"]["level"]), dtype=np.int64)
        extras["cage_face_vertices"] = info["cage"].face_vertices
        extras["cage_face_counts"] = info["cage"].face_counts
    model, pca = model_from_shapes(shapes, faces, components=components, align=align,
                                   template_vertices=info.get("template_vertices"),
                                   template_landmarks=info["template_landmarks"],
                                   metadata=metadata, extras=extras)
    save_model(out_path, model)
    return model, coefficients_of(pca, shapes), stems


def coefficients_of(pca, shapes: np.ndarray) -> np.ndarray:
    """Shape coefficients b (N,t) of the training shapes, in the PCA's own (aligned) frame."""
    aligned = pca.alignment["aligned"] if pca.alignment is not None else shapes
    return pca.project(np.asarray(aligned).reshape(shapes.shape))
