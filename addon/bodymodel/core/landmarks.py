"""Landmarks without bpy: definitions, the `<stem>.landmarks.json` and MeshLab `.pp` formats,
and matching template landmarks to scan landmarks.

    lms = read_landmarks("scan.landmarks.json")         # {name: np.array([x, y, z])}
    names, src, dst = match_landmarks(template_lms, lms, scan_label="scan.ply")

File formats
    <stem>.landmarks.json   {"units": "mm", "landmarks": {name: [x, y, z], ...}}
                            (a name is absent, or null, when the landmark was not placed)
    <stem>.pp               MeshLab picked points:
                            <PickedPoints><point x= y= z= name= active="1"/>...</PickedPoints>
                            points with active="0" are ignored on read.
    definitions file        [{"name", "description", "mirror"}, ...] (read_landmark_definitions)

Landmark names: `_l` = the subject's anatomical left, `_r` = right; `mirror` is the L/R partner.
numpy + stdlib only.
"""
from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .mesh_io import atomic_write

__all__ = [
    "LandmarkDefinition",
    "LandmarkError",
    "DEFAULT_LANDMARKS",
    "DEFAULT_LANDMARK_NAMES",
    "CAESAR_LANDMARKS",
    "LANDMARK_SETS",
    "landmark_set",
    "read_landmarks",
    "read_landmark_units",
    "write_landmarks",
    "read_landmark_definitions",
    "validate_landmark_names",
    "validate_landmark_definitions",
    "find_landmark_file",
    "match_landmarks",
    "mirror_partner",
    "write_predicted_landmarks",
    "read_prediction_info",
]

PathLike = Union[str, "os.PathLike[str]"]
Landmarks = Dict[str, np.ndarray]


class LandmarkError(ValueError):
    """Bad or insufficient landmarks (the message names the file and the landmarks)."""


@dataclass(frozen=True)
class LandmarkDefinition:
    """One landmark: its name, what it is on the body, and its left/right partner (or None)."""

    name: str
    description: str = ""
    mirror: Optional[str] = None


#: The 25 landmarks of the simulated population (CAESAR meanings), in template order.
DEFAULT_LANDMARKS: Tuple[LandmarkDefinition, ...] = (
    LandmarkDefinition('vertex',
                       'Top of the head (highest point of the skull, head upright)',
                       None),
    LandmarkDefinition('pronasale',
                       'Nose tip (most anterior point of the nose)',
                       None),
    LandmarkDefinition('sellion',
                       'Deepest point of the nasal bridge between the eyes',
                       None),
    LandmarkDefinition('cervicale',
                       'Tip of the spinous process of the 7th cervical vertebra (back of neck base)',
                       None),
    LandmarkDefinition('suprasternale',
                       'Jugular notch, top of the sternum between the clavicles',
                       None),
    LandmarkDefinition('acromion_l',
                       'Left acromion: lateral tip of the shoulder (acromial process)',
                       'acromion_r'),
    LandmarkDefinition('acromion_r',
                       'Right acromion: lateral tip of the shoulder (acromial process)',
                       'acromion_l'),
    LandmarkDefinition('olecranon_l',
                       'Left olecranon: posterior tip of the elbow',
                       'olecranon_r'),
    LandmarkDefinition('olecranon_r',
                       'Right olecranon: posterior tip of the elbow',
                       'olecranon_l'),
    LandmarkDefinition('radial_styloid_l',
                       'Left radial styloid: thumb-side bony point of the wrist',
                       'radial_styloid_r'),
    LandmarkDefinition('radial_styloid_r',
                       'Right radial styloid: thumb-side bony point of the wrist',
                       'radial_styloid_l'),
    LandmarkDefinition('dactylion_l',
                       'Left dactylion: tip of the middle finger',
                       'dactylion_r'),
    LandmarkDefinition('dactylion_r',
                       'Right dactylion: tip of the middle finger',
                       'dactylion_l'),
    LandmarkDefinition('asis_l',
                       'Left anterior superior iliac spine',
                       'asis_r'),
    LandmarkDefinition('asis_r',
                       'Right anterior superior iliac spine',
                       'asis_l'),
    LandmarkDefinition('trochanterion_l',
                       'Left trochanterion: top of the greater trochanter (lateral hip)',
                       'trochanterion_r'),
    LandmarkDefinition('trochanterion_r',
                       'Right trochanterion: top of the greater trochanter (lateral hip)',
                       'trochanterion_l'),
    LandmarkDefinition('femoral_lateral_epicondyle_l',
                       'Left lateral femoral epicondyle (lateral knee)',
                       'femoral_lateral_epicondyle_r'),
    LandmarkDefinition('femoral_lateral_epicondyle_r',
                       'Right lateral femoral epicondyle (lateral knee)',
                       'femoral_lateral_epicondyle_l'),
    LandmarkDefinition('lateral_malleolus_l',
                       'Left lateral malleolus (outer ankle bone)',
                       'lateral_malleolus_r'),
    LandmarkDefinition('lateral_malleolus_r',
                       'Right lateral malleolus (outer ankle bone)',
                       'lateral_malleolus_l'),
    LandmarkDefinition('digit_ii_l',
                       'Left digit II: tip of the second toe',
                       'digit_ii_r'),
    LandmarkDefinition('digit_ii_r',
                       'Right digit II: tip of the second toe',
                       'digit_ii_l'),
    LandmarkDefinition('calcaneus_posterior_l',
                       'Left calcaneus posterior: most posterior point of the heel',
                       'calcaneus_posterior_r'),
    LandmarkDefinition('calcaneus_posterior_r',
                       'Right calcaneus posterior: most posterior point of the heel',
                       'calcaneus_posterior_l'),
)

