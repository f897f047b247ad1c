"""The conventional limits as fitted baselines (jointsom.limits): a swing
cone or ellipse plus a twist range (PhysX D6, Jolt SwingTwist) and a
per-channel Euler box (Blender's Limit Rotation), checked against scipy
Rotation, brute force and hand-computed values, on synthetic data and on
the Character Creator rig's upper arm."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js
from jointsom.errors import InvalidParameterError, NotFittedError
from jointsom.limits import EulerBoxLimit, SwingTwistLimit

from tests.conftest import assert_quaternion_equal

ICLONE = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap" / "iclone-cmu"
needs_iclone = pytest.mark.skipif(not (ICLONE / "001_01.bvh").exists(), reason="the iclone-cmu takes are not present")

AXIS = np.array([0.0, 1.0, 0.0])  # a bone along +y, as the rig's upper arm
E1, E2 = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])  # the swing plane, (AXIS, E1, E2) right-handed
CENTRE = Rotation.from_rotvec([0.5, 0.9, -0.3])  # about 61 degrees from the rest pose


# -- independent references ----------------------------------------------------------------


def twist_deg(q, axis):
    """The twist angle about ``axis`` (degrees, in (-180, 180]) by the plain
    projection formula: the twist quaternion is (q.v . axis) axis, q.w."""
    q = np.atleast_2d(q)
    return (np.degrees(2 * np.arctan2(q[:, :3] @ axis, q[:, 3])) + 180) % 360 - 180


def swing_rotvec(q, axis):
    """The swing's rotation vector by scipy: q * conj(twist)."""
    q = np.atleast_2d(q)
    t = np.column_stack([(q[:, :3] @ axis)[:, None] * axis, q[:, 3]])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return (Rotation.from_quat(q) * Rotation.from_quat(t).inv()).as_rotvec()


def relative(lim, q):
    """Rotations relative to a fitted centre, by scipy."""
    return (Rotation.from_quat(lim.centre_).inv() * Rotation.from_quat(q)).as_quat()


def swing_twist_data(rng, n, *, a=50.0, b=20.0, tilt=30.0, twist=(-40.0, 25.0), centre=CENTRE):
    """Rotations ``centre * swing * twist`` about AXIS: swings uniform in
    an ellipse of half-angles a, b (degrees) whose major axis is ``tilt``
    degrees from E1 towards E2, twists uniform in ``twist``."""
    r = np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    x, y = a * r * np.cos(phi), b * r * np.sin(phi)
    c, s = np.cos(np.radians(tilt)), np.sin(np.radians(tilt))
    u1, u2 = c * E1 + s * E2, -s * E1 + c * E2
    swing = np.radians(x)[:, None] * u1 + np.radians(y)[:, None] * u2
    tw = np.radians(rng.uniform(*twist, n))
    return (centre * Rotation.from_rotvec(swing) * Rotation.from_rotvec(tw[:, None] * AXIS)).as_quat()


def along(lim, coords_deg, twist=0.0):
    """Rotations at swing coordinates (degrees, along swing_frame_) and a
    twist (degrees) relative to the fitted centre, composed by scipy."""
    coords = np.radians(np.atleast_2d(coords_deg))
    rv = coords[:, :1] * lim.swing_frame_[0] + coords[:, 1:] * lim.swing_frame_[1]
    tw = Rotation.from_rotvec(np.radians(twist) * np.asarray(lim.axis_) * np.ones((len(rv), 1)))
    return (Rotation.from_quat(lim.centre_) * Rotation.from_rotvec(rv) * tw).as_quat()


@pytest.fixture(scope="module")
def st_data():
    return swing_twist_data(np.random.default_rng(7), 3000)


@pytest.fixture(scope="module")
def queries():
    return Rotation.random(4000, random_state=11).as_quat()


# -- swing and twist: the fit ----------------------------------------------------------------


