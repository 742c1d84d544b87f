"""model_file: .npz round trip without pickle, validation on save and load, clear messages."""
from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pytest

from bodymodel.core.model_file import (
    FORMAT_VERSION,
    BodyModelData,
    ModelFileError,
    load_model,
    save_model,
)


def make_model(k=12, t=3):
    rng = np.random.default_rng(7)
    return BodyModelData(
        mean=rng.normal(size=(k, 3)),
        components=rng.normal(size=(t, k, 3)),
        variances=np.array([9.0, 4.0, 1.0])[:t],
        explained_ratio=np.array([0.6, 0.3, 0.1])[:t],
        faces=np.array([[0, 1, 2], [2, 3, 4], [k - 3, k - 2, k - 1]], dtype=np.int32),
        landmark_names=["vertex", "sellion", "acromion_l"],
        template_landmarks=rng.normal(size=(3, 3)),
        metadata={"units": "mm", "n_subjects": np.int64(40), "subjects": ["mh000", "mh001"],
                  "options": {"kernel": "r2logr2", "smoothing": 0.0}, "ratio": np.float32(0.5)},
        extras={"joint_regressor": rng.random((5, k)), "flags": np.array([True, False]),
                "labels": np.array(["head", "arm"])},
    )


def test_round_trip(tmp_path):
    m = make_model()
    p = tmp_path / "model.npz"
    save_model(p, m)
    back = load_model(p)
    for f in ("mean", "components", "variances", "explained_ratio", "faces", "template_landmarks"):
        np.testing.assert_array_equal(getattr(back, f), getattr(m, f))
    assert back.mean.dtype == np.float64 and back.faces.dtype == np.int32
    assert back.landmark_names == ["vertex", "sellion", "acromion_l"]
    assert all(type(n) is str for n in back.landmark_names)
    assert back.metadata == {"units": "mm", "n_subjects": 40, "subjects": ["mh000", "mh001"],
                             "options": {"kernel": "r2logr2", "smoothing": 0.0}, "ratio": 0.5}
    assert set(back.extras) == {"joint_regressor", "flags", "labels"}
    for k, v in m.extras.items():
        np.testing.assert_array_equal(back.extras[k], v)
        assert back.extras[k].dtype == v.dtype
    assert back.n_components == 3 and back.n_vertices == 12
    np.testing.assert_allclose(back.reconstruct([1.0, -2.0]),
                               m.mean + m.components[0] - 2 * m.components[1])
    assert list(tmp_path.iterdir()) == [p]


def test_file_is_plain_npz_without_pickle(tmp_path):
    p = tmp_path / "model.npz"
    save_model(p, make_model())
    with np.load(p, allow_pickle=False) as z:
        assert int(z["format_version"]) == FORMAT_VERSION == 1
        assert z["landmark_names"].dtype.kind == "U"
        assert json.loads(str(z["metadata_json"]))["units"] == "mm"
        assert "extra.joint_regressor" in z.files
        assert all(z[k].dtype.kind != "O" for k in z.files)


def test_empty_landmarks_and_zero_components(tmp_path):
    m = dataclasses.replace(make_model(), components=np.zeros((0, 12, 3)), variances=np.zeros(0),
                            explained_ratio=np.zeros(0), landmark_names=[],
                            template_landmarks=np.zeros((0, 3)), metadata={}, extras={})
    save_model(tmp_path / "m.npz", m)
    back = load_model(tmp_path / "m.npz")
    assert back.n_components == 0 and back.landmark_names == [] and back.template_landmarks.shape == (0, 3)


