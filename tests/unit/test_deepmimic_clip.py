"""DeepMimic clips as whole takes (jointsom.deepmimic): the humanoid3d rig
against DeepMimic's own character file, every joint's rotations against
the columns of the clip read independently, the knees' and elbows' hinge
about local z checked with scipy, and the writer: byte-identical when
nothing changed, only the changed numbers' text replaced otherwise, and
what is written reads back exactly.

The shared clips are in ``../shared/data/mocap/deepmimic``; the tests that
need them are skipped where that folder is absent.
"""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jointsom.deepmimic import FRAME_WIDTH, HINGE_AXIS, read_deepmimic_clip
from jointsom.errors import InvalidParameterError, MotionFileError, UnknownJointError
from jointsom.motion import DEEPMIMIC_JOINTS, hierarchy_difference, read_deepmimic
from tests.conftest import assert_quaternion_equal, random_quats

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap" / "deepmimic"
CHARACTER = SHARED / "humanoid3d_character.txt"
CLIPS = sorted(p for p in SHARED.glob("humanoid3d_*.txt") if p.name != CHARACTER.name)
needs_clips = pytest.mark.skipif(len(CLIPS) != 12, reason="../shared/data/mocap/deepmimic is not present")

#: Where each joint's numbers are in a frame, read off the format's
#: description (duration, root position, then the joints in order; the
#: knees and elbows take one number, the others four).
COLUMNS = {"root": 4, "chest": 8, "neck": 12, "right_hip": 16, "right_knee": 20, "right_ankle": 21,
           "right_shoulder": 25, "right_elbow": 29, "left_hip": 30, "left_knee": 34, "left_ankle": 35,
           "left_shoulder": 39, "left_elbow": 43}
HINGES = ["right_knee", "right_elbow", "left_knee", "left_elbow"]
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def stored_frames(path) -> np.ndarray:
    return np.asarray(json.loads(Path(path).read_text())["Frames"], dtype=float)


def clip_text(frames, loop="wrap", sep=", ") -> str:
    """A clip in DeepMimic's layout, each number with repr."""
    rows = ",\n".join("[" + sep.join(repr(float(v)) for v in f) + "]" for f in frames)
    return '{\n"Loop": "' + loop + '",\n"Frames":\n[\n' + rows + "\n]\n}"


def tiny_frames(n=4, seed=0) -> np.ndarray:
    """``n`` frames of unit quaternions (scalar-first, as stored) and hinge
    angles, seeded."""
    rng = np.random.default_rng(seed)
    f = np.zeros((n, FRAME_WIDTH))
    f[:, 0] = 1 / 30
    f[:, 1:4] = rng.normal(size=(n, 3))
    for name, c in COLUMNS.items():
        if name in HINGES:
            f[:, c] = rng.uniform(-2.5, 0.0, n)
        else:
            q = random_quats(rng, n)
            f[:, c:c + 4] = q[:, [3, 0, 1, 2]]
    return f


# -- the rig -----------------------------------------------------------------------------


@needs_clips
def test_the_rig_is_the_humanoid3d_character_file():
    # Every joint of the character file that has numbers in a clip (all but
    # the fixed wrists), in clip order, with its parent, kind and Attach
    # offset; no Attach rotation anywhere (so a revolute joint's local
    # rotation is its own turn about z, DeepMimic's RotateMat(z, theta)).
    chars = json.loads(CHARACTER.read_text())["Skeleton"]["Joints"]
    by_id = {j["ID"]: j for j in chars}
    moving = [j for j in chars if j["Type"] != "fixed"]
    m = read_deepmimic_clip(CLIPS[0])
    assert m.joint_names == [j["Name"] for j in moving] == list(COLUMNS)
    kinds = {"none": "root", "spherical": "ball", "revolute": "hinge"}
    for mine, theirs in zip(m.joints, moving):
        parent = None if theirs["Parent"] < 0 else by_id[theirs["Parent"]]["Name"]
        assert (None if mine.parent is None else m.joint_names[mine.parent]) == parent, mine.name
        assert mine.kind == kinds[theirs["Type"]] == m.kind(mine.name)
        np.testing.assert_array_equal(mine.offset, [theirs["AttachX"], theirs["AttachY"], theirs["AttachZ"]])
        assert [theirs[f"AttachTheta{a}"] for a in "XYZ"] == [0, 0, 0]
        assert mine.column == COLUMNS[mine.name]
        assert m.has_position(mine.name) == (mine.name == "root")
        assert mine.channels == {"root": ["position", "rotation"], "ball": ["rotation"], "hinge": ["hinge"]}[mine.kind]
    # A rig comparison sees two clips as the same rig.
    assert hierarchy_difference(m, read_deepmimic_clip(CLIPS[1])) is None


