"""Every row of docs/input-table.md: each input path against each kind of
bad input, with the behaviour the table promises. Test ids are the table's
row ids."""

import csv
import io
import json
import re
import shutil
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
    NotAModelError,
    NotFittedError,
    QuaternionTypeError,
    UnknownJointError,
)
from jointsom.motion import DEEPMIMIC_JOINTS, MotionFileError, load_joint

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
    ("bvh-empty", "", r"m\.bvh: the file is empty; expected a BVH file"),
    ("bvh-blank", " \n\t\n", r"m\.bvh: the file is empty \(only white space\)"),
    ("bvh-wrong-count", BVH_OK.replace("0 0 0 40 50 60", "0 0 0 40 50"), r"line 20: expected 6 numbers"),
    # A deleted OFFSET line was read as a zero offset; now the joint and both lines are named.
    ("bvh-no-offset", BVH_OK.replace("  OFFSET 1 0 0\n", ""),
     r"line 8: joint 'Arm' \(line 6\) has no OFFSET line: expected 'OFFSET X Y Z' first .* got 'CHANNELS 3 "),
    ("bvh-no-channels", BVH_OK.replace("  CHANNELS 3 Zrotation Yrotation Xrotation\n", ""),
     r"line 9: joint 'Arm' \(line 6\) has no CHANNELS line: expected 'CHANNELS N \.\.\.' after its OFFSET, got 'End Site'"),
    ("bvh-two-offsets", BVH_OK.replace("  OFFSET 1 0 0\n", "  OFFSET 1 0 0\n  CHANNELS 0\n  OFFSET 2 0 0\n", 1),
     r"line 10: a second OFFSET line in joint 'Arm' \(line 6\)"),
    # Frames: N must be the number of rows that follow, in both directions.
    ("bvh-frames-over", BVH_OK + "0 0 0 1 2 3\n\n", r"line 17: the header says Frames: 2 but 3 frame rows follow "
     r"\(lines 19 to 21\); set it to Frames: 3"),
    ("bvh-frames-under", BVH_OK.replace("Frames: 2", "Frames: 4"), r"line 20: the file ends early \(truncated\): the "
     r"header \(line 17\) says Frames: 4 but only 2 frame rows follow"),
    ("bvh-trailing", BVH_OK + "garbage here\n", r"line 21: unexpected 'garbage here' after the last of the 2 frames "
     r"that the header \(line 17\) announces"),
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


# -- rough edges a new user met on a Character Creator rig ------------------------------


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "jointsom", *map(str, args)], capture_output=True, text=True, **kw)


def one_error_line(r):
    """The single ``jointsom: error:`` line of a failed run (exit 2, no traceback)."""
    lines = r.stderr.splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("jointsom: error: "), r.stderr
    return lines[0]


#: Joint names in the style of a Character Creator rig (about 100 there).
CC_NAMES = ["CC_Base_Hip", "CC_Base_Pelvis", "CC_Base_Waist", "CC_Base_Spine01", "CC_Base_Spine02",
            "CC_Base_R_Clavicle", "CC_Base_R_Upperarm", "CC_Base_R_UpperarmTwist01", "CC_Base_R_UpperarmTwist02",
            "CC_Base_R_Forearm", "CC_Base_R_ForearmTwist01", "CC_Base_R_ElbowShareBone", "CC_Base_R_Hand",
            "CC_Base_R_Thumb1", "CC_Base_R_Thumb2", "CC_Base_R_Thumb3", "CC_Base_R_Index1", "CC_Base_R_Index2",
            "CC_Base_R_Index3", "CC_Base_R_Mid1"]


def chain_bvh(names, frames):
    """A BVH chain (each joint the child of the one before, three rotation
    channels each, an End Site at the tip) with the given frame rows."""
    out = ["HIERARCHY"]
    for depth, n in enumerate(names):
        pad = " " * depth
        out += [f"{pad}{'JOINT' if depth else 'ROOT'} {n}", f"{pad}{{", f"{pad} OFFSET 0 {1 if depth else 0} 0",
                f"{pad} CHANNELS 3 Zrotation Yrotation Xrotation"]
    pad = " " * len(names)
    out += [f"{pad}End Site", f"{pad}{{", f"{pad} OFFSET 0 1 0", f"{pad}}}"]
    out += [" " * d + "}" for d in reversed(range(len(names)))]
    out += ["MOTION", f"Frames: {len(frames)}", "Frame Time: 0.0166667"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in frames]
    return "\n".join(out) + "\n"


