"""Writing a BVH file back: byte for byte as read, with only the tokens that
``set_local_quaternions`` changed rewritten; Euler angles chosen nearest to
the recorded ones (no 360-degree jumps, the recorded solution of the two,
the recorded split at gimbal lock); one- and two-channel joints; copies;
and ``hierarchy_difference``.

Rotations are checked against scipy (``Rotation.from_euler`` with upper-case
axes: intrinsic, as BVH composes its channels) and against values worked
out by hand in the comments. The rigs are written here; the round trips
also run on every shared BVH file where ``../shared/data`` is present.
"""

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom.motion as motion
from jointsom.errors import MotionFileError
from tests.conftest import assert_quaternion_equal

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "mixed_orders.bvh"
SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap"
SHARED_BVH = sorted(SHARED.glob("**/*.bvh"))
ICLONE_TAKE = SHARED / "iclone-cmu" / "003_02.bvh"
needs_iclone = pytest.mark.skipif(not ICLONE_TAKE.exists(), reason="../shared/data is not present")

#: Joints of the mixed_orders fixture with their rotation orders (tests/data/README.md).
FIXTURE_ORDERS = {"Hips": "ZXY", "Chest": "XYZ", "Neck": "YZX", "LeftArm": "ZYX", "LeftForeArm": "XZY",
                  "RightLeg": "YXZ"}


def _rig(rows, newline="\n", final_newline=True):
    """A rig with every kind of rotation channels: a 6-channel root (ZYX),
    a ZXZ shoulder (one axis twice, not in a row), a one-channel elbow, a
    two-channel wrist, a joint with positions only and one with the same
    axis twice in a row. Columns: Hips 0-5, Shoulder 6-8, Elbow 9, Wrist
    10-11, Tail 12-14, Twice 15-16. ``rows`` are the motion lines as text."""
    head = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Shoulder
