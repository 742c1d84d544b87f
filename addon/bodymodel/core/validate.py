"""Input validation up front, in one place (bpy-free): scans, templates and their landmarks.

The CLI (through pipeline.load_template / register_scan), the pipeline and the add-on call these
before any native work, so a bad input is refused with one sentence that names the file (or
object), the landmark where there is one, the problem and what to do, instead of coming out as
a "registration" that is garbage.

    facts = check_mesh(V, F, label="scans/a.ply", role="scan", units="mm")
    check_landmarks(lms, facts, label="scans/a.landmarks.json", closest=scene.closest_points)

Every tolerance is relative to the body's own size (its height, the largest extent of its
bounding box), so the checks work in any unit and on any population.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from .landmarks import mirror_partner
from .mesh_geometry import face_areas
from .mesh_io import merge_coincident_vertices

# A person (child to very tall adult) is between these heights, in metres.
MIN_BODY_HEIGHT_M = 0.3
MAX_BODY_HEIGHT_M = 3.0
# Metres per unit, for the unit names landmark files use.
UNIT_METRES = {"mm": 1e-3, "millimeter": 1e-3, "millimetre": 1e-3, "cm": 1e-2, "m": 1.0,
               "meter": 1.0, "metre": 1.0, "in": 0.0254, "inch": 0.0254}
# Tolerances, as fractions of the body's height.
DEGENERATE_AREA = 1e-12          # a face whose area is below this x height^2 has no area
COINCIDENT = 1e-4                # two landmarks closer than this x height are the same point
FLAT = 0.02                      # landmarks spread less than this x their main spread across an axis
OFF_SURFACE = 0.03               # a landmark further than this x height from the surface is off it
SWAPPED = 0.01                   # a left landmark this x height on the body's right is swapped

# Landmarks that give the body's own frame (when present): up = head - feet, front = nose - neck.
_HEAD = ("vertex", "sellion", "pronasale")
_FEET = ("lateral_malleolus_l", "lateral_malleolus_r", "calcaneus_posterior_l", "calcaneus_posterior_r",
         "digit_ii_l", "digit_ii_r")
_HIPS = ("asis_l", "asis_r", "trochanterion_l", "trochanterion_r")
_HANDS = ("dactylion_l", "dactylion_r", "radial_styloid_l", "radial_styloid_r")
_KNEES = ("femoral_lateral_epicondyle_l", "femoral_lateral_epicondyle_r")
_FRONT = ("pronasale", "sellion", "suprasternale")
_BACK = ("cervicale",)


class InputError(ValueError):
    """A scan, template or landmark file that cannot give a registration; the message is one
    sentence naming the file, the landmark where there is one, the problem and what to do."""


@dataclass(frozen=True)
class MeshFacts:
    """What the checks learnt about a mesh: its size and surface."""
    height: float            # the largest extent of the bounding box, mesh units
    diagonal: float          # the bounding box diagonal
    area: float              # total surface area
    n_vertices: int
    n_faces: int
    n_degenerate: int        # faces with no area


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(x):.4g}" for x in p) + ")"


def unit_metres(units: str | None) -> float | None:
    """Metres per unit for a unit name ("mm", "m", ...), None when unknown or not given."""
    if not units:
        return None
    return UNIT_METRES.get(str(units).strip().lower())


def _unit_hint(height: float) -> str:
    for name, lo, hi in (("metres", 0.3, 3.0), ("centimetres", 30.0, 300.0), ("millimetres", 300.0, 3000.0)):
        if lo <= height <= hi:
            return f"its coordinates look like {name}"
    return "that is not a person's size in any common unit"


def check_mesh(vertices, faces, *, label: str, role: str = "scan", units: str | None = None) -> MeshFacts:
    """Checks one mesh (a scan or a template): vertices finite, faces present (not a point cloud),
    indices valid, a surface with area (not all faces degenerate), a person's size in `units`
    (when known; any of m / cm / mm otherwise). Returns MeshFacts; raises InputError."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"{label}: the {role}'s vertices have shape {V.shape}, not (n, 3); the file is damaged.")
    if V.shape[0] == 0:
        raise InputError(f"{label}: the {role} has no vertices; the file is empty or holds no mesh.")
    if not np.isfinite(V).all():   # the whole-array test first: per-row reductions are ~15x slower
        bad = ~np.isfinite(V).all(axis=1)
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{label}: {int(bad.sum())} of the {role}'s {V.shape[0]} vertices have a non-finite "
                         f"coordinate (NaN or infinity; the first is vertex {i}); the file is damaged: "
                         "export it again.")
    if F.size == 0:
        raise InputError(f"{label}: the {role} is a point cloud ({V.shape[0]} points, no faces), and registration "
                         "needs a surface: mesh it first (e.g. Poisson or ball-pivoting reconstruction in "
                         "MeshLab or CloudCompare) and save it as PLY, OBJ or STL with its faces.")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"{label}: the {role}'s faces have shape {F.shape}, not (m, 3) triangles.")
    if F.dtype.kind not in "iu":
        raise InputError(f"{label}: the {role}'s faces hold {F.dtype} values, not vertex indices.")
    if F.min() < 0 or F.max() >= V.shape[0]:
        row = int(np.flatnonzero(((F < 0) | (F >= V.shape[0])).any(axis=1))[0])
        raise InputError(f"{label}: face {row} of the {role} refers to vertex {F[row].tolist()}, but it has "
                         f"{V.shape[0]} vertices; the file is damaged.")
    used = np.zeros(V.shape[0], bool)   # the vertices faces use (a mask: np.unique's sort cost 20 ms a scan)
    used[F.ravel()] = True
    lo, hi = V[used].min(axis=0), V[used].max(axis=0)
    height = float((hi - lo).max())
    diagonal = float(np.linalg.norm(hi - lo))
    areas = face_areas(V, F)
    area = float(areas.sum())
    degenerate = areas <= DEGENERATE_AREA * max(height, 1e-300) ** 2
    n_deg = int(degenerate.sum())
    if height <= 0.0 or n_deg == F.shape[0]:
        raise InputError(f"{label}: all {F.shape[0]} faces of the {role} have zero area (their corners coincide "
                         "or lie on one line), so there is no surface to register onto; the file is damaged "
                         "or was exported without its geometry: export it again.")
    m_per_unit = unit_metres(units)
    if m_per_unit is not None:
        metres = height * m_per_unit
        if not (MIN_BODY_HEIGHT_M <= metres <= MAX_BODY_HEIGHT_M):
            raise InputError(f"{label}: the {role} is {height:.4g} {units} tall (its largest extent), and a person is "
                             f"{MIN_BODY_HEIGHT_M:g}-{MAX_BODY_HEIGHT_M:g} m; {_unit_hint(height)}: scale the mesh to "
                             f"{units} (or give its landmark file the right \"units\").")
    else:
        lo_any, hi_any = MIN_BODY_HEIGHT_M, MAX_BODY_HEIGHT_M / UNIT_METRES["mm"]
        if not (lo_any <= height <= hi_any):
            raise InputError(f"{label}: the {role} is {height:.4g} units tall (its largest extent), which is not a "
                             f"person's height in metres, centimetres or millimetres "
                             f"({lo_any:g} m to {hi_any:g} mm); scale it to millimetres.")
    return MeshFacts(height=height, diagonal=diagonal, area=area, n_vertices=int(V.shape[0]),
                     n_faces=int(F.shape[0]), n_degenerate=n_deg)