@pytest.mark.parametrize("shape", ["cone", "ellipse"])
def test_every_row_a_swing_twist_limit_was_fitted_to_is_valid_at_margin_zero(st_data, shape):
    lim = SwingTwistLimit(AXIS, shape=shape).fit(st_data)
    assert lim.is_valid(st_data).all()
    assert (lim.outside_deg(st_data) == 0).all()
    # ... and the limit is tight: some row lies on the swing boundary and
    # some on each twist end.
    assert lim.signed_distance(st_data, degrees=True).max() > -1e-6
    tw = twist_deg(relative(lim, st_data), AXIS)
    assert np.isclose(tw.min(), lim.twist_range_[0], atol=1e-9) and np.isclose(tw.max(), lim.twist_range_[1], atol=1e-9)


def test_the_centre_is_the_mean_rotation_of_the_data_not_the_rest_pose(st_data):
    lim = SwingTwistLimit(AXIS, shape="cone").fit(st_data)
    mean = Rotation.from_quat(st_data).mean()
    assert (Rotation.from_quat(lim.centre_).inv() * mean).magnitude() < 1e-9
    assert Rotation.from_quat(lim.centre_).magnitude() > np.radians(50)
    # The rest pose is far outside a limit centred on the data.
    assert not lim.is_valid([0.0, 0.0, 0.0, 1.0])
    # The cone's half-angle is the largest swing about that centre (scipy).
    assert np.isclose(lim.swing_limits_[0], np.degrees(np.linalg.norm(swing_rotvec(relative(lim, st_data), AXIS),
                                                                      axis=1)).max(), atol=1e-9)


def test_the_ellipse_frame_follows_the_principal_direction_of_the_swings(st_data):
    lim = SwingTwistLimit(AXIS).fit(st_data)
    # The data's ellipse is tilted 30 degrees from E1 towards E2, in the
    # frame of the generating centre; the fitted centre is close to it.
    truth = Rotation.from_quat(lim.centre_).inv().apply(CENTRE.apply(np.cos(np.radians(30)) * E1
                                                                    + np.sin(np.radians(30)) * E2))
    assert np.degrees(np.arccos(abs(lim.swing_frame_[0] @ truth))) < 3
    assert np.allclose(np.cross(lim.axis_, lim.swing_frame_[0]), lim.swing_frame_[1], atol=1e-12)
    assert lim.swing_limits_[0] > 1.8 * lim.swing_limits_[1]


def test_the_ellipse_is_the_smallest_area_one_in_its_frame_that_holds_every_swing(st_data):
    lim = SwingTwistLimit(AXIS).fit(st_data)
    rv = swing_rotvec(relative(lim, st_data), AXIS)
    p = np.degrees(rv @ lim.swing_frame_.T)
    # Brute force: for each major half-angle on a fine grid the smallest
    # minor one that holds every point, and the least area over the grid.
    a_grid = np.linspace(np.abs(p[:, 0]).max() + 1e-9, 3 * lim.swing_limits_[0], 4001)
    ok = 1 - (p[None, :, 0] / a_grid[:, None]) ** 2
    b_need = np.sqrt(np.max(np.where(ok > 0, p[None, :, 1] ** 2 / np.where(ok > 0, ok, 1), np.inf), axis=1))
    a, b = lim.swing_limits_
    assert a * b <= (a_grid * b_need).min() * (1 + 1e-6)
    assert ((p[:, 0] / a) ** 2 + (p[:, 1] / b) ** 2 <= 1 + 1e-9).all()


def test_a_twist_range_across_180_degrees_is_one_short_interval(rng):
    q = swing_twist_data(rng, 2000, a=15, b=15, twist=(150.0, 210.0), centre=Rotation.identity())
    lim = SwingTwistLimit(AXIS, shape="cone").fit(q)
    lo, hi = lim.twist_range_
    assert 59 < hi - lo <= 60 + 1e-9
    about = lambda deg: Rotation.from_rotvec(np.radians(deg) * AXIS).as_quat()  # noqa: E731
    assert lim.is_valid(np.array([about(180), about(-170), about(160)])).all()
    assert not lim.is_valid(np.array([about(0), about(140), about(-140)])).any()


