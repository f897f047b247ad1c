"""The BVH and DeepMimic readers on small files written by hand (in
``tests/data`` and built here), checked against quaternions worked out by
hand. Nothing here needs ``../shared/data``.

BVH convention: a joint's rotation channels, left to right, are intrinsic
rotations, ``R = R1 R2 R3``; as quaternions ``q = q1 q2 q3`` (Hamilton
product), with ``q_axis(a) = (sin(a/2) e_axis, cos(a/2))`` scalar-last.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom.motion as motion
from tests.conftest import assert_quaternion_equal

DATA = Path(__file__).resolve().parents[1] / "data"
BVH = DATA / "mixed_orders.bvh"
CLIP = DATA / "tiny_deepmimic.txt"

S = math.sqrt(0.5)  # sin 45 = cos 45
C30 = math.sqrt(3.0) / 2  # cos 30


def _axis_quat(axis, deg):
    """Rotation by ``deg`` about the coordinate axis "X", "Y" or "Z", scalar-last."""
    q = [0.0, 0.0, 0.0, math.cos(math.radians(deg) / 2)]
    q["XYZ".index(axis)] = math.sin(math.radians(deg) / 2)
    return q


def _hamilton(a, b):
    """Hamilton product of two scalar-last quaternions, written out."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def _intrinsic(order, angles):
    q = [0.0, 0.0, 0.0, 1.0]
    for axis, a in zip(order, angles):
        q = _hamilton(q, _axis_quat(axis, a))
    return q


# -- the BVH fixture, as written in tests/data/mixed_orders.bvh ----------------------

_JOINTS = ["Hips", "Chest", "Neck", "LeftArm", "LeftForeArm", "RightLeg"]
_PARENTS = [None, 0, 1, 0, 3, 0]
_ORDER = {"Hips": "ZXY", "Chest": "XYZ", "Neck": "YZX", "LeftArm": "ZYX", "LeftForeArm": "XZY", "RightLeg": "YXZ"}
#: Rotation angles in each joint's channel order, frame by frame, as typed into the file.
_ANGLES = {
    "Hips": [[0, 0, 0], [0, 90, 0], [90, 90, 0], [90, 90, 90], [30, -45, 60]],
    "Chest": [[0, 0, 0], [0, 0, 90], [90, 90, 0], [90, 90, 90], [-20, 35, 50]],
    "Neck": [[0, 0, 0], [90, 0, 0], [90, 90, 0], [90, 90, 90], [10, -70, 25]],
    "LeftArm": [[0, 0, 0], [0, -90, 0], [90, 90, 0], [90, 90, 90], [120, 15, -40]],
    "LeftForeArm": [[0, 0, 0], [180, 0, 0], [90, 90, 0], [90, 90, 90], [-5, 80, -65]],
    "RightLeg": [[0, 0, 0], [0, 0, 60], [90, 90, 0], [90, 90, 90], [45, -30, 15]],
}
#: Frames 1 to 4 worked out by hand (q1 q2 q3 with 90-degree factors (S e, S)):
#: e.g. Hips frame 3 is qz qx = (1/2)(1, 1, 1, 1), frame 4 (qz qx) qy = (0, S, S, 0);
#: LeftArm frame 4, ZYX all 90, is 90 degrees about y alone.
_BY_HAND = {
    "Hips": [(0, 0, 0, 1), (S, 0, 0, S), (0.5, 0.5, 0.5, 0.5), (0, S, S, 0)],
    "Chest": [(0, 0, 0, 1), (0, 0, S, S), (0.5, 0.5, 0.5, 0.5), (S, 0, S, 0)],
    "Neck": [(0, 0, 0, 1), (0, S, 0, S), (0.5, 0.5, 0.5, 0.5), (S, S, 0, 0)],
    "LeftArm": [(0, 0, 0, 1), (0, -S, 0, S), (-0.5, 0.5, 0.5, 0.5), (0, S, 0, S)],
    "LeftForeArm": [(0, 0, 0, 1), (1, 0, 0, 0), (0.5, -0.5, 0.5, 0.5), (0, 0, S, S)],
    "RightLeg": [(0, 0, 0, 1), (0, 0, 0.5, C30), (0.5, 0.5, -0.5, 0.5), (S, 0, 0, S)],
}
#: The child bone directions from the OFFSETs, normalised by hand.
_REST = {
    "Hips": (1, 0, 0),  # the longest child, LeftArm at (4, 0, 0); Chest (0, 2, 0) is half as long
    "Chest": (1 / 3, 2 / 3, 2 / 3),  # Neck at (1, 2, 2)
    "Neck": (0, 0, 1),  # End Site (0, 0, 1.5)
    "LeftArm": (0, 0, -1),  # LeftForeArm at (0, 0, -2)
    "LeftForeArm": (1, 0, 0),  # End Site (3, 0, 0)
    "RightLeg": (0, -0.6, 0.8),  # End Site (0, -3, 4)
}
_ROOT_POSITIONS = [[12.5, -7.25, 100.0], [-3.0, 45.0, 90.0], [7.0, 8.0, 9.0], [0.0, -90.0, 180.0], [1.0, 2.0, 3.0]]


