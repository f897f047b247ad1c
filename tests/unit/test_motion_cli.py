"""Joints from recorded motion, fit-motion / check / correct / plot, and
the held-out evaluation (quick), on the shared recordings; the command
line's rough edges on the Character Creator rig (iclone-cmu)."""

import csv
import io
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jointsom as js
from jointsom.motion import DEEPMIMIC_REST_AXES, MotionFileError, load_joint

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
CMU = DATA / "mocap" / "cmu" / "01_01.bvh"
DM = DATA / "mocap" / "deepmimic"
pytestmark = pytest.mark.skipif(not CMU.exists(), reason="../shared/data is not present")


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "jointsom", *map(str, args)], capture_output=True, text=True, cwd=cwd)


def clips():
    return sorted(p for p in DM.glob("humanoid3d_*.txt") if "character" not in p.name)


def test_load_joint_concatenates_files_and_knows_the_rest_axis():
    t = load_joint(clips()[:3], "left_shoulder")
    n = [len(js.read_deepmimic(p, "left_shoulder")) for p in clips()[:3]]
    assert t.quaternions.shape == (sum(n), 4) and list(np.bincount(t.file_index)) == n
    assert t.frame[n[0]] == 0 and t.formats == ["deepmimic"] * 3
    np.testing.assert_array_equal(t.rest_axis, [0, -1, 0])
    b = load_joint(CMU, "RightArm")
    np.testing.assert_allclose(b.rest_axis, js.read_bvh(CMU).rest_axis("RightArm"))


def test_deepmimic_rest_axes_follow_the_character_file():
    doc = json.loads((DM / "humanoid3d_character.txt").read_text())
    joints = doc["Skeleton"]["Joints"]
    by_id = {j["ID"]: j for j in joints}
    for name, axis in DEEPMIMIC_REST_AXES.items():
        me = next(j for j in joints if j["Name"] == name)
        child = next(j for j in joints if j["Parent"] == me["ID"] and by_id[j["ID"]] is not me)
        off = np.array([child["AttachX"], child["AttachY"], child["AttachZ"]])
        np.testing.assert_allclose(axis, off / np.linalg.norm(off), atol=1e-12)


def test_load_joint_errors(tmp_path):
    with pytest.raises(MotionFileError, match="cannot tell the format"):
        load_joint(tmp_path / "x.dat", "a")
    with pytest.raises(MotionFileError, match="name one"):
        load_joint(CMU, None)
    with pytest.raises(MotionFileError, match="no joint named 'Elbow'"):
        load_joint(CMU, "Elbow")
    with pytest.raises(MotionFileError, match="unknown motion format"):
        load_joint(CMU, "LeftArm", format="fbx")
    mb = DATA / "mocap" / "bvh-python" / "test_mocapbank.bvh"
    with pytest.raises(MotionFileError, match="different rigs"):
        load_joint([CMU, mb], "LeftShoulder")


@pytest.fixture(scope="module")
def left_arm(tmp_path_factory):
    d = tmp_path_factory.mktemp("motion")
    r = run("fit-motion", CMU, "--joint", "LeftArm", "-o", d / "la.json", "-q")
    assert r.returncode == 0, r.stderr
    assert "calibrated to accept 99%" in r.stderr and "2752 frames" in r.stderr
    return d


def test_fit_motion_model_carries_joint_axis_and_calibration(left_arm):
    m = js.load_model(left_arm / "la.json")
    assert isinstance(m, js.LearnedConstraint) and m.som_.shape_ == (10, 10, 9)
    assert m.source_["joint"] == "LeftArm" and m.source_["frames"] == 2752
    np.testing.assert_allclose(m.axis_, [1, 0, 0])
    assert m.calibration_["recall"] == 0.99 and m.calibration_["parts"] == 5 and m.margin > 0.5