@pytest.mark.parametrize("shape", ["cone", "ellipse"])
def test_a_rotation_10_degrees_beyond_the_widest_axis_is_outside_by_10_degrees(st_data, shape):
    lim = SwingTwistLimit(AXIS, shape=shape, margin=5.0).fit(st_data)
    assert lim.twist_range_[0] - 5 < 0 < lim.twist_range_[1] + 5  # twist 0 is inside
    a = lim.swing_limits_[0] + 5.0
    q = along(lim, [[a + 10, 0.0], [-(a + 10), 0.0], [a - 1e-6, 0.0]])
    assert lim.is_valid(q).tolist() == [False, False, True]
    assert np.allclose(lim.signed_distance(q[:2], degrees=True), 10, atol=1e-7)
    assert np.allclose(lim.outside_deg(q[:2]), 10, atol=1e-7)
    # The correction moves it back by that rotation angle (scipy).
    moved = (Rotation.from_quat(q[:2]).inv() * Rotation.from_quat(lim.correct(q[:2]))).magnitude()
    assert np.allclose(np.degrees(moved), 10, atol=1e-6)


def test_the_ellipse_distance_in_the_log_swing_plane_matches_a_brute_force_over_its_boundary(st_data, rng):
    lim = SwingTwistLimit(AXIS).fit(st_data)
    a, b = np.radians(lim.swing_limits_)
    pts = np.column_stack([rng.uniform(-1.6 * a, 1.6 * a, 250), rng.uniform(-2.5 * b, 2.5 * b, 250)])
    q = along(lim, np.degrees(pts))
    t = np.linspace(0, 2 * np.pi, 200001)
    boundary = np.column_stack([a * np.cos(t), b * np.sin(t)])
    brute = np.array([np.hypot(*(boundary - p).T).min() for p in pts])
    sign = np.where((pts[:, 0] / a) ** 2 + (pts[:, 1] / b) ** 2 > 1, 1.0, -1.0)
    # Twist 0 lies well inside its range, so the swing decides alone
    # wherever the swing is outside or nearer its boundary than the twist.
    dt = -min(-lim.twist_range_[0], lim.twist_range_[1])
    sd = lim.signed_distance(q, degrees=True)
    ref = np.where(sign > 0, np.degrees(brute), np.maximum(-np.degrees(brute), dt))
    assert np.abs(sd - ref).max() < 1e-4


def test_a_margin_widens_both_the_swing_half_angles_and_the_twist_ends(st_data):
    lim = SwingTwistLimit(AXIS, margin=5.0).fit(st_data)
    a, b = lim.swing_limits_
    lo, hi = lim.twist_range_
    q = np.concatenate([along(lim, [[a + 4, 0], [0, b + 4], [a + 6, 0], [0, b + 6]])]
                       + [along(lim, [[0, 0]], twist=t) for t in (hi + 4, lo - 4, hi + 6, lo - 6)])
    assert lim.is_valid(q).tolist() == [True, True, False, False, True, True, False, False]
    assert lim.limits_deg() == {"swing": (a + 5, b + 5), "twist": (lo - 5, hi + 5)}
    box = EulerBoxLimit(margin=2.0).fit(st_data)
    assert box.limits_deg() == {"order": "ZYX", "low": tuple(box.low_deg_ - 2), "high": tuple(box.high_deg_ + 2)}
    assert not SwingTwistLimit(AXIS).fit(st_data).is_valid(q[[0, 1, 4, 5]]).any()


def test_margin_needed_is_the_smallest_margin_at_which_a_rotation_is_valid(st_data, queries):
    lim = SwingTwistLimit(AXIS).fit(st_data)
    need = lim.margin_needed(queries)
    out = need > 0
    assert out.any() and (need[~out] == 0).all() and lim.is_valid(queries[~out]).all()
    q = queries[out][:300]
    m = need[out][:300]
    assert all(lim.set_params(margin=float(v)).is_valid(r) for v, r in zip(m, q))
    assert not any(lim.set_params(margin=float(v) - 1e-6).is_valid(r) for v, r in zip(m, q))


# -- swing and twist: corrections -------------------------------------------------------------