# -- reading -----------------------------------------------------------------------------


@needs_clips
@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.stem)
def test_every_joint_reads_its_own_columns(path):
    raw = stored_frames(path)
    m = read_deepmimic_clip(path)
    assert m.n_frames == len(raw)
    np.testing.assert_array_equal(m.frame_times, raw[:, 0])
    for name, c in COLUMNS.items():
        if name in HINGES:
            np.testing.assert_array_equal(m.hinge_angles(name), raw[:, c])
            assert m.kind(name) == "hinge"
        else:
            # (w, x, y, z) as stored, returned (x, y, z, w) and not normalised;
            # the same as the single-joint reader.
            np.testing.assert_array_equal(m.local_quaternions(name), raw[:, [c + 1, c + 2, c + 3, c]])
            np.testing.assert_array_equal(m.local_quaternions(name), read_deepmimic(path, name))
            assert m.hinge_axis(name) is None
            with pytest.raises(InvalidParameterError, match="not a hinge"):
                m.hinge_angles(name)
    for name, axis in {"root": (0, 1, 0), "right_hip": (0, -1, 0), "left_shoulder": (0, -1, 0)}.items():
        np.testing.assert_array_equal(m.rest_axis(name), axis)
    assert m.rest_axis("right_knee") is None and m.rest_axis("neck") is None


@needs_clips
def test_knees_and_elbows_turn_about_local_z():
    # Each hinge's child (ankle, wrist) from the character file.
    chars = json.loads(CHARACTER.read_text())["Skeleton"]["Joints"]
    ids = {j["Name"]: j["ID"] for j in chars}
    children = {name: np.array([[j["AttachX"], j["AttachY"], j["AttachZ"]] for j in chars
                                if j["Parent"] == ids[name]][0]) for name in HINGES}
    for path in CLIPS[:4]:
        m = read_deepmimic_clip(path)
        for name in HINGES:
            a = m.hinge_angles(name)
            np.testing.assert_array_equal(m.hinge_axis(name), [0.0, 0.0, 1.0])
            q = m.local_quaternions(name)
            np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
            assert_quaternion_equal(q, Rotation.from_rotvec(np.outer(a, [0.0, 0.0, 1.0])).as_quat(), atol=1e-15)
            # The child bone (down the leg or arm) swings in the joint's
            # xy plane, by the stored angle.
            offset = children[name]
            moved = Rotation.from_quat(q).apply(offset)
            np.testing.assert_allclose(moved[:, 2], 0.0, atol=1e-15)
            turned = np.arctan2(moved[:, 1], moved[:, 0]) - np.arctan2(offset[1], offset[0])
            np.testing.assert_allclose(np.angle(np.exp(1j * (turned - a))), 0.0, atol=1e-12)


@needs_clips
def test_frame_time_is_the_duration_or_their_median():
    by_name = {p.stem: p for p in CLIPS}
    # dance_b's frames all last 0.016666 s; roll's last 0, 0.016666 or 0.032666 s.
    assert read_deepmimic_clip(by_name["humanoid3d_dance_b"]).frame_time == 0.0166660007
    roll = read_deepmimic_clip(by_name["humanoid3d_roll"])
    assert len(np.unique(roll.frame_times)) == 3
    assert roll.frame_time == float(np.median(stored_frames(by_name["humanoid3d_roll"])[:, 0])) == 0.016666