def test_check_json_summary_on_training_and_on_the_other_arm(left_arm):
    r = run("check", left_arm / "la.json", CMU, "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["frames"] == 2752 and d["joint"] == "LeftArm" and len(d["valid"]) == 2752
    assert d["valid_fraction"] > 0.99
    other = json.loads(run("check", left_arm / "la.json", CMU, "--joint", "RightArm", "--any-joint", "--json").stdout)
    assert other["valid_fraction"] < 0.2  # a mirrored joint is not a left arm
    plain = run("check", left_arm / "la.json", CMU)
    lines = plain.stdout.splitlines()
    assert lines[0] == "file,frame,valid,signed_distance_deg" and len(lines) == 2753
    assert "np.float64" not in plain.stdout and "valid" in plain.stderr


def test_correct_motion_moves_only_invalid_frames_onto_the_region(left_arm):
    out = left_arm / "right-corrected.csv"
    r = run("correct", left_arm / "la.json", CMU, "--joint", "RightArm", "--any-joint", "-o", out)
    assert r.returncode == 0, r.stderr
    m = js.load_model(left_arm / "la.json")
    q = js.read_bvh(CMU).local_quaternions("RightArm")
    fixed = js.read_quaternions(out)
    ok = m.is_valid(q)
    np.testing.assert_array_equal(fixed[ok], q[ok])
    assert m.is_valid(fixed).mean() > 0.99
    head = out.read_text().splitlines()[0]
    assert head == "qx,qy,qz,qw,file,frame,changed"


def test_plot_writes_a_png(left_arm):
    r = run("plot", left_arm / "la.json", "-o", left_arm / "region.png", "--twists", 8)
    assert r.returncode == 0, r.stderr
    assert (left_arm / "region.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fit_motion_on_deepmimic_clips_warns_once_about_non_unit_rows(tmp_path):
    files = [DM / "humanoid3d_roll.txt", DM / "humanoid3d_walk.txt", DM / "humanoid3d_run.txt"]
    r = run("fit-motion", *files, "--joint", "right_shoulder", "-o", tmp_path / "rs.json", "-q")
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "were not unit length" in warnings[0] and "normalised" in warnings[0]
    m = js.load_model(tmp_path / "rs.json")
    assert m.calibration_["split"] == "groups" and m.calibration_["parts"] == 3
    np.testing.assert_allclose(m.axis_, [0, -1, 0])


def test_fit_motion_on_quaternion_tracks_needs_an_axis_only_for_plots(tmp_path):
    q = js.read_bvh(CMU).local_quaternions("LeftArm")[::4]
    js.write_quaternions_csv(tmp_path / "t.csv", q)
    r = run("fit-motion", tmp_path / "t.csv", "-o", tmp_path / "m.json", "-q")
    assert r.returncode == 0 and "no rest axis" in r.stderr, r.stderr
    assert js.load_model(tmp_path / "m.json").axis_ is None
    r = run("plot", tmp_path / "m.json", "-o", tmp_path / "m.png")
    assert r.returncode == 2 and "--axis" in r.stderr and not (tmp_path / "m.png").exists(), r.stderr
    np.save(tmp_path / "t.npy", q[:, [3, 0, 1, 2]])
    r = run("fit-motion", tmp_path / "t.npy", "--scalar-first", "--axis", "1,0,0", "--margin", "2", "-o", tmp_path / "m.json", "-q")
    assert r.returncode == 0, r.stderr
    m = js.load_model(tmp_path / "m.json")
    assert m.margin == 2.0 and m.calibration_ is None
    np.testing.assert_allclose(np.abs((m.samples_ * js.quat.align_hemisphere(q)[m.kept_]).sum(1)), 1, atol=1e-12)
    bad = run("fit-motion", tmp_path / "t.csv", "--axis", "1,0", "-o", tmp_path / "m2.json")
    assert bad.returncode == 2 and "three comma-separated numbers" in bad.stderr


def test_cli_motion_errors_are_one_line(tmp_path):
    r = run("fit-motion", CMU, "--joint", "Elbow", "-o", tmp_path / "m.json")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no joint named 'Elbow'" in r.stderr
    cut = tmp_path / "cut.bvh"
    cut.write_text("\n".join(CMU.read_text().splitlines()[:400]))
    r = run("fit-motion", cut, "--joint", "LeftArm", "-o", tmp_path / "m.json")
    assert r.returncode == 2 and "truncated" in r.stderr and "line 400" in r.stderr
    assert not (tmp_path / "m.json").exists()
    r = run("plot", tmp_path / "none.json", "-o", tmp_path / "p.png")
    assert r.returncode == 2 and "No such file" in r.stderr


def test_evaluate_motion_quick_meets_the_acceptance(tmp_path):
    r = run("evaluate-motion", "--quick", "--data", DATA, "--out", tmp_path / "ev")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "ev" / "motion.json").read_text())
    assert len(res["datasets"]) == 2
    for ds in res["datasets"]:
        a = ds["acceptance"]
        assert a["recall_ok"] and a["volume_ok"], (ds["name"], a)
        c = ds["methods"]["learned"]["curve"]
        assert np.all(np.diff(c["recall"]) >= 0) and np.all(np.diff(c["volume"]) >= -1e-12)
        assert [s["n_train"] for s in ds["sparse"]] == [100, "all"]
    for f in ("motion.md", "motion-curves.png", "motion-sparse.png"):
        assert (tmp_path / "ev" / f).stat().st_size > 0
    assert "acceptance: learned recall" in r.stdout


# -- the Character Creator rig (iclone-cmu): what a new user met -------------------------

ICLONE = DATA / "mocap" / "iclone-cmu"
needs_iclone = pytest.mark.skipif(not (ICLONE / "003_02.bvh").exists(), reason="the iclone-cmu takes are not present")


@pytest.fixture(scope="module")
def upperarm(tmp_path_factory):
    d = tmp_path_factory.mktemp("iclone")
    r = run("fit-motion", ICLONE / "003_01.bvh", "--joint", "CC_Base_R_Upperarm", "-o", d / "ua.json", "-q")
    assert r.returncode == 0, r.stderr
    return d / "ua.json"