def cc_rig(tmp_path, n_frames=30):
    rng = np.random.default_rng(7)
    p = tmp_path / "take.bvh"
    p.write_text(chain_bvh(CC_NAMES, rng.uniform(-40, 40, (n_frames, 3 * len(CC_NAMES)))))
    return p


def test_bvh_joint_name_in_the_wrong_case_is_suggested_and_a_long_list_is_not_printed(tmp_path):  # bvh-joint-case
    p = cc_rig(tmp_path)
    with pytest.raises(UnknownJointError) as e:
        load_joint(p, "CC_Base_R_UpperArm")
    msg = str(e.value)
    assert ("no joint named 'CC_Base_R_UpperArm'; did you mean 'CC_Base_R_Upperarm'? (joint names are "
            "case-sensitive)") in msg
    assert e.value.suggestions == ["CC_Base_R_Upperarm"] and e.value.available == CC_NAMES
    # 20 names: a count and the way to list them, not the list.
    assert "20 joints; list them with --list-joints" in msg
    assert "CC_Base_Hip" not in msg and "CC_Base_Spine01" not in msg, msg
    with pytest.raises(UnknownJointError, match=r"did you mean 'CC_Base_R_Upperarm'") as e:
        js.read_bvh(p).joint("CC_Base_R_Uperarm")  # a typo: the close names, best first
    assert "case-sensitive" not in str(e.value)
    with pytest.raises(UnknownJointError, match=r"no joint named 'Tail'; the file has 20 joints; list them") as e:
        js.read_bvh(p).joint("Tail")
    assert e.value.suggestions == []
    with pytest.raises(UnknownJointError, match=r"did you mean 'left_shoulder'\? \(joint names are case-sensitive\) "
                       r"Its joints are: root, chest"):
        p2 = tmp_path / "clip.txt"
        p2.write_text(dm([DM_FRAME]))
        js.read_deepmimic(p2, "Left_Shoulder")


def test_cli_joint_name_error_suggests_first_and_list_joints_prints_every_name(tmp_path):  # cli-list-joints
    p = cc_rig(tmp_path)
    line = one_error_line(cli("fit-motion", p, "--joint", "CC_Base_R_UpperArm", "-o", tmp_path / "m.json"))
    assert "did you mean 'CC_Base_R_Upperarm'?" in line and "--list-joints" in line
    assert "CC_Base_Spine01" not in line  # the other names stay out of the error
    declared = re.findall(r"^\s*(?:ROOT|JOINT) (\S+)$", p.read_text(), flags=re.M)  # the file's own joint lines
    for args in (["fit-motion", p], ["check", tmp_path / "no-model.json", p], ["correct", "no-model.json", p]):
        r = cli(*args, "--list-joints")
        assert r.returncode == 0, r.stderr
        assert r.stdout.splitlines() == declared == CC_NAMES
        assert r.stderr == "# 20 joints in 1 file(s)\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["take.bvh"]  # nothing written, the model never read
    clip = tmp_path / "clip.txt"
    clip.write_text(dm([DM_FRAME]))
    track = tmp_path / "t.csv"
    track.write_text("qx,qy,qz,qw\n0,0,0,1\n")
    r = cli("fit-motion", clip, track, "--list-joints")
    assert r.returncode == 0 and r.stdout.splitlines() == list(DEEPMIMIC_JOINTS)
    assert f"{track} holds one quaternion track and no joint names" in r.stderr
    (tmp_path / "empty.txt").write_text("")
    line = one_error_line(cli("fit-motion", tmp_path / "empty.txt", "--list-joints"))  # the clip is still read
    assert "empty.txt: the file is empty; expected a DeepMimic clip" in line
    (tmp_path / "empty.txt").unlink()
    short = tmp_path / "short.bvh"
    short.write_text(chain_bvh(["CC_Base_Hip", "CC_Base_Pelvis"], [[0] * 6]))
    r = cli("fit-motion", p, short, "--list-joints")
    assert r.stdout.splitlines() == CC_NAMES and "# 20 joints in 2 file(s); 18 not in every file:" in r.stderr
    r = cli("fit-motion", p, "--joint", "CC_Base_R_Upperarm")  # no -o and no --list-joints: argparse's usage error
    assert r.returncode == 2 and "error: the following arguments are required: -o/--output" in r.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["clip.txt", "short.bvh", "t.csv", "take.bvh"]


EMPTY = [("bvh", "take.bvh", b""), ("deepmimic", "clip.txt", b""), ("csv", "track.csv", b""), ("npy", "track.npy", b""),
         ("bvh-blank", "take.bvh", b"\n  \n"), ("csv-blank", "track.csv", b"\n \r\n")]


