"""Registration, end to end, on arrays and files (bpy-free): the template onto every scan.

    template mesh + landmarks --TPS--> warped template --normal rays--> registered scan
    (+ the limb pre-alignment and the smooth surface fit or NICP by default: RegistrationOptions)

Model building from the registered shapes is core/model_building.py; the per-scan thread pool
is core/jobs.py; the output folder's layout is core/registration_folder.py.

Every registered shape has exactly the template's vertex count, order and faces, and lies in
the scan's frame and units. The heavy lifting is native (bodymodel.core.tps / correspondence /
pca); this module only orchestrates and times (every file is written atomically).
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .correspondence import STATUS_HIT, CorrespondenceResult, RayScene, correspond
from .landmarks import LandmarkError, find_landmark_file, match_landmarks, read_landmark_units, read_landmarks
from .mesh_io import Mesh, MeshFormatError, read_mesh
from .registration_folder import RegistrationFolder
from .subdivision import SubdivisionTemplate, read_cage, register_cage
from .jobs import run_per_scan
from .tps import ThinPlateSpline
from . import registration_qa, validate

MESH_SUFFIXES = (".ply", ".obj", ".stl")
KERNELS = ("r2logr2", "r")
MODES = ("paper", "robust")
REFINEMENTS = ("auto", "none", "smooth", "nicp")
PREALIGNMENTS = ("auto", "none", "limbs")
FLOOR_CHOICES = ("auto", "remove", "keep")
# A scan used as template is prepared (holes closed, largest piece, decimated to this many
# vertices, landmarks re-snapped: core/template_prep.py) unless the user asks for it as it is.
DEFAULT_TEMPLATE_VERTICES = 12500


class RegistrationError(ValueError):
    """A scan (or the template) cannot be registered; the message names the file and the problem."""


@dataclass
class RegistrationOptions:
    """How every scan is registered. "auto" fields are decided by resolve(template), the one place
    where the defaults are made (the CLI, the add-on and the benchmarks all go through it)."""
    kernel: str = "r2logr2"          # the paper's TPS kernel; "r" is the 3D biharmonic one
    mode: str = "robust"             # "paper": plain normal rays; "robust": bounded, checked, filled
    smoothing: float = 0.0           # TPS lambda (K + lambda I); > 0 tolerates landmark noise
    max_distance: float = 0.0        # robust mode hit bound, scan units; 0 = 1% of the bbox diagonal
    max_normal_angle_deg: float = 60.0
    normal_weighting: str = "mean"   # the paper's vertex normal: mean of adjacent face normals
    threads: int = 0                 # native threads per scan; 0 = all cores
    # after the rays: "smooth" = the smooth surface fit (thin-plate displacement, matches both ways,
    # landmarks annealed: native surface_fit.hpp); "nicp" = optimal-step non-rigid ICP; "none" =
    # the rays' correspondence (the paper's chain); "auto" = smooth in robust mode on a triangle
    # template, none in paper mode and for a subdivision cage (which has its own cage fit)
    refine: str = "auto"
    nicp_stiffness: tuple = ()       # the NICP's stiffness schedule; () = refine.DEFAULT_STIFFNESS
    # before the TPS: "limbs" = pose the template like the scan, limb by limb, from the landmarks
    # (core/articulate.py); "none" = the plain TPS (the paper's chain); "auto" = limbs in robust
    # mode on a triangle template, none in paper mode and for a subdivision cage
    prealign: str = "auto"
    # after the TPS: "remove" = a flat surface the person stands on or leans against (a floor, a
    # platform, a wall: large, far from the body beyond it, touching it) is taken out of the scan
    # before the matching (core/scan_floor.py); "keep" = the scan as it is; "auto" = remove in
    # robust mode, keep in paper mode
    floor: str = "auto"
    # model-prior rounds that follow this registration (register --rounds N): with rounds, round
    # one's NICP takes the shorter schedule refine.ROUND_ONE_STIFFNESS (refine.py says why)
    rounds: int = 1

    def validate(self) -> "RegistrationOptions":
        if self.kernel not in KERNELS:
            raise ValueError(f"unknown TPS kernel {self.kernel!r}; use one of {', '.join(KERNELS)}")
        if self.mode not in MODES:
            raise ValueError(f"unknown correspondence mode {self.mode!r}; use one of {', '.join(MODES)}")
        if not (self.smoothing >= 0.0 and np.isfinite(self.smoothing)):
            raise ValueError(f"TPS smoothing must be a finite number >= 0, got {self.smoothing}")
        if not (self.max_distance >= 0.0):
            raise ValueError(f"max distance must be >= 0 (0 = automatic), got {self.max_distance}")
        if self.prealign not in PREALIGNMENTS:
            raise ValueError(f"unknown pre-alignment {self.prealign!r}; use one of {', '.join(PREALIGNMENTS)}")
        if self.prealign == "limbs" and self.mode == "paper":
            raise ValueError("--prealign limbs goes beyond the paper's chain; use it with --mode robust")
        if self.floor not in FLOOR_CHOICES:
            raise ValueError(f"unknown floor choice {self.floor!r}; use one of {', '.join(FLOOR_CHOICES)}")
        if self.floor == "remove" and self.mode == "paper":
            raise ValueError("--floor remove goes beyond the paper's chain; use it with --mode robust")
        if self.refine not in REFINEMENTS:
            raise ValueError(f"unknown refinement {self.refine!r}; use one of {', '.join(REFINEMENTS)}")
        if self.nicp_stiffness:
            from .refine import nicp_options
            self.nicp_stiffness = tuple(nicp_options(stiffness=self.nicp_stiffness).stiffness)
        if self.refine not in ("auto", "none") and self.mode == "paper":
            raise ValueError(f"--refine {self.refine} goes beyond the paper's chain; use it with --mode robust "
                             "(--mode paper reproduces the paper exactly, without refinement)")
        return self

    def resolve(self, template: "Template | None" = None, *,
                robust_steps_in_paper: str = "refuse") -> "RegistrationOptions":
        """A copy with every "auto" decided for this template, checked; an option that cannot work
        with it is refused with a sentence instead of being ignored.

        robust_steps_in_paper: what a refinement or limb pre-alignment asked with mode "paper"
        gets: "refuse" (the command line, where the user typed both) or "drop" (the add-on's
        panel, where they are the robust mode's settings, greyed out in paper mode): paper mode
        runs the paper's chain, without them."""
        from dataclasses import replace
        if robust_steps_in_paper not in ("refuse", "drop"):
            raise ValueError(f"robust_steps_in_paper is 'refuse' or 'drop', got {robust_steps_in_paper!r}")
        o = replace(self)
        if o.mode == "paper" and robust_steps_in_paper == "drop":
            o.refine, o.prealign, o.floor = "none", "none", "keep"
        o.validate()
        if o.floor == "auto":
            o.floor = "remove" if o.mode == "robust" else "keep"
        cage = template is not None and template.subdivision is not None
        if o.refine == "auto":
            o.refine = "smooth" if o.mode == "robust" and not cage else "none"
        if o.prealign == "auto":
            o.prealign = "limbs" if o.mode == "robust" and not cage else "none"
        if cage and o.refine != "none":
            raise ValueError(f"--refine {o.refine} works on a triangle template; a --template-subdiv cage is "
                             "fitted by its own cage solve (leave --refine out)")
        if cage and o.prealign == "limbs":
            raise ValueError("--prealign limbs poses a triangle template; a --template-subdiv cage is not "
                             "pre-aligned (leave --prealign out)")
        if o.nicp_stiffness and o.refine != "nicp":
            raise ValueError("--nicp-stiffness sets the schedule of --refine nicp; add --refine nicp or leave it out")
        if o.refine == "nicp" and not o.nicp_stiffness:
            from .refine import DEFAULT_STIFFNESS, ROUND_ONE_STIFFNESS
            o.nicp_stiffness = ROUND_ONE_STIFFNESS if o.rounds > 1 else DEFAULT_STIFFNESS
        return o


@dataclass
class Template:
    mesh: Mesh
    landmarks: dict[str, np.ndarray]
    source: str = "template"
    # A Catmull-Clark cage template (--template-subdiv L): mesh holds the cage (polygons
    # fan-triangulated), registered shapes are cages, the correspondence runs on the refined surface.
    subdivision: SubdivisionTemplate | None = None
    preparation: dict | None = None   # prepare_template()'s report when the mesh was changed
    # the limb pre-alignment's rig (core/articulate.py), built on first use by limb_rig() and
    # dropped with the template; a template the rig cannot be placed on keeps the reason instead
    _rig: object = field(default=None, init=False, repr=False, compare=False)
    _rig_lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False, compare=False)

    def __getstate__(self):
        """Pickled (to the add-on's worker process) without its lock and its rig, which is built
        again there on first use."""
        state = dict(self.__dict__)
        state.pop("_rig_lock", None)
        state["_rig"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._rig_lock = threading.Lock()

    @property
    def vertex_count(self) -> int:
        return int(self.mesh.vertices.shape[0])

    def limb_rig(self):
        """This template's LimbRig (skeleton from its landmarks + skin weights), built once: every
        scan of a run and every model-prior round shares it (scans registered on threads wait for
        the one build). Raises ValueError naming the landmarks the rig needs when the template
        lacks them."""
        from .articulate import LimbRig
        with self._rig_lock:
            if self._rig is None:
                try:
                    self._rig = LimbRig.from_template(self.mesh.vertices, self.mesh.faces, self.landmarks)
                except ValueError as exc:
                    self._rig = str(exc)
        if isinstance(self._rig, str):
            raise ValueError(self._rig)
        return self._rig


@dataclass
class RegistrationResult:
    vertices: np.ndarray                  # (k,3) the template's topology on the scan
    correspondence: CorrespondenceResult
    landmark_names: list[str]
    stats: dict
    timings: dict


def load_template(mesh_path: str | os.PathLike, landmarks_path: str | os.PathLike | None = None, *,
                  subdiv_level: int = 0, cage_mu: float = 1e-2, prepare: bool | None = None,
                  target_vertices: int | None = None, ignore_landmarks=(), mode: str = "robust") -> Template:
    """Reads a template mesh and its landmarks (beside it unless given).

    subdiv_level 1-3: the mesh is a polygon cage (quads kept), refined by Catmull-Clark to that
    level for the correspondence; its operators and the cage fit (smoothness cage_mu) are built
    here, once.
    prepare: None (default) = True for a triangle template in robust mode (prepare_template()
    makes it fit for a model; a clean template comes out as it went in), unless the preparation
    would lose landmarks (preparation_problem: a template in pieces; then it is used as it is, and
    its preparation is {"not_prepared": why}), False for a cage and in mode "paper" (the paper's
    chain takes one scan as the template as it is); True = prepared or an error; False = as it is.
    ignore_landmarks: names left out of the template's set, so no scan's landmark of that name
    is used (a landmark a scanner or a population places inconsistently)."""
    if mode not in MODES:
        raise ValueError(f"unknown correspondence mode {mode!r}; use one of {', '.join(MODES)}")
    if prepare is None and mode == "paper":
        prepare = False
    mesh_path = Path(mesh_path)
    subdivision = None
    if subdiv_level:
        cage = read_cage(mesh_path)
        subdivision = SubdivisionTemplate(cage, subdiv_level, mu=cage_mu)
        mesh = Mesh(cage.vertices, cage.triangles())
    else:
        mesh = read_mesh(mesh_path)
    if landmarks_path is None:
        landmarks_path = find_landmark_file(mesh_path)
        if landmarks_path is None:
            raise LandmarkError(
                f"template {mesh_path}: no landmark file beside it ({mesh_path.stem}.landmarks.json "
                "or .pp); pass --template-landmarks")
    landmarks = read_landmarks(landmarks_path)
    unknown = [n for n in ignore_landmarks if n not in landmarks]
    if unknown:
        raise LandmarkError(f"template landmarks {landmarks_path}: no landmark named {', '.join(unknown)} to "
                            f"ignore; the template has {', '.join(landmarks)}")
    landmarks = {n: p for n, p in landmarks.items() if n not in set(ignore_landmarks)}
    # a cage is a coarse stand-in for the body: its landmarks are the TPS's control points and
    # need not lie on it (the bundled cage's hand landmarks are 7-21 cm off its subdivided surface)
    facts = check_template(mesh, landmarks, mesh_label=f"template {mesh_path}",
                           landmarks_label=f"template landmarks {landmarks_path}",
                           units=read_landmark_units(landmarks_path), on_surface=subdivision is None)
    if len(landmarks) < 5:
        raise LandmarkError(f"template landmarks {landmarks_path}: {len(landmarks)} landmarks; "
                            "the TPS needs at least 5 (the standard set has 25)")
    template = Template(mesh=mesh, landmarks=landmarks, source=str(mesh_path), subdivision=subdivision)
    if subdivision is not None:
        if prepare or target_vertices is not None:
            raise ValueError("--prepare-template / --template-vertices prepare a triangle template; a "
                             "--template-subdiv cage is used as it is: give one or the other")
        return template
    if prepare is None or prepare:
        prepared, problem = prepared_or_kept(template, facts.height, target_vertices=target_vertices)
        if problem is None:
            return prepared
        if prepare:   # asked for by name: it cannot be done
            raise LandmarkError(f"template {mesh_path}: --prepare-template cannot prepare it: {problem}; "
                                "leave it out (the template is then used as it is) or close the template "
                                "into one piece")
        # the default: a template the preparation would strip of landmarks is used as it is
        template.preparation = {"not_prepared": problem}
    elif target_vertices is not None:
        raise ValueError("--template-vertices sets the prepared template's size; it cannot go with "
                         "--no-prepare-template")
    if mode == "robust":   # the paper's chain only casts its rays from it
        template_used_as_it_is(template, label=f"template {mesh_path}")
    return template


def template_used_as_it_is(template: Template, *, label: str) -> Template:
    """A template the robust fit deforms as it is (not prepared): its faces must share their corners
    (validate.check_welded: raises InputError naming `label`) and face out as the scans' do (turned,
    as a scan's are, where they do not: outward_faces; template.preparation counts them)."""
    validate.check_welded(template.mesh.vertices, template.mesh.faces, label=label)
    template.mesh, turned = outward_faces(template.mesh)
    if turned is not None:
        template.preparation = {**(template.preparation or {}), "faces_turned_outward": turned["faces_turned"]}
    return template


def check_template(mesh: Mesh, landmarks: dict, *, mesh_label: str, landmarks_label: str | None = None,
                   units: str | None = None, on_surface: bool = True) -> validate.MeshFacts:
    """The template's mesh and landmarks checked up front (core/validate.py); raises InputError
    naming the file (or object) and the landmark. on_surface: whether the landmarks must lie on it."""
    facts = validate.check_mesh(mesh.vertices, mesh.faces, label=mesh_label, role="template", units=units)
    closest = RayScene(mesh.vertices, mesh.faces).closest_points if on_surface else None
    validate.check_landmarks(landmarks, facts, label=landmarks_label or mesh_label, role="template",
                             closest=closest)
    return facts


def check_scan(scan: Mesh, landmarks: dict, *, scan_label: str, landmarks_label: str | None = None,
               units: str | None = None, scene: RayScene | None = None,
               orient: bool = False) -> tuple[validate.MeshFacts, RayScene, Mesh, dict | None]:
    """A scan's mesh and landmarks checked up front (core/validate.py) -> (facts, its RayScene, the
    scan, its orientation report). orient: the scan's faces wound outward first (outward_faces; a
    given scene is then rebuilt if any face turned); the report is None when none did."""
    facts = validate.check_mesh(scan.vertices, scan.faces, label=scan_label, role="scan", units=units)
    orientation = None
    if orient:
        scan, orientation = outward_faces(scan)
        if orientation is not None:
            scene = None
    if scene is None:
        scene = RayScene(scan.vertices, scan.faces)
    validate.check_landmarks(landmarks, facts, label=landmarks_label or scan_label, role="scan",
                             closest=scene.closest_points)
    return facts, scene, scan, orientation


def outward_faces(scan: Mesh) -> tuple[Mesh, dict | None]:
    """The scan with its faces wound consistently and outward (native orient_outward: a scan
    exported inside out, mirrored, or with its faces wound every which way, which the matching's
    normal tests would otherwise refuse everywhere) -> (scan, report), or (scan itself, None) when
    every face already faces out."""
    from .native import lib
    r = lib.orient_outward(np.ascontiguousarray(scan.vertices, np.float64),
                           np.ascontiguousarray(scan.faces, np.int32))
    if r["faces_turned"] == 0:
        return scan, None
    report = {"faces_turned": int(r["faces_turned"]), "faces": int(len(scan.faces)),
              "pieces": int(r["pieces"]), "pieces_turned_out": int(r["pieces_turned_out"])}
    return Mesh(vertices=scan.vertices, faces=r["faces"]), report


def prepare_template(template: Template, *, target_vertices: int | None = None) -> Template:
    """The template fit for a model: its largest piece, every hole closed (faired), decimated to
    target_vertices (default DEFAULT_TEMPLATE_VERTICES) where it has more, landmarks re-snapped
    (core/template_prep.py). A closed template within the size comes out unchanged.
    template.preparation holds the report (None when nothing was changed)."""
    from .template_prep import prepare_template_mesh

    target = DEFAULT_TEMPLATE_VERTICES if target_vertices is None else int(target_vertices)
    mesh, lms, report = prepare_template_mesh(template.mesh, template.landmarks, target_vertices=target)
    changed = (report["vertices"] != report["input_vertices"] or report.get("holes_filled", 0) > 0
               or report.get("coincident_vertices_merged", 0) > 0 or report.get("faces_turned_outward", 0) > 0)
    if not changed:
        return template
    return Template(mesh=mesh, landmarks=lms, source=template.source, preparation=report)


def preparation_problem(template: Template, prepared: Template, height: float) -> str | None:
    """Why prepared (prepare_template(template)) cannot stand in for template, or None when it
    can: the preparation keeps the largest piece only, so a template in pieces whose landmarks lie
    on the others (a body made of separate limbs) loses them; a landmark further from the prepared
    surface than validate.OFF_SURFACE x height (the landmark check's bound) says so."""
    rep = prepared.preparation or {}
    snap = float(rep.get("landmark_snap_max", 0.0))
    if snap <= validate.OFF_SURFACE * height:
        return None
    pts = np.array([template.landmarks[n] for n in template.landmarks], np.float64)
    dist = RayScene(prepared.mesh.vertices, prepared.mesh.faces).closest_points(pts)["distance"]
    names = [n for n, d in zip(template.landmarks, dist) if d > validate.OFF_SURFACE * height]
    return (f"it is in pieces and the preparation keeps the largest only ({rep.get('largest_piece_vertices')} "
            f"of {rep.get('input_vertices')} vertices), which lacks the landmark(s) {', '.join(names[:5])}"
            f"{' ...' if len(names) > 5 else ''} (up to {snap:.3g} units away)")


def prepared_or_kept(template: Template, height: float, *,
                     target_vertices: int | None = None) -> tuple[Template, str | None]:
    """(prepare_template(template), None) when the prepared template can stand in for it (it may be
    template itself: a clean one comes out as it went in), else (template, why not:
    preparation_problem). height: the template's body height (check_template's facts). The one
    rule for the command line's load_template and the add-on's Prepare Template."""
    prepared = prepare_template(template, target_vertices=target_vertices)
    problem = None if prepared is template else preparation_problem(template, prepared, height)
    return (prepared, None) if problem is None else (template, problem)


def register_for_job(template: Template, options: RegistrationOptions | None, name: str, scan: Mesh,
                     scan_landmarks: dict[str, np.ndarray]) -> RegistrationResult:
    """One scan of the add-on's Register Scans job (run in its worker process): register_scan()
    with the scan's name in every sentence."""
    return register_scan(template, scan, scan_landmarks, options, scan_label=name)


def register_scan(template: Template, scan: Mesh, scan_landmarks: dict[str, np.ndarray],
                  options: RegistrationOptions | None = None, *, scan_label: str = "scan",
                  scene: RayScene | None = None, landmarks_label: str | None = None,
                  units: str | None = None) -> RegistrationResult:
    """TPS from the template's landmarks onto the scan's, dense correspondence by normal rays, then
    the refinement (options.refine, after resolve()). The scan and its landmarks are checked first
    (check_scan; units: the landmark file's, when known); stats["qa"] holds the QA gate's verdict
    (core/registration_qa.py: registration_verdict), which the caller acts on."""
    options = (options or RegistrationOptions()).resolve(template)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    facts, scene, scan, orientation = check_scan(scan, scan_landmarks, scan_label=scan_label,
                                                 landmarks_label=landmarks_label, units=units, scene=scene,
                                                 orient=options.mode == "robust")
    t_scene = time.perf_counter() - t0
    t0 = time.perf_counter()
    names, src, dst = match_landmarks(template.landmarks, scan_landmarks, scan_label=scan_label)
    start, prealign, src_on_template = template.mesh.vertices, None, src
    if options.prealign == "limbs":
        try:   # the template's rig is built once and shared by every scan (Template.limb_rig)
            posed = template.limb_rig().pose_like(scan_landmarks)
        except ValueError as exc:   # a landmark the rig needs is missing: the plain TPS
            prealign = {"method": "limbs", "applied": False, "reason": str(exc)}
        else:
            start, src = posed.vertices, posed.landmark_points(src)
            prealign = {"method": "limbs", "applied": True,
                        "swing_deg": {k: round(v, 2) for k, v in posed.pose.swing_deg.items()},
                        "applied_deg": {k: round(v, 2) for k, v in posed.pose.applied_deg.items()},
                        "skipped": posed.pose.skipped}
    tps = ThinPlateSpline(kernel=options.kernel, smoothing=options.smoothing).fit(src, dst)
    warped = tps.apply(start)
    t1 = time.perf_counter()
    timings["tps_s"] = t1 - t0
    floor_report = None
    if options.floor == "remove":
        from .scan_floor import floor_free_scene
        floor_report, floor_free = floor_free_scene(scan.vertices, scan.faces, warped, template.mesh.faces)
        if floor_free is not None:
            scene = floor_free
        timings["floor_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    timings["scene_s"] = t_scene   # the scene and the input checks
    if template.subdivision is not None:
        cage, corr, sub_stats, sub_t = register_cage(
            template.subdivision, warped, scene, mode=options.mode, max_distance=options.max_distance,
            max_normal_angle_deg=options.max_normal_angle_deg,
            normal_weighting=options.normal_weighting, threads=options.threads)
        timings.update(sub_t)
        stats = registration_stats(corr, names, template, scan_landmarks, tps, src, dst)
        stats["subdivision"] = sub_stats
        stats["floor"] = floor_report
        stats["orientation"] = orientation
        stats["body_height"] = facts.height
        stats["qa"] = registration_qa.registration_verdict(stats).to_dict()
        return RegistrationResult(vertices=cage, correspondence=corr, landmark_names=names,
                                  stats=stats, timings=timings)
    corr = correspond(scene, warped, template.mesh.faces, mode=options.mode,
                      max_distance=options.max_distance,
                      max_normal_angle_deg=options.max_normal_angle_deg,
                      normal_weighting=options.normal_weighting, threads=options.threads)
    timings["correspond_s"] = time.perf_counter() - t2
    stats = registration_stats(corr, names, template, scan_landmarks, tps, src, dst)
    if prealign is not None:
        stats["prealign"] = prealign
    stats["floor"] = floor_report
    stats["orientation"] = orientation
    vertices = corr.positions
    if options.refine == "smooth":
        from .refine import LandmarkAnchors, fit_surface, snap_to_surface, surface_fit_options
        t3 = time.perf_counter()
        anchors = LandmarkAnchors.on_mesh(template.mesh.vertices, template.mesh.faces, src_on_template, names)
        fit = fit_surface(scene, warped, template.mesh.faces, anchors, snap_to_surface(scene, dst),
                          surface_fit_options(threads=options.threads), template_vertices=template.mesh.vertices)
        vertices = fit.vertices
        timings["refine_s"] = time.perf_counter() - t3
        stats["refine"] = {"method": "smooth", "matched_fraction": fit.matched_fraction,
                           "reverse_matched_fraction": fit.reverse_matched_fraction,
                           "steps": fit.steps, "seconds": fit.seconds}
    elif options.refine == "nicp":
        from .refine import LandmarkAnchors, nicp_options, refine_nicp, snap_to_surface
        t3 = time.perf_counter()
        anchors = LandmarkAnchors.on_mesh(template.mesh.vertices, template.mesh.faces, src_on_template, names)
        matched = (corr.status == 0) | (corr.status == 1)   # ray hits and closest-point fallbacks
        nicp = refine_nicp(scene, warped, template.mesh.faces, anchors, snap_to_surface(scene, dst),
                           nicp_options(threads=options.threads, stiffness=options.nicp_stiffness),
                           initial_targets=corr.positions, initial_weights=matched.astype(np.float64))
        vertices = nicp.vertices
        timings["refine_s"] = time.perf_counter() - t3
        stats["refine"] = {"method": "nicp", "matched_fraction": nicp.matched_fraction,
                           "iterations": nicp.iterations, "seconds": nicp.seconds}
    stats["body_height"] = facts.height
    stats.update(landmark_errors(template, vertices, src_on_template, dst))
    stats["qa"] = registration_qa.registration_verdict(stats).to_dict()
    return RegistrationResult(vertices=vertices, correspondence=corr, landmark_names=names,
                              stats=stats, timings=timings)


def registration_stats(corr: CorrespondenceResult, names, template: Template, scan_landmarks,
                       tps: ThinPlateSpline, src: np.ndarray, dst: np.ndarray) -> dict:
    """QA figures of one registration: how vertices were matched and how far rays travelled."""
    fractions = corr.fractions()
    hit = corr.status == STATUS_HIT
    hit_d = np.abs(corr.distance[hit])
    landmark_residual = np.linalg.norm(tps.apply(src) - dst, axis=1)
    return {
        "fractions": fractions,
        "hit_distance_median": float(np.median(hit_d)) if hit_d.size else None,
        "hit_distance_p95": float(np.percentile(hit_d, 95)) if hit_d.size else None,
        "mean_confidence": float(np.mean(corr.confidence)),
        "landmarks_used": list(names),
        "landmarks_missing": [n for n in template.landmarks if n not in scan_landmarks],
        "landmark_residual_max": float(landmark_residual.max()),
    }


def landmark_errors(template: Template, vertices: np.ndarray, template_points: np.ndarray,
                    scan_points: np.ndarray) -> dict:
    """How far the registered shape's landmarks (the template's, carried barycentrically) are from
    the scan's: the landmark residual after the whole registration (median and max, scan units)."""
    from .refine import LandmarkAnchors
    anchors = LandmarkAnchors.on_mesh(template.mesh.vertices, template.mesh.faces, template_points)
    err = np.linalg.norm(anchors.positions(vertices, template.mesh.faces) - scan_points, axis=1)
    return {"landmark_error_median": float(np.median(err)), "landmark_error_max": float(err.max())}


def confidence_colors(confidence: np.ndarray) -> np.ndarray:
    """Per-vertex RGB (uint8): red where nothing matched, green where the ray hit with confidence."""
    c = np.clip(np.asarray(confidence, dtype=np.float64), 0.0, 1.0)[:, None]
    red = np.array([220.0, 40.0, 40.0])
    green = np.array([40.0, 200.0, 60.0])
    return np.round(red * (1.0 - c) + green * c).astype(np.uint8)


def confidence_colors_rgba(confidence: np.ndarray) -> np.ndarray:
    """The same ramp as (n,4) float32 RGBA in [0,1] (alpha 1), for Blender colour attributes."""
    rgb = confidence_colors(confidence).astype(np.float32) / np.float32(255.0)
    return np.concatenate([rgb, np.ones((len(rgb), 1), np.float32)], axis=1)


def find_scans(scans_dir: str | os.PathLike) -> list[Path]:
    scans_dir = Path(scans_dir)
    if not scans_dir.is_dir():
        raise RegistrationError(f"scan folder {scans_dir} does not exist")
    scans = sorted(p for p in scans_dir.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    if not scans:
        raise RegistrationError(f"scan folder {scans_dir} holds no .ply, .obj or .stl mesh")
    return scans


@dataclass
class ScanOutcome:
    scan: str
    ok: bool
    error: str | None = None
    qa_failed: bool = False          # registered, but the QA gate judged it garbage (not written as registered)
    stats: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


@dataclass
class RegistrationSummary:
    outcomes: list[ScanOutcome]
    folder: RegistrationFolder       # where the run wrote (registration_folder.py: the layout)
    cancelled: bool = False
    template: Template | None = None  # the template exactly as used (with its limb rig, once built)

    @property
    def failed(self) -> list[ScanOutcome]:
        return [o for o in self.outcomes if not o.ok]

    @property
    def succeeded(self) -> list[ScanOutcome]:
        return [o for o in self.outcomes if o.ok]


def register_one_file(template: Template, scan_path: Path, folder: RegistrationFolder,
                      options: RegistrationOptions) -> ScanOutcome:
    """Registers one scan file and writes registered/<stem>.ply and .json; errors become an outcome.

    A registration the QA gate fails (core/registration_qa.py) is not written as registered: its shape and
    report go to rejected/<stem>.ply and .json (to look at), and the outcome is a failure whose
    error names the file and the reasons. Whatever fails, an earlier run's registered/<stem>.*
    is removed, so a later build-model cannot take a stale shape for this scan."""
    label = str(scan_path)
    timings: dict[str, float] = {}
    stem = scan_path.stem
    try:
        options = options.resolve(template)   # the report says what was run, not "auto"
        t0 = time.perf_counter()
        lm_path = find_landmark_file(scan_path)
        if lm_path is None:
            raise LandmarkError(f"scan {scan_path}: no landmark file beside it "
                                f"({scan_path.stem}.landmarks.json or {scan_path.stem}.pp)")
        scan = read_mesh(scan_path)
        scan_landmarks = read_landmarks(lm_path)
        timings["read_s"] = time.perf_counter() - t0
        result = register_scan(template, scan, scan_landmarks, options, scan_label=label,
                               landmarks_label=str(lm_path), units=read_landmark_units(lm_path))
        timings.update(result.timings)
        verdict = registration_qa.QaVerdict.from_stats(result.stats)
        t1 = time.perf_counter()
        report = {
            "scan": str(scan_path), "landmarks": str(lm_path),
            "scan_vertices": int(scan.vertices.shape[0]), "scan_faces": int(scan.faces.shape[0]),
            "template_vertices": template.vertex_count,
            "options": asdict(options), **result.stats, "seconds": timings,
        }
        rejected = not verdict.passed
        folder.write_shape(stem, template, result.vertices, confidence_colors(result.correspondence.confidence),
                           rejected=rejected)
        timings["write_s"] = time.perf_counter() - t1
        timings["total_s"] = time.perf_counter() - t0
        folder.write_report(stem, report, rejected=rejected)
        folder.remove(stem, rejected=not rejected)   # no stale shape beside the new verdict
        if not verdict.passed:
            return ScanOutcome(scan=label, ok=False, qa_failed=True, stats=result.stats, timings=timings,
                               error=f"{scan_path}: the registration failed QA ({verdict.summary()}), so it was "
                                     f"not written as registered (it is in {folder.shape(stem, rejected=True)} "
                                     "to look at); check the scan's landmarks")
        return ScanOutcome(scan=label, ok=True, stats=result.stats, timings=timings)
    except (MeshFormatError, LandmarkError, RegistrationError, ValueError, OSError) as exc:
        folder.remove(stem)
        return ScanOutcome(scan=label, ok=False, error=_naming(label, str(exc)), timings=timings)
    except Exception as exc:  # a native failure: report it for this scan, keep going with the others
        folder.remove(stem)
        return ScanOutcome(scan=label, ok=False, error=f"{label}: {type(exc).__name__}: {exc}",
                           timings=timings)


def _naming(label: str, message: str) -> str:
    """The message as it is when it names the scan (or its landmark file), else prefixed with it."""
    stem = Path(label).stem
    return message if (label in message or stem in message) else f"{label}: {message}"


def register_directory(template: Template, scans: Iterable[Path] | str | os.PathLike, out_dir,
                       options: RegistrationOptions | None = None, *, jobs: int = 1,
                       progress: Callable[[int, int, ScanOutcome], None] | None = None,
                       cancel: threading.Event | None = None) -> RegistrationSummary:
    """Registers every scan; a failing scan is reported and the others still done.

    `jobs` scans run at once on threads (the native calls release the GIL); each gets
    cores/jobs native threads. `cancel` stops before the next scan and keeps what is finished.
    """
    # decided (and refused, for a combination the template cannot run) once, before any scan
    options = (options or RegistrationOptions()).validate().resolve(template)
    scan_paths = find_scans(scans) if isinstance(scans, (str, os.PathLike)) else list(scans)
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    if options.threads == 0:
        options = RegistrationOptions(**{**asdict(options),
                                         "threads": max(1, (os.cpu_count() or 1) // jobs)})
    folder = RegistrationFolder.at(out_dir)
    folder.write_template(template)

    def work(i: int) -> ScanOutcome:
        return register_one_file(template, scan_paths[i], folder, options)

    outcomes = run_per_scan(work, len(scan_paths), jobs=jobs, progress=progress, cancel=cancel)
    finished = [o for o in outcomes if o is not None]
    return RegistrationSummary(outcomes=finished, folder=folder, template=template,
                               cancelled=len(finished) < len(scan_paths))