DEFAULT_LANDMARK_NAMES: Tuple[str, ...] = tuple(d.name for d in DEFAULT_LANDMARKS)


# --------------------------------------------------------------------------- names, definitions

# The CAESAR anthropometric landmark set (the 73 points of the Civilian American and European
# Surface Anthropometry Resource survey, in the survey's order; left/right pairs as one entry):
# definitions only, in this project's naming (the standard set's names where the point is the same).
_CAESAR_TABLE = (
    # (name, description, bilateral) -- a bilateral entry gives name_l and name_r
    ("sellion", "Deepest point of the nasal bridge between the eyes", False),
    ("infraorbitale", "Lowest point of the lower rim of the eye socket", True),
    ("supramenton", "Deepest point of the chin's concavity below the lower lip", False),
    ("tragion", "Notch just above the tragus of the ear", True),
    ("gonion", "Corner of the lower jaw (angle of the mandible)", True),
    ("nuchale", "Lowest point of the back of the skull in the midline (nape)", False),
    ("clavicale", "Top of the medial end of the collarbone", True),
    ("suprasternale", "Jugular notch, top of the sternum between the clavicles", False),
    ("thelion", "Nipple, or the bust point (most prominent point of the breast)", True),
    ("substernale", "Lowest point of the sternum in the midline", False),
    ("rib_10", "Lowest point of the 10th rib on the side of the chest", True),
    ("asis", "Anterior superior iliac spine (front point of the hip bone)", True),
    ("iliocristale", "Highest point of the iliac crest on the side of the waist", True),
    ("trochanterion", "Top of the greater trochanter (lateral hip)", True),
    ("cervicale", "Tip of the spinous process of the 7th cervical vertebra (back of neck base)", False),
    ("rib_10_midspine", "Point of the spine level with the 10th ribs", False),
    ("psis", "Posterior superior iliac spine (dimple over the back of the pelvis)", True),
    ("waist_preferred_posterior", "Back of the waist at the preferred (natural) waist level", False),
    ("acromion", "Lateral tip of the shoulder (acromial process)", True),
    ("axilla_anterior", "Front fold of the armpit, where the arm meets the chest", True),
    ("radial_styloid", "Thumb-side bony point of the wrist", True),
    ("axilla_posterior", "Back fold of the armpit, where the arm meets the back", True),
    ("olecranon", "Posterior tip of the elbow", True),
    ("humeral_lateral_epicondyle", "Outer bony point of the elbow (lateral epicondyle of the humerus)", True),
    ("humeral_medial_epicondyle", "Inner bony point of the elbow (medial epicondyle of the humerus)", True),
    ("radiale", "Top of the head of the radius at the outer elbow", True),
    ("metacarpal_phalangeal_ii", "Knuckle of the index finger (2nd metacarpal-phalangeal joint)", True),
    ("dactylion", "Tip of the middle finger", True),
    ("ulnar_styloid", "Little-finger-side bony point of the wrist", True),
    ("metacarpal_phalangeal_v", "Knuckle of the little finger (5th metacarpal-phalangeal joint)", True),
    ("knee_crease", "Middle of the crease at the back of the knee", True),
    ("femoral_lateral_epicondyle", "Lateral femoral epicondyle (outer knee)", True),
    ("femoral_medial_epicondyle", "Medial femoral epicondyle (inner knee)", True),
    ("metatarsal_phalangeal_v", "Outer side of the foot at the little toe's joint (5th metatarsal head)", True),
    ("lateral_malleolus", "Lateral malleolus (outer ankle bone)", True),
    ("medial_malleolus", "Medial malleolus (inner ankle bone)", True),
    ("sphyrion", "Lowest point of the medial malleolus' front edge, at the top of the foot's inner side", True),
    ("metatarsal_phalangeal_i", "Inner side of the foot at the big toe's joint (1st metatarsal head)", True),
    ("calcaneus_posterior", "Most posterior point of the heel", True),
    ("digit_ii", "Tip of the second toe", True),
    ("crotch", "Highest point between the legs (crotch)", False),
)