@pytest.mark.parametrize("fmt, name, data", EMPTY, ids=[f"empty-{e[0]}" for e in EMPTY])
def test_empty_motion_files_say_the_file_is_empty(tmp_path, fmt, name, data):  # bvh-empty, dm-empty, csv-empty, ...
    p = tmp_path / name
    p.write_bytes(data)
    with pytest.raises(DataFileError, match=rf"{re.escape(str(p))}: the file is empty"):
        load_joint(p, "CC_Base_R_Upperarm", format=None)
    line = one_error_line(cli("fit-motion", p, "--joint", "CC_Base_R_Upperarm", "--axis", "1,0,0",
                              "-o", tmp_path / "m.json"))
    assert f"{p}: the file is empty" in line and "no joint" not in line
    assert not (tmp_path / "m.json").exists()


def test_empty_model_file_says_the_file_is_empty(tmp_path):  # model-empty
    (tmp_path / "m.json").write_bytes(b"")
    with pytest.raises(ModelFileError, match=r"m\.json: the file is empty; expected a jointsom model"):
        js.load_model(tmp_path / "m.json")


def _motion_files(tmp_path):
    (tmp_path / "take.bvh").write_text(BVH_OK)
    (tmp_path / "take.mocap").write_text(BVH_OK)  # by content, whatever the suffix
    (tmp_path / "track.csv").write_text("qx,qy,qz,qw\n0,0,0,1\n")
    np.save(tmp_path / "track.npy", GOOD)
    (tmp_path / "clip.txt").write_text(dm([DM_FRAME]))
    return [("take.bvh", "BVH motion file"), ("take.mocap", "BVH motion file"), ("track.csv", "CSV quaternion track"),
            ("track.npy", "NPY quaternion track"), ("clip.txt", "DeepMimic motion clip")]


def test_a_motion_file_in_the_model_place_is_named_and_the_argument_order_shown(tmp_path):  # model-is-motion, cli-swapped
    SOM.save(tmp_path / "map.json")
    for name, kind in _motion_files(tmp_path):
        p = tmp_path / name
        with pytest.raises(NotAModelError) as e:
            js.load_model(p)
        assert e.value.kind == kind and f"{p}: this is a {kind}, not a jointsom model" in str(e.value)
        line = one_error_line(cli("check", p, tmp_path / "map.json"))
        assert f"this is a {kind}, not a jointsom model" in line
        assert line.endswith("The model comes first: usage: jointsom check MODEL FILE [FILE ...] [--joint NAME]")
    line = one_error_line(cli("correct", tmp_path / "take.bvh", tmp_path / "track.csv", "-o", tmp_path / "out.csv"))
    assert "usage: jointsom correct MODEL FILE [FILE ...] -o OUTPUT" in line and not (tmp_path / "out.csv").exists()
    # The other way round: a model where a DeepMimic clip (.json) is expected.
    with pytest.raises(MotionFileError, match=r"this is a jointsom model, not a motion clip"):
        js.read_deepmimic(tmp_path / "map.json", "root")


def test_cli_refuses_an_output_suffix_it_cannot_write_and_writes_nothing(tmp_path):  # cli-output-suffix
    SOM.save(tmp_path / "map.json")
    js.LearnedConstraint(3, 3, k=4, random_state=0).fit(js.sample_cone(40, 60, rng=0)).save(tmp_path / "lc.json")
    np.save(tmp_path / "q.npy", GOOD)
    cases = [
        (["correct", "map.json", "q.npy", "-o", "out.bvh"], "`jointsom correct` writes CSV", "'.bvh'", "out.csv"),
        (["correct", "lc.json", "q.npy", "-o", "out"], "`jointsom correct` writes CSV", "no suffix", "out.csv"),
        (["fit", "q.npy", "-o", "model.csv"], "`jointsom fit` writes a model file (JSON)", "'.csv'", "model.json"),
        (["fit-motion", "q.npy", "--axis", "1,0,0", "-o", "m.npy"], "writes a model file (JSON)", "'.npy'", "m.json"),
        (["plot", "lc.json", "-o", "region.pdf"], "`jointsom plot` writes a PNG image", "'.pdf'", "region.png"),
    ]
    before = sorted(x.name for x in tmp_path.iterdir())
    for args, writes, got, fix in cases:
        line = one_error_line(cli(*args, cwd=tmp_path))
        assert writes in line and f"the output name has {got if got == 'no suffix' else 'the suffix ' + got}" in line
        assert line.endswith(f"for example -o {fix}."), line
        assert sorted(x.name for x in tmp_path.iterdir()) == before  # nothing written, no temporary file
    r = cli("correct", "map.json", "q.npy", "-o", "OUT.CSV", cwd=tmp_path)  # the suffix in any case
    assert r.returncode == 0, r.stderr
    np.testing.assert_array_equal(js.read_quaternions(tmp_path / "OUT.CSV"), SOM.correct(GOOD))


