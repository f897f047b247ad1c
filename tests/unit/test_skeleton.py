"""Whole-rig limits: SkeletonConstraint, fit-skeleton, report, the file."""

import glob
import json
import os
from pathlib import Path

import numpy as np
import pytest

import jointsom as js
from jointsom import cli
from jointsom.errors import ModelFileError, RigMismatchError, UnknownJointError
from jointsom.motion import read_bvh
from jointsom.skeleton import SkeletonConstraint, fold_labels, _pack, _unpack, read_take

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap"
CC = sorted(glob.glob(str(DATA / "iclone-cmu" / "*.bvh")))
needs_data = pytest.mark.skipif(not CC, reason="the shared motion data is not here")


@pytest.fixture(scope="module")
def cc_model(tmp_path_factory):
    """The CC rig fitted on three of its takes (the other two are held out)."""
    path = tmp_path_factory.mktemp("skeleton") / "cc.json"
    model = SkeletonConstraint(progress=False).fit(CC[:3])
    model.save(path)
    return model, path


@needs_data
def test_every_joint_of_the_cc_rig_gets_a_status_and_limits_where_it_moves(cc_model):
    model, _ = cc_model
    takes = [read_bvh(p) for p in CC[:3]]
    assert model.joint_names_ == takes[0].joint_names
    for name in model.joint_names_:
        j = takes[0].joint(name)
        has_pos = any(c.endswith("position") for c in j.channels)
        q = np.concatenate([t.local_quaternions(name) for t in takes])
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        spread = np.degrees(js._core.quat_spread(np.ascontiguousarray(js.align_hemisphere(q))))
        status = model.status_[name]
        if has_pos:
            assert status == "root" and model.limits_[name] is None
        elif spread <= 1.0:
            assert status == "static", (name, spread)
        else:
            assert status == "learned", (name, spread)
            assert isinstance(model.limits_[name], js.LearnedConstraint)
            assert model.margin_deg_[name] > 0 and 0 <= model.accepts_[name] < 1
        assert model.frames_[name] == len(q)
    # A joint fitted on its own with the same settings is the skeleton's limit.
    name = "CC_Base_L_Upperarm"
    lim = model.limits_[name]
    assert lim.min_spacing == 0.5 and lim.calibration_["parts"] == 3 and lim.calibration_["split"] == "groups"


@needs_data
def test_every_shared_rig_fits_without_an_error(tmp_path):
    dm = sorted(p for p in glob.glob(str(DATA / "deepmimic" / "humanoid3d_*.txt")) if "character" not in p)
    rigs = [[p] for p in sorted(glob.glob(str(DATA / "bvh-python" / "*.bvh")))] + [[str(DATA / "cmu" / "01_01.bvh")]]
    rigs += [dm[:1], dm]
    for takes in rigs:
        model = SkeletonConstraint(progress=False, joints=None).fit(takes)
        assert set(model.status_.values()) <= {"learned", "static", "root", "skipped"}
        assert "learned" in model.status_.values()
        model.save(tmp_path / "m.json")
        again = SkeletonConstraint.load(tmp_path / "m.json")
        assert again.status_ == model.status_


@needs_data
def test_the_file_loads_exactly_and_answers_bit_for_bit(cc_model, tmp_path):
    model, path = cc_model
    loaded = SkeletonConstraint.load(path)
    loaded.save(tmp_path / "again.json")
    assert (tmp_path / "again.json").read_bytes() == Path(path).read_bytes()
    take = read_bvh(CC[3])
    rng = np.random.default_rng(3)
    for name in model.joint_names_:
        if model.limits_[name] is None:
            continue
        q = np.concatenate([model.rotations(take, name), _random(rng, 200)])
        assert np.array_equal(model.is_valid(name, q), loaded.is_valid(name, q)), name
        assert np.array_equal(model.correct(name, q), loaded.correct(name, q)), name
        assert np.array_equal(model.outside_deg(name, q), loaded.outside_deg(name, q)), name


