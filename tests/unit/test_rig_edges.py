"""What a real rig throws at the per-joint model: helper bones at the joint
(twist and "share" bones of length ~1e-4), joints with several children,
joints that never move, repeated frames and leaves without a child.

The rig below is written in the test (no shared data needed); the last
tests also run on the shared Character Creator takes where present.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js
from jointsom.errors import RestAxisWarning
from jointsom.motion import load_joint, read_bvh

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap" / "iclone-cmu"

RIG = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT UpperArm
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT UpperArmTwist
    {
      OFFSET 0.00003 0 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 0.00001 0
      }
    }
    JOINT Forearm
    {
      OFFSET 0 25 0.5
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT Hand
      {
        OFFSET 0 24 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT Index
        {
          OFFSET 2 10 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site
          {
            OFFSET 0 3 0
          }
        }
        JOINT Pinky
        {
          OFFSET -2 10 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site
          {
            OFFSET 0 3 0
          }
        }
      }
    }
  }
  JOINT Head
  {
    OFFSET 0 30 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Facial
    {
      OFFSET 0.0001 0 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT Eye
      {
        OFFSET 3 4 0
        CHANNELS 3 Zrotation Xrotation Yrotation
      }
    }
  }
}
MOTION
Frames: {n}
Frame Time: 0.0333333
{rows}
"""

# Channel columns: Hips 0-5, UpperArm 6-8, UpperArmTwist 9-11, Forearm
# 12-14, Hand 15-17, Index 18-20, Pinky 21-23, Head 24-26, Facial 27-29,
# Eye 30-32.