@pytest.mark.parametrize("shape", ["cone", "ellipse"])
def test_correct_returns_valid_rows_bit_for_bit_and_moves_the_others_onto_the_limit(st_data, queries, shape):
    lim = SwingTwistLimit(AXIS, shape=shape).fit(st_data)
    q = np.concatenate([queries, st_data[:500]])
    valid = lim.is_valid(q)
    assert 0 < valid.sum() < len(q)
    out = lim.correct(q)
    assert out[valid].tobytes() == q[valid].tobytes()
    assert lim.is_valid(out).all()
    assert (np.einsum("ij,ij->i", out, q) >= 0).all()  # the input's hemisphere
    bad = ~valid
    # Each part is clamped separately: a twist inside keeps its angle and a
    # swing inside keeps its rotation vector (scipy / the plain formula).
    r_in, r_out = relative(lim, q[bad]), relative(lim, out[bad])
    tw_in, tw_out = twist_deg(r_in, lim.axis_), twist_deg(r_out, lim.axis_)
    sw_in, sw_out = swing_rotvec(r_in, lim.axis_), swing_rotvec(r_out, lim.axis_)
    lo, hi = lim.twist_range_
    twist_ok = np.abs((tw_in - (lo + hi) / 2 + 180) % 360 - 180) <= (hi - lo) / 2
    assert np.allclose(tw_in[twist_ok], tw_out[twist_ok], atol=1e-8)
    a, b = np.radians(lim.swing_limits_)
    rho = lambda sw: np.hypot(*(sw @ lim.swing_frame_.T / [a, b]).T)  # noqa: E731
    swing_ok = rho(sw_in) <= 1
    assert np.allclose(sw_in[swing_ok], sw_out[swing_ok], atol=1e-9)
    # Clamped swings lie on the boundary, clamped twists at an end.
    assert np.allclose(rho(sw_out[~swing_ok]), 1, atol=1e-9)
    ends = np.minimum(np.abs(tw_out[~twist_ok] - lo), np.abs(tw_out[~twist_ok] - hi))
    assert np.allclose(ends, 0, atol=1e-8)


def test_the_cone_correction_is_radial_the_nearest_swing_in_the_log_plane(st_data, rng):
    lim = SwingTwistLimit(AXIS, shape="cone").fit(st_data)
    a = lim.swing_limits_[0]
    ang = rng.uniform(0, 2 * np.pi, 200)
    r = rng.uniform(a + 1, 170, 200)
    q = along(lim, np.column_stack([r * np.cos(ang), r * np.sin(ang)]))
    sw = np.degrees(swing_rotvec(relative(lim, lim.correct(q)), AXIS) @ lim.swing_frame_.T)
    assert np.allclose(np.hypot(*sw.T), a, atol=1e-8)
    assert np.allclose(np.arctan2(sw[:, 1], sw[:, 0]), np.arctan2(np.sin(ang), np.cos(ang)), atol=1e-9)


# -- calibration ---------------------------------------------------------------------------------


def drifting(rng, parts, n):
    """A slow drift through the range: ``parts`` blocks of ``n`` rows whose
    swing centre and twist window move, so no block is inside the rest."""
    return np.concatenate([swing_twist_data(rng, n, a=30, b=12, twist=(-40 + 12 * k, -10 + 12 * k),
                                            centre=CENTRE * Rotation.from_rotvec(np.radians(6 * k) * E1))
                           for k in range(parts)])


def held_out_recall(make, fit, q, labels, query=None):
    """The calibration protocol by hand: each part held out in turn from a
    limit fitted on the rest, the share of the pooled held-out rows it
    accepts."""
    query = q if query is None else query
    hits = []
    for g in np.unique(labels):
        held = labels == g
        hits.append(getattr(make(), fit)(q[~held]).is_valid(query[held]))
    return np.concatenate(hits).mean()


