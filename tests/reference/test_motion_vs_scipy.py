"""Motion readers cross-checked against scipy: on every shared file (when
``../shared/data`` is present) and on the in-tree fixtures in
``tests/data`` (always). The Euler angles given to scipy are read from the
file text here, not taken from the reader."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom.motion as motion
from tests.conftest import assert_quaternion_equal

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap"
FIXTURES = Path(__file__).resolve().parents[1] / "data"
SHARED_BVH = sorted(DATA.glob("**/*.bvh"))
BVH = [FIXTURES / "mixed_orders.bvh", *SHARED_BVH]
SHARED_CLIPS = sorted(p for p in DATA.glob("deepmimic/humanoid3d_*.txt") if "character" not in p.name)
CLIPS = [FIXTURES / "tiny_deepmimic.txt", *SHARED_CLIPS]

needs_shared = pytest.mark.skipif(not SHARED_BVH, reason="../shared/data is not present")


def _channels_and_frames(path):
    """Each joint's (name, channel names, first column), from the CHANNELS
    lines in file order, and the frame rows: a plain second reading of the
    file, independent of jointsom's parser."""
    text = path.read_text()
    head, body = re.split(r"^\s*MOTION\s*$", text, maxsplit=1, flags=re.M)
    joints, column, name = [], 0, None
    for line in head.splitlines():
        toks = line.split()
        if toks[:1] in (["ROOT"], ["JOINT"]):
            name = " ".join(toks[1:])
        elif toks[:1] == ["CHANNELS"]:
            joints.append((name, toks[2:], column))
            column += int(toks[1])
    rows = body.splitlines()
    first = next(i for i, line in enumerate(rows) if line.split()[:2] == ["Frame", "Time:"]) + 1
    frames = np.array([[float(v) for v in line.split()] for line in rows[first:] if line.strip()])
    assert frames.shape[1] == column
    return joints, frames


@pytest.mark.parametrize("path", BVH, ids=lambda p: p.name)
def test_every_bvh_joint_matches_scipy_from_euler(path):
    m = motion.read_bvh(path)
    joints, frames = _channels_and_frames(path)
    assert m.joint_names == [name for name, _, _ in joints]
    checked = 0
    for name, channels, first in joints:
        rot = [(i, c) for i, c in enumerate(channels) if c.endswith("rotation")]
        if not rot:
            continue
        order = "".join(c[0].upper() for _, c in rot)
        angles = frames[:, [first + i for i, _ in rot]]
        got_order, got = m.euler_degrees(name)
        assert got_order == order
        np.testing.assert_array_equal(got, angles)
        # Upper-case axes: scipy's intrinsic rotations, as BVH composes them.
        want = Rotation.from_euler(order, angles, degrees=True).as_quat()
        assert_quaternion_equal(m.local_quaternions(name), want, atol=1e-9)
        checked += 1
    assert checked >= 6


@needs_shared
def test_cmu_shoulders_and_their_rest_axes():
    m = motion.read_bvh(DATA / "cmu" / "01_01.bvh")
    assert len(m.frames) == 2752 and m.frame_time == pytest.approx(1 / 120, rel=1e-3)
    for name in ("LeftArm", "RightArm"):
        q = m.local_quaternions(name)
        assert q.shape == (2752, 4)
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
        axis = m.rest_axis(name)
        np.testing.assert_allclose(np.linalg.norm(axis), 1.0)
        child = m.joints[m.joint(name).children[0]]
        np.testing.assert_allclose(axis, child.offset / np.linalg.norm(child.offset))
    with pytest.raises(motion.MotionFileError, match="no joint named 'Elbow'"):
        m.joint("Elbow")


#: First column of each joint's (w, x, y, z) quaternion in a humanoid3d frame,
#: counted from the layout in ../shared/data/README.md (duration, root
#: position, then root, chest, neck, right_hip, right_knee (1 angle),
#: right_ankle, right_shoulder, right_elbow (1), left_hip, left_knee (1),
#: left_ankle, left_shoulder, left_elbow (1)).
_DEEPMIMIC_COLUMNS = {"root": 4, "chest": 8, "neck": 12, "right_hip": 16, "right_ankle": 21, "right_shoulder": 25,
                      "left_hip": 30, "left_ankle": 35, "left_shoulder": 39}


@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.name)
def test_every_deepmimic_clip_loads_scalar_last(path):
    frames = np.asarray(json.loads(path.read_text())["Frames"])
    for joint, c in _DEEPMIMIC_COLUMNS.items():
        q = motion.read_deepmimic(path, joint)
        np.testing.assert_array_equal(q, frames[:, [c + 1, c + 2, c + 3, c]])
        # The same rotations as scipy reads from the stored (w, x, y, z) rows.
        want = Rotation.from_quat(frames[:, c:c + 4], scalar_first=True)
        assert (Rotation.from_quat(q).inv() * want).magnitude().max() < 1e-7


def _broken(tmp_path, edit):
    src = (DATA / "bvh-python" / "test_mocapbank.bvh").read_text().splitlines()
    lines, bad_line = edit(src)
    p = tmp_path / "bad.bvh"
    p.write_text("\n".join(lines) + "\n")
    return p, bad_line


def _motion_start(lines):
    return next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1  # 0-based first frame


@needs_shared
def test_truncated_bvh(tmp_path):
    def edit(src):
        start = _motion_start(src)
        return src[: start + 10], len(src[: start + 10])
    p, line = _broken(tmp_path, edit)
    with pytest.raises(motion.MotionFileError, match=rf"line {line}: the file ends early \(truncated\)"):
        motion.read_bvh(p)


@needs_shared
def test_wrong_channel_count(tmp_path):
    def edit(src):
        i = _motion_start(src) + 3
        src = list(src)
        src[i] = " ".join(src[i].split()[:-1])
        return src, i + 1
    p, line = _broken(tmp_path, edit)
    with pytest.raises(motion.MotionFileError, match=rf"line {line}: expected 60 numbers for frame 4"):
        motion.read_bvh(p)


@needs_shared
def test_non_numeric_value(tmp_path):
    def edit(src):
        i = _motion_start(src) + 7
        src = list(src)
        toks = src[i].split()
        toks[5] = "abc"
        src[i] = " ".join(toks)
        return src, i + 1
    p, line = _broken(tmp_path, edit)
    with pytest.raises(motion.MotionFileError, match=rf"line {line}: 'abc' is not a number"):
        motion.read_bvh(p)


@needs_shared
def test_truncated_hierarchy_and_bad_deepmimic(tmp_path):
    src = (DATA / "cmu" / "01_01.bvh").read_text().splitlines()
    p = tmp_path / "h.bvh"
    p.write_text("\n".join(src[:40]) + "\n")
    with pytest.raises(motion.MotionFileError, match=r"line 40: the file ends early"):
        motion.read_bvh(p)
    d = tmp_path / "d.txt"
    d.write_text('{"Frames": [[1, 2, 3]]}')
    with pytest.raises(motion.MotionFileError, match="frame 1 has 3 values; expected 44"):
        motion.read_deepmimic(d, "left_shoulder")
    d.write_text('{"Frames": [[1, 2, 3]')
    with pytest.raises(motion.MotionFileError, match=r"line 1: not valid JSON"):
        motion.read_deepmimic(d, "left_shoulder")
    with pytest.raises(motion.MotionFileError, match="no joint 'elbow'"):
        motion.read_deepmimic(SHARED_CLIPS[0], "elbow")