def test_the_bvh_fixture_is_strictly_valid():
    # Every joint and End Site has an OFFSET, and "Frames:" counts the data rows,
    # so the fixture stays readable by a stricter parser.
    lines = [line.split() for line in BVH.read_text().splitlines()]
    heads = [t[0] for t in lines if t]
    n_joints = heads.count("ROOT") + heads.count("JOINT")
    n_ends = sum(t[:2] == ["End", "Site"] for t in lines)
    assert (n_joints, n_ends) == (6, 3)
    assert heads.count("OFFSET") == n_joints + n_ends
    frame_time = next(i for i, t in enumerate(lines) if t[:2] == ["Frame", "Time:"])
    rows = [t for t in lines[frame_time + 1:] if t]
    assert next(t for t in lines if t[:1] == ["Frames:"]) == ["Frames:", str(len(rows))]
    assert all(len(r) == 24 for r in rows)


def test_bvh_hierarchy_channels_and_frames():
    m = motion.read_bvh(BVH)
    assert m.joint_names == _JOINTS
    assert [j.parent for j in m.joints] == _PARENTS
    assert m.joints[0].children == [1, 3, 5] and m.joints[3].children == [4]
    assert m.joints[0].channels == ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
    assert m.joints[5].channels == ["Yrotation", "Xrotation", "Zrotation", "Xposition", "Yposition", "Zposition"]
    assert m.frame_time == 0.04 and m.frames.shape == (5, 24)
    np.testing.assert_array_equal(m.frames[:, :3], _ROOT_POSITIONS)
    np.testing.assert_array_equal(m.joints[2].offset, [1.0, 2.0, 2.0])
    np.testing.assert_array_equal(m.joints[5].end_site, [0.0, -3.0, 4.0])


@pytest.mark.parametrize("name", _JOINTS)
def test_euler_degrees_gives_the_rotation_channels_not_the_positions(name):
    order, angles = motion.read_bvh(BVH).euler_degrees(name)
    assert order == _ORDER[name]
    assert angles.shape == (5, 3)
    np.testing.assert_array_equal(angles, _ANGLES[name])


@pytest.mark.parametrize("name", _JOINTS)
def test_local_quaternions_equal_the_hand_worked_products(name):
    q = motion.read_bvh(BVH).local_quaternions(name)
    assert q.shape == (5, 4)
    assert_quaternion_equal(q[:4], _BY_HAND[name], atol=1e-14)
    # Frame 5 (no round angles): the product written out here, and scipy's
    # intrinsic Euler angles fed the angles as typed into the file.
    want = _intrinsic(_ORDER[name], _ANGLES[name][4])
    assert_quaternion_equal(q[4], want, atol=1e-14)
    ref = Rotation.from_euler(_ORDER[name], _ANGLES[name][4], degrees=True).as_quat()
    assert_quaternion_equal(q[4], ref, atol=1e-14)


def test_bvh_rotations_are_active_and_relative_to_the_parent():
    m = motion.read_bvh(BVH)
    # Chest frame 2 is 90 degrees about z: it takes x to y. LeftArm frame 2 is
    # -90 about y: x to +z. LeftForeArm frame 4 (XZY all 90) is 90 about z.
    np.testing.assert_allclose(Rotation.from_quat(m.local_quaternions("Chest")[1]).apply([1, 0, 0]), [0, 1, 0],
                               atol=1e-14)
    np.testing.assert_allclose(Rotation.from_quat(m.local_quaternions("LeftArm")[1]).apply([1, 0, 0]), [0, 0, 1],
                               atol=1e-14)
    np.testing.assert_allclose(Rotation.from_quat(m.local_quaternions("LeftForeArm")[3]).apply([1, 0, 0]), [0, 1, 0],
                               atol=1e-14)


@pytest.mark.parametrize("name", _JOINTS)
def test_rest_axis_is_the_longest_child_bone_normalised(name):
    np.testing.assert_allclose(motion.read_bvh(BVH).rest_axis(name), _REST[name], rtol=0, atol=1e-15)