@pytest.mark.parametrize("shape", ["cone", "ellipse"])
def test_calibrate_reaches_the_requested_recall_on_the_pooled_held_out_rows(shape):
    q = drifting(np.random.default_rng(3), 5, 400)
    lim = SwingTwistLimit(AXIS, shape=shape).fit(q).calibrate(0.95, folds=5)
    assert lim.margin > 0
    assert lim.calibration_ == {"recall": 0.95, "parts": 5, "split": "5 contiguous blocks", "margin": lim.margin,
                                "margin_deg": lim.margin, "held_out": len(q)}
    labels = np.arange(len(q)) * 5 // len(q)
    got = held_out_recall(lambda: SwingTwistLimit(AXIS, shape=shape, margin=lim.margin), "fit", q, labels)
    assert got >= 0.95
    # Not by a margin so large that every held-out row is in easily.
    smaller = held_out_recall(lambda: SwingTwistLimit(AXIS, shape=shape, margin=0.8 * lim.margin), "fit", q, labels)
    assert smaller < 0.95


def test_recall_given_to_the_constructor_calibrates_in_fit_by_groups():
    q = drifting(np.random.default_rng(4), 3, 300)
    groups = np.repeat(["a", "b", "c"], 300)
    lim = SwingTwistLimit(AXIS, recall=0.9).fit(q, groups=groups)
    assert lim.calibration_["split"] == "groups" and lim.calibration_["parts"] == 3
    again = SwingTwistLimit(AXIS).fit(q).calibrate(0.9, groups=groups)
    assert lim.margin == again.margin > 0
    assert held_out_recall(lambda: SwingTwistLimit(AXIS, margin=lim.margin), "fit", q, groups) >= 0.9


# -- the Euler box -----------------------------------------------------------------------------


def euler_data(rng, n, low=(-60.0, -20.0, 5.0), high=(40.0, 35.0, 70.0), order="ZYX"):
    deg = rng.uniform(low, high, (n, 3))
    return deg, Rotation.from_euler(order, deg, degrees=True).as_quat()


@pytest.mark.parametrize("how", ["fit", "fit_angles"])
def test_every_row_an_euler_box_was_fitted_to_is_valid_and_the_box_is_the_channel_range(rng, how):
    deg, q = euler_data(rng, 2000)
    box = EulerBoxLimit("ZYX")
    box = box.fit(q) if how == "fit" else box.fit_angles(deg)
    assert box.is_valid(q).all()
    assert np.allclose(box.low_deg_, deg.min(axis=0), atol=1e-9)
    assert np.allclose(box.high_deg_, deg.max(axis=0), atol=1e-9)
    circ = np.degrees(np.arctan2(np.sin(np.radians(deg)).mean(0), np.cos(np.radians(deg)).mean(0)))
    assert np.allclose(box.mean_deg_, circ, atol=1e-9)


def test_an_euler_channel_range_across_180_degrees_is_one_short_interval(rng):
    deg = np.column_stack([rng.uniform(170, 200, 1000), rng.uniform(-10, 10, 1000), rng.uniform(-5, 5, 1000)])
    deg[::2, 0] -= 360  # as a recording may hold them: 175, -170, ...
    q = Rotation.from_euler("ZYX", deg, degrees=True).as_quat()
    for box in (EulerBoxLimit().fit_angles(deg), EulerBoxLimit().fit(q)):
        width = box.high_deg_[0] - box.low_deg_[0]
        assert 29 < width <= 30 + 1e-9
        z = Rotation.from_euler("ZYX", [[185, 0, 0], [-175, 0, 0], [0, 0, 0], [160, 0, 0], [-150, 0, 0]],
                                degrees=True).as_quat()
        assert box.is_valid(z).tolist() == [True, True, False, False, False]
        # Z = 0 is 160 from 200 (= -160) and 170 from 170; 160 and -150 (210)
        # are 10 beyond an end.
        assert np.allclose(box.outside_deg(z[2:]), [160, 10, 10], atol=0.1)