\t{
\t\tOFFSET 1 2 0
\t\tCHANNELS 3 Zrotation Xrotation Zrotation
\t\tJOINT Elbow
\t\t{
\t\t\tOFFSET 0 -3 0
\t\t\tCHANNELS 1 Xrotation
\t\t\tJOINT Wrist
\t\t\t{
\t\t\t\tOFFSET 0 -2 0
\t\t\t\tCHANNELS 2 Zrotation Xrotation
\t\t\t\tEnd Site
\t\t\t\t{
\t\t\t\t\tOFFSET 0 -1 0
\t\t\t\t}
\t\t\t}
\t\t}
\t}
\tJOINT Tail
\t{
\t\tOFFSET 0 0 -1
\t\tCHANNELS 3 Xposition Yposition Zposition
\t\tJOINT Twice
\t\t{
\t\t\tOFFSET 0 0 -1
\t\t\tCHANNELS 2 Yrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0 -1
\t\t\t}
\t\t}
\t}
}
MOTION
"""
    lines = head.splitlines() + [f"Frames: {sum(1 for r in rows if r.strip())}", "Frame Time: 0.0333333"] + rows
    text = newline.join(lines)
    return text + newline if final_newline else text


#: Rows with irregular white space: leading blanks, tabs, runs of spaces,
#: trailing blanks; a blank line (white space only) between two rows.
RIG_ROWS = [
    "  1.5 2.25\t-3.0   10 20 30\t 5  15 25\t 40   12.5  -7.25  0.0 1 2   3 4   ",
    "-1.5e+00 2.250000 3   -170.0 45.5 179.25   370 80 -365   -30.125   100 -100   0 0 0   7 8",
    " \t ",
    "\t0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0",
    "9.75 8.5 7.25 1 2 3 4 5 6 7 8 9 10 11 12 13 14  ",
]


def _write(path, text):
    path.write_bytes(text.encode("utf-8"))
    return path


def _angle(a, b):
    """Rotation angles (rad) between scalar-last quaternion rows, via scipy."""
    return (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()


def _tokens(line):
    return line.split()


# -- read, then write: byte for byte ---------------------------------------------------


@pytest.mark.parametrize("path", [FIXTURE, *SHARED_BVH], ids=lambda p: p.name)
def test_read_then_write_gives_back_the_file_byte_for_byte(tmp_path, path):
    # The shared files: iclone-cmu (trailing blanks on every row), CMU 01_01
    # ("Frame Time: .0083333"), bvh-python (one with CRLF line endings and a tab).
    out = tmp_path / "out.bvh"
    motion.read_bvh(path).write(out)
    assert out.read_bytes() == path.read_bytes()


@pytest.mark.parametrize("newline, final", [("\r\n", True), ("\r\n", False), ("\n", False), ("\r", True)],
                         ids=["crlf", "crlf-no-final-newline", "lf-no-final-newline", "cr"])
def test_read_then_write_keeps_line_endings_tabs_blank_lines_and_spacing(tmp_path, newline, final):
    text = _rig(RIG_ROWS + ["", "  "], newline=newline, final_newline=final)
    src = _write(tmp_path / "rig.bvh", text)
    m = motion.read_bvh(src)
    assert m.n_frames == 4
    m.write(tmp_path / "out.bvh")
    assert (tmp_path / "out.bvh").read_bytes() == text.encode()


def test_a_motion_not_read_from_a_file_cannot_be_written(tmp_path):
    m = motion.read_bvh(FIXTURE)
    bare = motion.BvhMotion(path=m.path, joints=m.joints, frame_time=m.frame_time, frames=m.frames)
    with pytest.raises(ValueError, match="not read from a file"):
        bare.write(tmp_path / "out.bvh")


# -- the new read-only accessors --------------------------------------------------------


def test_n_frames_rotation_order_and_has_position_on_the_hand_written_rigs(tmp_path):
    m = motion.read_bvh(FIXTURE)
    assert m.n_frames == 5
    assert {n: m.rotation_order(n) for n in m.joint_names} == FIXTURE_ORDERS
    assert [m.has_position(n) for n in m.joint_names] == [True, False, False, False, False, True]
    r = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(RIG_ROWS)))
    assert [r.rotation_order(n) for n in r.joint_names] == ["ZYX", "ZXZ", "X", "ZX", "", "YY"]
    assert [r.has_position(n) for n in r.joint_names] == [True, False, False, False, True, False]


def test_frames_are_read_only_so_write_cannot_miss_a_change():
    m = motion.read_bvh(FIXTURE)
    with pytest.raises(ValueError, match="read-only"):
        m.frames[0, 3] = 1.0


# -- set, write, read back ------------------------------------------------------------------


def _set_random_everywhere(m, rng):
    """Random rotations on every frame of every three-channel joint; returns them."""
    wanted = {}
    for name in m.joint_names:
        if len(m.rotation_order(name)) == 3:
            q = Rotation.random(m.n_frames, random_state=rng).as_quat()
            m.set_local_quaternions(name, q)
            wanted[name] = q
    return wanted


def test_random_rotations_set_on_every_joint_read_back_from_the_written_file(tmp_path):
    rng = np.random.default_rng(20240601)
    m = motion.read_bvh(FIXTURE)
    positions = m.frames[:, [0, 1, 2, 21, 22, 23]].copy()
    wanted = _set_random_everywhere(m, rng)
    assert sorted(wanted) == sorted(FIXTURE_ORDERS)
    m.write(tmp_path / "out.bvh")
    back = motion.read_bvh(tmp_path / "out.bvh")
    for name, q in wanted.items():
        got = back.local_quaternions(name)
        assert _angle(got, q).max() < 1e-9, name
        # In memory the frames hold exactly what the written text reads as.
        np.testing.assert_array_equal(m.local_quaternions(name), got)
        # scipy's intrinsic composition of the written angles is the same rotation.
        order, ang = back.euler_degrees(name)
        assert order == FIXTURE_ORDERS[name]
        assert _angle(Rotation.from_euler(order, ang, degrees=True).as_quat(), q).max() < 1e-9, name
    np.testing.assert_array_equal(back.frames, m.frames)
    np.testing.assert_array_equal(back.frames[:, [0, 1, 2, 21, 22, 23]], positions)


def test_random_rotations_on_a_sequence_with_an_axis_twice_read_back(tmp_path):
    # Shoulder is ZXZ (a proper Euler sequence): q_z(a) q_x(b) q_z(c).
    rng = np.random.default_rng(7)
    m = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(RIG_ROWS)))
    q = Rotation.random(m.n_frames, random_state=rng).as_quat()
    m.set_local_quaternions("Shoulder", q)
    m.write(tmp_path / "out.bvh")
    back = motion.read_bvh(tmp_path / "out.bvh")
    assert _angle(back.local_quaternions("Shoulder"), q).max() < 1e-9
    _, ang = back.euler_degrees("Shoulder")
    assert _angle(Rotation.from_euler("ZXZ", ang, degrees=True).as_quat(), q).max() < 1e-9


def test_set_accepts_scalar_first_quaternions_and_rotation_objects():
    rng = np.random.default_rng(3)
    r = Rotation.random(5, random_state=rng)
    a, b, c = (motion.read_bvh(FIXTURE) for _ in range(3))
    a.set_local_quaternions("Neck", r.as_quat())
    b.set_local_quaternions("Neck", r.as_quat(scalar_first=True), scalar_first=True)
    c.set_local_quaternions("Neck", r)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.frames, c.frames)
    assert _angle(a.local_quaternions("Neck"), r.as_quat()).max() < 1e-9


def test_only_the_given_frames_change():
    m = motion.read_bvh(FIXTURE)
    before = m.frames.copy()
    q = Rotation.from_euler("ZYX", [[5, 6, 7], [8, 9, 10]], degrees=True).as_quat()
    m.set_local_quaternions("LeftArm", q, np.array([4, 1]))
    # LeftArm is ZYX in columns 12-14: rows 4 and 1 get the angles, in that order.
    np.testing.assert_allclose(m.frames[[4, 1], 12:15], [[5, 6, 7], [8, 9, 10]], rtol=0, atol=1e-9)
    rest = np.ones(before.shape, dtype=bool)
    rest[np.ix_([1, 4], [12, 13, 14])] = False
    np.testing.assert_array_equal(m.frames[rest], before[rest])


# -- nearest to the recorded angles ----------------------------------------------------------


def _one_row_rig(tmp_path, hips_zyx, shoulder_zxz=(0, 45, 0)):
    row = ("0 0 0 " + " ".join(map(str, hips_zyx)) + " " + " ".join(map(str, shoulder_zxz))
           + " 0 0 0 0 0 0 0 0")
    return motion.read_bvh(_write(tmp_path / "one.bvh", _rig([row])))


@pytest.mark.parametrize("recorded, target", [
    # Across the +-180 wrap: the nearest turn of each channel, not -179.9 or 179.9.
    ((179.5, 10, -179.8), (180.1, 10.2, -180.1)),
    # Recorded more than a turn out (an unwrapped recording): it stays out there.
    ((370, 5, -365), (370.5, 5.5, -364.5)),
    ((-715, -20, 540), (-714, -21, 541)),
    # The second solution of ZYX (middle angle beyond 90, first and third
    # 180 away from scipy's): the recorded one is kept.
    ((10, 100, 20), (11, 101, 19)),
    ((-170, -95, 175), (-171, -96, 176)),
    # Near gimbal lock (the middle angle 0.1 and 0.05 degrees off 90).
    ((30, 89.9, 20), (30.5, 89.95, 20.3)),
])
def test_angles_are_the_solution_nearest_to_the_recorded_ones(tmp_path, recorded, target):
    m = _one_row_rig(tmp_path, recorded)
    q = Rotation.from_euler("ZYX", [target], degrees=True).as_quat()
    m.set_local_quaternions("Hips", q)
    np.testing.assert_allclose(m.euler_degrees("Hips")[1][0], target, rtol=0, atol=1e-8)


@pytest.mark.parametrize("order_row, lock, target, want", [
    # ZYX at y = +90: Rz(a) Ry(90) Rx(c) = Rz(a - c) Ry(90) (Ry(90) takes x to
    # -z), so only a - c is defined. The target's a - c = 30, the recorded
    # (40, 25) has 15: the nearest (a, c) with a - c = 30 moves both by 7.5.
    ("hips", 90, (50, 90, 20), (47.5, 90, 17.5)),
    # y = -90: Ry(-90) takes x to +z, so a + c is defined; 70 wanted, 65 recorded.
    ("hips", -90, (50, -90, 20), (42.5, -90, 27.5)),
    # The same rotation as recorded, written another way: nothing moves.
    ("hips", 90, (41, 90, 26), (40, 90, 25)),
    # ZXZ at x = 0: Rz(a + c); 70 wanted, 65 recorded.
    ("shoulder", 0, (50, 0, 20), (42.5, 0, 27.5)),
    # ZXZ at x = 180: Rx(180) takes z to -z, so a - c is defined; 30 wanted, 15 recorded.
    ("shoulder", 180, (50, 180, 20), (47.5, 180, 17.5)),
])
def test_at_gimbal_lock_first_and_third_angles_are_split_nearest_to_the_recorded(tmp_path, order_row, lock, target,
                                                                                   want):
    recorded = (40, lock, 25)
    if order_row == "hips":
        m, name, order = _one_row_rig(tmp_path, recorded), "Hips", "ZYX"
    else:
        m, name, order = _one_row_rig(tmp_path, (0, 0, 0), recorded), "Shoulder", "ZXZ"
    q = Rotation.from_euler(order, [target], degrees=True).as_quat()
    m.set_local_quaternions(name, q)
    got = m.euler_degrees(name)[1][0]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-8)
    assert _angle(m.local_quaternions(name), q).max() < 1e-9


@needs_iclone
def test_a_nudged_run_of_a_real_take_stays_near_its_recorded_angles():
    # Every frame of three limbs of a Character Creator take turned by 2
    # degrees: each channel moves a few degrees (the middle ZYX angle stays
    # away from the lock there), never a turn.
    m = motion.read_bvh(ICLONE_TAKE)
    rng = np.random.default_rng(11)
    for name in ("CC_Base_L_Upperarm", "CC_Base_R_Thigh", "CC_Base_Spine02"):
        order, rec = m.euler_degrees(name)
        far = np.abs(np.abs(rec[:, 1]) - 90) > 30
        assert far.mean() > 0.9
        nudge = Rotation.from_rotvec(np.radians(2.0) * rng.standard_normal((m.n_frames, 3)) / np.sqrt(3))
        q = (Rotation.from_quat(m.local_quaternions(name)) * nudge).as_quat()
        m.set_local_quaternions(name, q)
        moved = np.abs(m.euler_degrees(name)[1] - rec)[far]
        assert moved.max() < 15, name
        assert _angle(m.local_quaternions(name), q).max() < 1e-9


# -- only the changed tokens change -----------------------------------------------------------


def _rows_of(text):
    lines = text.splitlines(keepends=True)
    first = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1
    return lines[:first], lines[first:]


def test_only_the_changed_tokens_differ_and_a_rows_white_space_is_kept(tmp_path):
    text = _rig(RIG_ROWS, newline="\r\n")
    m = motion.read_bvh(_write(tmp_path / "rig.bvh", text))
    q = Rotation.from_euler("ZXZ", [[11, 22, 33], [-44, 55, -66]], degrees=True).as_quat()
    m.set_local_quaternions("Shoulder", q, [0, 3])  # rows on lines 0 and 4 of the motion block
    m.write(tmp_path / "out.bvh")
    head_a, rows_a = _rows_of(text)
    head_b, rows_b = _rows_of((tmp_path / "out.bvh").read_bytes().decode())
    assert head_a == head_b and len(rows_a) == len(rows_b)
    for k, (a, b) in enumerate(zip(rows_a, rows_b)):
        if k not in (0, 4):
            assert a == b, k
            continue
        # Split into token, space, token, ...: every space run is as it was.
        pa, pb = re.split(r"(\s+)", a), re.split(r"(\s+)", b)
        assert len(pa) == len(pb)
        assert pa[1::2] == pb[1::2]
        ta, tb = _tokens(a), _tokens(b)
        assert [i for i in range(len(ta)) if ta[i] != tb[i]] == [6, 7, 8]
    np.testing.assert_allclose(motion.read_bvh(tmp_path / "out.bvh").euler_degrees("Shoulder")[1][[0, 3]],
                               [[11, 22, 33], [-44, 55, -66]], rtol=0, atol=1e-9)


@needs_iclone
def test_on_a_real_take_only_the_joints_rows_and_columns_change(tmp_path):
    m = motion.read_bvh(ICLONE_TAKE)
    j = m.joint("CC_Base_R_Forearm")
    frames = np.arange(100, 160)
    q = Rotation.from_euler("ZYX", np.tile([[20.0, -10.0, 35.0]], (len(frames), 1)), degrees=True).as_quat()
    m.set_local_quaternions("CC_Base_R_Forearm", q, frames)
    m.write(tmp_path / "out.bvh")
    head_a, rows_a = _rows_of(ICLONE_TAKE.read_text())
    head_b, rows_b = _rows_of((tmp_path / "out.bvh").read_text())
    assert head_a == head_b
    differ = [k for k, (a, b) in enumerate(zip(rows_a, rows_b)) if a != b]
    assert differ == list(frames)
    cols = [j.first_channel + i for i in range(3)]
    for k in differ:
        ta, tb = _tokens(rows_a[k]), _tokens(rows_b[k])
        assert [i for i in range(len(ta)) if ta[i] != tb[i]] == cols
        assert re.split(r"\S+", rows_a[k]) == re.split(r"\S+", rows_b[k])
        assert [float(t) for t in tb[cols[0]:cols[-1] + 1]] == [20.0, -10.0, 35.0]


@pytest.mark.parametrize("path", [FIXTURE, ICLONE_TAKE], ids=lambda p: p.name)
def test_setting_every_joint_to_its_own_rotations_changes_no_byte(tmp_path, path):
    # Each recorded angle is the nearest solution to itself and reads back
    # to the same number, so no token is rewritten (the fixture holds frames
    # at gimbal lock, 180 degrees and -90; the take 100 joints of real motion).
    if not path.exists():
        pytest.skip("../shared/data is not present")
    m = motion.read_bvh(path)
    for name in m.joint_names:
        if m.rotation_order(name):
            m.set_local_quaternions(name, m.local_quaternions(name))
    m.write(tmp_path / "out.bvh")
    assert (tmp_path / "out.bvh").read_bytes() == path.read_bytes()


@pytest.mark.parametrize("deg, text", [
    (12.3456789012345, "12.3456789012"),  # 12 significant digits
    (-0.000015, "-0.000015000000"),  # %g would write -1.5e-05: 12 decimals in fixed point
    (0.0000123456789012345, "0.000012345679"),
    (150.0, "150.000000000"),  # trailing zeros kept: at least 10 digits shown
])
def test_a_changed_angle_is_written_with_twelve_digits_and_no_exponent(tmp_path, deg, text):
    m = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(RIG_ROWS)))
    q = Rotation.from_euler("X", [deg], degrees=True).as_quat()
    m.set_local_quaternions("Elbow", q, [3])  # Elbow is column 9; the row was all zeros
    m.write(tmp_path / "out.bvh")
    _, rows = _rows_of((tmp_path / "out.bvh").read_text())
    token = _tokens([r for r in rows if r.strip()][3])[9]
    assert token == text
    assert m.frames[3, 9] == float(token)  # the frames hold what the text reads as


# -- one and two channels; what cannot be set -------------------------------------------------


def test_a_one_channel_joint_gets_the_twist_angle_nearest_the_recorded(tmp_path):
    rng = np.random.default_rng(5)
    m = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(RIG_ROWS)))
    recorded = m.frames[:, 9].copy()  # Elbow (Xrotation): 40, -30.125, 0, 10
    q = Rotation.random(m.n_frames, random_state=rng).as_quat()
    m.set_local_quaternions("Elbow", q)
    got = m.frames[:, 9]
    # The twist about x of q = (x, y, z, w) is the rotation by 2 atan2(x, w)
    # about x: the rotation about x nearest to q. Brute force agrees.
    twist = np.degrees(2 * np.arctan2(q[:, 0], q[:, 3]))
    turns = (got - twist) / 360
    np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-12)
    assert (np.abs(got - recorded) <= 180 + 1e-9).all()
    grid = Rotation.from_euler("X", np.arange(-180, 180, 0.01)[:, None], degrees=True).as_quat()
    best = np.abs(grid @ q.T).max(axis=0)
    mine = np.abs(np.sum(Rotation.from_euler("X", got[:, None], degrees=True).as_quat() * q, axis=1))
    assert (mine >= best - 1e-12).all()


def test_a_one_channel_joint_recorded_past_a_turn_stays_there(tmp_path):
    rows = list(RIG_ROWS)
    rows[0] = rows[0].replace("\t 40 ", "\t 350 ")  # Elbow recorded at 350
    m = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(rows)))
    assert m.frames[0, 9] == 350
    m.set_local_quaternions("Elbow", Rotation.from_euler("X", [-5], degrees=True).as_quat(), [0])
    assert m.frames[0, 9] == pytest.approx(355, abs=1e-9)


def test_a_two_channel_joint_gets_its_exact_or_nearest_rotation(tmp_path):
    rng = np.random.default_rng(9)
    m = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(RIG_ROWS)))
    # Representable rotations Rz(a) Rx(b) come back exactly, near the recorded angles.
    want = m.frames[:, 10:12] + rng.uniform(-20, 20, (m.n_frames, 2))
    m.set_local_quaternions("Wrist", Rotation.from_euler("ZX", want, degrees=True).as_quat())
    np.testing.assert_allclose(m.frames[:, 10:12], want, rtol=0, atol=1e-9)
    # Any other rotation: the nearest Rz(a) Rx(b). On a grid of a and b 0.25
    # degrees apart no point is nearer, and the best one is about as near.
    q = Rotation.random(m.n_frames, random_state=rng).as_quat()
    m.set_local_quaternions("Wrist", q)
    mine = np.abs(np.sum(Rotation.from_euler("ZX", m.frames[:, 10:12], degrees=True).as_quat() * q, axis=1))
    g = np.arange(-180, 180, 0.25)
    a, b = np.meshgrid(g, g)
    grid = Rotation.from_euler("ZX", np.column_stack([a.ravel(), b.ravel()]), degrees=True).as_quat()
    best = np.abs(grid @ q.T).max(axis=0)
    assert (mine >= best - 1e-12).all()
    assert (mine - best < 1e-4).all()


def test_joints_that_cannot_be_set_say_why(tmp_path):
    m = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(RIG_ROWS)))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (m.n_frames, 1))
    with pytest.raises(MotionFileError, match=r"joint 'Tail' has no rotation channels \(channels: Xposition "
                                              r"Yposition Zposition\)"):
        m.set_local_quaternions("Tail", q)
    with pytest.raises(MotionFileError, match=r"joint 'Twice' has rotation channels Yrotation Yrotation: an axis "
                                              r"twice in a row"):
        m.set_local_quaternions("Twice", q)


def test_frames_must_be_distinct_indices_one_per_quaternion():
    m = motion.read_bvh(FIXTURE)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    with pytest.raises(ValueError, match="frame 5 is out of range: .* has 5 frames"):
        m.set_local_quaternions("Neck", q, [0, 5])
    with pytest.raises(ValueError, match="frame -1 is out of range"):
        m.set_local_quaternions("Neck", q, [-1, 2])
    with pytest.raises(ValueError, match="an index twice"):
        m.set_local_quaternions("Neck", q, [2, 2])
    with pytest.raises(ValueError, match="2 frames but q has 3 rows"):
        m.set_local_quaternions("Neck", np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)), [1, 2])
    with pytest.raises(ValueError, match="integers"):
        m.set_local_quaternions("Neck", q, [0.0, 1.0])
    before = m.frames.copy()
    m.set_local_quaternions("Neck", np.empty((0, 4)), [])
    np.testing.assert_array_equal(m.frames, before)


# -- copies ------------------------------------------------------------------------------


def test_a_copy_shares_nothing_mutable(tmp_path):
    m = motion.read_bvh(FIXTURE)
    c = m.copy()
    assert not np.shares_memory(c.frames, m.frames)
    assert c.joints is not m.joints and all(a is not b for a, b in zip(c.joints, m.joints))
    assert not any(np.shares_memory(a.offset, b.offset) for a, b in zip(c.joints, m.joints))
    c.set_local_quaternions("Chest", Rotation.from_euler("XYZ", [[1, 2, 3]] * 5, degrees=True).as_quat())
    np.testing.assert_array_equal(m.frames, motion.read_bvh(FIXTURE).frames)
    m.write(tmp_path / "original.bvh")
    assert (tmp_path / "original.bvh").read_bytes() == FIXTURE.read_bytes()
    # A copy of a changed motion keeps the changes made so far, and the
    # original's later changes do not reach it: not in its frames, not in
    # the tokens it rewrites (Hips' "-170.0" would be written "-170").
    r = motion.read_bvh(_write(tmp_path / "rig.bvh", _rig(RIG_ROWS)))
    r.set_local_quaternions("Elbow", Rotation.from_euler("X", [[12.5]], degrees=True).as_quat(), [0])
    r.write(tmp_path / "before.bvh")
    d = r.copy()
    r.set_local_quaternions("Hips", Rotation.from_euler("ZYX", [[-160, 40, 170]], degrees=True).as_quat(), [1])
    d.write(tmp_path / "d.bvh")
    assert (tmp_path / "d.bvh").read_bytes() == (tmp_path / "before.bvh").read_bytes()
    r.write(tmp_path / "r.bvh")
    assert (tmp_path / "r.bvh").read_bytes() != (tmp_path / "before.bvh").read_bytes()


# -- hierarchy_difference ---------------------------------------------------------------------


def _fixture_text():
    return FIXTURE.read_text()


def _variant(tmp_path, old, new, name="b.bvh"):
    text = _fixture_text()
    assert text.count(old) == 1
    return motion.read_bvh(_write(tmp_path / name, text.replace(old, new)))


def test_the_same_rig_has_no_difference(tmp_path):
    a = motion.read_bvh(FIXTURE)
    # Other motion, other frame count: still the same rig.
    text = _fixture_text()
    head = text[: text.index("Frames:")]
    b = motion.read_bvh(_write(tmp_path / "b.bvh", head + "Frames: 1\nFrame Time: 0.5\n" + "1 " * 24 + "\n"))
    assert motion.hierarchy_difference(a, b) is None
    # A lightweight description (a stored model's rig) compares the same way.
    light = SimpleNamespace(joints=[SimpleNamespace(name=j.name, parent=j.parent, offset=tuple(j.offset),
                                                    channels=tuple(j.channels)) for j in a.joints])
    assert motion.hierarchy_difference(a, light) is None
    assert motion.hierarchy_difference(light, a) is None
    # Offsets within 1e-6 of the largest (4.0) are the same.
    c = _variant(tmp_path, "OFFSET 1.0 2.0 2.0", "OFFSET 1.000003 2.0 2.0")
    assert motion.hierarchy_difference(a, c) is None


def test_a_renamed_joint_is_named_with_its_index(tmp_path):
    a = motion.read_bvh(FIXTURE)
    b = _variant(tmp_path, "JOINT LeftForeArm", "JOINT LeftLowerArm")
    assert motion.hierarchy_difference(a, b) == "joint 4 is 'LeftForeArm' in a but 'LeftLowerArm' in b"
    assert (motion.hierarchy_difference(b, a, labels=("take.bvh", "the model"))
            == "joint 4 is 'LeftLowerArm' in take.bvh but 'LeftForeArm' in the model")


def test_channels_in_another_order_are_a_difference(tmp_path):
    a = motion.read_bvh(FIXTURE)
    b = _variant(tmp_path, "CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Xrotation Yrotation Zrotation")
    assert motion.hierarchy_difference(a, b) == ("joint 'LeftArm' has channels Zrotation Yrotation Xrotation in a "
                                                 "but Xrotation Yrotation Zrotation in b")


def test_an_offset_beyond_the_tolerance_is_a_difference(tmp_path):
    a = motion.read_bvh(FIXTURE)
    b = _variant(tmp_path, "OFFSET 1.0 2.0 2.0", "OFFSET 1.00001 2.0 2.0")  # 1e-5, above 1e-6 x 4.0
    assert motion.hierarchy_difference(a, b) == ("joint 'Neck' has offset [1.0, 2.0, 2.0] in a but "
                                                 "[1.00001, 2.0, 2.0] in b")
    c = _variant(tmp_path, "OFFSET 3.0 0.0 0.0", "OFFSET 3.5 0.0 0.0", name="c.bvh")  # LeftForeArm's End Site
    assert motion.hierarchy_difference(a, c) == ("joint 'LeftForeArm' has End Site [3.0, 0.0, 0.0] in a but "
                                                 "[3.5, 0.0, 0.0] in b")


def _chain(leg_under_chest=False, with_tail=False):
    """Hips > Chest > Neck and a Leg under Hips (or under Chest, after Neck),
    optionally a Tail under Hips last: the joints in the same file order."""
    leg = """    JOINT Leg
    {
      OFFSET 0 -2 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 -2 0
      }
    }