def check_welded(vertices, faces, *, label: str, role: str = "template") -> None:
    """A mesh the fit deforms as it is (a template not prepared) must share its faces' corners:
    raises InputError when vertices its faces use lie exactly on one another (an unwelded file: a
    triangle soup, split texture seams), which leaves the surface in pieces for the fit's
    smoothness. The preparation (prepare_template_mesh) merges them itself."""
    used = np.unique(np.asarray(faces).ravel())
    n = merge_coincident_vertices(np.asarray(vertices, dtype=np.float64)[used], np.zeros((0, 3), np.int64))[2]
    if n:
        raise InputError(f"{label}: {n} of the {role}'s {used.size} vertices lie exactly on another one (its "
                         "faces do not share their corners: an unwelded mesh, as a triangle soup or split "
                         "texture seams leave), so its surface is in pieces for the fit; weld them (Blender: "
                         "Mesh > Clean Up > Merge by Distance) or let the template be prepared (the default), "
                         "which welds them.")


def _mean_of(lms: Mapping[str, np.ndarray], names) -> np.ndarray | None:
    pts = [lms[n] for n in names if n in lms]
    return np.mean(pts, axis=0) if pts else None


def body_left_axis(lms: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """The subject's anatomical left (unit vector) in the body's own frame, from the head, feet
    (or hips), nose and neck landmarks: left = up x front. None when they are missing or degenerate."""
    head = _mean_of(lms, _HEAD)
    low = _mean_of(lms, _FEET)
    if low is None:
        low = _mean_of(lms, _HIPS)
    front, back = _mean_of(lms, _FRONT), _mean_of(lms, _BACK)
    if head is None or low is None or front is None or back is None:
        return None
    up = head - low
    n_up = np.linalg.norm(up)
    if n_up == 0:
        return None
    up /= n_up
    fwd = front - back
    fwd = fwd - up * float(fwd @ up)
    n_f = np.linalg.norm(fwd)
    if n_f < 1e-3 * n_up:
        return None
    left = np.cross(up, fwd / n_f)
    return left / np.linalg.norm(left)


def check_landmarks(landmarks: Mapping[str, object], facts: MeshFacts, *, label: str, role: str = "scan",
                    closest: Callable | None = None) -> None:
    """Checks the landmarks of one mesh (facts from check_mesh): finite; not all at one point,
    on a line or in a plane; no two at the same point; left/right pairs on the body's own left and
    right; on the surface within OFF_SURFACE x height when `closest` (a RayScene's closest_points)
    is given. Raises InputError naming `label` and the landmark."""
    names = list(landmarks)
    if not names:
        raise InputError(f"{label}: the {role} has no landmarks; place them (or import a landmark file).")
    P = np.empty((len(names), 3))
    for i, n in enumerate(names):
        p = np.asarray(landmarks[n], dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise InputError(f"{label}: landmark '{n}' is {p.tolist()}, not three finite coordinates; place it again.")
        P[i] = p
    h = facts.height
    centred = P - P.mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False) / np.sqrt(len(names)) if len(names) > 1 else np.zeros(3)
    spread = np.concatenate([spread, np.zeros(3 - spread.size)])
    if len(names) > 1 and np.abs(centred).max() <= COINCIDENT * h:
        raise InputError(f"{label}: all {len(names)} landmarks are at one point {_fmt(P[0])}, so they say nothing "
                         "about the body; they were never placed or were all set to the same position: place "
                         "each on its body part.")
    if len(names) >= 3 and spread[1] < FLAT * spread[0]:
        raise InputError(f"{label}: all {len(names)} landmarks lie on one line (spread {spread[1]:.3g} across it "
                         f"against {spread[0]:.3g} along it), so the warp is undetermined; they were placed in "
                         "a 2D view or projected: place them on the body's surface.")
    if len(names) >= 4 and spread[2] < FLAT * spread[0]:
        raise InputError(f"{label}: all {len(names)} landmarks lie in one plane (spread {spread[2]:.3g} across it "
                         f"against {spread[0]:.3g} along the body), so the warp cannot tell front from back; "
                         "they were placed in a 2D view or projected: place them on the body's surface.")
    d = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
    iu = np.triu_indices(len(names), 1)
    close = np.flatnonzero(d[iu] <= COINCIDENT * h)
    if close.size:
        a, b = names[iu[0][close[0]]], names[iu[1][close[0]]]
        more = f" ({close.size - 1} more such pair(s))" if close.size > 1 else ""
        raise InputError(f"{label}: landmarks '{a}' and '{b}' are at the same point {_fmt(landmarks[a])}{more}; "
                         f"one of them was placed twice: move it to where it belongs.")
    _check_left_right(landmarks, names, P, h, label)
    _check_hands_and_feet(landmarks, label)
    if closest is not None:
        res = closest(P)
        dist = np.where(np.asarray(res["found"], bool), np.asarray(res["distance"], np.float64), np.inf)
        off = np.flatnonzero(dist > OFF_SURFACE * h)
        if off.size > len(names) / 2:
            raise InputError(f"{label}: {off.size} of the {len(names)} landmarks are off the {role}'s surface "
                             f"(median distance {np.median(dist):.3g} units, the body is {h:.4g} tall), so the "
                             "landmarks belong to another mesh or another frame or units: give the matching file.")
        if off.size:
            worst = sorted(off, key=lambda i: -dist[i])
            shown = ", ".join(f"'{names[i]}' ({dist[i]:.3g})" for i in worst[:5])
            raise InputError(f"{label}: landmark(s) {shown} lie further from the {role}'s surface than "
                             f"{100 * OFF_SURFACE:g} % of the body's height ({OFF_SURFACE * h:.3g} units); "
                             "move them onto the body.")


def _check_hands_and_feet(landmarks, label) -> None:
    """Every hand landmark below the knees while a foot landmark is above them: hand and foot
    landmarks were exchanged. (A standing body: the hands hang above the knees, arms down or raised;
    up is judged from the head landmarks against the centre of all of them, which the exchange
    does not move.)"""
    lms = {n: np.asarray(p, np.float64) for n, p in landmarks.items()}
    head, knees = _mean_of(lms, _HEAD), _mean_of(lms, _KNEES)
    hands = [n for n in _HANDS if n in lms]
    feet = [n for n in _FEET if n in lms]
    if head is None or knees is None or not hands or not feet:
        return
    up = head - np.mean(list(lms.values()), axis=0)
    if not np.linalg.norm(up) > 0:
        return
    up = up / np.linalg.norm(up)
    above = {n: float((lms[n] - knees) @ up) for n in hands + feet}
    raised = [n for n in feet if above[n] > 0]
    if raised and all(above[n] < 0 for n in hands):
        raise InputError(f"{label}: the hand landmarks ({', '.join(hands)}) lie below the knees and "
                         f"{', '.join(repr(n) for n in raised)} above them, so hand and foot landmarks were "
                         "exchanged; place each on its body part.")


def _check_left_right(landmarks, names, P, h, label) -> None:
    """Left/right pairs on the wrong sides of the body's own frame (or, without the landmarks
    that give the frame, on the other side from the other pairs)."""
    index = {n: i for i, n in enumerate(names)}
    pairs = []
    for n in names:
        m = mirror_partner(n)
        if m is not None and m in index and (n.endswith(("_l", "_left", "_L"))):
            pairs.append((n, m))
    if not pairs:
        return
    diffs = np.array([P[index[a]] - P[index[b]] for a, b in pairs])
    left = body_left_axis(landmarks)
    if left is None:
        if len(pairs) < 3:
            return
        mean = diffs.sum(axis=0)
        if np.linalg.norm(mean) == 0:
            return
        left = mean / np.linalg.norm(mean)
        lateral = diffs @ left
        swapped = [p for p, x in zip(pairs, lateral) if x < -SWAPPED * h]
        if swapped and len(swapped) < len(pairs) / 2:
            a, b = swapped[0]
            raise InputError(f"{label}: landmarks '{a}' and '{b}' are swapped (each lies on the side where the other "
                             "pairs have their partner); exchange them.")
        return
    lateral = diffs @ left
    swapped = [p for p, x in zip(pairs, lateral) if x < -SWAPPED * h]
    if not swapped:
        return
    if len(swapped) == len(pairs) and len(pairs) >= 2:
        raise InputError(f"{label}: every left landmark lies on the body's right and every right one on its left "
                         "(judged from the head, feet, nose and neck landmarks); '_l' means the subject's own left, "
                         "not the viewer's: exchange each '_l' and '_r' (or the scan is mirrored).")
    shown = ", ".join(f"'{a}' and '{b}'" for a, b in swapped[:4])
    raise InputError(f"{label}: landmarks {shown} are swapped: the left one lies on the body's right side "
                     "(judged from the head, feet, nose and neck landmarks); exchange them.")