def test_the_two_tait_bryan_solutions_do_not_alias_near_a_middle_angle_of_90(rng):
    # Y from 70 to 110: past 90 scipy returns the other solution
    # (Z + 180, 180 - Y, X + 180); the box must still be the recorded one.
    deg = np.column_stack([rng.uniform(-20, 10, 1500), rng.uniform(70, 110, 1500), rng.uniform(30, 45, 1500)])
    q = Rotation.from_euler("ZYX", deg, degrees=True).as_quat()
    for box in (EulerBoxLimit().fit(q), EulerBoxLimit().fit_angles(deg)):
        assert box.is_valid(q).all()
        width = box.high_deg_ - box.low_deg_
        assert np.allclose(width, [30, 40, 15], atol=0.5), width
        # The box is the recorded one in one of its two solutions.
        lo, hi = deg.min(axis=0), deg.max(axis=0)
        twin_lo, twin_hi = lo + [180, 0, 180], hi + [180, 0, 180]
        twin_lo[1], twin_hi[1] = 180 - hi[1], 180 - lo[1]
        turns = lambda a, b: np.allclose((a - b + 180) % 360 - 180, 0, atol=1e-6)  # noqa: E731
        assert (turns(box.low_deg_, lo) and turns(box.high_deg_, hi)) or (
            turns(box.low_deg_, twin_lo) and turns(box.high_deg_, twin_hi)), (box.low_deg_, box.high_deg_)


@pytest.mark.parametrize("order", ["ZYX", "XZY", "YXZ"])
def test_the_euler_clamp_equals_a_per_channel_np_clip_after_scipy_decomposition(rng, order):
    deg, q = euler_data(rng, 1000, order=order)
    box = EulerBoxLimit(order).fit(q)
    # Queries whose scipy solution is the one nearer the box (the other is
    # 180 degrees away in the first and third channels): middle channel
    # within 70 degrees, the others within 60 degrees of the box's middle.
    mid = (box.low_deg_ + box.high_deg_) / 2
    qdeg = mid + rng.uniform(-1, 1, (3000, 3)) * [60, 0, 60]
    qdeg[:, 1] = rng.uniform(-70, 70, 3000)
    queries = Rotation.from_euler(order, qdeg, degrees=True).as_quat()
    e = Rotation.from_quat(queries).as_euler(order, degrees=True)
    e = box.mean_deg_ + (e - box.mean_deg_ + 180) % 360 - 180
    expected = Rotation.from_euler(order, np.clip(e, box.low_deg_, box.high_deg_), degrees=True).as_quat()
    out = box.correct(queries)
    assert_quaternion_equal(out, expected, atol=1e-9)
    valid = box.is_valid(queries)
    assert 0 < valid.sum() < len(queries)
    assert out[valid].tobytes() == queries[valid].tobytes()
    assert box.is_valid(out).all()


def test_the_euler_signed_distance_is_the_worst_channel_in_euler_degrees(rng):
    deg = np.array([[-30.0, -10.0, 0.0], [20.0, 40.0, 60.0]])
    box = EulerBoxLimit("ZYX").fit_angles(np.concatenate([deg, rng.uniform(deg[0], deg[1], (50, 3))]))
    q = Rotation.from_euler("ZYX", [[25, 52, 61], [0, 15, 30], [-33, 15, 58], [19, 39, 30]], degrees=True).as_quat()
    # Beyond the worst channel outside (Y by 12, X by 1: 12; Z by 3: 3);
    # inside, minus the distance to the nearest face (Z: 30 to -30 and 20;
    # Y 15 is 25 from both; X 30 is 30 from both: 20; and 1).
    assert np.allclose(box.signed_distance(q, degrees=True), [12, -20, 3, -1], atol=1e-9)
    assert np.allclose(box.signed_distance(q), np.radians([12, -20, 3, -1]), atol=1e-11)
    assert np.allclose(box.outside_deg(q), [12, 0, 3, 0], atol=1e-9)
    assert np.allclose(box.margin_needed(q), [12, 0, 3, 0], atol=1e-9)
    assert box.set_params(margin=12.5).is_valid(q).all()


