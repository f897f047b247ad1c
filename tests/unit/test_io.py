import json

import numpy as np
import pytest

import jointsom as js


@pytest.fixture(scope="module")
def model():
    return js.QuaternionSOM(6, 5, random_state=9).fit(js.sample_cone(400, 90, rng=9))


def test_model_round_trip_is_exact(model, tmp_path):
    p = tmp_path / "m.json"
    model.save(p)
    loaded = js.QuaternionSOM.load(p)
    np.testing.assert_array_equal(loaded.prototypes_, model.prototypes_)
    q = js.sample_sphere(500, rng=1)
    np.testing.assert_array_equal(loaded.correct(q), model.correct(q))
    assert loaded.get_params() | {"random_state": None} == model.get_params() | {"random_state": None}
    assert (loaded.seed_, loaded.n_epochs_, loaded.converged_, loaded.n_train_) == (
        model.seed_, model.n_epochs_, model.converged_, model.n_train_)
    doc = json.loads(p.read_text())
    assert doc["format"] == "jointsom-model" and doc["schema_version"] == js.io.MODEL_SCHEMA_VERSION == 3 and doc["quaternion_order"] == "xyzw"


def test_tol_is_saved_and_older_files_without_it_read_as_the_paper_rule(tmp_path):
    data = js.sample_cone(400, 90, rng=9)
    p = tmp_path / "m.json"
    js.QuaternionSOM(6, 5, tol=0.01, random_state=9).fit(data).save(p)
    assert js.QuaternionSOM.load(p).tol == 0.01
    doc = json.loads(p.read_text())
    del doc["params"]["tol"]
    p.write_text(json.dumps(doc))
    assert js.QuaternionSOM.load(p).tol == 0.0
    lp = tmp_path / "l.json"
    js.LearnedConstraint(6, 5, tol=0.01, random_state=9).fit(data).save(lp)
    loaded = js.LearnedConstraint.load(lp)
    assert loaded.tol == 0.01 and loaded.som_.tol == 0.01


def _broken(model, tmp_path, edit):
    p = tmp_path / "m.json"
    model.save(p)
    doc = json.loads(p.read_text())
    edit(doc)
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda d: d.pop("prototypes"), r"missing field `prototypes`"),
        (lambda d: d["prototypes"].pop(), r"`prototypes` has shape \(29, 4\); expected \(30, 4\)"),
        (lambda d: d["prototypes"][0].pop(), r"`prototypes` is not a rectangular array"),
        (lambda d: d["params"].pop("lr_min"), r"missing field `params.lr_min`"),
        (lambda d: d["lattice"].update(rows=0), r"`lattice.rows` is 0"),
        (lambda d: d["lattice"].update(rows="6"), r"`lattice.rows` is '6'"),
        (lambda d: d.update(schema_version=4), r"schema_version 4 is newer"),
        (lambda d: d.update(schema_version=0), r"schema_version 0 is not a version"),
        (lambda d: d.update(format="other"), r"`format` is 'other'"),
        (lambda d: d["params"].update(lr_factor=3.0), r"lr_factor"),
        (lambda d: d["training"].pop("seed"), r"missing field `training.seed`"),
        (lambda d: d["params"].update(tol=2.0), r"tol"),
        (lambda d: d["params"].update(tol="x"), r"`params.tol` is 'x'"),
    ],
)
def test_broken_model_files_name_the_field(model, tmp_path, edit, match):
    p = _broken(model, tmp_path, edit)
    with pytest.raises(js.ModelFileError, match=match):
        js.load_model(p)


def test_non_json_and_nan_model_files(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(js.ModelFileError, match="not valid JSON"):
        js.load_model(p)
    p.write_text('{"format": NaN}')
    with pytest.raises(js.ModelFileError, match="finite numbers only"):
        js.load_model(p)
    p.write_text("[1, 2]")
    with pytest.raises(js.ModelFileError, match="JSON object"):
        js.load_model(p)


def test_save_is_atomic_and_keeps_old_file_on_failure(model, tmp_path, monkeypatch):
    p = tmp_path / "m.json"
    model.save(p)
    before = p.read_bytes()
    import jointsom.io as jio

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(jio.os, "fsync", boom)
    with pytest.raises(RuntimeError):
        model.save(p)
    assert p.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir()] == ["m.json"]


def test_csv_and_npy_reading(tmp_path):
    q = js.sample_cone(20, 90, rng=0)
    js.write_quaternions_csv(tmp_path / "q.csv", q, {"winner": np.arange(20)})
    np.testing.assert_array_equal(js.read_quaternions(tmp_path / "q.csv"), q)
    # Column order comes from the header, not position.
    lines = ["qw,frame,qx,qy,qz"] + [f"{r[3]!r},{i},{r[0]!r},{r[1]!r},{r[2]!r}" for i, r in enumerate(q.tolist())]
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(js.read_quaternions(tmp_path / "r.csv"), q)
    np.save(tmp_path / "q.npy", q)
    np.testing.assert_array_equal(js.read_quaternions(tmp_path / "q.npy"), q)


@pytest.mark.parametrize(
    "name,content,match",
    [
        ("a.csv", "x,y,z,w\n0,0,0,1\n", r"must name the columns qx,qy,qz,qw.*missing qx,qy,qz,qw"),
        ("b.csv", "", r"empty"),
        ("c.csv", "qx,qy,qz,qw\n", r"no data rows"),
        ("d.csv", "qx,qy,qz,qw\n0,0,0,1\n0,zero,0,1\n", r"line 3: 'zero' is not a number"),
        ("e.csv", "qx,qy,qz,qw\n0,0,0\n", r"line 2: expected 4 fields"),
        ("f.txt", "qx,qy,qz,qw\n", r"unknown file type"),
    ],
)
def test_bad_data_files(tmp_path, name, content, match):
    p = tmp_path / name
    p.write_text(content)
    with pytest.raises(js.DataFileError, match=match):
        js.read_quaternions(p)


def test_bad_npy_shape(tmp_path):
    np.save(tmp_path / "q.npy", np.zeros((5, 3)))
    with pytest.raises(js.DataFileError, match=r"shape \(n, 4\), got dtype float64 and shape \(5, 3\)"):
        js.read_quaternions(tmp_path / "q.npy")