def _caesar_definitions() -> Tuple[LandmarkDefinition, ...]:
    out = []
    for name, desc, bilateral in _CAESAR_TABLE:
        if not bilateral:
            out.append(LandmarkDefinition(name, desc[0].upper() + desc[1:], None))
            continue
        for side, other, word in (("_l", "_r", "Left"), ("_r", "_l", "Right")):
            out.append(LandmarkDefinition(name + side, f"{word}: {desc[0].lower() + desc[1:]}", name + other))
    return tuple(out)


#: The 73 CAESAR anthropometric landmarks (definitions only: names, one-line descriptions, mirrors).
CAESAR_LANDMARKS: Tuple[LandmarkDefinition, ...] = _caesar_definitions()

#: The named landmark sets: "standard" (the 25 of the simulated population), "caesar" (the 73).
LANDMARK_SETS: Dict[str, Tuple[LandmarkDefinition, ...]] = {"standard": DEFAULT_LANDMARKS,
                                                              "caesar": CAESAR_LANDMARKS}


def landmark_set(name: str) -> Tuple[LandmarkDefinition, ...]:
    """A named landmark set (LANDMARK_SETS): "standard" or "caesar"."""
    try:
        return LANDMARK_SETS[name]
    except KeyError:
        raise ValueError(f"no landmark set named {name!r}; the sets are {', '.join(LANDMARK_SETS)}") from None


def validate_landmark_names(names: Iterable[str], *, source: str = "landmark names") -> List[str]:
    """Check user-defined landmark names: non-empty strings (no surrounding blanks), unique.

    Returns the names as a list; raises LandmarkError naming the offending entry.
    """
    out: List[str] = []
    seen = set()
    for i, name in enumerate(names):
        if not isinstance(name, str):
            raise LandmarkError(f"{source}: landmark {i + 1} has a name of type "
                                f"{type(name).__name__}, not a string")
        if not name.strip():
            raise LandmarkError(f"{source}: landmark {i + 1} has an empty name")
        if name != name.strip():
            raise LandmarkError(f"{source}: landmark name {name!r} begins or ends with blanks")
        if name in seen:
            raise LandmarkError(f"{source}: landmark name {name!r} appears more than once")
        seen.add(name)
        out.append(name)
    return out


