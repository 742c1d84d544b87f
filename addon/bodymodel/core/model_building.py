"""Model building (bpy-free): the registered shapes of a `register` output -> PCA -> model file.

    stems, shapes, faces, info = load_registered(OUT)        # every shape in the template topology
    model, pca = model_from_shapes(shapes, faces, components=20, template_vertices=..., ...)
    model, b, stems = build_model(OUT, "model.npz")           # both, and the file (build-model)

Before the PCA each registration's limbs are turned back to the template's posture
(posture_free_shapes; posture="registered" keeps them as registered), so that the components hold
body shape and not the scans' arm and leg postures, which the rig's bones take. With alignment the
shapes are Procrustes-aligned first and the mean placed where the template stood; the model file
also carries the landmarks, the joint regressor of the rig and, for a cage template, the cage.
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

__all__ = ["ALIGNMENTS", "POSTURES", "load_registered", "posture_free_shapes", "model_from_shapes",
           "build_model", "coefficients_of", "nearest_vertices"]

ALIGNMENTS = ("none", "rigid", "similarity")
# "template": each registration's limbs turned back to the template's posture before the PCA;
# "registered": the shapes as registered (their arm and leg postures then go into the components).
POSTURES = ("template", "registered")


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


def posture_free_shapes(shapes: np.ndarray, faces: np.ndarray, template_vertices: np.ndarray | None,
                        template_landmarks: dict | None, posture: str = "template") -> tuple[np.ndarray, str, str]:
    """(shapes (N,k,3) a model is built from, the posture they are in ("template" when the limbs
    were turned back, else "registered"), a sentence saying what was done and why).

    posture "template" (the default): each registration's limbs turned back to the template's
    posture. The registration poses the template's limbs like each scan's (core/articulate.py), so
    the registered bodies hold their scans' postures; a PCA of them spends components on arms
    raised or knees bent, and +-3 sigma along such a component bends limbs by a linear blend (which
    folds the skin at the joints) instead of changing the body. Here each body gets its own limb
    rig (its joints placed from its landmarks, which the registration carried from the template's;
    the template's skin weights, vertex by vertex), posed like the template (LimbRig.scan_pose,
    LimbRig.pose): each limb turns about the body's own joints. Measured (bench/ACCURACY.md),
    folded faces at +-3 sigma on PC1-5: 10 re-posed subjects' model 0.072 -> 0.002 %; a man's scan
    as template 0.048 -> 0.002 %; the whole A-pose population 0.009 -> 0.000 % (gen@10 4.10 -> 3.83
    mm, specificity 12.4 -> 11.9 mm, PC1-stature |r| 0.994 -> 0.993). Turning the limbs back with
    the template's own rig instead (about the template's joints, LimbRig.unpose) left 0.052 % on the
    re-posed subjects, mostly at the feet.
    The shapes stay as registered, with the sentence saying why, when the template lacks the
    landmarks the rig needs (or its vertices are not given); "registered" keeps them as they are.
    """
    if posture not in POSTURES:
        raise ValueError(f"unknown posture {posture!r}; use one of {', '.join(POSTURES)}")
    shapes = np.asarray(shapes, np.float64)
    if posture == "registered":
        return shapes, "registered", "as registered (posture 'registered' asked)"
    if template_vertices is None or np.shape(template_vertices) != shapes.shape[1:]:
        return shapes, "registered", "as registered: no template vertices to build the limb rig on"
    from .articulate import LimbRig
    from .rig_layout import joints_from_landmarks, missing_landmarks
    from .surface_points import closest_surface_points
    landmarks = dict(template_landmarks or {})
    missing = missing_landmarks(landmarks)
    if missing:
        return shapes, "registered", ("as registered: the template lacks the landmark(s) the limb rig needs ("
                                      + ", ".join(missing) + ")")
    names = list(landmarks)
    weights = LimbRig.from_template(template_vertices, faces, landmarks).weights   # by vertex: any shape's
    anchors, _ = closest_surface_points(np.array([landmarks[n] for n in names], np.float64),
                                        np.asarray(template_vertices, np.float64), faces)
    out = np.empty_like(shapes)
    for i, v in enumerate(shapes):
        # the shape's own rig (its joints from its landmarks, the template's skin weights), posed
        # like the template: each limb turns about the body's own joint, not the template's
        own_landmarks = dict(zip(names, anchors.positions(v, faces)))
        own = LimbRig(bones=joints_from_landmarks(own_landmarks), weights=weights, vertices=v,
                      landmarks=own_landmarks)
        pose = own.scan_pose(landmarks)
        out[i] = own.pose(pose.rotations, pose.translations)
    return out, "template", ("limbs turned back to the template's posture (each body's own limb rig posed "
                             "like the template's)")


def model_from_shapes(shapes: np.ndarray, faces: np.ndarray, *, components: int, align: str = "rigid",
                      template_vertices: np.ndarray | None = None,
                      template_landmarks: dict[str, np.ndarray] | None = None,
                      metadata: dict | None = None, extras: dict | None = None,
                      posture: str = "template"):
    """PCA of registered shapes (N,k,3) in one topology → (BodyModelData, PcaResult).

    The shapes first go through posture_free_shapes (posture "template": the limbs turned back
    to the template's posture; "registered": as they are); metadata["posture"] says which was done
    and metadata["posture_note"] why.
    With alignment, they are Procrustes-aligned and the model is then rigidly placed on
    `template_vertices` (when given), so the mean stands where the template stood. Used by
    `build-model` and by the add-on's Build Model alike. The PcaResult's `training` holds the
    shapes it was fitted to (coefficients_of reads them).
    """
    if align not in ALIGNMENTS:
        raise ValueError(f"unknown alignment {align!r}; use one of {', '.join(ALIGNMENTS)}")
    if components < 1:
        raise ValueError(f"the number of components must be at least 1, got {components}")
    if shapes.shape[0] < 2:
        raise RegistrationError(f"a model needs at least 2 registered shapes, got {shapes.shape[0]}")
    if extras and "cage_face_vertices" in extras:   # a cage's vertices are not the triangle template's
        shapes, applied, posture_note = np.asarray(shapes, np.float64), "registered", "as registered: a cage model"
    else:
        shapes, applied, posture_note = posture_free_shapes(shapes, faces, template_vertices, template_landmarks,
                                                            posture)
    pca = fit_pca(shapes, min(components, shapes.shape[0] - 1), align=align)
    pca.training = shapes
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
            "posture": applied, "posture_note": posture_note,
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
            model.extras.update(population_measurement_model(model, coefficients_of(pca)).to_extras())
        except ValueError:   # the template lacks a landmark the measurements need: no measurement model
            pass
    return model, pca


def build_model(registered: str | os.PathLike, out_path: str | os.PathLike, *,
                components: int = 20, align: str = "rigid",
                posture: str = "template") -> tuple[BodyModelData, np.ndarray, list[str]]:
    """PCA of a `register` output folder → model file. Returns (model, coefficients (N,t), stems).
    posture: model_from_shapes'."""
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
                                   metadata=metadata, extras=extras, posture=posture)
    save_model(out_path, model)
    return model, coefficients_of(pca), stems


def coefficients_of(pca) -> np.ndarray:
    """Shape coefficients b (N,t) of the shapes the PCA was fitted to (model_from_shapes keeps them,
    after the posture step, as pca.training), in the PCA's own (aligned) frame."""
    if pca.training is None:
        raise ValueError("the PCA does not hold its training shapes; fit it with model_from_shapes")
    aligned = pca.alignment["aligned"] if pca.alignment is not None else pca.training
    return pca.project(np.asarray(aligned).reshape(pca.training.shape))
