"""The whole-rig evaluation (``jointsom evaluate-skeleton``) on a rig written
in the test: one ball joint moving inside a known cone and a one-angle
elbow across 3 takes, so the right answers are known; and its injection
samplers checked against scipy by brute force."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js
from jointsom.errors import DataFileError
from jointsom.hinge import HingeConstraint
from jointsom.paper import skeleton_eval as se
from jointsom.skeleton import fold_labels, read_take

CONE_DEG = 40.0
ELBOW_DEG = (0.0, 90.0)

RIG = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT LeftArm
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT LeftForeArm
    {
      OFFSET 10 0 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 10 0 0
      }
    }
  }
}
MOTION
"""


def _write_take(path, arm_q, elbow_deg):
    n = len(arm_q)
    arm = Rotation.from_quat(arm_q).as_euler("ZYX", degrees=True)
    elbow = Rotation.from_rotvec(np.outer(np.radians(elbow_deg), [0.0, 0.0, 1.0])).as_euler("ZYX", degrees=True)
    rows = np.hstack([np.zeros((n, 6)), arm, elbow])
    body = "\n".join(" ".join(f"{v:.10g}" for v in r) for r in rows)
    Path(path).write_text(f"{RIG}Frames: {n}\nFrame Time: 0.033333\n{body}\n")


def _shared_layout(root, takes=3, frames=400, seed=0):
    """Takes in the Character Creator folder of the shared layout: LeftArm
    inside a CONE_DEG cone about +x (its bone), LeftForeArm bent 0 to 90
    degrees about z; every frame drawn afresh, so each take covers the
    range."""
    rng = np.random.default_rng(seed)
    folder = Path(root) / "mocap" / "iclone-cmu"
    folder.mkdir(parents=True)
    for t in range(takes):
        _write_take(folder / f"take{t}.bvh", js.sample_cone(frames, CONE_DEG, rng),
                    rng.uniform(*ELBOW_DEG, frames))
    return Path(root)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    data = _shared_layout(tmp_path_factory.mktemp("rig"))
    return se.evaluate_skeleton(data, None, quick=False, seed=0)


def test_a_take_inside_the_cone_is_hardly_flagged(full_run):
    rig = full_run["rigs"][0]
    learned = rig["default"]["learned"]
    assert rig["status_counts"] == {"root": 1, "learned": 2}
    assert set(learned["false_flags"]) == {"LeftArm", "LeftForeArm"}
    # Held-out takes sample the same cone: recall 0.99 leaves about 1% flagged.
    assert learned["false_flags"]["LeftArm"] <= 0.02
    assert learned["median_false_flag"] <= 0.02
    assert full_run["targets"]["methods"]["learned"]["at_default"]["false_flag"] is True
    # The baselines see the same frames (1200 over 3 held-out takes).
    for m in ("swing-twist cone", "Euler box"):
        assert rig["default"][m]["false_flags"]["LeftArm"] <= 0.02


def test_rotations_45_to_90_degrees_from_the_data_are_flagged_and_corrected_towards_it(full_run):
    rig = full_run["rigs"][0]
    learned = rig["default"]["learned"]
    arm = learned["detection"]["LeftArm"]
    assert arm["role"] == "upper arm"
    assert arm["random"]["frames"] == 3 * se.N_INJECT
    assert arm["random"]["flagged"] >= 0.99
    # Injected 45-90 degrees from every recorded rotation, so at least 45
    # from the frame's own; corrected onto the cone, which the original is in.
    assert arm["random"]["median_injected_deg"] >= 45.0
    assert arm["random"]["median_corrected_deg"] < 0.75 * arm["random"]["median_injected_deg"]
    elbow = learned["detection"]["LeftForeArm"]
    assert elbow["hyperextension"]["flagged"] >= 0.99
    assert rig["default"]["swing-twist cone"]["detection"]["LeftArm"]["random"]["flagged"] >= 0.99


def test_the_hyperextension_is_the_least_bent_elbow_turned_30_degrees_the_other_way(full_run):
    info = full_run["rigs"][0]["injected"]["LeftForeArm"]
    assert len(info) == 3  # one per held-out take
    for e in info:
        assert e["kind"] == "hyperextension"
        # The elbow bends 0 to 90 degrees about +z: flexion positive about +z.
        np.testing.assert_allclose(e["axis"], [0.0, 0.0, 1.0], atol=1e-6)
        assert 0.0 <= e["least_flexed_deg"] < 1.0
        assert e["injected_flexion_deg"] == pytest.approx(e["least_flexed_deg"] - 30.0)


