"""Model-prior rounds ("bootstrapping"): a PCA of the registrations re-registers every scan.

    register (round 1: TPS + robust rays + non-rigid ICP)  ->  OUT/registered/*.ply
    round r = 2..R, for every scan i:
        model_i = PCA of the current registrations of the OTHER scans (leave-one-out, rigid
                  Procrustes), so that a scan's own registration errors are not its prior;
        fit b and a rigid pose of model_i to scan i's current registration (shape_fit.fit_shape,
        ridge on b / sigma^2), which keeps only what the population's shape space explains;
        bounded free refinement: non-rigid ICP onto the scan starting from, and regularised
        against, that model fit, with a stiff schedule (it cannot slide far from the fit);
    and the registered files are replaced by the last round's result (their .json says which round).

The scan and landmark files are the ones named in each registered/<stem>.json, so the rounds need
only the output folder of `register`; prior_rounds reads it once and works in memory. bpy-free; the heavy parts are native (rays, NICP, PCA).
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from .correspondence import RayScene
from .scan_floor import floor_free_scene
from .landmarks import match_landmarks, read_landmarks
from .mesh_io import Mesh, read_mesh
from .pca import fit_pca, generalized_procrustes
from .jobs import run_per_scan
from .model_building import load_registered
from .pipeline import Template, confidence_colors, outward_faces
from .shape_fit import fit_shape
from .registration_folder import RegistrationFolder
from .refine import (PRIOR_SMOOTHING, PRIOR_STIFFNESS, LandmarkAnchors, nicp_options, fit_surface, refine_nicp,
                     snap_to_surface, surface_fit_options)


@dataclass
class PriorOptions:
    components: int = 10                 # model components of the prior
    regularization: float = 1.0          # ridge weight on b_j^2 / sigma_j^2 (mm^2 units)
    leave_one_out: bool = True           # the prior of scan i is built without scan i
    # leave-one-out models from one Procrustes alignment and one N x N Gram matrix of all shapes
    # (exact PCA of the other N-1 aligned shapes) instead of N separate alignments + PCAs
    shared_alignment: bool = True
    # the bounded refinement from the model fit: "smooth" (surface fit, the last stages of its
    # schedule: refine.PRIOR_SMOOTHING) or "nicp" (stiffness schedule below)
    refine: str = "smooth"
    stiffness: tuple = PRIOR_STIFFNESS   # --refine nicp: the bounded refinement's schedule (refine.py: why)
    # the model in the template's posture: every registration is unposed limb by limb (articulate.py,
    # the posture from its scan's landmarks) before the PCA, the fit is made there and posed back,
    # so posture differences are not taken for shape (needs the rig's landmarks; scans without
    # them enter as they are)
    unpose: bool = True
    # a floor or wall in a scan taken out before the refinement, as in round one (core/scan_floor.py,
    # found against the prior's fit; register --floor keep: False)
    remove_floor: bool = True
    threads: int = 0

    def validate(self) -> "PriorOptions":
        if self.components < 1:
            raise ValueError(f"the prior needs at least 1 component, got {self.components}")
        if not self.regularization >= 0:
            raise ValueError(f"regularization must be >= 0, got {self.regularization}")
        if self.refine not in ("smooth", "nicp"):
            raise ValueError(f"the rounds refine with 'smooth' or 'nicp', got {self.refine!r}")
        nicp_options(stiffness=self.stiffness)
        return self


@dataclass
class _Model:
    mean: np.ndarray
    components: np.ndarray
    variances: np.ndarray

    @property
    def n_components(self) -> int:
        return int(self.variances.shape[0])


class _LeaveOneOut:
    """PCA models of all shapes but one, from one rigid Procrustes alignment of all of them and
    their Gram matrix: for the N-1 others, the centred Gram matrix's eigenvectors give the
    components exactly as a PCA of those N-1 aligned shapes (1/(N-1) variances)."""

    def __init__(self, shapes: np.ndarray, components: int):
        aligned = generalized_procrustes(shapes, "rigid")["aligned"]
        self.k = shapes.shape[1]
        self.A = np.ascontiguousarray(aligned.reshape(len(shapes), -1))
        self.G = self.A @ self.A.T
        self.t = components

    def without(self, i: int) -> _Model:
        n = len(self.A)
        idx = np.array([j for j in range(n) if j != i])
        m = len(idx)
        h = np.eye(m) - 1.0 / m
        gc = h @ self.G[np.ix_(idx, idx)] @ h
        w, v = np.linalg.eigh(gc)
        order = np.argsort(w)[::-1]
        t = min(self.t, m - 1)
        w, v = np.maximum(w[order[:t]], 1e-300), v[:, order[:t]]
        mean = self.A[idx].mean(axis=0)
        comps = ((self.A[idx] - mean).T @ v) / np.sqrt(w)
        return _Model(mean=mean.reshape(self.k, 3), components=comps.T.reshape(t, self.k, 3), variances=w / m)


@dataclass
class RoundOutcome:
    stem: str
    ok: bool
    error: str | None = None
    stats: dict = field(default_factory=dict)


def _unposed(template, scan_landmarks, shapes):
    """(shapes in the template's posture, per scan (rig, ScanPose) or None): each registration
    unposed with the posture its scan's landmarks give (articulate.py, the template's own rig).
    Without the rig's landmarks on the template nothing is unposed; a scan without them enters as
    it is."""
    try:
        rig = template.limb_rig()
    except ValueError:
        return shapes, [None] * len(shapes)
    out, poses = shapes.copy(), []
    for i, lms in enumerate(scan_landmarks):
        try:
            pose = rig.scan_pose(lms)
        except ValueError:
            poses.append(None)
            continue
        out[i] = rig.unpose(shapes[i], pose)
        poses.append((rig, pose))
    return out, poses


def prior_round_shapes(shapes, template: Template, scan_landmarks: list,
                       load_scan: Callable[[int], object], round_index: int, options: PriorOptions | None = None,
                       *, labels: list | None = None, jobs: int = 1,
                       progress: Callable[[int, int, RoundOutcome], None] | None = None,
                       cancel: threading.Event | None = None) -> list:
    """One model-prior round on arrays (the file-free core of prior_round; the add-on uses it).

    shapes (n,k,3) the current registrations (the topology of `template`, a pipeline.Template whose
    limb rig every round shares, each in its scan's frame);
    scan_landmarks[i] the landmarks of scan i; load_scan(i) -> its Mesh (called on the worker, once).
    Returns per scan: (vertices (k,3), stats, confidence (k,) in 0..1: the refinement's match weight)
    for its new registration, RoundOutcome(ok=False)
    for a failure (keep the previous registration), or None where `cancel` stopped the round
    before that scan. Every scan is refitted against the same (previous) shapes.
    """
    options = (options or PriorOptions()).validate()
    shapes = np.asarray(shapes, np.float64)
    n = len(shapes)
    labels = list(labels) if labels is not None else [f"scan {i}" for i in range(n)]
    if n < 3:
        raise ValueError(f"a model-prior round needs at least 3 registered scans, got {n}")
    if len(scan_landmarks) != n or len(labels) != n:
        raise ValueError(f"{n} shapes but {len(scan_landmarks)} landmark sets and {len(labels)} labels")
    template_lms = dict(template.landmarks)
    faces = template.mesh.faces
    names_all = list(template_lms)
    anchors_all = LandmarkAnchors.on_mesh(template.mesh.vertices, faces,
                                          np.array([template_lms[k] for k in names_all]), names_all)
    poses = [None] * n
    model_shapes = shapes
    if options.unpose:
        model_shapes, poses = _unposed(template, scan_landmarks, shapes)
    full = None if options.leave_one_out else fit_pca(model_shapes, options.components, align="rigid")
    loo = (_LeaveOneOut(model_shapes, options.components)
           if options.leave_one_out and options.shared_alignment else None)
    threads = options.threads or max(1, (os.cpu_count() or 1) // max(1, jobs))
    nicp_opts = nicp_options(stiffness=tuple(options.stiffness), threads=threads)
    smooth_opts = surface_fit_options(threads=threads, **PRIOR_SMOOTHING)

    def work(i: int):
        """(vertices, stats, label) of scan i's new registration, or its failure as a RoundOutcome."""
        t0 = time.perf_counter()
        try:
            scan, _ = outward_faces(load_scan(i))   # as round one saw it (register_scan)
            names, _, dst = match_landmarks(template_lms, scan_landmarks[i], scan_label=labels[i])
            t1 = time.perf_counter()
            if full is not None:
                pca = full
            elif loo is not None:
                pca = loo.without(i)
            else:
                pca = fit_pca(np.delete(model_shapes, i, axis=0), options.components, align="rigid")
            fit = fit_shape(pca.mean, pca.components, pca.variances, model_shapes[i],
                            regularization=options.regularization)
            start = fit.vertices if poses[i] is None else poses[i][0].repose(fit.vertices, poses[i][1])
            t2 = time.perf_counter()
            floor_report, scene = (floor_free_scene(scan.vertices, scan.faces, start, faces)
                                   if options.remove_floor else (None, None))
            if scene is None:
                scene = RayScene(scan.vertices, scan.faces)
            anchors, targets = anchors_all.subset(names), snap_to_surface(scene, dst)
            if options.refine == "smooth":
                res = fit_surface(scene, start, faces, anchors, targets, smooth_opts)
                refined = {"method": "smooth", "matched_fraction": res.matched_fraction,
                           "reverse_matched_fraction": res.reverse_matched_fraction, "steps": res.steps,
                           "seconds": res.seconds}
            else:
                res = refine_nicp(scene, start, faces, anchors, targets, nicp_opts, rest=start)
                refined = {"method": "nicp", "matched_fraction": res.matched_fraction,
                           "iterations": res.iterations, "seconds": res.seconds}
            t3 = time.perf_counter()
            stats = {"round": round_index, "prior": {"components": int(pca.n_components),
                                                     "leave_one_out": options.leave_one_out,
                                                     "fit_rms": fit.residual_rms,
                                                     "unposed": poses[i] is not None,
                                                     "b": [float(x) for x in fit.b]},
                     "refine": refined,
                     "floor": floor_report,
                     "seconds_round": {"read_s": t1 - t0, "prior_fit_s": t2 - t1, "refine_s": t3 - t2}}
            return res.vertices, stats, labels[i], np.clip(np.asarray(res.weights, np.float64), 0.0, 1.0)
        except Exception as exc:  # keep the previous registration of this scan, report, go on
            return RoundOutcome(stem=labels[i], ok=False, error=f"{labels[i]}: {type(exc).__name__}: {exc}")

    def report_progress(done: int, total: int, result) -> None:
        if progress is not None:
            progress(done, total, result if isinstance(result, RoundOutcome)
                     else RoundOutcome(stem=result[2], ok=True, stats=result[1]))

    results = run_per_scan(work, n, jobs=jobs, progress=report_progress, cancel=cancel)
    return [r if (r is None or isinstance(r, RoundOutcome)) else (r[0], r[1], r[3]) for r in results]


def prior_rounds(out_dir: str | os.PathLike, rounds, options: PriorOptions | None = None, *,
                 jobs: int = 1, progress: Callable[[int, int, int, RoundOutcome], None] | None = None,
                 cancel: threading.Event | None = None,
                 template: Template | None = None) -> dict[int, list[RoundOutcome]]:
    """Model-prior rounds (e.g. range(2, 4)) over a `register` output folder, in memory.

    The registrations, reports, landmarks and scans are read once; every round refits all scans
    against the previous round's shapes; the files are written once at the end (each registered
    PLY with its confidence colours, each report with the last round it took part in). A scan a
    round fails on keeps its previous registration. progress(round, done, total, outcome).
    template: the Template the run registered with (register_directory's summary.template), so
    its limb rig is not built again; None = the one in OUT/template.ply.
    Returns {round: [RoundOutcome per scan]}.
    """
    options = (options or PriorOptions()).validate()
    rounds = [int(r) for r in rounds]
    run = RegistrationFolder.containing(out_dir)
    stems, shapes, faces, info = load_registered(out_dir)
    n = len(stems)
    if n < 3:
        raise ValueError(f"a model-prior round needs at least 3 registered scans, {run.registered_dir} has {n}")
    reports = [run.read_report(s) for s in stems]
    missing = [run.report(s) for s, rep in zip(stems, reports) if rep is None]
    if missing:
        raise ValueError(f"{missing[0]} is missing: model-prior rounds need the per-scan reports of 'register'")
    template_lms = info.get("template_landmarks") or {}
    template_v = info.get("template_vertices")
    if template_v is None or not template_lms:
        raise ValueError(f"{run.root} lacks {run.template_mesh.name} / {run.template_landmarks.name} "
                         "written by 'register'")
    if template is None:
        template = Template(mesh=Mesh(vertices=template_v, faces=faces), landmarks=template_lms,
                            source=str(run.template_mesh))
    elif template.vertex_count != len(template_v) or not np.array_equal(template.mesh.faces, faces):
        raise ValueError(f"the template given is not the one in {run.template_mesh} "
                         f"({template.vertex_count} against {len(template_v)} vertices)")
    scan_lms = [read_landmarks(rep["landmarks"]) for rep in reports]
    scans: dict[int, object] = {}
    scans_lock = threading.Lock()

    def load_scan(i: int):
        """Each scan file is read once for all rounds (on the worker that first needs it)."""
        with scans_lock:
            mesh = scans.get(i)
        if mesh is None:
            mesh = read_mesh(reports[i]["scan"])
            with scans_lock:
                scans[i] = mesh
        return mesh

    shapes = shapes.copy()
    latest: dict[int, tuple] = {}            # scan -> (stats, confidence) of its last new registration
    outcomes: dict[int, list[RoundOutcome]] = {}
    for r in rounds:
        if cancel is not None and cancel.is_set():
            break
        step = None if progress is None else (lambda done, total, o, r=r: progress(r, done, total, o))
        results = prior_round_shapes(shapes, template, scan_lms, load_scan, r, options,
                                     labels=[rep["scan"] for rep in reports], jobs=jobs, progress=step,
                                     cancel=cancel)
        outcomes[r] = []
        for i, res in enumerate(results):   # applied only after every scan used the same (previous) shapes
            if res is None:
                continue
            if isinstance(res, RoundOutcome):
                outcomes[r].append(RoundOutcome(stem=stems[i], ok=False, error=res.error))
                continue
            vertices, stats, confidence = res
            shapes[i] = vertices
            latest[i] = (stats, confidence)
            outcomes[r].append(RoundOutcome(stem=stems[i], ok=True, stats=stats))
    prior_options = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(options).items()}
    for i, (stats, confidence) in latest.items():
        report = dict(reports[i])
        report.update(stats)
        report["prior_options"] = prior_options
        run.rewrite_registered(stems[i], shapes[i], faces, confidence_colors(confidence), report)
    return outcomes


def prior_round(out_dir: str | os.PathLike, round_index: int, options: PriorOptions | None = None, *,
                jobs: int = 1, progress: Callable[[int, int, RoundOutcome], None] | None = None,
                cancel: threading.Event | None = None) -> list[RoundOutcome]:
    """One model-prior round over a `register` output folder (replaces its registered shapes)."""
    step = None if progress is None else (lambda r, done, total, o: progress(done, total, o))
    return prior_rounds(out_dir, [round_index], options, jobs=jobs, progress=step,
                        cancel=cancel).get(round_index, [])