def test_load_joint_reads_the_bvh_fixture_and_concatenates_files():
    track = motion.load_joint([BVH, BVH], "LeftForeArm")
    assert track.formats == ["bvh", "bvh"] and track.joint == "LeftForeArm"
    np.testing.assert_array_equal(track.file_index, [0] * 5 + [1] * 5)
    np.testing.assert_array_equal(track.frame, [0, 1, 2, 3, 4] * 2)
    np.testing.assert_allclose(track.rest_axis, (1, 0, 0), atol=1e-15)
    assert_quaternion_equal(track.quaternions[:4], _BY_HAND["LeftForeArm"], atol=1e-14)
    assert_quaternion_equal(track.quaternions[5:9], _BY_HAND["LeftForeArm"], atol=1e-14)
    assert track.metadata()["frames"] == 10


# -- BVH text built here: every rotation order under a 6-channel root ----------------

_LAYOUTS = {
    "positions first": ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"],
    "positions last": ["Yrotation", "Zrotation", "Xrotation", "Xposition", "Yposition", "Zposition"],
    "interleaved": ["Zposition", "Xrotation", "Xposition", "Zrotation", "Yposition", "Yrotation"],
}
_ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def _write_bvh(path, root_channels, child_order, rows):
    child = " ".join(f"{a}rotation" for a in child_order)
    text = f"""HIERARCHY
ROOT Pelvis
{{
  OFFSET 0 0 0
  CHANNELS 6 {' '.join(root_channels)}
  JOINT Knee
  {{
    OFFSET 0 -2 0
    CHANNELS 3 {child}
    End Site
    {{
      OFFSET 0 0 -5
    }}
  }}
}}
MOTION
Frames: {len(rows)}
Frame Time: 0.5
""" + "".join(" ".join(repr(float(v)) for v in r) + "\n" for r in rows)
    path.write_text(text)


@pytest.mark.parametrize("layout", list(_LAYOUTS))
@pytest.mark.parametrize("child_order", _ORDERS)
def test_every_rotation_order_under_a_six_channel_root(tmp_path, layout, child_order):
    root = _LAYOUTS[layout]
    root_order = "".join(c[0] for c in root if c.endswith("rotation"))
    # Positions are large and angles are distinct per frame, so that a
    # position read as an angle (or one channel for another) shows.
    positions = {"Xposition": 250.0, "Yposition": -17.5, "Zposition": 33.0}
    root_angles = [[90.0, 0.0, 0.0], [0.0, 0.0, 90.0], [35.0, -60.0, 150.0]]
    child_angles = [[0.0, 90.0, 0.0], [90.0, 90.0, 90.0], [-25.0, 40.0, 110.0]]
    rows = []
    for ra, ca in zip(root_angles, child_angles):
        it = iter(ra)
        rows.append([positions[c] if c in positions else next(it) for c in root] + ca)
    _write_bvh(tmp_path / "two.bvh", root, child_order, rows)
    m = motion.read_bvh(tmp_path / "two.bvh")

    order, ang = m.euler_degrees("Pelvis")
    assert order == root_order
    np.testing.assert_array_equal(ang, root_angles)
    order, ang = m.euler_degrees("Knee")
    assert order == child_order
    np.testing.assert_array_equal(ang, child_angles)

    want_root = [_intrinsic(root_order, a) for a in root_angles]
    want_child = [_intrinsic(child_order, a) for a in child_angles]
    assert_quaternion_equal(m.local_quaternions("Pelvis"), want_root, atol=1e-14)
    assert_quaternion_equal(m.local_quaternions("Knee"), want_child, atol=1e-14)
    # A single 90 about one axis, by hand: the first frame of each joint.
    assert_quaternion_equal(m.local_quaternions("Pelvis")[0], _axis_quat(root_order[0], 90), atol=1e-14)
    assert_quaternion_equal(m.local_quaternions("Knee")[0], _axis_quat(child_order[1], 90), atol=1e-14)
    np.testing.assert_array_equal(m.rest_axis("Pelvis"), [0.0, -1.0, 0.0])
    np.testing.assert_array_equal(m.rest_axis("Knee"), [0.0, 0.0, -1.0])


# -- the DeepMimic fixture, tests/data/tiny_deepmimic.txt ----------------------------

#: First column of each (w, x, y, z) quaternion, counted by hand from the
#: humanoid3d layout: duration 0, root position 1-3, root 4-7, chest 8-11,
#: neck 12-15, right_hip 16-19, right_knee 20, right_ankle 21-24,
#: right_shoulder 25-28, right_elbow 29, left_hip 30-33, left_knee 34,
#: left_ankle 35-38, left_shoulder 39-42, left_elbow 43.
_COLUMNS = {"root": 4, "chest": 8, "neck": 12, "right_hip": 16, "right_ankle": 21, "right_shoulder": 25,
            "left_hip": 30, "left_ankle": 35, "left_shoulder": 39}