@pytest.mark.parametrize("change,message", [
    ({"mean": np.zeros((12, 2))}, "mean must have shape (k, 3) with k > 0, got (12, 2)"),
    ({"components": np.zeros((3, 11, 3))},
     "components has shape (3, 11, 3) but the mean has 12 vertices; expected (t, 12, 3)"),
    ({"components": np.zeros((3, 36))}, "components must have 3 dimensions, got shape (3, 36)"),
    ({"variances": np.ones(2)}, "variances has length 2 but there are 3 components"),
    ({"variances": np.array([1.0, -1e-3, 0.0])}, "variances must be >= 0; variance 1 is -0.001"),
    ({"explained_ratio": np.ones(4)}, "explained_ratio has length 4 but there are 3 components"),
    ({"faces": np.array([[0, 1, 12]])}, "face index 12 out of range for 12 vertices"),
    ({"faces": np.array([[0, 1, 2.0]])}, "faces must be integer vertex indices"),
    ({"mean": np.full((12, 3), np.nan)}, "mean contains a non-finite value (NaN or inf)"),
    ({"template_landmarks": np.zeros((2, 3))},
     "template_landmarks has shape (2, 3) but there are 3 landmark names; expected (3, 3)"),
    ({"landmark_names": ["a", "a", "b"]}, "landmark name 'a' appears more than once"),
    ({"landmark_names": ["a", "", "b"]}, "landmark name '' is not a non-empty string"),
    ({"metadata": {"x": object()}}, "metadata is not JSON serialisable"),
    ({"metadata": {"x": float("nan")}}, "metadata is not JSON serialisable"),
    ({"extras": {"bad/name": np.zeros(2)}}, "extra array name 'bad/name' must use letters"),
    ({"extras": {"obj": np.array([{}, 1], dtype=object)}}, "extra array 'obj' has dtype object"),
])
def test_save_rejects_bad_models(tmp_path, change, message):
    p = tmp_path / "m.npz"
    with pytest.raises(ModelFileError) as e:
        save_model(p, dataclasses.replace(make_model(), **change))
    assert message in str(e.value)
    assert str(e.value).startswith(f"cannot save model to {p}: ")
    assert list(tmp_path.iterdir()) == []  # nothing written


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    np.savez(dst, **arrays)


@pytest.mark.parametrize("changes,message", [
    ({"format_version": np.array(2)}, "written in model format version 2; this bodymodel reads version 1"),
    ({"format_version": np.array(0)}, "invalid model format version 0"),
    ({"format_version": np.array("1")}, "format_version must be an integer scalar"),
    ({"components": None}, "not a bodymodel model file or damaged: it lacks components"),
    ({"components": np.zeros((3, 12, 2))}, "components has shape (3, 12, 2) but the mean has 12 vertices"),
    ({"variances": -np.ones(3)}, "variances must be >= 0"),
    ({"faces": np.array([[0, 1, 99]], dtype=np.int32)}, "face index 99 out of range for 12 vertices"),
    ({"landmark_names": np.array([1, 2, 3])}, "landmark_names must be a 1-D unicode array"),
    ({"metadata_json": np.array("{bad")}, "metadata_json is not valid JSON"),
    ({"metadata_json": np.array("[1]")}, "metadata_json must hold a JSON object"),
    ({"extra.obj": np.array([{}], dtype=object)}, "cannot be read safely"),
])
def test_load_rejects_bad_files(tmp_path, changes, message):
    good = tmp_path / "good.npz"
    save_model(good, make_model())
    bad = tmp_path / "bad.npz"
    _rewrite(good, bad, **changes)
    with pytest.raises(ModelFileError) as e:
        load_model(bad)
    assert message in str(e.value)
    assert str(e.value).startswith(f"{bad}: ")


def test_load_non_archives(tmp_path):
    good = tmp_path / "good.npz"
    save_model(good, make_model())
    data = good.read_bytes()
    for name, content in [("text.npz", b"hello"), ("cut.npz", data[: len(data) // 2]),
                          ("arr.npy", None)]:
        p = tmp_path / name
        if content is None:
            np.save(p, np.zeros(3))
        else:
            p.write_bytes(content)
        with pytest.raises(ModelFileError, match="not a bodymodel model file, or truncated") as e:
            load_model(p)
        assert str(p) in str(e.value)
    with pytest.raises(FileNotFoundError, match="model file not found"):
        load_model(tmp_path / "missing.npz")


def test_archive_holds_only_npy_members(tmp_path):
    good = tmp_path / "good.npz"
    save_model(good, make_model())
    with zipfile.ZipFile(good) as zf:
        assert all(name.endswith(".npy") for name in zf.namelist())


def test_failed_save_keeps_previous_file(tmp_path, monkeypatch):
    p = tmp_path / "m.npz"
    save_model(p, make_model())
    before = p.read_bytes()
    import bodymodel.core.model_file as mf

    def failing_savez(f, **arrays):
        f.write(b"PK partial")
        raise OSError("disk full")
    monkeypatch.setattr(mf.np, "savez", failing_savez)
    with pytest.raises(OSError, match="disk full"):
        save_model(p, dataclasses.replace(make_model(), metadata={"v": 2}))
    assert p.read_bytes() == before
    assert list(tmp_path.iterdir()) == [p]