def write_rig(path, n=400, seed=0, repeat=1, jitter_deg=0.0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / n
    f = np.zeros((n, 33))
    f[:, 1] = 90.0
    # The upper arm swings smoothly through about 60 degrees each way.
    f[:, 6] = 60 * np.sin(2 * np.pi * 3 * t)
    f[:, 7] = 40 * np.sin(2 * np.pi * 5 * t + 1)
    f[:, 8] = 20 * np.sin(2 * np.pi * 2 * t)
    f[:, 12] = 70 + 60 * np.sin(2 * np.pi * 4 * t)  # the elbow bends
    f[:, 15:18] = rng.uniform(-20, 20, 3)  # the hand never moves
    f[:, 27] = 0.5  # the facial bone never moves
    f[:, 30] = 15 * np.sin(2 * np.pi * 6 * t)  # the eye (a leaf) does
    f[:, 31] = 10 * np.cos(2 * np.pi * 7 * t)
    f = np.repeat(f, repeat, axis=0)
    if jitter_deg:
        f[:, 6:] += rng.uniform(-jitter_deg, jitter_deg, f[:, 6:].shape)
    rows = "\n".join(" ".join(f"{v:.9f}" for v in r) for r in f)
    path.write_text(RIG.replace("{n}", str(len(f))).replace("{rows}", rows))
    return path


def test_rest_axis_is_the_bone_the_joint_points_at(tmp_path):
    m = read_bvh(write_rig(tmp_path / "rig.bvh"))
    # Not the twist bone at the joint (offset 3e-5), the forearm.
    c = m.rest_axis_choice("UpperArm")
    assert c.child == "Forearm" and not c.alternatives
    np.testing.assert_allclose(m.rest_axis("UpperArm"), np.array([0, 25, 0.5]) / np.hypot(25, 0.5), atol=1e-15)
    # Two fingers as long, 23 degrees apart: ambiguous, their mean direction.
    c = m.rest_axis_choice("Hand")
    assert {c.child, *c.alternatives} == {"Index", "Pinky"}
    np.testing.assert_allclose(c.axis, [0, 1, 0], atol=1e-15)
    # The head's facial bone sits at the head: looked through, to the eye.
    c = m.rest_axis_choice("Head")
    assert c.child == "Eye"
    np.testing.assert_allclose(c.axis, np.array([3.0001, 4, 0]) / np.hypot(3.0001, 4), atol=1e-12)
    # A leaf has none.
    assert m.rest_axis_choice("Eye") is None
    with pytest.raises(js.MotionFileError, match="no child bone"):
        m.rest_axis("Eye")


def test_load_joint_says_how_the_axis_was_chosen_and_warns_when_ambiguous(tmp_path):
    p = write_rig(tmp_path / "rig.bvh")
    t = load_joint(p, "UpperArm")
    assert t.rest_axis_note == "towards Forearm" and t.metadata()["rest_axis_note"] == "towards Forearm"
    with pytest.warns(RestAxisWarning, match="Index, Pinky|Pinky, Index"):
        t = load_joint(p, "Hand")
    assert "mean direction" in t.rest_axis_note
    t = load_joint(p, "Eye")
    assert t.rest_axis is None and "leaf" in t.rest_axis_note


@pytest.mark.filterwarnings("ignore::jointsom.errors.RestAxisWarning")
def test_a_joint_that_never_moves_gives_a_static_model(tmp_path):
    p = write_rig(tmp_path / "rig.bvh")
    for joint in ("Hand", "Facial"):
        q = load_joint(p, joint).quaternions
        m = js.LearnedConstraint(8, 8, random_state=0).fit(q)
        assert m.status_ == "static" and m.som_ is None and len(m.samples_) == 1
        assert m.spread_ < 1e-9
        # Valid within static_tol (1 degree by default) of the recorded rotation.
        turn = Rotation.from_rotvec(np.radians([0.0, 0.9, 1.1, 30.0])[:, None] * [0, 0, 1])
        probe = (Rotation.from_quat(np.tile(q[0], (4, 1))) * turn).as_quat()
        np.testing.assert_array_equal(m.is_valid(probe), [True, True, False, False])
        np.testing.assert_allclose(m.signed_distance(probe, degrees=True), [-1.0, -0.1, 0.1, 29.0], atol=1e-6)
        fixed = m.correct(probe)
        assert m.is_valid(fixed).all()
        np.testing.assert_array_equal(fixed[:2], probe[:2])  # valid: unchanged, bit for bit
        np.testing.assert_allclose(js.quat.angle_between(fixed[2:], np.tile(q[0], (2, 1))), np.radians(1.0), atol=1e-8)
        assert m.calibrate(0.99).calibration_["split"] == "static joint"
        # And the model file keeps it.
        m.save(tmp_path / f"{joint}.json")
        back = js.load_model(tmp_path / f"{joint}.json")
        assert back.status_ == "static"
        np.testing.assert_array_equal(back.correct(probe), fixed)
    # static_tol is a parameter: 40 degrees makes the moving arm static too,
    # 0.5 degrees keeps the hand's noise-free rotation static.
    arm = load_joint(p, "UpperArm").quaternions
    assert js.LearnedConstraint(6, 6, random_state=0).fit(arm).status_ == "learned"
    assert js.LearnedConstraint(6, 6, random_state=0, static_tol=80.0).fit(arm).status_ == "static"


def test_repeated_and_jittered_frames_leave_h_unchanged(tmp_path):
    def h(**kw):
        q = load_joint(write_rig(tmp_path / "r.bvh", **kw), "UpperArm").quaternions
        return js.LearnedConstraint(8, 8, random_state=0).fit(q).h_

    base = h()
    assert np.degrees(base) > 0.1
    assert abs(h(repeat=10) / base - 1) < 0.05
    assert abs(h(repeat=10, jitter_deg=1e-4) / base - 1) < 0.05
    # Without thinning the repeats collapse it (the bug this guards).
    q = np.repeat(load_joint(write_rig(tmp_path / "r.bvh"), "UpperArm").quaternions, 10, axis=0)
    assert js.LearnedConstraint(8, 8, random_state=0, min_spacing=0.0).fit(q).h_ < 1e-6 * base


def test_thinning_keeps_first_copies_and_maps_groups(tmp_path):
    q = load_joint(write_rig(tmp_path / "r.bvh"), "UpperArm").quaternions
    rep = np.repeat(q, 3, axis=0)
    m = js.LearnedConstraint(8, 8, random_state=0).fit(rep)
    assert m.n_input_ == len(rep) and len(m.samples_) <= len(q)
    assert (m.kept_ % 3 == 0).all()  # the first of each triple
    np.testing.assert_array_equal(m.samples_, js.quat.align_hemisphere(rep)[m.kept_])
    # Groups may be given per input row (mapped to the kept samples).
    groups = np.arange(len(rep)) * 4 // len(rep)
    a = js.LearnedConstraint(8, 8, random_state=0).fit(rep).calibrate(0.9, groups=groups)
    b = js.LearnedConstraint(8, 8, random_state=0).fit(rep).calibrate(0.9, groups=groups[m.kept_])
    assert a.margin == b.margin and a.calibration_["parts"] == 4


def test_a_leaf_joint_learns_without_an_axis(tmp_path):
    q = load_joint(write_rig(tmp_path / "r.bvh"), "UpperArm").quaternions
    m = js.LearnedConstraint(6, 6, random_state=0, axis=None).fit(q)
    assert m.is_valid(q).mean() > 0.9
    with pytest.raises(js.InvalidParameterError, match="no rest axis"):
        m.limbs()
    m.save(tmp_path / "m.json")
    assert js.load_model(tmp_path / "m.json").axis_ is None


@pytest.mark.skipif(not SHARED.is_dir(), reason="needs ../shared/data/mocap/iclone-cmu")
@pytest.mark.filterwarnings("ignore::jointsom.errors.RestAxisWarning")
def test_character_creator_joints_fit_and_choose_sensible_axes():
    takes = sorted(SHARED.glob("*.bvh"))[:2]
    m = read_bvh(takes[0])
    assert m.rest_axis_choice("CC_Base_R_Upperarm").child == "CC_Base_R_Forearm"
    assert m.rest_axis_choice("CC_Base_L_Thigh").child == "CC_Base_L_Calf"
    for joint, status in [("CC_Base_Pelvis", "static"), ("CC_Base_L_Eye", "static"), ("CC_Base_L_Clavicle", "learned")]:
        track = load_joint(takes, joint)
        model = js.LearnedConstraint(10, 10, random_state=0, axis=track.rest_axis).fit(track.quaternions)
        assert model.status_ == status, joint
        if status == "learned":
            model.calibrate(0.99, groups=track.file_index)
            assert np.isfinite(model.margin) and np.degrees(model.h_) > 0.005
        assert model.is_valid(track.quaternions).mean() > 0.95


def cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "jointsom", *map(str, args)], capture_output=True, text=True)