#: Each joint's two frames, scalar-last, converted by hand from the file's (w, x, y, z).
_CLIP = {
    "root": [(0, S, 0, S), (0, 0, 0, 1)],  # 90 about y; identity
    "chest": [(S, 0, 0, S), (1, 0, 0, 0)],  # 90 about x; 180 about x
    "neck": [(0, 0, 1, 0), (0, 0, S, S)],  # 180 about z; 90 about z
    "right_hip": [(0.5, 0, 0, C30), (0, 1, 0, 0)],  # 60 about x; 180 about y
    "right_ankle": [(0.5, 0.5, -0.5, 0.5), (0, 0, 0.8, 0.6)],
    "right_shoulder": [(0, 0, -S, S), (0.5, -0.5, 0.5, 0.5)],  # 90 about -z
    "left_hip": [(0, 0.8, 0, 0.6), (0.6, 0, 0.8, 0)],
    "left_ankle": [(0, 0, -0.6, 0.8), (0.8, 0.6, 0, 0)],
    "left_shoulder": [(-0.5, 0.5, -0.5, 0.5), (0, 0, 0, 1.1)],  # frame 2 is not unit length, kept as stored
}
_HINGES = {20: [-0.75, 0.3], 29: [1.25, -1.5], 34: [-0.5, 0.125], 43: [2.0, 0.25]}


def test_the_deepmimic_fixture_has_the_humanoid3d_layout():
    frames = json.loads(CLIP.read_text())["Frames"]
    assert [len(f) for f in frames] == [44, 44]
    assert [f[0] for f in frames] == [0.0625, 0.125]
    assert frames[0][1:4] == [0.25, 0.875, -1.5]
    for col, values in _HINGES.items():
        assert [f[col] for f in frames] == values
    assert motion.DEEPMIMIC_JOINTS == _COLUMNS


@pytest.mark.parametrize("joint", list(_CLIP))
def test_read_deepmimic_gives_the_hand_converted_scalar_last_rows(joint):
    q = motion.read_deepmimic(CLIP, joint)
    assert q.shape == (2, 4) and q.flags.c_contiguous
    np.testing.assert_array_equal(q, np.array(_CLIP[joint], dtype=float))


def test_deepmimic_rotations_mean_what_the_file_says():
    # The file's root frame 1 is (w, x, y, z) = (S, 0, S, 0): 90 degrees about
    # y, which takes x to -z; right_shoulder's (S, 0, 0, -S) is -90 about z: x to -y.
    root = motion.read_deepmimic(CLIP, "root")[0]
    np.testing.assert_allclose(Rotation.from_quat(root).apply([1, 0, 0]), [0, 0, -1], atol=1e-14)
    shoulder = motion.read_deepmimic(CLIP, "right_shoulder")[0]
    np.testing.assert_allclose(Rotation.from_quat(shoulder).apply([1, 0, 0]), [0, -1, 0], atol=1e-14)
    frames = np.asarray(json.loads(CLIP.read_text())["Frames"])
    for joint, c in _COLUMNS.items():
        stored = frames[:, c:c + 4]
        np.testing.assert_allclose(Rotation.from_quat(stored, scalar_first=True).as_quat(canonical=False),
                                   Rotation.from_quat(motion.read_deepmimic(CLIP, joint)).as_quat(canonical=False),
                                   atol=1e-14)


def test_load_joint_reads_the_deepmimic_fixture_with_its_rest_axis():
    track = motion.load_joint(CLIP, "left_shoulder")
    assert track.formats == ["deepmimic"]
    np.testing.assert_array_equal(track.quaternions, np.array(_CLIP["left_shoulder"], dtype=float))
    np.testing.assert_array_equal(track.rest_axis, [0.0, -1.0, 0.0])
    np.testing.assert_array_equal(track.frame, [0, 1])
    assert motion.load_joint(CLIP, "neck").rest_axis is None
    np.testing.assert_array_equal(motion.load_joint(CLIP, "chest").rest_axis, [0.0, 1.0, 0.0])


def test_load_joint_converts_scalar_first_npy_tracks(tmp_path):
    wxyz = np.array([[S, 0.0, S, 0.0], [0.8, 0.0, 0.0, -0.6]])
    np.save(tmp_path / "t.npy", wxyz)
    track = motion.load_joint(tmp_path / "t.npy", scalar_first=True)
    np.testing.assert_array_equal(track.quaternions, [[0.0, S, 0.0, S], [0.0, 0.0, -0.6, 0.8]])
    np.testing.assert_array_equal(motion.load_joint(tmp_path / "t.npy").quaternions, wxyz)