def test_smallest_angle_matches_scipy_by_brute_force(rng):
    train = Rotation.random(300, random_state=1).as_quat()
    train[::2] *= -1  # q and -q are one rotation
    q = Rotation.random(50, random_state=2).as_quat()
    brute = np.array([np.degrees((Rotation.from_quat(train).inv() * Rotation.from_quat(x)).magnitude().min())
                      for x in q])
    np.testing.assert_allclose(se.smallest_angle_deg(q, train, chunk=64), brute, atol=1e-6)


def test_the_sampler_keeps_only_rotations_45_to_90_degrees_from_every_training_rotation():
    train = js.sample_cone(2000, 30, np.random.default_rng(3))
    train[1::3] *= -1
    q, drawn = se.sample_far_rotations(train, 400, np.random.default_rng(4))
    assert q.shape == (400, 4) and drawn >= 400
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    rt = Rotation.from_quat(train)
    smallest = np.array([np.degrees((rt.inv() * Rotation.from_quat(x)).magnitude().min()) for x in q])
    assert smallest.min() >= 45.0 - 1e-9 and smallest.max() <= 90.0 + 1e-9
    # Uniform among them, not bunched at one end of the band.
    assert smallest.min() < 50.0 and smallest.max() > 85.0


def test_the_sampler_returns_nothing_when_no_rotation_is_that_far():
    # Every rotation is within about 20 degrees of one of 4000 uniform ones.
    train = Rotation.random(4000, random_state=5).as_quat()
    q, drawn = se.sample_far_rotations(train, 10, np.random.default_rng(6), max_draws=5000)
    assert q.shape == (0, 4)
    assert drawn == 5000


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("svd_sign", [1.0, -1.0])
def test_flexion_axis_and_hyperextension_on_a_pure_hinge(sign, svd_sign, monkeypatch):
    # A singular vector's sign is arbitrary (it depends on the data and the
    # LAPACK build): both are forced, and the convention must orient each.
    svd = np.linalg.svd

    def signed_svd(a, *args, **kwargs):
        u, s, vt = svd(a, *args, **kwargs)
        return svd_sign * u, s, svd_sign * vt

    monkeypatch.setattr(np.linalg, "svd", signed_svd)
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    ang = np.random.default_rng(7).uniform(10.0, 120.0, 500)
    ang[0] = 10.0
    q = Rotation.from_rotvec(np.outer(sign * np.radians(ang), axis)).as_quat()
    a, flex = se.flexion_axis(q)
    # Oriented so that flexion is positive, whichever way the data bends.
    np.testing.assert_allclose(a, sign * axis, atol=1e-9)
    np.testing.assert_allclose(flex, ang, atol=1e-9)
    h, info = se.hyperextended(q)
    assert info["least_flexed_deg"] == pytest.approx(10.0)
    assert info["injected_flexion_deg"] == pytest.approx(-20.0)
    want = Rotation.from_rotvec(sign * np.radians(-20.0) * axis)
    assert (Rotation.from_quat(h).inv() * want).magnitude() < 1e-9


def test_turned_rotates_about_the_axis_in_the_joint_frame():
    q = Rotation.random(20, random_state=8).as_quat()
    deg = np.linspace(-150, 150, 20)
    out = se.turned(q, (0.0, 1.0, 0.0), deg)
    want = Rotation.from_quat(q) * Rotation.from_rotvec(np.outer(np.radians(deg), [0.0, 1.0, 0.0]))
    np.testing.assert_allclose((Rotation.from_quat(out).inv() * want).magnitude(), 0.0, atol=1e-9)
    np.testing.assert_allclose(js.angle_between(out, q, degrees=True), np.abs(deg), atol=1e-9)


def test_recalibrating_at_the_default_recall_gives_the_skeletons_own_margins(tmp_path):
    data = _shared_layout(tmp_path, takes=3, frames=150, seed=2)
    parts, _ = se._parts([read_take(p) for p in sorted((data / "mocap" / "iclone-cmu").glob("*.bvh"))])
    model = se.fit_rig(parts, seed=0)
    groups = fold_labels(parts, se.FOLDS)
    for name in ("LeftArm", "LeftForeArm"):
        limit = model.limits_[name]
        fitted = limit.margin
        lim = se._Learned(limit, lambda name=name: np.concatenate([model.rotations(t, name) for t in parts]))
        lim.recalibrate(0.5, groups)
        assert limit.margin < fitted
        lim.recalibrate(se.RECALL, groups)
        assert limit.margin == fitted