def brute_force_winners(prototypes, q):
    """Nearest prototype with q and -q the same rotation ('nearest' sign): index and 4-D distance."""
    d = np.minimum(np.linalg.norm(q[:, None] - prototypes[None], axis=2),
                   np.linalg.norm(q[:, None] + prototypes[None], axis=2))
    return d.argmin(axis=1), d.min(axis=1)


def test_cli_outputs_hold_plain_numbers(tmp_path):  # cli-plain-numbers
    som = js.QuaternionSOM(5, 5, random_state=0).fit(js.sample_cone(300, 60, rng=0))
    som.save(tmp_path / "map.json")
    lc = js.LearnedConstraint(3, 3, k=4, random_state=0).fit(js.sample_cone(60, 60, rng=0))
    lc.save(tmp_path / "lc.json")
    q = js.sample_sphere(40, rng=2)
    js.write_quaternions_csv(tmp_path / "q.csv", q)
    win, dist = brute_force_winners(som.prototypes_, q)
    outputs = []

    r = cli("check", tmp_path / "map.json", tmp_path / "q.csv")
    rows = list(csv.DictReader(io.StringIO(r.stdout)))
    assert [int(x["winner"]) for x in rows] == win.tolist()
    np.testing.assert_allclose([float(x["distance"]) for x in rows], dist, rtol=1e-12)
    outputs.append(r)
    r = cli("check", tmp_path / "map.json", tmp_path / "q.csv", "--json")
    doc = json.loads(r.stdout)
    assert doc["winner"] == win.tolist() and all(type(v) is float for v in doc["distance"])
    assert type(doc["summary"]["distance_max"]) is float and doc["summary"]["distance_max"] == pytest.approx(dist.max())
    outputs.append(r)
    sd = lc.signed_distance(q, degrees=True)
    r = cli("check", tmp_path / "lc.json", tmp_path / "q.csv")
    rows = list(csv.DictReader(io.StringIO(r.stdout)))
    assert [float(x["signed_distance_deg"]) for x in rows] == sd.tolist()  # repr: exact round trip
    assert [x["valid"] for x in rows] == ["true" if v else "false" for v in lc.is_valid(q)]
    outputs.append(r)
    r = cli("check", tmp_path / "lc.json", tmp_path / "q.csv", "--json")
    doc = json.loads(r.stdout)
    assert doc["signed_distance_deg"] == sd.tolist() and all(type(v) is bool for v in doc["valid"])
    outputs.append(r)
    r = cli("correct", tmp_path / "lc.json", tmp_path / "q.csv", "-o", tmp_path / "out.csv")
    rows = list(csv.DictReader(io.StringIO((tmp_path / "out.csv").read_text())))
    np.testing.assert_array_equal([[float(x[c]) for c in ("qx", "qy", "qz", "qw")] for x in rows], lc.correct(q))
    assert [int(x["frame"]) for x in rows] == list(range(40))
    outputs.append(r)
    for r in outputs:
        assert r.returncode == 0, r.stderr
        assert "np." not in r.stdout and "np." not in r.stderr


def test_check_json_names_its_depths_so_that_they_read_as_positive_degrees(tmp_path):  # cli-check-depths
    train = js.sample_cone(200, 60, rng=0)
    lc = js.LearnedConstraint(4, 4, k=8, random_state=0).fit(train)
    lc.save(tmp_path / "lc.json")
    far = Rotation.from_euler("z", [[160], [170], [175]], degrees=True).as_quat()  # limb +x turned nearly to -x
    inside = train[lc.is_valid(train)][:50]
    sets = {"inside": inside, "outside": far, "mixed": np.vstack([inside[:5], far])}
    for name, q in sets.items():
        js.write_quaternions_csv(tmp_path / f"{name}.csv", q)
        r = cli("check", tmp_path / "lc.json", tmp_path / f"{name}.csv", "--json")
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        assert "max_distance_deg" not in d
        sd, valid = lc.signed_distance(q, degrees=True), lc.is_valid(q)
        assert d["valid"] == valid.tolist() and d["signed_distance_deg"] == sd.tolist()
        if name == "inside":
            assert valid.all() and d["worst_outside_deg"] is None
            assert d["nearest_inside_deg"] == -sd.max() and d["nearest_inside_deg"] >= 0
            text = cli("check", tmp_path / "lc.json", tmp_path / f"{name}.csv").stderr
            assert f"the valid frame nearest the boundary {-sd.max():.3g} deg inside" in text and "outside" not in text
        elif name == "outside":
            assert not valid.any() and d["nearest_inside_deg"] is None
            assert d["worst_outside_deg"] == sd.max() > 90  # a limb turned 175 degrees from the cone's axis
        else:
            assert d["worst_outside_deg"] == sd[~valid].max() > 0 and d["nearest_inside_deg"] == -sd[valid].max() >= 0
    assert "worst_outside_deg" in cli("check", "--help").stdout