@needs_iclone
@pytest.mark.skipif(shutil.which("head") is None, reason="needs head(1)")
def test_iclone_check_piped_into_head_ends_quietly(upperarm):
    takes = [ICLONE / f"001_{n}.bvh" for n in ("01", "08", "14")]  # 3850 rows, about 300 kB: more than a pipe holds
    p = subprocess.Popen([sys.executable, "-m", "jointsom", "check", upperarm, *takes, "--joint", "CC_Base_R_Upperarm"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    head = subprocess.Popen(["head", "-1"], stdin=p.stdout, stdout=subprocess.PIPE)
    p.stdout.close()
    first, _ = head.communicate(timeout=120)
    _, err = p.communicate(timeout=120)
    assert first == b"file,frame,valid,signed_distance_deg\n" and err == b"" and p.returncode == 141


@needs_iclone
def test_iclone_joint_in_the_wrong_case_is_suggested_and_listed_on_request(upperarm):
    r = run("check", upperarm, ICLONE / "003_02.bvh", "--joint", "CC_Base_R_UpperArm")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "did you mean 'CC_Base_R_Upperarm'? (joint names are case-sensitive)" in r.stderr
    assert "CC_Base_Pelvis" not in r.stderr and "100 joints; list them with --list-joints" in r.stderr
    listed = run("check", upperarm, ICLONE / "003_02.bvh", "--list-joints")
    declared = re.findall(r"^\s*(?:ROOT|JOINT) (\S+)\s*$", (ICLONE / "003_02.bvh").read_text(), flags=re.M)
    assert listed.returncode == 0 and listed.stdout.splitlines() == declared and len(declared) == 100


@needs_iclone
def test_iclone_take_with_a_deleted_offset_or_a_wrong_frame_count_is_refused(tmp_path):
    src = (ICLONE / "003_02.bvh").read_text().splitlines()
    at = next(i for i, line in enumerate(src) if line.split() == ["JOINT", "CC_Base_R_Upperarm"])
    assert src[at + 2].split()[0] == "OFFSET"
    cut = tmp_path / "no-offset.bvh"
    cut.write_text("\n".join(src[:at + 2] + src[at + 3:]) + "\n")
    r = run("fit-motion", cut, "--joint", "CC_Base_R_Forearm", "-o", tmp_path / "m.json")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert f"line {at + 3}: joint 'CC_Base_R_Upperarm' (line {at + 1}) has no OFFSET line" in r.stderr, r.stderr
    count = next(i for i, line in enumerate(src) if line.startswith("Frames:"))
    assert src[count] == "Frames: 182"
    for n, says in ((150, "the header says Frames: 150 but 182 frame rows follow"),
                    (200, "says Frames: 200 but only 182 frame rows follow")):
        p = tmp_path / f"frames-{n}.bvh"
        p.write_text("\n".join(src[:count] + [f"Frames: {n}"] + src[count + 1:]) + "\n")
        r = run("fit-motion", p, "--joint", "CC_Base_R_Upperarm", "-o", tmp_path / "m.json")
        assert r.returncode == 2 and says in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "m.json").exists()


@needs_iclone
def test_iclone_static_pelvis_prints_no_numpy_warning(tmp_path):
    r = run("fit-motion", ICLONE / "003_01.bvh", "--joint", "CC_Base_Pelvis", "-o", tmp_path / "p.json", "-q")
    assert "encountered" not in r.stderr and "Warning" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert all(line.startswith("jointsom: ") or line.startswith("fit CC_Base_Pelvis") for line in r.stderr.splitlines())


@needs_iclone
def test_iclone_swapped_arguments_name_the_motion_file_and_the_order(upperarm):
    r = run("check", ICLONE / "003_02.bvh", upperarm)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "003_02.bvh: this is a BVH motion file, not a jointsom model" in r.stderr
    assert "usage: jointsom check MODEL FILE [FILE ...]" in r.stderr and "JSON" not in r.stderr.split("model;")[0]


@needs_iclone
def test_iclone_check_depths_and_numbers_parse_plainly(upperarm, tmp_path):
    m = js.load_model(upperarm)
    for take in ("003_01", "003_02"):
        q = js.read_bvh(ICLONE / f"{take}.bvh").local_quaternions("CC_Base_R_Upperarm")
        sd, valid = m.signed_distance(q, degrees=True), m.is_valid(q)
        d = json.loads(run("check", upperarm, ICLONE / f"{take}.bvh", "--json").stdout)
        assert d["worst_outside_deg"] == (sd[~valid].max() if (~valid).any() else None)
        assert d["nearest_inside_deg"] == -sd[valid].max() > 0
        rows = list(csv.DictReader(io.StringIO(run("check", upperarm, ICLONE / f"{take}.bvh").stdout)))
        assert [float(x["signed_distance_deg"]) for x in rows] == sd.tolist()
    assert d["worst_outside_deg"] > 0  # 003_02 (not trained on) has frames outside; 003_01 had none
    r = run("correct", upperarm, ICLONE / "003_02.bvh", "-o", tmp_path / "fixed.bvh")
    assert r.returncode == 2 and "writes CSV" in r.stderr and not list(tmp_path.iterdir())