def validate_landmark_definitions(definitions: Sequence[LandmarkDefinition], *,
                                  source: str = "landmark definitions") -> None:
    """Names valid and unique; every mirror names another defined landmark that mirrors back."""
    validate_landmark_names([d.name for d in definitions], source=source)
    by_name = {d.name: d for d in definitions}
    for d in definitions:
        if d.mirror is None:
            continue
        if d.mirror == d.name:
            raise LandmarkError(f"{source}: landmark {d.name!r} names itself as its mirror")
        partner = by_name.get(d.mirror)
        if partner is None:
            raise LandmarkError(f"{source}: landmark {d.name!r} has mirror {d.mirror!r}, "
                                f"which is not defined")
        if partner.mirror != d.name:
            raise LandmarkError(f"{source}: landmark {d.name!r} has mirror {d.mirror!r}, but "
                                f"{d.mirror!r} has mirror {partner.mirror!r}")


def read_landmark_definitions(path: PathLike) -> List[LandmarkDefinition]:
    """Read a definition list: [{"name", "description", "mirror"}, ...] (or a list of names).

    Also accepts {"landmarks": [...]}. Validated with validate_landmark_definitions.
    """
    path = Path(path)
    data = _load_json(path)
    if isinstance(data, dict) and isinstance(data.get("landmarks"), list):
        data = data["landmarks"]
    if not isinstance(data, list):
        raise LandmarkError(f"{path}: a landmark definition file must hold a JSON list of "
                            f'{{"name", "description", "mirror"}} entries')
    defs = []
    for i, entry in enumerate(data):
        if isinstance(entry, str):
            defs.append(LandmarkDefinition(entry))
            continue
        if not isinstance(entry, dict) or "name" not in entry:
            raise LandmarkError(f"{path}: entry {i + 1} is not an object with a 'name'")
        desc = entry.get("description") or ""
        mirror = entry.get("mirror")
        if not isinstance(desc, str):
            raise LandmarkError(f"{path}: entry {i + 1} has a description that is not a string")
        if mirror is not None and not isinstance(mirror, str):
            raise LandmarkError(f"{path}: entry {i + 1} has a mirror that is not a string or null")
        defs.append(LandmarkDefinition(entry["name"], desc, mirror))
    validate_landmark_definitions(defs, source=str(path))
    return defs


def mirror_partner(name: str, definitions: Optional[Sequence[LandmarkDefinition]] = None) -> Optional[str]:
    """The left/right partner of `name`, or None for a midline landmark.

    Looks `name` up in `definitions` (default DEFAULT_LANDMARKS); a name not defined there
    follows the suffix convention `_l` <-> `_r` (also `_left` <-> `_right`).
    """
    defs = DEFAULT_LANDMARKS if definitions is None else definitions
    for d in defs:
        if d.name == name:
            return d.mirror
    for a, b in (("_l", "_r"), ("_left", "_right"), ("_L", "_R")):
        if name.endswith(a) and len(name) > len(a):
            return name[: -len(a)] + b
        if name.endswith(b) and len(name) > len(b):
            return name[: -len(b)] + a
    return None


# --------------------------------------------------------------------------- reading

def _load_json(path: Path):
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"landmark file not found: {path}") from None
    except UnicodeDecodeError as exc:
        raise LandmarkError(f"{path}: not a UTF-8 text file (byte {exc.start} cannot be decoded); "
                            f"a landmark file is JSON text") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise LandmarkError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, "
                            f"column {exc.colno})") from None


def _point(path, name, value) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise LandmarkError(f"{path}: landmark {name!r} is not a list of 3 numbers") from None
    if p.shape != (3,):
        raise LandmarkError(f"{path}: landmark {name!r} must be a list of 3 numbers [x, y, z], "
                            f"got {np.asarray(value).tolist()!r}")
    if not np.isfinite(p).all():
        raise LandmarkError(f"{path}: landmark {name!r} has a non-finite coordinate {p.tolist()}")
    return p