@pytest.mark.skipif(shutil.which("head") is None, reason="needs head(1)")
def test_cli_output_into_a_pipe_closed_early_ends_quietly(tmp_path):  # cli-broken-pipe
    SOM.save(tmp_path / "map.json")
    np.save(tmp_path / "q.npy", js.sample_sphere(40_000, rng=1))
    # About 1 MB of rows against a 64 KiB pipe: most of them are written
    # after `head -1` has read its line and gone, into a closed pipe.
    # (The JSON is one line: `head -c` stops inside it.)
    for extra, take in (([], "-1"), (["--json"], "-c64")):
        p = subprocess.Popen([sys.executable, "-m", "jointsom", "check", tmp_path / "map.json", tmp_path / "q.npy",
                              *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        head = subprocess.Popen(["head", take], stdin=p.stdout, stdout=subprocess.PIPE)
        p.stdout.close()  # head holds the only reading end: once it exits, writes fail
        first, _ = head.communicate(timeout=120)
        _, err = p.communicate(timeout=120)
        assert first.startswith(b"row,winner,distance\n" if not extra else b'{"frames": 40000')
        assert err == b"" and p.returncode == 141  # 128 + SIGPIPE, as a shell reports for `yes | head -1`


NUMERICAL = [
    ("divide", "np.ones(1) / np.zeros(1)", "a division by zero"),
    ("invalid", "np.sqrt(-np.ones(1))", "an invalid operation"),
    ("overflow", "np.exp(np.full(1, 1000.0))", "an overflow"),
    ("empty-mean", "np.mean(np.zeros(0))", "the mean of no values"),
]


@pytest.mark.parametrize("rid, expr, words", NUMERICAL, ids=[n[0] for n in NUMERICAL])
def test_cli_turns_numpy_floating_point_warnings_into_one_explained_error(rid, expr, words):  # cli-numpy-warnings
    # The real main() around a command whose computation meets NumPy's warning.
    code = ("import sys; import numpy as np; import jointsom.cli as cli; "
            f"cli.cmd_reproduce = lambda args: print(float(({expr})[()] if np.ndim({expr}) == 0 else ({expr})[0])); "
            "sys.exit(cli.main(['reproduce']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    line = one_error_line(r)
    assert line.startswith(f"jointsom: error: `jointsom reproduce` stopped at {words}") and "finite number" in line
    assert "encountered" not in r.stderr and "RuntimeWarning" not in r.stderr and r.stdout == ""


def test_cli_names_the_library_behind_any_other_warning():  # cli-library-warning
    code = ("import sys, warnings; import jointsom.cli as cli; "
            "cli.cmd_reproduce = lambda args: warnings.warn_explicit('old call\\n  style', FutureWarning, "
            "'/x/site-packages/somelib/api.py', 3) or 0; sys.exit(cli.main(['reproduce']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0
    assert r.stderr == "jointsom: warning: old call style (FutureWarning from somelib, not from jointsom's checks)\n"


def test_cli_on_a_joint_that_never_moves_prints_no_numpy_text(tmp_path):  # cli-numpy-warnings
    rng = np.random.default_rng(3)
    frames = rng.uniform(-30, 30, (60, 9))
    frames[:, 3:6] = [10.0, 20.0, 30.0]  # Arm: the same rotation in every frame
    p = tmp_path / "still.bvh"
    p.write_text(chain_bvh(["Hips", "Arm", "Hand"], frames))
    r = cli("fit-motion", p, "--joint", "Arm", "-o", tmp_path / "m.json", "-q")
    assert "encountered" not in r.stderr and "Warning" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    if r.returncode == 0:  # a static joint fitted as such
        js.load_model(tmp_path / "m.json")
    else:
        one_error_line(r)
        assert not (tmp_path / "m.json").exists()