@pytest.mark.parametrize("how", ["fit", "fit_angles"])
def test_euler_calibrate_reaches_the_requested_recall_on_the_pooled_held_out_rows(how):
    rng = np.random.default_rng(5)
    deg = np.concatenate([rng.uniform([-60 + 5 * k, -20, 5 - 3 * k], [40 + 6 * k, 35 + 2 * k, 70], (300, 3))
                          for k in range(4)])
    q = Rotation.from_euler("ZYX", deg, degrees=True).as_quat()
    data = q if how == "fit" else deg
    box = getattr(EulerBoxLimit(), how)(data).calibrate(0.95, folds=4)
    assert box.margin > 0 and box.calibration_["held_out"] == len(q)
    labels = np.arange(len(q)) * 4 // len(q)
    assert held_out_recall(lambda: EulerBoxLimit(margin=box.margin), how, data, labels, query=q) >= 0.95
    assert held_out_recall(lambda: EulerBoxLimit(margin=0.8 * box.margin), how, data, labels, query=q) < 0.95


# -- conventions, errors, files --------------------------------------------------------------


@pytest.mark.parametrize("make", [lambda d: SwingTwistLimit(AXIS).fit(d), lambda d: EulerBoxLimit().fit(d)],
                         ids=["swing_twist", "euler_box"])
def test_scalar_first_and_rotation_objects_give_the_same_answers(st_data, queries, make):
    lim = make(st_data)
    first = queries[:, [3, 0, 1, 2]]
    again = make(Rotation.from_quat(st_data))
    assert np.allclose(again.is_valid(st_data), lim.is_valid(st_data)) and np.allclose(
        again.signed_distance(queries), lim.signed_distance(queries), rtol=0, atol=1e-9)
    for method in ("is_valid", "signed_distance", "outside_deg", "margin_needed"):
        ref = getattr(lim, method)(queries)
        assert np.array_equal(getattr(lim, method)(first, scalar_first=True), ref, equal_nan=False), method
        # (scipy normalises the quaternions it is given again: the last bit may differ.)
        assert np.allclose(getattr(lim, method)(Rotation.from_quat(queries)), ref, rtol=0, atol=1e-9), method
    assert np.allclose(lim.correct(first, scalar_first=True), lim.correct(queries)[:, [3, 0, 1, 2]], atol=0)
    one = lim.correct(queries[0])
    assert one.shape == (4,) and np.array_equal(one, lim.correct(queries[:1])[0])
    assert isinstance(lim.is_valid(queries[0]), np.bool_)


def test_errors_say_what_was_expected_and_what_came(st_data):
    with pytest.raises(InvalidParameterError, match=r"Expected shape to be one of \['cone', 'ellipse'\], got 'oval'"):
        SwingTwistLimit(shape="oval").fit(st_data)
    with pytest.raises(InvalidParameterError, match=r"Expected margin as a finite number in \[0, 360\], got -1"):
        SwingTwistLimit(margin=-1).fit(st_data)
    with pytest.raises(InvalidParameterError, match=r"upper case \(intrinsic.*got 'zyx'"):
        EulerBoxLimit("zyx").fit(st_data)
    with pytest.raises(InvalidParameterError, match=r"Expected deg of shape \(n, 3\).*got shape \(4, 2\)"):
        EulerBoxLimit().fit_angles(np.zeros((4, 2)))
    with pytest.raises(js.InvalidQuaternionError, match=r"shape \(n, 4\)"):
        SwingTwistLimit().fit(np.zeros((3, 3)))
    with pytest.raises(NotFittedError, match="not fitted yet"):
        SwingTwistLimit().is_valid(st_data)
    with pytest.raises(InvalidParameterError, match=r"groups has shape \(2,\); expected one label per row"):
        SwingTwistLimit().fit(st_data).calibrate(groups=[0, 1])


