"""Every row of docs/input-table.md: each input path against each kind of
bad input, with the behaviour the table promises. Test ids are the table's
row ids."""

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js
from jointsom.errors import (
    DataFileError,
    InvalidParameterError,
    InvalidQuaternionError,
    ModelFileError,
    NonUnitQuaternionWarning,
    NotFittedError,
    QuaternionTypeError,
)
from jointsom.motion import MotionFileError, load_joint

SOM = js.QuaternionSOM(4, 4, random_state=0).fit(js.sample_cone(60, 60, rng=0))
GOOD = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.6, 0.8]])


# -- Python API: quaternion arguments (every function takes them through one check) ----

API = [
    ("api-nan", [[np.nan, 0, 0, 1.0]], InvalidQuaternionError, r"row 0 .*NaN or infinity"),
    ("api-inf", [[0, np.inf, 0, 1.0]], InvalidQuaternionError, r"NaN or infinity"),
    ("api-zero", [[0.0, 0, 0, 0]], InvalidQuaternionError, r"all zeros"),
    ("api-shape", np.zeros((3, 3)) + 1, InvalidQuaternionError, r"shape \(n, 4\) or \(4,\), got shape \(3, 3\)"),
    ("api-shape-3d", np.ones((2, 4, 1)), InvalidQuaternionError, r"got shape \(2, 4, 1\)"),
    ("api-empty", np.zeros((0, 4)), InvalidQuaternionError, r"at least one quaternion"),
    ("api-string", "0,0,0,1", QuaternionTypeError, r"numeric array, got a str"),
    ("api-complex", np.ones((1, 4), dtype=complex), QuaternionTypeError, r"real numeric dtype"),
    ("api-bool", np.ones((1, 4), dtype=bool), QuaternionTypeError, r"real numeric dtype"),
    ("api-ragged", [[0, 0, 0, 1], [0, 1]], InvalidQuaternionError, r"rectangular|Could not read"),
]


@pytest.mark.parametrize("rid, value, exc, msg", API, ids=[a[0] for a in API])
def test_api_bad_quaternions(rid, value, exc, msg):
    for call in (SOM.winner, SOM.correct, js.quat.limb, js.ConeConstraint(60).is_valid):
        with pytest.raises(exc, match=msg):
            call(value)


def test_api_near_zero_and_huge_and_non_unit_are_normalised_with_a_count():  # api-tiny, api-huge, api-nonunit
    q = np.array([[1e-300, 0, 0, 1e-300], [1e300, 0, 0, 1e300], [0, 0, 0, 1.5], [0, 0, 0, 1 + 1e-9]])
    with pytest.warns(NonUnitQuaternionWarning, match=r"3 of 4 quaternions .* were not unit length"):
        out = js.quat.canonical(q)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(out[0], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-15)
    assert out[3][3] == 1 + 1e-9  # within 1e-6: used as given