# -- writing -----------------------------------------------------------------------------


@needs_clips
@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.stem)
def test_a_clip_written_unchanged_is_byte_identical(path, tmp_path):
    m = read_deepmimic_clip(path)
    out = tmp_path / path.name
    m.write(out)
    assert out.read_bytes() == path.read_bytes()
    # Setting the ball joints to the rotations they already have changes
    # nothing either (the same numbers keep their text); rows that are not
    # unit length would be normalised, so they are left out.
    for name in COLUMNS:
        if name in HINGES:
            continue
        rows = np.flatnonzero(np.abs(np.linalg.norm(m.local_quaternions(name), axis=1) - 1) <= 1e-6)
        m.set_local_quaternions(name, m.local_quaternions(name)[rows], rows)
    assert len(m.changed_frames()) == 0
    m.write(out)
    assert out.read_bytes() == path.read_bytes()


def test_odd_layout_crlf_and_extra_keys_survive_a_write(tmp_path):
    # White space, CRLF line ends, integers, exponents, keys before and
    # after "Frames": all kept byte for byte, and one changed number alone
    # replaced.
    f = tiny_frames(3, seed=4)
    rows = ["[ " + " ,\t".join(repr(float(v)) for v in r) + " ]" for r in f]
    rows[1] = rows[1].replace(repr(float(f[1, 1])), "1.25E+0", 1).replace(repr(float(f[1, 0])), "0", 1)
    text = '{ "Loop" : "none" ,\r\n  "Extra": {"Frames": [1]},\r\n "Frames" : [\r\n' + ",\r\n".join(rows) + \
           '\r\n] , "Tail": [1, 2.5e-3]\r\n}\r\n'
    src = tmp_path / "odd.txt"
    src.write_bytes(text.encode())
    m = read_deepmimic_clip(src)
    assert m.frames[1, 1] == 1.25 and m.frames[1, 0] == 0.0
    m.write(tmp_path / "same.txt")
    assert (tmp_path / "same.txt").read_bytes() == text.encode()
    m.set_local_quaternions("left_elbow", np.array([[0.0, 0.0, math.sin(-0.35), math.cos(-0.35)]]), [2])
    assert abs(m.frames[2, 43] + 0.7) < 1e-15
    m.write(tmp_path / "one.txt")
    assert text.count(repr(float(f[2, 43]))) == 1
    want = text.replace(repr(float(f[2, 43])), repr(float(m.frames[2, 43])))
    assert (tmp_path / "one.txt").read_bytes() == want.encode()


@needs_clips
def test_set_write_read_gives_back_what_was_set(tmp_path):
    rng = np.random.default_rng(20240611)
    path = CLIPS[5]
    m = read_deepmimic_clip(path)
    frames = np.sort(rng.choice(m.n_frames, 20, replace=False))
    given = {}
    for name in ["root", "chest", "left_ankle", "right_knee", "left_elbow"]:
        q = random_quats(rng, len(frames))
        if name in HINGES:  # hinge rotations, a few slightly off the axis (dropped)
            a = rng.uniform(-math.pi, math.pi, len(frames))
            q = Rotation.from_rotvec(np.outer(a, [0, 0, 1.0])).as_quat()
            q[:3] = (Rotation.from_rotvec([[1e-3, 0, 0]]) * Rotation.from_quat(q[:3])).as_quat()
        m.set_local_quaternions(name, q, frames)
        given[name] = q
    out = tmp_path / "set.txt"
    m.write(out)
    back = read_deepmimic_clip(out)
    # Exactly what the object holds, on every joint and frame.
    np.testing.assert_array_equal(back.frames, m.frames)
    for name, q in given.items():
        got = back.local_quaternions(name)[frames]
        if name in HINGES:
            # The turn about z of what was set (scipy's twist: the z part of q).
            twist = q[:, [2, 3]] / np.linalg.norm(q[:, [2, 3]], axis=1, keepdims=True)
            want = np.column_stack([0 * twist[:, 0], 0 * twist[:, 0], twist[:, 0], twist[:, 1]])
            assert_quaternion_equal(got, want, atol=1e-12)
        else:
            # The same rotation, with the sign of the recorded quaternion.
            assert_quaternion_equal(got, q, atol=0)
            recorded = read_deepmimic_clip(path).local_quaternions(name)[frames]
            assert ((got * recorded).sum(axis=1) >= 0).all()
        untouched = np.setdiff1d(np.arange(m.n_frames), frames)
        np.testing.assert_array_equal(back.local_quaternions(name)[untouched],
                                      read_deepmimic_clip(path).local_quaternions(name)[untouched])
    assert set(m.changed_frames()) == set(frames)
    assert set(m.changed_frames("right_knee")) == set(frames)


