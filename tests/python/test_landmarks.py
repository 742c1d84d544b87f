"""landmarks: definitions, .landmarks.json and MeshLab .pp round trips, matching, bad inputs."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bodymodel.core.landmarks import (
    DEFAULT_LANDMARK_NAMES,
    DEFAULT_LANDMARKS,
    LandmarkDefinition,
    LandmarkError,
    find_landmark_file,
    match_landmarks,
    mirror_partner,
    read_landmark_definitions,
    read_landmarks,
    validate_landmark_definitions,
    validate_landmark_names,
    write_landmarks,
)


def sample():
    rng = np.random.default_rng(3)
    return {name: rng.normal(size=3) * 500 for name in DEFAULT_LANDMARK_NAMES[:10]}


# ----------------------------------------------------------------------------- definitions

def test_default_landmarks():
    assert len(DEFAULT_LANDMARKS) == 25
    assert DEFAULT_LANDMARK_NAMES[:5] == ("vertex", "pronasale", "sellion", "cervicale", "suprasternale")
    assert DEFAULT_LANDMARK_NAMES[-1] == "calcaneus_posterior_r"
    validate_landmark_definitions(DEFAULT_LANDMARKS)  # unique names, symmetric mirrors
    for d in DEFAULT_LANDMARKS:
        assert d.description
        assert (d.mirror is None) == (not d.name.endswith(("_l", "_r")))


def test_defaults_match_shared_definition_file(shared_bodies):
    defs = read_landmark_definitions(shared_bodies / "population" / "landmarks.json")
    assert defs == list(DEFAULT_LANDMARKS)


def test_read_definition_file_forms(tmp_path):
    p = tmp_path / "defs.json"
    p.write_text(json.dumps([{"name": "a_l", "description": "left a", "mirror": "a_r"},
                             {"name": "a_r", "mirror": "a_l"}, "tip"]))
    assert read_landmark_definitions(p) == [LandmarkDefinition("a_l", "left a", "a_r"),
                                            LandmarkDefinition("a_r", "", "a_l"),
                                            LandmarkDefinition("tip")]
    p.write_text(json.dumps({"landmarks": [{"name": "x"}]}))
    assert read_landmark_definitions(p) == [LandmarkDefinition("x")]


@pytest.mark.parametrize("content,message", [
    ([{"name": "a"}, {"name": "a"}], "landmark name 'a' appears more than once"),
    ([{"name": ""}], "landmark 1 has an empty name"),
    ([{"name": " a"}], "landmark name ' a' begins or ends with blanks"),
    ([{"name": 3}], "landmark 1 has a name of type int, not a string"),
    ([{"name": "a_l", "mirror": "a_r"}], "landmark 'a_l' has mirror 'a_r', which is not defined"),
    ([{"name": "a_l", "mirror": "a_r"}, {"name": "a_r", "mirror": None}],
     "landmark 'a_l' has mirror 'a_r', but 'a_r' has mirror None"),
    ([{"name": "a", "mirror": "a"}], "landmark 'a' names itself as its mirror"),
    ([{"description": "x"}], "entry 1 is not an object with a 'name'"),
    ({"a": 1}, "a landmark definition file must hold a JSON list"),
])
def test_bad_definition_files(tmp_path, content, message):
    p = tmp_path / "defs.json"
    p.write_text(json.dumps(content))
    with pytest.raises(LandmarkError) as e:
        read_landmark_definitions(p)
    assert message in str(e.value) and str(p) in str(e.value)


def test_validate_names():
    assert validate_landmark_names(["a", "b"]) == ["a", "b"]
    with pytest.raises(LandmarkError, match="my points: landmark name 'b' appears more than once"):
        validate_landmark_names(["a", "b", "b"], source="my points")
    with pytest.raises(LandmarkError, match="landmark 2 has an empty name"):
        validate_landmark_names(["a", "  "])


def test_mirror_partner():
    assert mirror_partner("acromion_l") == "acromion_r"
    assert mirror_partner("calcaneus_posterior_r") == "calcaneus_posterior_l"
    assert mirror_partner("vertex") is None
    assert mirror_partner("knee_left") == "knee_right"  # suffix convention for user names
    assert mirror_partner("elbow_r") == "elbow_l"
    assert mirror_partner("navel") is None
    assert mirror_partner("_l") is None
    custom = [LandmarkDefinition("p", mirror="q"), LandmarkDefinition("q", mirror="p")]
    assert mirror_partner("p", custom) == "q"


# ----------------------------------------------------------------------------- files

@pytest.mark.parametrize("name", ["s.landmarks.json", "s.pp"])
def test_round_trip_exact(tmp_path, name):
    lms = sample()
    p = tmp_path / name
    write_landmarks(p, lms)
    back = read_landmarks(p)
    assert list(back) == list(lms)  # order kept
    for k in lms:
        assert back[k].dtype == np.float64 and back[k].shape == (3,)
        np.testing.assert_array_equal(back[k], lms[k])


def test_json_format_on_disk(tmp_path):
    p = tmp_path / "s.landmarks.json"
    write_landmarks(p, {"vertex": [1, 2, 3.5]}, units="mm")
    assert json.loads(p.read_text()) == {"units": "mm", "landmarks": {"vertex": [1.0, 2.0, 3.5]}}


def test_pp_format_and_inactive_points(tmp_path):
    p = tmp_path / "s.pp"
    write_landmarks(p, {"vertex": [1, 2, 3]}, mesh_name="s.ply")
    text = p.read_text()
    assert text.startswith("<!DOCTYPE PickedPoints>\n<PickedPoints>")
    assert '<DataFileName name="s.ply" />' in text
    assert '<point x="1.0" y="2.0" z="3.0" active="1" name="vertex" />' in text
    # a file as MeshLab writes it, with an inactive point
    p.write_text("""<!DOCTYPE PickedPoints>