"""
    tail = leg.replace("Leg", "Tail")
    text = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Chest
  {
    OFFSET 0 2 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Neck
    {
      OFFSET 0 2 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 1 0
      }
    }
""" + (leg if leg_under_chest else "") + """  }
""" + ("" if leg_under_chest else leg) + (tail if with_tail else "") + """}
MOTION
Frames: 1
Frame Time: 0.1
""" + "0 " * (15 + 3 * with_tail) + "\n"
    return text


def test_another_parent_is_a_difference(tmp_path):
    a = motion.read_bvh(_write(tmp_path / "a.bvh", _chain()))
    b = motion.read_bvh(_write(tmp_path / "b.bvh", _chain(leg_under_chest=True)))
    assert a.joint_names == b.joint_names == ["Hips", "Chest", "Neck", "Leg"]
    assert motion.hierarchy_difference(a, b) == "joint 'Leg' has parent 'Hips' in a but parent 'Chest' in b"
    # A lightweight rig may name its parents; a root has none.
    light = SimpleNamespace(joints=[SimpleNamespace(name=j.name, parent=None if j.parent is None else
                                                    a.joints[j.parent].name, offset=j.offset, channels=j.channels)
                                    for j in a.joints])
    assert motion.hierarchy_difference(a, light) is None
    light.joints[0] = SimpleNamespace(name="Hips", parent="Leg", offset=(0, 0, 0), channels=a.joints[0].channels)
    assert motion.hierarchy_difference(a, light) == "joint 'Hips' has no parent (a root) in a but parent 'Leg' in b"


def test_an_extra_joint_at_the_end_is_a_difference(tmp_path):
    a = motion.read_bvh(_write(tmp_path / "a.bvh", _chain()))
    b = motion.read_bvh(_write(tmp_path / "b.bvh", _chain(with_tail=True)))
    assert motion.hierarchy_difference(a, b) == "a has 4 joints but b has 5: joint 4 ('Tail') is only in b"
    assert motion.hierarchy_difference(b, a) == "a has 5 joints but b has 4: joint 4 ('Tail') is only in a"