# -- the motion rows: read all at once, row by row where that fails -------------------

_TWO_JOINTS = (
    "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Yrotation Xrotation\n"
    " JOINT Arm\n {\n  OFFSET 1 0 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n"
    "  End Site\n  {\n   OFFSET 0 -1 0\n  }\n }\n}\nMOTION\nFrames: 3\nFrame Time: 0.01\n"
)  # the first frame row is line 19


@pytest.mark.parametrize("rows, msg", [
    # A '#' is not a comment in a BVH row (a text reader's default would skip the rest of the line).
    ("1 2 3 4 5 6\n1 2 3 # 5 6\n1 2 3 4 5 6\n", r"line 20: '#' is not a number \(frame 2"),
    ("1 2 3 4 5 6\n1 2 3 4 5 6 # note\n1 2 3 4 5 6\n",
     r"line 20: expected 6 numbers for frame 2 \(6 channels\), got 8"),
    # A short row and a long one: the right number of values in all, not per row.
    ("1 2 3 4 5 6\n1 2 3 4 5\n6 1 2 3 4 5 6\n", r"line 20: expected 6 numbers for frame 2 \(6 channels\), got 5"),
    ("1 2 3 4 5 6 7\n1 2 3 4 5\n1 2 3 4 5 6\n", r"line 19: expected 6 numbers for frame 1 \(6 channels\), got 7"),
    # Three rows' values on two lines.
    ("1 2 3 4 5 6 1 2 3\n4 5 6 1 2 3 4 5 6\n", r"line 19: expected 6 numbers for frame 1 \(6 channels\), got 9"),
])
def test_rows_that_only_add_up_are_refused_with_the_line(tmp_path, rows, msg):
    p = tmp_path / "m.bvh"
    p.write_text(_TWO_JOINTS + rows)
    with pytest.raises(motion.MotionFileError, match=msg):
        motion.read_bvh(p)


def test_numbers_only_python_reads_take_the_row_by_row_path_with_the_same_values(tmp_path):
    # float() reads "1_5" (15) and full-width digits; numpy's reader does not,
    # so the file is read row by row: as before, with the rows where they are.
    p = tmp_path / "m.bvh"
    p.write_text(_TWO_JOINTS + "1 2 3 4 5 6\n\n  7 8 9 1_5 \uff11\uff12 0.5\n-1 -2 -3 -4 -5 -6\n", encoding="utf-8")
    m = motion.read_bvh(p)
    np.testing.assert_array_equal(m.frames, [[1, 2, 3, 4, 5, 6], [7, 8, 9, 15, 12, 0.5], [-1, -2, -3, -4, -5, -6]])
    m.write(tmp_path / "out.bvh")
    assert (tmp_path / "out.bvh").read_bytes() == p.read_bytes()
    # Each frame knows its line: a change to frame 2 (after the blank line) lands there.
    m.set_local_quaternions("Arm", Rotation.from_euler("ZYX", [[1.25, 2.5, 3.75]], degrees=True).as_quat(), [1])
    m.write(tmp_path / "out.bvh")
    a, b = p.read_text(encoding="utf-8").splitlines(), (tmp_path / "out.bvh").read_text(encoding="utf-8").splitlines()
    assert [k + 1 for k in range(len(a)) if a[k] != b[k]] == [21]
    assert b[20] == "  7 8 9 1.25000000000 2.50000000000 3.75000000000"


@pytest.mark.parametrize("n_frames", [1, 4])
def test_one_channel_rigs_and_one_frame_files_read_in_shape(tmp_path, n_frames):
    text = ("HIERARCHY\nROOT Hinge\n{\n OFFSET 0 0 0\n CHANNELS 1 Xrotation\n End Site\n {\n  OFFSET 0 1 0\n }\n}\n"
            f"MOTION\nFrames: {n_frames}\nFrame Time: 0.1\n" + "".join(f"{10 * k}\n\n" for k in range(n_frames)))
    p = tmp_path / "hinge.bvh"
    p.write_text(text)
    m = motion.read_bvh(p)
    assert m.frames.shape == (n_frames, 1)
    np.testing.assert_array_equal(m.frames[:, 0], [10.0 * k for k in range(n_frames)])
    assert_quaternion_equal(m.local_quaternions("Hinge")[-1], _axis_quat("X", 10.0 * (n_frames - 1)), atol=1e-15)