@needs_clips
def test_only_the_changed_numbers_text_differs(tmp_path):
    rng = np.random.default_rng(7)
    path = CLIPS[2]
    m = read_deepmimic_clip(path)
    frames = np.array([0, 3, 17, m.n_frames - 1])
    m.set_local_quaternions("right_shoulder", random_quats(rng, 4), frames)
    m.set_local_quaternions("left_knee", Rotation.from_rotvec([[0, 0, -0.1]] * 4).as_quat(), frames)
    out = tmp_path / "changed.txt"
    m.write(out)
    old, new = path.read_text(), out.read_text()
    # Between the numbers, everything is the same text.
    assert NUMBER.split(old) == NUMBER.split(new)
    a, b = NUMBER.findall(old), NUMBER.findall(new)
    assert len(a) == len(b)
    differ = {i for i, (x, y) in enumerate(zip(a, b)) if x != y}
    # The clip's first number is "Frames"[0][0] (nothing numeric comes
    # before it in these files): cell (frame, column) is number
    # frame * 44 + column.
    assert old.index(a[0]) > old.index('"Frames"')
    cells = {f * FRAME_WIDTH + c for f in frames for c in [25, 26, 27, 28, 34]}
    assert differ == cells
    for i in differ:
        # Written so that it reads back as exactly the value set.
        f, c = divmod(i, FRAME_WIDTH)
        assert float(b[i]) == m.frames[f, c]


def test_a_hinge_keeps_the_recorded_turn_and_a_ball_the_recorded_sign(tmp_path):
    f = tiny_frames(3, seed=1)
    f[:, COLUMNS["right_knee"]] = [-3.1, 3.0, 9.0]  # near the half turn, and a stored angle past it
    src = tmp_path / "clip.txt"
    src.write_text(clip_text(f))
    m = read_deepmimic_clip(src)
    # Turns by -3.2, 3.3 and 9.1 rad: the twist angles are 3.083, -2.983
    # and 2.817; stored as the values nearest the recorded ones modulo 2 pi.
    want = np.array([-3.2, 3.3, 9.1])
    m.set_local_quaternions("right_knee", Rotation.from_rotvec(np.outer(want, [0, 0, 1.0])).as_quat())
    np.testing.assert_allclose(m.hinge_angles("right_knee"), want, atol=1e-12)
    # A ball joint set to -q stores the recorded sign, so nothing changes.
    q = m.local_quaternions("neck")
    m.set_local_quaternions("neck", -q)
    np.testing.assert_array_equal(m.local_quaternions("neck"), q)
    assert list(m.changed_frames("neck")) == []
    assert list(m.changed_frames()) == [0, 1, 2]


def test_copy_shares_nothing_mutable(tmp_path):
    src = tmp_path / "clip.txt"
    src.write_text(clip_text(tiny_frames(5, seed=2)))
    m = read_deepmimic_clip(src)
    c = m.copy()
    c.set_local_quaternions("chest", Rotation.from_rotvec([[0.1, 0.2, 0.3]] * 5).as_quat())
    c.set_local_quaternions("left_knee", Rotation.from_rotvec([[0, 0, -0.4]] * 5).as_quat())
    c.joints[0].offset[0] = 99.0
    assert len(m.changed_frames()) == 0 and len(c.changed_frames()) == 5
    assert m.joints[0].offset[0] == 0.0
    m.write(tmp_path / "orig.txt")
    assert (tmp_path / "orig.txt").read_bytes() == src.read_bytes()
    c.write(tmp_path / "copy.txt")
    np.testing.assert_allclose(read_deepmimic_clip(tmp_path / "copy.txt").hinge_angles("left_knee"), -0.4, atol=1e-15)