def test_api_rotation_objects_and_scalar_first():  # api-rotation, api-scalar-first
    r = Rotation.from_rotvec([[0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(SOM.winner(r), SOM.winner(r.as_quat()))
    np.testing.assert_array_equal(SOM.winner(r.as_quat(scalar_first=True), scalar_first=True), SOM.winner(r))


def test_api_bad_parameters_and_unfitted():  # api-param, api-unfitted
    with pytest.raises(InvalidParameterError, match="rows"):
        js.QuaternionSOM(0, 3).fit(GOOD)
    with pytest.raises(InvalidParameterError, match="margin"):
        js.LearnedConstraint(3, 3, margin=-1).fit(js.sample_cone(30, 60, rng=0))
    with pytest.raises(NotFittedError, match="not fitted"):
        js.LearnedConstraint().is_valid(GOOD)
    with pytest.raises(InvalidParameterError):
        js.ConeConstraint(200)


# -- files ----------------------------------------------------------------------------

BVH_OK = (
    "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Yrotation Xrotation\n"
    " JOINT Arm\n {\n  OFFSET 1 0 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n"
    "  End Site\n  {\n   OFFSET 0 -1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.01\n"
    "0 0 0 10 20 30\n0 0 0 40 50 60\n"
)
BVH = [
    ("bvh-truncated", BVH_OK[: BVH_OK.index("0 0 0 40")], r"line 1[89]: .*truncated"),
    ("bvh-garbled", BVH_OK.replace("JOINT Arm", "JIONT Arm"), r"line 6: unexpected 'JIONT Arm'"),
    ("bvh-channels", BVH_OK.replace("CHANNELS 3 Zrotation Yrotation Xrotation\n JOINT", "CHANNELS 4 Zrotation Yrotation Xrotation\n JOINT"),
     r"line 5: CHANNELS says 4 channels but names 3"),
    ("bvh-non-numeric", BVH_OK.replace("0 0 0 40", "0 0 x 40"), r"line 20: 'x' is not a number"),
    ("bvh-nan", BVH_OK.replace("0 0 0 40", "0 0 nan 40"), r"frame 2 holds a non-finite value"),
    ("bvh-empty", "", r"ends early"),
    ("bvh-wrong-count", BVH_OK.replace("0 0 0 40 50 60", "0 0 0 40 50"), r"line 20: expected 6 numbers"),
]


@pytest.mark.parametrize("rid, text, msg", BVH, ids=[b[0] for b in BVH])
def test_bvh_bad_files(tmp_path, rid, text, msg):
    p = tmp_path / "m.bvh"
    p.write_text(text)
    with pytest.raises(MotionFileError, match=msg):
        js.read_bvh(p).local_quaternions("Arm")


def test_bvh_not_utf8_and_unknown_joint(tmp_path):  # bvh-binary, bvh-joint
    p = tmp_path / "m.bvh"
    p.write_bytes(BVH_OK.encode().replace(b"MOTION", b"MOT\xffON"))
    with pytest.raises(MotionFileError, match=r"line 16: byte 0xff is not UTF-8"):
        js.read_bvh(p)
    p.write_text(BVH_OK)
    with pytest.raises(MotionFileError, match=r"no joint named 'Leg'; the file has: Hips, Arm"):
        load_joint(p, "Leg")


DM_FRAME = [0.03, 0, 0, 0] + [1, 0, 0, 0] * 3 + [1, 0, 0, 0, 0.1, 1, 0, 0, 0, 1, 0, 0, 0, 0.2] * 2


def dm(frames):
    return json.dumps({"Loop": "wrap", "Frames": frames})


DEEPMIMIC = [
    ("dm-truncated", dm([DM_FRAME])[:-5], r"line 1: not valid JSON"),
    ("dm-no-frames", json.dumps({"Loop": "wrap"}), r'non-empty "Frames"'),
    ("dm-width", dm([DM_FRAME[:-1]]), r"frame 1 has 43 values; expected 44"),
    ("dm-non-number", dm([DM_FRAME[:10] + ["x"] + DM_FRAME[11:]]), r"frame 1 holds a value that is not a number"),
]


@pytest.mark.parametrize("rid, text, msg", DEEPMIMIC, ids=[d[0] for d in DEEPMIMIC])
def test_deepmimic_bad_files(tmp_path, rid, text, msg):
    p = tmp_path / "clip.txt"
    p.write_text(text)
    with pytest.raises(MotionFileError, match=msg):
        js.read_deepmimic(p, "left_shoulder")


def test_deepmimic_joint_nan_and_non_unit(tmp_path):  # dm-joint, dm-nan, dm-nonunit
    p = tmp_path / "clip.txt"
    f = list(DM_FRAME)
    f[39:43] = [1.2, 0, 0, 0]
    p.write_text(dm([f, DM_FRAME]))
    with pytest.raises(MotionFileError, match=r"no joint 'elbow'"):
        js.read_deepmimic(p, "elbow")
    with pytest.warns(NonUnitQuaternionWarning, match=r"1 of 2"):
        js.LearnedConstraint(2, 2, k=1).fit(load_joint(p, "left_shoulder").quaternions)
    p.write_text(dm([DM_FRAME[:39] + [float("nan"), 0, 0, 0] + DM_FRAME[43:]]))
    with pytest.raises(InvalidQuaternionError, match="NaN"):
        SOM.winner(js.read_deepmimic(p, "left_shoulder"))


CSV = [
    ("csv-columns", "a,b,c\n1,2,3\n", r"must name the columns qx,qy,qz,qw.*missing qx,qy,qz,qw"),
    ("csv-non-numeric", "qx,qy,qz,qw\n0,0,0,1\n0,0,zero,1\n", r"line 3: 'zero' is not a number"),
    ("csv-fields", "qx,qy,qz,qw\n0,0,0\n", r"line 2: expected 4 fields"),
    ("csv-empty", "", r"the file is empty"),
    ("csv-no-rows", "qx,qy,qz,qw\n", r"no data rows"),
    ("csv-nul", "qx,qy,qz,qw\n0,0,0,1\x00\n", r"NUL bytes"),
]


@pytest.mark.parametrize("rid, text, msg", CSV, ids=[c[0] for c in CSV])
def test_csv_bad_files(tmp_path, rid, text, msg):
    p = tmp_path / "q.csv"
    p.write_text(text)
    with pytest.raises(DataFileError, match=msg):
        js.read_quaternions(p)


def test_csv_binary_nan_and_npy(tmp_path):  # csv-binary, csv-nan, npy-shape, npy-dtype, npy-garbled, npy-empty, file-suffix
    p = tmp_path / "q.csv"
    p.write_bytes(b"qx,qy,qz,qw\n\xc3\x28,0,0,1\n")
    with pytest.raises(DataFileError, match=r"line 2: byte 0xc3 is not UTF-8"):
        js.read_quaternions(p)
    p.write_text("qx,qy,qz,qw\nnan,0,0,1\n")
    with pytest.raises(InvalidQuaternionError, match="NaN"):
        SOM.winner(js.read_quaternions(p))
    n = tmp_path / "q.npy"
    np.save(n, np.zeros((3, 3)))
    with pytest.raises(DataFileError, match=r"shape \(n, 4\), got dtype float64 and shape \(3, 3\)"):
        js.read_quaternions(n)
    np.save(n, np.array([["a", "b", "c", "d"]]))
    with pytest.raises(DataFileError, match=r"numeric array"):
        js.read_quaternions(n)
    np.save(n, np.array([[1, 2, 3, {}]], dtype=object), allow_pickle=True)
    with pytest.raises(DataFileError, match=r"not a readable .npy array"):
        js.read_quaternions(n)
    n.write_bytes(b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, 'shape': (2, 4), }" + b" " * 40)
    with pytest.raises(DataFileError, match=r"not a readable .npy array"):
        js.read_quaternions(n)
    np.save(n, np.zeros((0, 4)))
    with pytest.raises(InvalidQuaternionError, match="at least one"):
        SOM.winner(js.read_quaternions(n))
    with pytest.raises(DataFileError, match=r"unknown file type '.txt'"):
        js.read_quaternions(tmp_path / "q.txt")


# -- model files ----------------------------------------------------------------------


@pytest.fixture
def model_doc(tmp_path):
    p = tmp_path / "m.json"
    js.LearnedConstraint(3, 3, k=4, random_state=0).fit(js.sample_cone(40, 60, rng=0)).save(p)
    return p, json.loads(p.read_text())


MODEL = [
    ("model-truncated", lambda p, d: p.write_text(p.read_text()[:-40]), r"not valid JSON"),
    ("model-garbled", lambda p, d: p.write_bytes(b"\xff\xfe{}"), r"not valid JSON"),
    ("model-newer", lambda p, d: p.write_text(json.dumps({**d, "schema_version": 99})), r"schema_version 99 is newer .* upgrade"),
    ("model-older", lambda p, d: p.write_text(json.dumps({**d, "schema_version": 0})), r"schema_version 0 is not a version"),
    ("model-kind", lambda p, d: p.write_text(json.dumps({**d, "model": "Pickle"})), r"field `model` is 'Pickle'"),
    ("model-missing", lambda p, d: p.write_text(json.dumps({k: v for k, v in d.items() if k != "samples"})), r"missing field `samples`"),
    ("model-type", lambda p, d: p.write_text(json.dumps({**d, "params": {**d["params"], "k": "16"}})), r"field `params.k` is '16'"),
    ("model-shape", lambda p, d: p.write_text(json.dumps({**d, "samples": [[1, 0, 0]]})), r"field `samples` has shape"),
    ("model-nan", lambda p, d: p.write_text(p.read_text().replace('"h": ', '"h": NaN, "x": ', 1)), r"finite numbers only; found NaN"),
    ("model-tampered", lambda p, d: p.write_text(json.dumps({**d, "h": d["h"] * 2})), r"changed after the file was written"),
    ("model-not-object", lambda p, d: p.write_text("[1, 2]"), r"expected a JSON object at the top level"),
]


@pytest.mark.parametrize("rid, edit, msg", MODEL, ids=[m[0] for m in MODEL])
def test_model_bad_files(model_doc, rid, edit, msg):
    p, d = model_doc
    edit(p, d)
    with pytest.raises(ModelFileError, match=msg):
        js.load_model(p)


def test_model_too_large_is_refused_before_parsing(tmp_path):  # model-size
    p = tmp_path / "huge.json"
    with open(p, "wb") as f:
        f.truncate(300 * 1024 * 1024)  # sparse: no disk used
    with pytest.raises(ModelFileError, match=r"larger than the 268435456-byte limit"):
        js.load_model(p)


# -- command line ---------------------------------------------------------------------

CLI_CASES = [
    ("cli-nan", "q.csv", "qx,qy,qz,qw\nnan,0,0,1\n", "NaN or infinity"),
    ("cli-columns", "q.csv", "x,y\n1,2\n", "must name the columns qx,qy,qz,qw"),
    ("cli-bvh", "m.bvh", BVH_OK[: BVH_OK.index(" JOINT")], "truncated"),
    ("cli-joint", "m.bvh", BVH_OK, "no joint named 'LeftArm'"),
]


@pytest.mark.parametrize("rid, name, text, msg", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_one_line_error_and_nothing_written(tmp_path, rid, name, text, msg):
    (tmp_path / name).write_text(text)
    out = tmp_path / "out.json"
    args = ["fit-motion", tmp_path / name, "--joint", "LeftArm", "--axis", "1,0,0", "-o", out]
    r = subprocess.run([sys.executable, "-m", "jointsom", *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 2 and msg in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.json*"))


def test_bvh_offsets_must_be_finite_and_huge_ones_normalise(tmp_path):  # bvh-offset
    p = tmp_path / "m.bvh"
    p.write_text(BVH_OK.replace("OFFSET 0 -1 0", "OFFSET 0 nan 0"))
    with pytest.raises(MotionFileError, match=r"line 12: OFFSET holds a non-finite value"):
        js.read_bvh(p)
    p.write_text(BVH_OK.replace("OFFSET 0 -1 0", "OFFSET 1e300 -1e300 0"))
    np.testing.assert_allclose(js.read_bvh(p).rest_axis("Arm"), [np.sqrt(0.5), -np.sqrt(0.5), 0], atol=1e-15)


def test_model_nesting_and_deepmimic_binary(tmp_path):  # model-nesting, dm-binary
    p = tmp_path / "m.json"
    p.write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(ModelFileError, match=r"nested too deeply|expected a JSON object"):
        js.load_model(p)
    c = tmp_path / "clip.txt"
    c.write_bytes(b'{"Frames": [[0.1, \xff]]}')
    with pytest.raises(MotionFileError, match=r"line 1: byte 0xff is not UTF-8"):
        js.read_deepmimic(c, "left_shoulder")


def test_cli_usage_errors_and_interrupt(tmp_path):  # cli-usage, cli-interrupt
    import signal
    import time

    r = subprocess.run([sys.executable, "-m", "jointsom", "--threads", "x", "reproduce"], capture_output=True, text=True)
    assert r.returncode == 2 and "invalid int value: 'x'" in r.stderr
    # (SIGINT back to its default in the child: a shell's background job
    # inherits it ignored, and Python then installs no handler for it.)
    p = subprocess.Popen([sys.executable, "-m", "jointsom", "reproduce", "--reps", "50"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(1.5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "jointsom: interrupted" in err and "Traceback" not in err