<PickedPoints>
 <DocumentData>
  <DateTime time="10:00:00" date="2024-01-01"/>
  <User name="someone"/>
  <DataFileName name="scan.ply"/>
  <templateName name=""/>
 </DocumentData>
 <point x="1.5" y="-2" z="3e2" active="1" name="sellion"/>
 <point x="0" y="0" z="0" active="0" name="vertex"/>
 <point y="5" x="4" z="6" name="pronasale"/>
</PickedPoints>
""")
    lms = read_landmarks(p)
    assert list(lms) == ["sellion", "pronasale"]
    np.testing.assert_array_equal(lms["sellion"], [1.5, -2.0, 300.0])
    np.testing.assert_array_equal(lms["pronasale"], [4, 5, 6])


def test_json_null_means_not_placed(tmp_path):
    p = tmp_path / "s.landmarks.json"
    p.write_text(json.dumps({"units": "mm", "landmarks": {"vertex": [1, 2, 3], "sellion": None}}))
    assert list(read_landmarks(p)) == ["vertex"]


def test_real_scan_landmarks(shared_bodies):
    p = shared_bodies / "population" / "scans" / "mh000.landmarks.json"
    lms = read_landmarks(p)
    assert set(lms) <= set(DEFAULT_LANDMARK_NAMES) and len(lms) >= 20
    assert find_landmark_file(p.with_name("mh000.ply")) == p


@pytest.mark.parametrize("text,message", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", 'expected {"units": "mm", "landmarks": {name: [x, y, z]}}'),
    ('{"units": "mm", "landmarks": [1]}', '"landmarks" must be an object'),
    ('{"units": 3, "landmarks": {}}', '"units" must be a string'),
    ('{"landmarks": {"vertex": [1, 2]}}', "landmark 'vertex' must be a list of 3 numbers [x, y, z], got [1, 2]"),
    ('{"landmarks": {"vertex": "abc"}}', "landmark 'vertex' is not a list of 3 numbers"),
    ('{"landmarks": {"vertex": [1, 2, NaN]}}', "landmark 'vertex' has a non-finite coordinate"),
    ('{"landmarks": {"": [1, 2, 3]}}', "landmark 1 has an empty name"),
])
def test_bad_json_landmarks(tmp_path, text, message):
    p = tmp_path / "s.landmarks.json"
    p.write_text(text)
    with pytest.raises(LandmarkError) as e:
        read_landmarks(p)
    assert message in str(e.value) and str(p) in str(e.value)


@pytest.mark.parametrize("body,message", [
    ('<point x="1" y="2" z="3" active="1"/>', "point 1 has no name"),
    ('<point x="1" y="2" active="1" name="a"/>', "landmark 'a' has no z coordinate"),
    ('<point x="1" y="two" z="3" name="a"/>', "landmark 'a' has a y coordinate 'two' that is not a number"),
    ('<point x="1" y="2" z="inf" name="a"/>', "landmark 'a' has a non-finite coordinate"),
    ('<point x="1" y="2" z="3" name="a"/><point x="1" y="2" z="3" name="a"/>',
     "landmark name 'a' appears more than once"),
    ('<point x="1"', "not a valid MeshLab picked-points file"),
])
def test_bad_pp(tmp_path, body, message):
    p = tmp_path / "s.pp"
    p.write_text(f"<!DOCTYPE PickedPoints>\n<PickedPoints>{body}</PickedPoints>\n")
    with pytest.raises(LandmarkError) as e:
        read_landmarks(p)
    assert message in str(e.value) and str(p) in str(e.value)
    p.write_text("<Other/>")
    with pytest.raises(LandmarkError, match="root element <Other>, expected <PickedPoints>"):
        read_landmarks(p)


def test_unsupported_and_missing(tmp_path):
    with pytest.raises(LandmarkError, match=r"unsupported landmark format '\.txt'"):
        read_landmarks(tmp_path / "a.txt")
    with pytest.raises(FileNotFoundError, match="landmark file not found"):
        read_landmarks(tmp_path / "a.landmarks.json")
    with pytest.raises(FileNotFoundError, match="landmark file not found"):
        read_landmarks(tmp_path / "a.pp")
    with pytest.raises(LandmarkError, match=r"unsupported landmark format '\.csv'"):
        write_landmarks(tmp_path / "a.csv", {"a": [1, 2, 3]})


def test_write_rejects_bad_landmarks_and_leaves_nothing(tmp_path):
    with pytest.raises(LandmarkError, match="landmark 'a' has a non-finite coordinate"):
        write_landmarks(tmp_path / "a.landmarks.json", {"a": [1, np.nan, 3]})
    with pytest.raises(LandmarkError, match="landmark 1 has an empty name"):
        write_landmarks(tmp_path / "a.pp", {"": [1, 2, 3]})
    assert list(tmp_path.iterdir()) == []


def test_find_landmark_file(tmp_path):
    mesh = tmp_path / "scan7.ply"
    assert find_landmark_file(mesh) is None
    (tmp_path / "scan7_picked_points.pp").write_text("<PickedPoints/>")
    assert find_landmark_file(mesh) == tmp_path / "scan7_picked_points.pp"
    (tmp_path / "scan7.pp").write_text("<PickedPoints/>")
    assert find_landmark_file(mesh) == tmp_path / "scan7.pp"
    (tmp_path / "scan7.landmarks.json").write_text("{}")
    assert find_landmark_file(mesh) == tmp_path / "scan7.landmarks.json"


# ----------------------------------------------------------------------------- matching

def test_match_landmarks_template_order():
    template = {n: np.full(3, float(i)) for i, n in enumerate(DEFAULT_LANDMARK_NAMES)}
    scan = {n: np.full(3, 100.0 + i) for i, n in enumerate(reversed(DEFAULT_LANDMARK_NAMES[2:]))}
    scan["extra_point"] = np.zeros(3)
    names, src, dst = match_landmarks(template, scan, scan_label="s.ply")
    assert names == list(DEFAULT_LANDMARK_NAMES[2:])
    assert src.shape == dst.shape == (23, 3) and src.dtype == dst.dtype == np.float64
    np.testing.assert_array_equal(src[:, 0], np.arange(2, 25))
    np.testing.assert_array_equal(dst[0], scan[names[0]])


def test_match_landmarks_too_few():
    template = {n: np.zeros(3) for n in DEFAULT_LANDMARK_NAMES}
    scan = {n: np.ones(3) for n in DEFAULT_LANDMARK_NAMES[:7]}
    with pytest.raises(LandmarkError) as e:
        match_landmarks(template, scan, scan_label="/data/mh007.ply")
    msg = str(e.value)
    assert msg.startswith("/data/mh007.ply: only 7 of the template's 25 landmarks are on the scan "
                          "and at least 8 are needed; missing: ")
    assert "missing: olecranon_l, olecranon_r, radial_styloid_l" in msg and "acromion" not in msg
    assert msg.endswith("calcaneus_posterior_l, calcaneus_posterior_r")
    names, _, _ = match_landmarks(template, scan, scan_label="x", min_common=7)
    assert len(names) == 7
    with pytest.raises(ValueError, match="min_common must be at least 1"):
        match_landmarks(template, scan, scan_label="x", min_common=0)


def test_match_landmarks_non_finite():
    template = {n: np.zeros(3) for n in DEFAULT_LANDMARK_NAMES[:10]}
    scan = {n: [1.0, 2.0, 3.0] for n in DEFAULT_LANDMARK_NAMES[:10]}
    scan["sellion"] = [1.0, np.inf, 3.0]
    with pytest.raises(LandmarkError, match="mh001.ply: landmark 'sellion' has a non-finite coordinate"):
        match_landmarks(template, scan, scan_label="mh001.ply")
    scan["sellion"] = [1.0, 2.0, 3.0]
    template["vertex"] = np.array([np.nan, 0, 0])
    with pytest.raises(LandmarkError, match="template: landmark 'vertex' has a non-finite coordinate"):
        match_landmarks(template, scan, scan_label="mh001.ply")