def _random(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@needs_data
def test_the_file_is_compact(cc_model):
    _, path = cc_model
    assert os.path.getsize(path) < 10e6


def test_packed_arrays_round_trip_exactly():
    rng = np.random.default_rng(0)
    doc = {"f": rng.standard_normal((40, 4)).tolist(), "u": rng.integers(0, 900, 50).tolist(),
           "neg": (-rng.integers(0, 9, 30)).tolist(), "short": [1.5, 2.0], "mixed": [1, 2.5] * 10, "s": "x",
           "nested": {"kept": list(range(100))}}
    packed = _pack(doc)
    assert isinstance(packed["f"], dict) and packed["f"]["dtype"] == "<f8"
    assert packed["u"]["dtype"] == "<u4" and packed["neg"]["dtype"] == "<i8"
    assert packed["short"] == [1.5, 2.0] and isinstance(packed["mixed"], list)
    back = _unpack(json.loads(json.dumps(packed)), "t")
    assert back == doc
    assert all(type(a) is type(b) for a, b in zip(back["mixed"], doc["mixed"]))


def test_a_packed_array_of_the_wrong_length_is_refused():
    packed = _pack({"a": list(np.arange(20.0))})
    packed["a"]["shape"] = [21]
    with pytest.raises(ModelFileError, match="needs 168 bytes, its data has 160"):
        _unpack(packed, "t")


class _T:
    def __init__(self, n):
        self.n_frames = n


def test_more_takes_than_folds_are_dealt_into_balanced_parts():
    takes = [_T(n) for n in (100, 90, 80, 70, 60, 50, 40)]
    labels = fold_labels(takes, 5)
    assert len(np.unique(labels)) == 5 and len(labels) == 490
    sizes = np.bincount(labels)
    assert sizes.max() - sizes.min() <= 60
    assert fold_labels(takes[:3], 5).tolist() == [0] * 100 + [1] * 90 + [2] * 80
    assert fold_labels(takes[:1], 5) is None


@needs_data
def test_report_matches_each_joints_own_validity(cc_model):
    model, _ = cc_model
    takes = [read_bvh(p) for p in CC[3:]]
    rep = model.report(takes)
    assert set(rep) == {"frames", "files", "ranking", "joints"}
    assert rep["frames"] == sum(len(t.frames) for t in takes)
    assert rep["files"] == [str(t.path) for t in takes] and sorted(rep["ranking"]) == sorted(model.joint_names_)
    fractions = [rep["joints"][n]["invalid_fraction"] for n in rep["ranking"]]
    assert fractions == sorted(fractions, reverse=True)
    flagged = 0
    for name in model.joint_names_:
        j = rep["joints"][name]
        assert set(j) == {"status", "frames", "invalid_frames", "invalid_fraction", "worst", "runs"}
        lim = model.limits_[name]
        per_file = []
        for t in takes:
            if lim is None:
                per_file.append(np.zeros(len(t.frames), bool))
                continue
            q = t.local_quaternions(name)
            per_file.append(~np.asarray(lim.is_valid(q / np.linalg.norm(q, axis=1, keepdims=True))))
        bad = np.concatenate(per_file)
        assert j["invalid_frames"] == int(bad.sum()), name
        assert j["invalid_fraction"] == pytest.approx(bad.mean())
        # runs are the maximal runs of invalid frames, last frame inclusive
        from_runs = [np.zeros(len(p), bool) for p in per_file]
        for f, a, b in j["runs"]:
            assert a <= b and (a == 0 or not per_file[f][a - 1]) and (b == len(per_file[f]) - 1 or not per_file[f][b + 1])
            from_runs[f][a:b + 1] = True
        assert all(np.array_equal(x, y) for x, y in zip(from_runs, per_file)), name
        if bad.any():
            flagged += 1
            w = j["worst"]
            f = rep["files"].index(w["file"])
            assert per_file[f][w["frame"]] and w["outside_deg"] > 0
        else:
            assert j["worst"] is None
    assert flagged > 0  # held-out takes of another subject leave some limits


@needs_data
def test_a_take_of_another_rig_is_refused_naming_the_difference(cc_model, tmp_path):
    model, _ = cc_model
    text = Path(CC[3]).read_text()
    cases = {
        "renamed": (text.replace("CC_Base_L_Calf\n", "CC_Base_L_Knee\n", 1), "CC_Base_L_Calf"),
        "channels": (text.replace("Zrotation Yrotation Xrotation", "Xrotation Yrotation Zrotation", 2),
                     "has channels"),
    }
    for label, (changed, words) in cases.items():
        assert changed != text, label
        p = tmp_path / f"{label}.bvh"
        p.write_text(changed)
        with pytest.raises(RigMismatchError, match=words):
            model.report([p])
    with pytest.raises(RigMismatchError, match="a bvh rig but"):
        model.report([str(DATA / "deepmimic" / "humanoid3d_walk.txt")])


@needs_data
def test_joint_patterns_choose_what_is_limited():
    model = SkeletonConstraint(joints=["*Upperarm", "*Forearm"], exclude=["CC_Base_R_*"], progress=False).fit(CC[3:])
    limited = {n for n, s in model.status_.items() if s in ("learned", "static")}
    assert limited == {"CC_Base_L_Upperarm", "CC_Base_L_Forearm"}
    assert model.status_["CC_Base_R_Upperarm"] == "excluded" and model.status_["CC_Base_Hip"] == "root"
    with pytest.raises(UnknownJointError, match="did you mean 'CC_Base_L_Upperarm'"):
        SkeletonConstraint(joints=["CC_Base_L_UpperArm"], progress=False).fit(CC[3:])


@needs_data
def test_a_joints_limit_does_not_depend_on_the_other_joints_fitted():
    alone = SkeletonConstraint(joints=["CC_Base_L_Forearm"], progress=False).fit(CC[3:])
    many = SkeletonConstraint(joints=["CC_Base_L_*"], progress=False).fit(CC[3:])
    a, b = alone.limits_["CC_Base_L_Forearm"].to_dict(), many.limits_["CC_Base_L_Forearm"].to_dict()
    assert a == b


@needs_data
def test_fit_skeleton_and_report_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "sk.json"
    rc = cli.main(["fit-skeleton", *CC[3:], "-o", str(out), "--joints", "CC_Base_L_*", "--workers", "1"])
    cap = capsys.readouterr()
    assert rc == 0 and out.exists()
    lines = cap.out.splitlines()
    assert lines[0].split() == ["joint", "status", "frames", "margin_deg", "accepts"]
    assert any(line.split()[:2] == ["CC_Base_L_Upperarm", "learned"] for line in lines)
    assert "wrote" in cap.err and "fit-skeleton" in cap.err
    rc = cli.main(["report", str(out), CC[4], "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and rep["files"] == [CC[4]]
    worst = max(j["invalid_fraction"] for j in rep["joints"].values())
    assert worst > 0
    assert cli.main(["report", str(out), CC[4], "--fail-above", str(worst)]) == 0
    capsys.readouterr()
    assert cli.main(["report", str(out), CC[4], "--fail-above", str(worst * 0.99)]) == 1
    assert "exceed --fail-above" in capsys.readouterr().err


@needs_data
def test_local_pool_gives_the_same_file_as_one_process(tmp_path, capsys):
    args = [*CC[3:], "--joints", "CC_Base_L_Hand", "--joints", "CC_Base_L_Forearm", "--joints", "CC_Base_Pelvis", "-q"]
    assert cli.main(["fit-skeleton", *args, "-o", str(tmp_path / "one.json"), "--workers", "1"]) == 0
    assert cli.main(["fit-skeleton", *args, "-o", str(tmp_path / "pool.json"), "--workers", "2"]) == 0
    assert (tmp_path / "one.json").read_bytes() == (tmp_path / "pool.json").read_bytes()


@needs_data
def test_dask_gives_the_same_model_as_the_local_run(tmp_path, dask_cluster, capsys):
    args = [*CC[3:], "--joints", "CC_Base_L_Hand", "--joints", "CC_Base_L_Forearm", "-q"]
    assert cli.main(["fit-skeleton", *args, "-o", str(tmp_path / "local.json"), "--workers", "1"]) == 0
    assert cli.main(["fit-skeleton", *args, "-o", str(tmp_path / "dask.json"),
                     "--executor", f"dask://127.0.0.1:{dask_cluster}"]) == 0
    assert "Dask scheduler" in capsys.readouterr().err
    assert (tmp_path / "local.json").read_bytes() == (tmp_path / "dask.json").read_bytes()


def test_a_one_joint_model_in_the_skeletons_place_is_named(tmp_path):
    q = js.sample_cone(300, 40, rng=0)
    m = js.LearnedConstraint(5, 5, random_state=0).fit(q)
    m.save(tmp_path / "one.json")
    with pytest.raises(ModelFileError, match="a one-joint model"):
        SkeletonConstraint.load(tmp_path / "one.json")


@needs_data
def test_a_changed_skeleton_file_is_refused(cc_model, tmp_path):
    _, path = cc_model
    doc = json.loads(Path(path).read_text())
    doc["joints"] = doc["joints"][1:]
    (tmp_path / "cut.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="every joint of `rig` once"):
        SkeletonConstraint.load(tmp_path / "cut.json")
    (tmp_path / "trunc.json").write_bytes(Path(path).read_bytes()[:1000])
    with pytest.raises(ModelFileError, match="not JSON"):
        SkeletonConstraint.load(tmp_path / "trunc.json")


@needs_data
def test_takes_of_two_rigs_are_not_fitted_together(tmp_path):
    other = str(DATA / "cmu" / "01_01.bvh")
    with pytest.raises(RigMismatchError, match="not the rig of"):
        SkeletonConstraint(progress=False).fit([CC[4], other])


@pytest.fixture(scope="module")
def cleaned(cc_model):
    model, _ = cc_model
    take = read_bvh(CC[4])
    out, report = model.clean(take, blend=0.05)
    return model, take, out, report


@needs_data
def test_clean_changes_only_the_frames_its_report_lists(cleaned, tmp_path):
    model, take, out, report = cleaned
    path = tmp_path / "clean.bvh"
    out.write(path)
    src = Path(CC[4]).read_text().splitlines()
    got = path.read_text().splitlines()
    first = next(i for i, line in enumerate(src) if line.startswith("Frame Time:")) + 1
    assert got[:first] == src[:first] and len(got) == len(src)
    changed = np.zeros((take.n_frames, len(take.frames[0])), bool)
    for name, j in report["joints"].items():
        assert set(j) == {"status", "frames", "invalid_frames", "invalid_fraction", "worst", "runs", "changed_runs"}
        jt = take.joint(name)
        cols = [jt.first_channel + i for i, c in enumerate(jt.channels) if c.endswith("rotation")]
        for _, a, b in j["changed_runs"]:
            changed[a:b + 1, cols] = True
    assert changed.any()
    for f in range(take.n_frames):
        s, g = src[first + f].split(), got[first + f].split()
        assert len(s) == len(g)
        for c, (x, y) in enumerate(zip(s, g)):
            if not changed[f, c]:
                assert x == y, (f, c)
            elif x != y:
                digits = len(y.lstrip("-").replace(".", "").split("e")[0].lstrip("0"))
                assert digits >= 10 or float(y) == float(x), y


@needs_data
def test_the_cleaned_file_reads_back_valid_with_no_tolerance(cleaned, tmp_path):
    model, take, out, report = cleaned
    path = tmp_path / "clean.bvh"
    out.write(path)
    back = model.report([path])
    before = [n for n in report["ranking"] if report["joints"][n]["invalid_frames"]]
    assert before, "the held-out take should have something to clean"
    for name in before:
        assert back["joints"][name]["invalid_frames"] == 0, name
        # the invalid runs are among the changed frames
        changed = {(f, i) for f, a, b in report["joints"][name]["changed_runs"] for i in range(a, b + 1)}
        assert {(f, i) for f, a, b in report["joints"][name]["runs"] for i in range(a, b + 1)} <= changed


@needs_data
def test_blending_widens_each_run_by_the_window_and_stays_continuous(cc_model):
    model, _ = cc_model
    take = read_bvh(CC[4])
    _, hard = model.clean(take, blend=0.0)
    soft_take, soft = model.clean(take, blend=0.1)
    w = round(0.1 / take.frame_time)
    for name, j in hard["joints"].items():
        assert j["changed_runs"] == j["runs"]
        grown = np.zeros(take.n_frames, bool)
        for _, a, b in j["runs"]:
            grown[max(0, a - w):b + w + 1] = True
        from_soft = np.zeros(take.n_frames, bool)
        for _, a, b in soft["joints"][name]["changed_runs"]:
            from_soft[a:b + 1] = True
        assert np.array_equal(grown, from_soft), name
    # No 360-degree jumps: a cleaned channel moves from frame to frame no
    # more than the recorded one does plus the correction.
    for name in [n for n in soft["ranking"] if soft["joints"][n]["runs"]]:
        _, a = take.euler_degrees(name)
        _, b = soft_take.euler_degrees(name)
        assert np.abs(np.diff(b, axis=0)).max() < 180, name
        assert np.abs(b - a).max() < 180, name


@needs_data
def test_clean_on_the_command_line_writes_the_input_format_and_the_report(cc_model, tmp_path, capsys):
    _, path = cc_model
    out, rep = tmp_path / "c.bvh", tmp_path / "r.json"
    assert cli.main(["clean", str(path), CC[4], "-o", str(out), "--report", str(rep)]) == 0
    doc = json.loads(rep.read_text())
    assert set(doc) == {"frames", "files", "ranking", "joints"} and out.exists()
    assert "corrected onto their limits" in capsys.readouterr().err
    assert cli.main(["clean", str(path), CC[4], "-o", str(tmp_path / "c.txt")]) == 2
    assert "writes the input's format" in capsys.readouterr().err


def test_rotation_speed_is_the_frame_to_frame_angle_over_the_frame_time():
    from scipy.spatial.transform import Rotation

    from jointsom.skeleton import rotation_speed

    r = Rotation.random(50, random_state=4)
    want = np.degrees((r[1:] * r[:-1].inv()).magnitude()) / 0.02
    assert np.allclose(rotation_speed(r.as_quat(), 0.02), want, atol=1e-9)
    assert np.allclose(rotation_speed(r, 0.02), want, atol=1e-9)
    assert np.allclose(rotation_speed(r.as_quat(scalar_first=True), 0.02, scalar_first=True), want, atol=1e-9)
    with pytest.raises(js.InvalidParameterError, match="frame_time"):
        rotation_speed(r.as_quat(), 0.0)


DM = sorted(p for p in glob.glob(str(DATA / "deepmimic" / "humanoid3d_*.txt")) if "character" not in p)


@needs_data
def test_deepmimic_clips_fit_with_hinge_knees_and_clean_back_to_a_clip(tmp_path):
    held = next(p for p in DM if p.endswith("roll.txt"))
    model = SkeletonConstraint(progress=False).fit([p for p in DM if p != held])
    assert model.rig_.format == "deepmimic" and model.status_["root"] == "root"
    for j in ("right_knee", "left_knee", "right_elbow", "left_elbow"):
        assert model.kind_[j] == "hinge" and type(model.limits_[j]).__name__ == "HingeConstraint"
    for j in ("chest", "right_shoulder", "left_hip"):
        assert model.kind_[j] == "ball" and model.status_[j] == "learned"
    model.save(tmp_path / "dm.json")
    assert (tmp_path / "dm.json").read_bytes() == _resaved(tmp_path / "dm.json", tmp_path)
    take = read_take(held)
    cleaned, report = model.clean(take)
    flagged = [n for n in report["ranking"] if report["joints"][n]["invalid_frames"]]
    assert flagged  # the roll leaves the other clips' range
    cleaned.write(tmp_path / "roll.txt")
    back = model.report([tmp_path / "roll.txt"])
    assert all(back["joints"][n]["invalid_frames"] == 0 for n in flagged)
    src = json.loads(Path(held).read_text())["Frames"]
    out = json.loads((tmp_path / "roll.txt").read_text())["Frames"]
    changed = {(a, b) for n in flagged for _, a, b in report["joints"][n]["changed_runs"]}
    rows = {f for a, b in changed for f in range(a, b + 1)}
    assert all(src[f] == out[f] for f in range(len(src)) if f not in rows)
    assert all(src[f][:8] == out[f][:8] for f in range(len(src)))  # duration, root position and rotation


def _resaved(path, tmp_path):
    SkeletonConstraint.load(path).save(tmp_path / "again.json")
    return (tmp_path / "again.json").read_bytes()


@needs_data
@pytest.mark.parametrize("edit, words", [
    (lambda d: d.update(quaternion_order="wxyz"), "quaternion_order"),
    (lambda d: d["rig"]["joints"][2].update(name=d["rig"]["joints"][1]["name"]), "repeats the joint name"),
    (lambda d: d["rig"]["joints"][2].update(parent=True), r"rig.joints\[2\]"),
    (lambda d: next(e for e in d["joints"] if e["status"] == "learned")["limit"]["params"].update(mode="fast"),
     "params.mode"),
    (lambda d: next(e for e in d["joints"] if e["status"] == "learned")["limit"]["params"].update(k=-1), "params.k"),
])
def test_a_skeleton_file_with_a_bad_field_is_refused_naming_it(cc_model, tmp_path, edit, words):
    _, path = cc_model
    doc = json.loads(Path(path).read_text())
    edit(doc)
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match=words):
        SkeletonConstraint.load(tmp_path / "bad.json")


def test_a_corrected_run_follows_the_recorded_motion_instead_of_jumping_between_boundary_points():
    from jointsom.skeleton import _follow_the_motion, _steps

    # A joint turning slowly about z, invalid on frames 10-29; the "nearest
    # boundary point" of each invalid frame alternates between two far
    # apart rotations, as on a non-convex boundary.
    ang = np.radians(np.arange(40) * 0.5)
    q = np.column_stack([np.zeros(40), np.zeros(40), np.sin(ang / 2), np.cos(ang / 2)])
    far = np.array([[np.sin(0.6), 0.0, 0.0, np.cos(0.6)], [0.0, np.sin(0.6), 0.0, np.cos(0.6)]])

    class Model:
        def is_valid(self, name, x):
            return np.ones(len(np.atleast_2d(x)), bool)  # what follows the motion stays inside

        def correct(self, name, x):
            return far[: len(np.atleast_2d(x))]

    invalid = np.zeros(40, bool)
    invalid[10:30] = True
    new = q.copy()
    new[invalid] = far[np.arange(20) % 2]
    _follow_the_motion(Model(), "j", q, new, invalid)
    fastest = _steps(q[1:], q[:-1]).max()
    assert _steps(new[1:30], new[:29]).max() <= fastest + 1e-12
    assert np.array_equal(new[~invalid], q[~invalid])