def _read_json_landmarks(path: Path) -> Landmarks:
    data = _load_json(path)
    if not isinstance(data, dict):
        raise LandmarkError(f'{path}: expected {{"units": "mm", "landmarks": {{name: [x, y, z]}}}}')
    lms = data.get("landmarks", None)
    if lms is None:  # tolerate a bare {name: [x, y, z]} mapping
        lms = {k: v for k, v in data.items() if k != "units"}
    if not isinstance(lms, dict):
        raise LandmarkError(f'{path}: "landmarks" must be an object {{name: [x, y, z]}}')
    units = data.get("units", "mm")
    if not isinstance(units, str):
        raise LandmarkError(f'{path}: "units" must be a string such as "mm"')
    validate_landmark_names(lms.keys(), source=str(path))
    return {name: _point(path, name, v) for name, v in lms.items() if v is not None}


def _read_pp(path: Path) -> Landmarks:
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise FileNotFoundError(f"landmark file not found: {path}") from None
    except ET.ParseError as exc:
        raise LandmarkError(f"{path}: not a valid MeshLab picked-points file ({exc})") from None
    if root.tag != "PickedPoints":
        raise LandmarkError(f"{path}: not a MeshLab picked-points file (root element "
                            f"<{root.tag}>, expected <PickedPoints>)")
    out: Landmarks = {}
    for i, pt in enumerate(root.iter("point")):
        active = pt.get("active", "1").strip().lower()
        if active in ("0", "false", "no"):
            continue
        name = pt.get("name")
        if name is None or not name.strip():
            raise LandmarkError(f"{path}: point {i + 1} has no name")
        if name in out:
            raise LandmarkError(f"{path}: landmark name {name!r} appears more than once")
        coords = []
        for axis in ("x", "y", "z"):
            s = pt.get(axis)
            if s is None:
                raise LandmarkError(f"{path}: landmark {name!r} has no {axis} coordinate")
            try:
                coords.append(float(s))
            except ValueError:
                raise LandmarkError(f"{path}: landmark {name!r} has a {axis} coordinate "
                                    f"{s!r} that is not a number") from None
        out[name] = _point(path, name, coords)
    return out


def read_landmarks(path: PathLike) -> Landmarks:
    """Read landmarks from `<stem>.landmarks.json` (or any .json of that shape) or MeshLab `.pp`.

    Returns {name: (3,) float64} in file order. Raises LandmarkError naming the file and,
    where it applies, the landmark.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        return _read_json_landmarks(path)
    if suffix == ".pp":
        return _read_pp(path)
    raise LandmarkError(f"{path}: unsupported landmark format {path.suffix!r}; use .landmarks.json or .pp")


def read_landmark_units(path: PathLike) -> Optional[str]:
    """The units a landmark file declares ("mm" when a .landmarks.json leaves them out), or None
    when the format has none (MeshLab .pp) or the file cannot say (read_landmarks reports why)."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        return None
    try:
        data = _load_json(path)
    except (OSError, LandmarkError):
        return None
    units = data.get("units", "mm") if isinstance(data, dict) else None
    return units if isinstance(units, str) else None


# --------------------------------------------------------------------------- writing

def _checked(landmarks: Mapping[str, object], target) -> Landmarks:
    validate_landmark_names(landmarks.keys(), source=f"landmarks for {target}")
    return {name: _point(f"landmarks for {target}", name, v) for name, v in landmarks.items()}