def test_a_hinge_read_back_from_its_document_is_recalibrated_on_its_training_rotations():
    rng = np.random.default_rng(9)
    angles = rng.uniform(0.0, 2.0, 600)
    q = Rotation.from_rotvec(np.outer(angles, [0.0, 0.0, 1.0])).as_quat()
    groups = np.repeat([0, 1, 2], 200)
    fitted = HingeConstraint().fit(q).calibrate(0.99, groups=groups)
    limit = HingeConstraint.from_dict(fitted.to_dict())  # as a skeleton holds it: no angles
    assert limit.angles_ is None
    lim = se._Learned(limit, lambda: q)
    lim.recalibrate(0.99, groups)
    assert limit.margin == fitted.margin
    lim.recalibrate(1.0, groups)
    assert limit.margin == HingeConstraint().fit(q).calibrate(1.0, groups=groups).margin > fitted.margin


def test_roles_are_found_by_name_per_rig():
    rig, axis, roles = se.find_roles(["Hips", "LeftArm", "LeftForeArm", "LeftShoulder", "Head", "Spine"])
    assert rig == "CMU" and roles == {"LeftArm": "upper arm", "LeftForeArm": "forearm", "Head": "head"}
    rig, _, roles = se.find_roles(["Hips", "LeftShoulder", "LeftElbow", "LeftHip", "LeftKnee", "Head"])
    assert rig == "MocapBank" and roles["LeftShoulder"] == "upper arm" and roles["LeftKnee"] == "calf"
    assert se.find_roles(["a", "b"]) == (None, None, {})


def test_the_quick_run_writes_the_report_with_its_documented_keys(tmp_path):
    data = _shared_layout(tmp_path / "data", takes=3, frames=150, seed=1)
    out = tmp_path / "out"
    result = se.evaluate_skeleton(data, out, quick=True, seed=0)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["skeleton-eval-curves.png", "skeleton-eval-false-flags.png", "skeleton-eval.json",
                     "skeleton-eval.md"]
    for png in ("skeleton-eval-curves.png", "skeleton-eval-false-flags.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads((out / "skeleton-eval.json").read_text())
    assert doc == json.loads(json.dumps(result))
    assert set(doc) == {"config", "targets", "overall", "rigs", "notes"}
    assert doc["config"]["quick"] is True and doc["config"]["recall_sweep"] == list(se.QUICK_RECALL_SWEEP)
    assert doc["config"]["held_out_parts"] == f"the first {se.QUICK_HELD_OUT} of each rig"
    assert set(doc["targets"]["methods"]) == set(se.METHODS)
    for m in se.METHODS:
        assert set(doc["targets"]["methods"][m]["at_default"]) == {"false_flag", "detected", "correction", "all"}
    rig = doc["rigs"][0]
    assert rig["held_out_parts"] == se.QUICK_HELD_OUT and rig["parts"] == 3
    for key in ("name", "files", "split", "status_counts", "default", "by_recall", "curves", "roles"):
        assert key in rig
    assert set(rig["by_recall"]) == {f"{r:g}" for r in se.QUICK_RECALL_SWEEP}
    h = rig["default"]["learned"]
    for key in ("false_flags", "detection", "median_false_flag", "detected", "median_injected_deg",
                "median_corrected_deg", "correction_ratio"):
        assert key in h
    assert h["detection"]["LeftArm"]["random"]["frames"] == se.QUICK_HELD_OUT * se.QUICK_N_INJECT
    # Quick runs the Character Creator rig and DeepMimic only; DeepMimic is missing here.
    assert any(n.startswith("DeepMimic humanoid3d: skipped") for n in doc["notes"])
    assert not any(n.startswith("CMU") for n in doc["notes"])
    md = (out / "skeleton-eval.md").read_text()
    assert "Quick run" in md
    assert "median false-flag share <= 2.00%" in md and "injected frames flagged >= 99.00%" in md
    assert md.count("**met**") + md.count("**missed**") == 3 * len(se.METHODS)


def test_no_recordings_at_all_is_an_error_naming_the_folder(tmp_path):
    with pytest.raises(DataFileError, match=r"mocap/iclone-cmu/\*\.bvh.*--data"):
        se.evaluate_skeleton(tmp_path, None)


SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


@pytest.mark.skipif(not (SHARED / "mocap" / "iclone-cmu").is_dir(), reason="the shared motion data is not here")
def test_the_quick_evaluation_on_the_shared_takes_flags_injected_poses_with_few_false_flags(tmp_path, capsys):
    from jointsom import cli

    assert cli.main(["evaluate-skeleton", "--data", str(SHARED), "--out", str(tmp_path), "--quick", "-q"]) == 0
    doc = json.loads((tmp_path / "skeleton-eval.json").read_text())
    learned = doc["targets"]["methods"]["learned"]["at_default"]
    assert learned["false_flag"] is True and learned["detected"] is True, learned
    assert "learned" in capsys.readouterr().out