# -- errors ------------------------------------------------------------------------------


@pytest.mark.parametrize("edit, message", [
    (lambda f: f[:1] + [f[1][:43]] + f[2:], r"frame 2 has 43 values; expected a list of 44 numbers"),
    (lambda f: f[:2] + [{"a": 1}], r"frame 3 has a dict; expected a list of 44 numbers"),
    (lambda f: [f[0][:21] + ["x"] + f[0][22:]] + f[1:],
     r"frame 1, value 22 \(right_ankle quaternion\) is 'x', not a number"),
    (lambda f: f[:1] + [f[1][:20] + [True] + f[1][21:]] + f[2:], r"frame 2, value 21 \(right_knee angle\) is True"),
    (lambda f: f[:1] + [[-0.5] + f[1][1:]] + f[2:], r"frame 2 has duration -0.5 seconds; expected 0 or more"),
])
def test_bad_frames_name_the_file_frame_and_problem(tmp_path, edit, message):
    frames = edit(tiny_frames(3).tolist())
    p = tmp_path / "bad.txt"
    p.write_text(json.dumps({"Loop": "wrap", "Frames": frames}))
    with pytest.raises(MotionFileError, match=message) as e:
        read_deepmimic_clip(p)
    assert str(p) in str(e.value)


@pytest.mark.parametrize("text, message", [
    ("", r"the file is empty"),
    ('{"Frames": [[1, 2]', r"line 1: not valid JSON"),
    ('{"Loop": "wrap"}', r'non-empty "Frames" list'),
    ('{"Frames": []}', r'non-empty "Frames" list'),
    ('[1, 2]', r'non-empty "Frames" list'),
    ('{"format": "jointsom-model", "model": "HingeConstraint"}', r"this is a jointsom model, not a motion clip"),
])
def test_files_that_are_not_clips_are_refused(tmp_path, text, message):
    p = tmp_path / "not.txt"
    p.write_text(text)
    with pytest.raises(MotionFileError, match=message):
        read_deepmimic_clip(p)


@pytest.mark.parametrize("token, value", [("NaN", "nan"), ("-Infinity", "-inf"), ("1e999", "inf")])
def test_non_finite_numbers_are_refused_with_their_frame(tmp_path, token, value):
    f = tiny_frames(2)
    text = clip_text(f).replace(repr(float(f[1, 30])), token, 1)
    p = tmp_path / "inf.txt"
    p.write_text(text)
    with pytest.raises(MotionFileError, match=rf"frame 2, value 31 \(left_hip quaternion\) is {value}; expected finite"):
        read_deepmimic_clip(p)


def test_bad_arguments_are_refused(tmp_path):
    p = tmp_path / "clip.txt"
    p.write_text(clip_text(tiny_frames(3)))
    m = read_deepmimic_clip(p)
    with pytest.raises(UnknownJointError, match="did you mean 'right_knee'"):
        m.local_quaternions("right_kne")
    with pytest.raises(InvalidParameterError, match="2 rotations for 3 frames"):
        m.set_local_quaternions("chest", random_quats(np.random.default_rng(0), 2))
    with pytest.raises(InvalidParameterError, match="frame index 3 is out of range"):
        m.set_local_quaternions("chest", random_quats(np.random.default_rng(0), 1), [3])
    with pytest.raises(InvalidParameterError, match="frame indices"):
        m.set_local_quaternions("chest", random_quats(np.random.default_rng(0), 1), [0.5])
    assert len(m.changed_frames()) == 0
    assert list(DEEPMIMIC_JOINTS) == [n for n in COLUMNS if n not in HINGES]
    assert HINGE_AXIS == (0.0, 0.0, 1.0)