def write_landmarks(path: PathLike, landmarks: Mapping[str, object], units: str = "mm", *,
                    mesh_name: Optional[str] = None) -> None:
    """Write landmarks atomically as .json ({"units", "landmarks"}) or MeshLab .pp, by suffix.

    Coordinates are written with full float64 precision (exact round trip). A .pp file has no
    units field; `mesh_name` (optional) fills MeshLab's DataFileName.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".pp"):
        raise LandmarkError(f"{path}: unsupported landmark format {path.suffix!r}; use .landmarks.json or .pp")
    if not isinstance(units, str) or not units:
        raise ValueError("units must be a non-empty string such as 'mm'")
    pts = _checked(landmarks, path)
    if suffix == ".json":
        doc = {"units": units, "landmarks": {k: [float(c) for c in v] for k, v in pts.items()}}
        with atomic_write(path, "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        return
    root = ET.Element("PickedPoints")
    dd = ET.SubElement(root, "DocumentData")
    ET.SubElement(dd, "DataFileName", name=mesh_name or "")
    ET.SubElement(dd, "templateName", name="")
    for name, p in pts.items():
        ET.SubElement(root, "point", x=repr(float(p[0])), y=repr(float(p[1])), z=repr(float(p[2])),
                      active="1", name=name)
    ET.indent(root, space=" ")
    body = ET.tostring(root, encoding="unicode")
    with atomic_write(path, "w") as f:
        f.write("<!DOCTYPE PickedPoints>\n")
        f.write(body)
        f.write("\n")


def write_predicted_landmarks(path: PathLike, landmarks: Mapping[str, object], confidence: Mapping[str, float],
                              *, units: str = "mm", given: Iterable[str] = (), info: Optional[dict] = None) -> None:
    """Write predicted landmarks atomically as `.landmarks.json`: the usual {"units", "landmarks"}
    (any reader of the format reads them) plus {"predicted": {"confidence": {name: c}, "given":
    [names placed by hand], ...info}}. A landmark not in "given" is predicted, not yet confirmed."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise LandmarkError(f"{path}: predicted landmarks are written as .landmarks.json (they carry confidences)")
    pts = _checked(landmarks, path)
    missing = [n for n in pts if n not in confidence]
    if missing:
        raise ValueError(f"{path}: no confidence for landmark {missing[0]!r}")
    pred = {"confidence": {n: float(confidence[n]) for n in pts}, "given": [n for n in given if n in pts]}
    pred.update(info or {})
    doc = {"units": units, "landmarks": {k: [float(c) for c in v] for k, v in pts.items()}, "predicted": pred}
    with atomic_write(path, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")


def read_prediction_info(path: PathLike) -> Optional[dict]:
    """The "predicted" part of a landmark file written by write_predicted_landmarks ({"confidence":
    {name: c}, "given": [...], ...}), or None for a file of placed landmarks only."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        return None
    data = _load_json(path)
    pred = data.get("predicted") if isinstance(data, dict) else None
    if pred is None:
        return None
    if not isinstance(pred, dict) or not isinstance(pred.get("confidence", {}), dict):
        raise LandmarkError(f'{path}: "predicted" must be an object with "confidence": {{name: number}}')
    return pred


# --------------------------------------------------------------------------- lookup, matching

def find_landmark_file(mesh_path: PathLike) -> Optional[Path]:
    """The landmark file next to a mesh: `<stem>.landmarks.json`, then `<stem>.pp`, then
    MeshLab's default `<stem>_picked_points.pp`; None when there is none."""
    mesh_path = Path(mesh_path)
    folder, stem = mesh_path.parent, mesh_path.stem
    for name in (f"{stem}.landmarks.json", f"{stem}.pp", f"{stem}_picked_points.pp"):
        candidate = folder / name
        if candidate.is_file():
            return candidate
    return None


def match_landmarks(template_lms: Mapping[str, object], scan_lms: Mapping[str, object], *,
                    scan_label: str, min_common: int = 8
                    ) -> Tuple[List[str], np.ndarray, np.ndarray]:
    """Landmarks present on both the template and the scan, in template order.

    Returns (names, src (n,3) template positions, dst (n,3) scan positions), float64.
    Raises LandmarkError naming `scan_label` (the scan file) and the missing landmarks when
    fewer than `min_common` are shared, or naming a landmark with a non-finite coordinate.
    """
    if int(min_common) < 1:
        raise ValueError(f"min_common must be at least 1, got {min_common}")
    names = [n for n in template_lms if n in scan_lms]
    if len(names) < min_common:
        missing = [n for n in template_lms if n not in scan_lms]
        shown = ", ".join(missing[:30]) + (", ..." if len(missing) > 30 else "")
        raise LandmarkError(
            f"{scan_label}: only {len(names)} of the template's {len(template_lms)} landmarks are "
            f"on the scan and at least {min_common} are needed; missing: {shown or '(none)'}")
    src = np.empty((len(names), 3), dtype=np.float64)
    dst = np.empty((len(names), 3), dtype=np.float64)
    for i, n in enumerate(names):
        src[i] = _point("template", n, template_lms[n])
        dst[i] = _point(scan_label, n, scan_lms[n])
    return names, src, dst