@pytest.mark.parametrize("make", [
    lambda d: SwingTwistLimit(AXIS, shape="cone").fit(d),
    lambda d: SwingTwistLimit((0.3, -0.8, 0.52), margin=2.5).fit(d).calibrate(0.9),
    lambda d: EulerBoxLimit("YXZ").fit(d).calibrate(0.9),
    lambda d: EulerBoxLimit(margin=1.25).fit_angles(Rotation.from_quat(d).as_euler("ZYX", degrees=True)),
], ids=["cone", "ellipse_calibrated", "euler_calibrated", "euler_from_angles"])
def test_a_limit_read_back_from_its_file_gives_the_same_answers_bit_for_bit(tmp_path, st_data, queries, make):
    lim = make(st_data)
    js.save_model(lim, tmp_path / "limit.json")
    back = js.load_model(tmp_path / "limit.json")
    assert type(back) is type(lim) and type(lim).load(tmp_path / "limit.json").get_params() == back.get_params()
    assert json.dumps(back.to_dict()) == json.dumps(lim.to_dict())
    q = np.concatenate([queries, st_data])
    for method in ("is_valid", "correct", "signed_distance", "outside_deg", "margin_needed"):
        a, b = getattr(lim, method)(q), getattr(back, method)(q)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), method
    with pytest.raises(NotFittedError, match="keeps the limits but not the training rotations"):
        back.calibrate()


def test_a_limit_file_with_a_broken_field_is_refused_naming_it(tmp_path, st_data):
    doc = SwingTwistLimit(AXIS).fit(st_data).to_dict()
    doc["swing_frame"][1] = doc["swing_frame"][0]
    with pytest.raises(js.ModelFileError, match=r"^m\.json: field `swing_frame` must hold two unit vectors"):
        SwingTwistLimit.from_dict(doc, path="m.json")
    doc = EulerBoxLimit().fit(st_data).to_dict()
    doc["low_deg"], doc["high_deg"] = doc["high_deg"], doc["low_deg"]
    with pytest.raises(js.ModelFileError, match=r"^model: fields `low_deg` .* and `high_deg` .* must give"):
        EulerBoxLimit.from_dict(doc)


# -- the Character Creator rig --------------------------------------------------------------------


@pytest.fixture(scope="module")
def upper_arm():
    takes = [js.read_bvh(p) for p in sorted(ICLONE.glob("*.bvh"))]
    name = "CC_Base_L_Upperarm"
    q = np.concatenate([t.local_quaternions(name) for t in takes])
    deg = np.concatenate([t.euler_degrees(name)[1] for t in takes])
    groups = np.concatenate([[i] * len(t.local_quaternions(name)) for i, t in enumerate(takes)])
    return q, deg, groups, takes[0].rest_axis(name), takes[0].euler_degrees(name)[0]


@needs_iclone
@pytest.mark.parametrize("shape", ["cone", "ellipse"])
def test_the_rig_upper_arm_swing_twist_limit_holds_its_takes_and_calibrates_by_take(upper_arm, queries, shape):
    q, _, groups, axis, _ = upper_arm
    lim = SwingTwistLimit(axis, shape=shape).fit(q)
    assert lim.is_valid(q).all()
    assert (Rotation.from_quat(lim.centre_).inv() * Rotation.from_quat(q).mean()).magnitude() < 1e-9
    out = lim.correct(queries)
    assert lim.is_valid(out).all()
    lim.calibrate(0.95, groups=groups)
    assert held_out_recall(lambda: SwingTwistLimit(axis, shape=shape, margin=lim.margin), "fit", q, groups) >= 0.95


@needs_iclone
def test_the_rig_upper_arm_euler_box_is_the_recorded_channel_range(upper_arm, queries):
    q, deg, groups, _, order = upper_arm
    assert order == "ZYX"
    box = EulerBoxLimit(order).fit_angles(deg)
    # No channel of this joint wraps: the box is the recorded minimum and
    # maximum, and the rotations' box (fit) is the same.
    assert np.allclose(box.low_deg_, deg.min(axis=0), atol=1e-9)
    assert np.allclose(box.high_deg_, deg.max(axis=0), atol=1e-9)
    from_q = EulerBoxLimit(order).fit(q)
    assert np.allclose(from_q.low_deg_, box.low_deg_, atol=1e-6)
    assert np.allclose(from_q.high_deg_, box.high_deg_, atol=1e-6)
    assert box.is_valid(q).all() and from_q.is_valid(q).all()
    assert box.is_valid(box.correct(queries)).all()
    box.calibrate(0.95, groups=groups)
    assert held_out_recall(lambda: EulerBoxLimit(order, margin=box.margin), "fit_angles", deg, groups, query=q) >= 0.95
