"""The command line, run as a real subprocess."""

import json
import subprocess
import sys

import numpy as np
import pytest

import jointsom as js


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "jointsom", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    q = js.sample_cone(300, 90, rng=0)
    js.write_quaternions_csv(d / "train.csv", q)
    np.save(d / "test.npy", js.sample_sphere(50, rng=1))
    r = run("fit", d / "train.csv", "-o", d / "model.json", "--rows", 6, "--cols", 6, "--seed", 3)
    assert r.returncode == 0, r.stderr
    return d


def test_fit_writes_a_loadable_model(files):
    m = js.load_model(files / "model.json")
    assert m.prototypes_.shape == (36, 4) and m.seed_ == 3
    direct = js.QuaternionSOM(6, 6, random_state=3).fit(js.read_quaternions(files / "train.csv"))
    np.testing.assert_array_equal(m.prototypes_, direct.prototypes_)


def test_fit_tol_is_used_and_an_unsettled_fit_says_which_tol_would_stop_it(tmp_path):
    # 5000 rows on a 10 x 10 map: some keep changing node at the final
    # learning rate, so the paper's rule never stops it.
    js.write_quaternions_csv(tmp_path / "t.csv", js.sample_cone(5000, 90, rng=4))
    r = run("fit", tmp_path / "t.csv", "-o", tmp_path / "a.json", "--rows", 10, "--cols", 10, "--max-epochs", 120)
    assert r.returncode == 0, r.stderr
    assert "not converged:" in r.stderr and "--tol" in r.stderr, r.stderr
    suggested = float(r.stderr.split("--tol ")[1].split()[0])
    r = run("fit", tmp_path / "t.csv", "-o", tmp_path / "b.json", "--rows", 10, "--cols", 10, "--max-epochs", 120,
            "--tol", suggested)
    assert r.returncode == 0 and ", converged," in r.stderr, r.stderr
    m = js.load_model(tmp_path / "b.json")
    assert m.tol == suggested and m.converged_ and m.n_epochs_ < 120
    r = run("fit", tmp_path / "t.csv", "-o", tmp_path / "c.json", "--tol", 1.5)
    assert r.returncode != 0 and "tol" in r.stderr and not (tmp_path / "c.json").exists()


def test_check_prints_winner_and_distance_per_row(files):
    r = run("check", files / "model.json", files / "test.npy")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0] == "row,winner,distance" and len(lines) == 51
    m = js.load_model(files / "model.json")
    q = np.load(files / "test.npy")
    assert [int(line.split(",")[1]) for line in lines[1:]] == m.winner(q).tolist()
    # Plain numbers (numpy 2's repr would write np.float64(...)), exactly the API's.
    assert [float(line.split(",")[2]) for line in lines[1:]] == m.distance(q).tolist()
    assert "50 rows" in r.stderr
    j = run("check", files / "model.json", files / "test.npy", "--json")
    doc = json.loads(j.stdout)
    assert doc["summary"]["rows"] == 50 and doc["distance"] == m.distance(q).tolist()


def test_correct_writes_csv(files):
    out = files / "out.csv"
    r = run("correct", files / "model.json", files / "test.npy", "-o", out)
    assert r.returncode == 0, r.stderr
    m = js.load_model(files / "model.json")
    np.testing.assert_array_equal(js.read_quaternions(out), m.correct(np.load(files / "test.npy")))
    assert out.read_text().splitlines()[0] == "qx,qy,qz,qw,file,frame,winner"


def test_reproduce_json_small():
    r = run("reproduce", "--reps", 2, "--nodes", 100, "--patterns", 500, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["config"]["nodes"] == 100 and len(doc["paper"]["runs"]) == 2
    for k in ("e3_mean", "e3_rms", "mse", "epochs_mean"):
        assert np.isfinite(doc["paper"][k])
    assert r.stderr == ""


def test_reproduce_table():
    r = run("reproduce", "--reps", 2, "--nodes", 100, "--patterns", 500)
    assert r.returncode == 0, r.stderr
    assert "3D error, RMS" in r.stdout and "5.630e-02" in r.stdout


@pytest.mark.parametrize(
    "make,args_fn,match",
    [
        (lambda d: (d / "nan.csv").write_text("qx,qy,qz,qw\n0,0,nan,1\n"), lambda d: ["fit", d / "nan.csv", "-o", d / "x.json"], "NaN or infinity"),
        (lambda d: (d / "zero.csv").write_text("qx,qy,qz,qw\n0,0,0,0\n"), lambda d: ["fit", d / "zero.csv", "-o", d / "x.json"], "all zeros"),
        (lambda d: np.save(d / "three.npy", np.ones((4, 3))), lambda d: ["fit", d / "three.npy", "-o", d / "x.json"], r"shape \(n, 4\)"),
        (lambda d: np.save(d / "empty.npy", np.ones((0, 4))), lambda d: ["fit", d / "empty.npy", "-o", d / "x.json"], "at least one"),
        (lambda d: (d / "cols.csv").write_text("a,b,c,d\n0,0,0,1\n"), lambda d: ["fit", d / "cols.csv", "-o", d / "x.json"], "qx,qy,qz,qw"),
        (lambda d: (d / "m.json").write_text('{"format": "jointsom-model"}'), lambda d: ["check", d / "m.json", d / "test.npy"], "missing field"),
        (lambda d: None, lambda d: ["check", d / "nope.json", d / "test.npy"], "No such file"),
        (lambda d: None, lambda d: ["reproduce", "--nodes", 99], "perfect square"),
        (lambda d: None, lambda d: ["correct", d / "model.json", d / "test.npy", "-o", d / "out.bvh"],
         r"out\.bvh: `jointsom correct` writes CSV .* the suffix '\.bvh'; name it with \.csv"),
        (lambda d: None, lambda d: ["fit", d / "train.csv", "-o", d / "model.csv"],
         r"`jointsom fit` writes a model file \(JSON\), but the output name has the suffix '\.csv'"),
        (lambda d: (d / "empty.npy").write_bytes(b""), lambda d: ["fit", d / "empty.npy", "-o", d / "x.json"],
         r"empty\.npy: the file is empty; expected a \.npy array"),
        (lambda d: None, lambda d: ["check", d / "train.csv", d / "model.json"],
         r"train\.csv: this is a CSV quaternion track, not a jointsom model.* usage: jointsom check MODEL FILE"),
    ],
)
def test_bad_input_one_line_no_traceback(files, make, args_fn, match):
    make(files)
    before = sorted(p.name for p in files.iterdir())
    r = run(*args_fn(files))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("jointsom: error: ")
    assert "Traceback" not in r.stderr
    import re

    assert re.search(match, lines[0]), lines[0]
    assert sorted(p.name for p in files.iterdir()) == before  # nothing half-written


def test_non_unit_rows_warn_once_and_fit(files):
    (files / "scaled.csv").write_text("qx,qy,qz,qw\n0,0,0,2\n0,0.1,0,1\n0,0,0.2,1\n")
    r = run("fit", files / "scaled.csv", "-o", files / "s.json", "--rows", 2, "--cols", 2, "-q")
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("jointsom: warning:") == 1 and "3 of 3 quaternions" in r.stderr