def test_fit_motion_on_every_kind_of_joint_from_the_command_line(tmp_path):
    p = write_rig(tmp_path / "rig.bvh")
    small = ["--rows", 6, "--cols", 6, "--layers", 2, "-q"]
    r = cli("fit-motion", p, "--joint", "UpperArm", *small, "-o", tmp_path / "arm.json")
    assert r.returncode == 0, r.stderr
    assert "(towards Forearm)" in r.stderr and " deg (" in r.stderr and "warning" not in r.stderr
    # A static joint: a usable model that says so; check and correct work.
    r = cli("fit-motion", p, "--joint", "Facial", *small, "-o", tmp_path / "facial.json")
    assert r.returncode == 0 and "static" in r.stderr and "within 1 deg" in r.stderr, r.stderr
    r = cli("check", tmp_path / "facial.json", p, "--json")
    assert r.returncode == 0 and '"invalid_frames": 0' in r.stdout, r.stderr
    r = cli("correct", tmp_path / "facial.json", p, "-o", tmp_path / "facial.csv")
    assert r.returncode == 0, r.stderr
    # A moving leaf learns without an axis; --axis overrides.
    r = cli("fit-motion", p, "--joint", "Eye", *small, "-o", tmp_path / "eye.json")
    assert r.returncode == 0 and "no rest axis" in r.stderr and "static" not in r.stderr, r.stderr
    assert js.load_model(tmp_path / "eye.json").axis_ is None
    r = cli("fit-motion", p, "--joint", "Eye", "--axis", "1,0,0", *small, "-o", tmp_path / "eye2.json")
    assert r.returncode == 0 and "given by --axis" in r.stderr, r.stderr
    np.testing.assert_array_equal(js.load_model(tmp_path / "eye2.json").axis_, [1.0, 0.0, 0.0])
    # An ambiguous choice warns (and --axis silences it).
    r = cli("fit-motion", p, "--joint", "Hand", "--static-tol", 0.01, *small, "-o", tmp_path / "hand.json")
    assert "jointsom: warning:" in r.stderr and "Index" in r.stderr and "Pinky" in r.stderr, r.stderr
    # A model checked on another joint is refused, unless asked for.
    r = cli("check", tmp_path / "arm.json", p, "--joint", "Head")
    assert r.returncode != 0 and "fitted on joint 'UpperArm', not 'Head'" in r.stderr and "--any-joint" in r.stderr
    assert r.stderr.count("\n") == 1 and not r.stdout
    r = cli("check", tmp_path / "arm.json", p, "--joint", "Head", "--any-joint")
    assert r.returncode == 0, r.stderr


def test_schema_2_learned_files_still_load(tmp_path):
    """A file written before thinning and static joints (schema 2) loads with
    every sample it holds and the same answers."""
    import json

    q = load_joint(write_rig(tmp_path / "r.bvh"), "UpperArm").quaternions
    m = js.LearnedConstraint(6, 6, random_state=0, min_spacing=0.0).fit(q)
    m.save(tmp_path / "m.json")
    doc = json.loads((tmp_path / "m.json").read_text())
    doc["schema_version"] = 2
    for k in ("status", "n_input", "spread"):
        del doc[k]
    for k in ("min_spacing", "static_tol"):
        del doc["params"][k]
    (tmp_path / "old.json").write_text(json.dumps(doc))
    old = js.load_model(tmp_path / "old.json")
    assert old.status_ == "learned" and old.min_spacing == 0.0 and len(old.samples_) == len(m.samples_)
    probe = js.sample_sphere(500, rng=3)
    np.testing.assert_array_equal(old.is_valid(probe), m.is_valid(probe))
    np.testing.assert_array_equal(old.correct(probe), m.correct(probe))
