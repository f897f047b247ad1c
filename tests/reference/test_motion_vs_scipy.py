"""Motion readers on every shared file, cross-checked against scipy."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom.motion as motion
from tests.conftest import assert_quaternion_equal

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap"
BVH = sorted(DATA.glob("**/*.bvh"))
CLIPS = sorted(p for p in DATA.glob("deepmimic/humanoid3d_*.txt") if "character" not in p.name)

pytestmark = pytest.mark.skipif(not BVH, reason="../shared/data is not present")


@pytest.mark.parametrize("path", BVH, ids=lambda p: p.name)
def test_every_bvh_joint_matches_scipy_from_euler(path):
    m = motion.read_bvh(path)
    checked = 0
    for j in m.joints:
        order, ang = m.euler_degrees(j.name)
        if not order:
            continue
        want = Rotation.from_euler(order.upper(), ang, degrees=True).as_quat()
        assert_quaternion_equal(m.local_quaternions(j.name), want, atol=1e-9)
        checked += 1
    assert checked >= 10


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


@pytest.mark.parametrize("path", CLIPS, ids=lambda p: p.name)
def test_every_deepmimic_clip_loads_scalar_last(path):
    frames = np.asarray(json.loads(path.read_text())["Frames"])
    for joint in ("left_shoulder", "right_shoulder"):
        q = motion.read_deepmimic(path, joint)
        c = motion.DEEPMIMIC_JOINTS[joint]
        np.testing.assert_array_equal(q, frames[:, [c + 1, c + 2, c + 3, c]])
    assert list(motion.DEEPMIMIC_JOINTS.values())[5] == 25 and motion.DEEPMIMIC_JOINTS["left_shoulder"] == 39


def _broken(tmp_path, edit):
    src = (DATA / "bvh-python" / "test_mocapbank.bvh").read_text().splitlines()
    lines, bad_line = edit(src)
    p = tmp_path / "bad.bvh"
    p.write_text("\n".join(lines) + "\n")
    return p, bad_line


def _motion_start(lines):
    return next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1  # 0-based first frame


def test_truncated_bvh(tmp_path):
    def edit(src):
        start = _motion_start(src)
        return src[: start + 10], len(src[: start + 10])
    p, line = _broken(tmp_path, edit)
    with pytest.raises(motion.MotionFileError, match=rf"line {line}: the file ends early \(truncated\)"):
        motion.read_bvh(p)


def test_wrong_channel_count(tmp_path):
    def edit(src):
        i = _motion_start(src) + 3
        src = list(src)
        src[i] = " ".join(src[i].split()[:-1])
        return src, i + 1
    p, line = _broken(tmp_path, edit)
    with pytest.raises(motion.MotionFileError, match=rf"line {line}: expected 60 numbers for frame 4"):
        motion.read_bvh(p)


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
        motion.read_deepmimic(CLIPS[0], "elbow")
