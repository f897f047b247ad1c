"""Hinge joints: the core's ``HingeJoint`` against a plain NumPy brute force
(the twist angle by projection, scipy for the off-axis angle, the nearest
hinge rotation over a fine grid of angles), and ``HingeConstraint`` fitted
and calibrated on the knees and elbows of the shared DeepMimic clips,
checked against ranges and held-out recall computed here independently;
model files round trip exactly.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jointsom import _core
from jointsom.errors import InvalidParameterError, InvalidQuaternionError, ModelFileError, NotFittedError
from jointsom.hinge import HingeConstraint
from jointsom.io import load_model, save_model
from tests.conftest import random_quats, random_unit_vectors

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap" / "deepmimic"
CLIPS = sorted(p for p in SHARED.glob("humanoid3d_*.txt") if p.name != "humanoid3d_character.txt")
needs_clips = pytest.mark.skipif(len(CLIPS) != 12, reason="../shared/data/mocap/deepmimic is not present")
HINGES = ["right_knee", "right_elbow", "left_knee", "left_elbow"]
TAU = 2 * math.pi


def turns(axis, angles):
    """Rotations about the unit ``axis`` by ``angles``, scalar-last."""
    return Rotation.from_rotvec(np.outer(angles, axis)).as_quat()


def twist_angle(q, axis):
    """The hinge angle by projection: the twist is (q.v . axis, q.w), in (-pi, pi]."""
    a = 2 * np.arctan2(q[:, :3] @ axis, q[:, 3])
    a = np.where(a > math.pi, a - TAU, a)
    return np.where(a <= -math.pi, a + TAU, a)


def off_axis_angle(q, axis):
    """The swing's angle: the rotation left after taking off the twist
    (scipy's magnitude, accurate near 0)."""
    p = q[:, :3] @ axis
    twist = np.column_stack([np.outer(p, axis), q[:, 3]])
    twist /= np.linalg.norm(twist, axis=1, keepdims=True)
    return (Rotation.from_quat(q) * Rotation.from_quat(twist).inv()).magnitude()


def circle_distance_to_ends(a, lo, hi):
    """Smallest distance on the circle from each angle to lo or hi."""
    k = np.arange(-3, 4)[:, None] * TAU
    return np.minimum(np.abs(a + k - lo).min(axis=0), np.abs(a + k - hi).min(axis=0))


def in_arc(a, lo, hi, slack=0.0):
    k = np.arange(-3, 4)[:, None] * TAU
    return ((a + k >= lo - slack) & (a + k <= hi + slack)).any(axis=0)


def test_the_core_hinge_agrees_with_a_numpy_brute_force(rng):
    for case, (lo, hi, tol) in enumerate([(-2.6, 0.0, 0.0), (0.2, 2.9, 0.02), (2.8, 3.7, 0.1), (-4.0, -2.5, 0.3)]):
        axis = random_unit_vectors(rng, 1)[0]
        # Uniform rotations, exact hinge rotations, and hinge rotations
        # swung off the axis by up to three times the tolerance.
        n = 300
        hinge = turns(axis, rng.uniform(-math.pi, math.pi, n))
        perp = np.cross(axis, random_unit_vectors(rng, n))
        perp /= np.linalg.norm(perp, axis=1, keepdims=True)
        swing = Rotation.from_rotvec(perp * rng.uniform(0, 3 * tol + 0.01, n)[:, None])
        swung = (swing * Rotation.from_quat(hinge)).as_quat()
        q = np.ascontiguousarray(np.concatenate([random_quats(rng, n), hinge, swung]))
        q[::3] *= -1
        c = _core.HingeJoint(tuple(axis), lo, hi, tol)
        a, off = twist_angle(q, axis), off_axis_angle(q, axis)
        got_off, got_a = c.angles(q)
        np.testing.assert_allclose(got_a, a, atol=1e-12)
        np.testing.assert_allclose(got_off, off, atol=1e-12)
        # Away from the boundary (where rounding could decide), validity by
        # definition: within the tolerance (exact hinge rotations are off
        # by rounding only, far below the core's 1e-12 slack), or beyond it.
        within, beyond = off <= tol + 1e-13, off > tol + 1e-9
        clear = (within | beyond) & (circle_distance_to_ends(a, lo, hi) > 1e-9)
        want_valid = within & in_arc(a, lo, hi)
        valid = c.is_valid(q)
        np.testing.assert_array_equal(valid[clear], want_valid[clear])
        assert want_valid[clear].any() and (~want_valid[clear]).any(), case
        # The signed distance: the hinge angle's, within the tolerance ...
        d = c.signed_distance(q)
        near = within
        want = np.where(in_arc(a, lo, hi), -1.0, 1.0) * circle_distance_to_ends(a, lo, hi)
        np.testing.assert_allclose(d[near], want[near], atol=1e-12)
        # ... beyond it, the smallest angle to a hinge rotation of the range,
        # over a grid 1e-4 rad apart (2 acos |<q, t(b)>|).
        far = beyond
        grid = np.linspace(lo, hi, int(np.ceil((hi - lo) / 1e-4)) + 1)
        g = turns(axis, grid)
        angle = 2 * np.arccos(np.clip(np.abs(q[far] @ g.T), 0.0, 1.0))
        best = angle.argmin(axis=1)
        np.testing.assert_allclose(d[far], angle.min(axis=1), atol=1e-4)
        fixed = c.correct(q)
        np.testing.assert_allclose(np.abs((fixed[far] * g[best]).sum(axis=1)), 1.0, atol=1e-8)
        # Every correction is valid and in the hemisphere of its input; a
        # valid row comes back bit for bit; within the tolerance only the
        # hinge angle moves (onto the nearer end).
        assert c.is_valid(fixed).all()
        assert ((fixed * q).sum(axis=1) >= 0).all()
        assert np.array_equal(fixed[valid], q[valid])
        moved = near & ~valid
        ends = np.where(np.abs(np.angle(np.exp(1j * (a - lo)))) < np.abs(np.angle(np.exp(1j * (a - hi)))), lo, hi)
        np.testing.assert_allclose(circle_distance_to_ends(twist_angle(fixed[moved], axis), ends[moved], ends[moved]), 0,
                                   atol=1e-12)
        np.testing.assert_allclose(off_axis_angle(fixed[moved], axis), off[moved], atol=1e-12)


def test_the_core_hinge_refuses_bad_parameters():
    z = (0.0, 0.0, 1.0)
    for args in [((0.0, 0.0, 0.0), -1.0, 1.0, 0.0), (z, 1.0, -1.0, 0.0), (z, -3.0, 3.5, 0.0), (z, -1.0, 1.0, -0.1),
                 (z, 7.0, 7.5, 0.0), (z, math.nan, 1.0, 0.0)]:
        with pytest.raises(InvalidParameterError):
            _core.HingeJoint(*args)
    c = _core.HingeJoint((0.0, 0.0, 3.0), -1.0, 0.5, 0.25)
    assert (c.axis, c.lo, c.hi, c.off_axis_tol) == ((0.0, 0.0, 1.0), -1.0, 0.5, 0.25)


# -- HingeConstraint on the shared clips -------------------------------------------------


@pytest.fixture(scope="module")
def hinge_data():
    """Per hinge joint: (unit rotations, stored angles, clip label) over all 12 clips."""
    if len(CLIPS) != 12:
        pytest.skip("../shared/data/mocap/deepmimic is not present")
    from jointsom.deepmimic import read_deepmimic_clip

    clips = [read_deepmimic_clip(p) for p in CLIPS]
    out = {}
    for name in HINGES:
        q = np.concatenate([c.local_quaternions(name) for c in clips])
        a = np.concatenate([c.hinge_angles(name) for c in clips])
        labels = np.concatenate([np.full(c.n_frames, i) for i, c in enumerate(clips)])
        out[name] = (np.ascontiguousarray(q), a, labels)
    return out


@needs_clips
def test_the_learned_range_holds_every_training_angle(hinge_data):
    for name, (q, a, _) in hinge_data.items():
        h = HingeConstraint(axis=(0, 0, 1)).fit(q)
        # The knees' and elbows' angles stay well inside (-180, 180): the
        # range is their plain minimum and maximum.
        assert h.lo_ == pytest.approx(np.degrees(a.min()), abs=1e-9)
        assert h.hi_ == pytest.approx(np.degrees(a.max()), abs=1e-9)
        assert h.is_valid(q).all()
        np.testing.assert_allclose(h.hinge_angle(q), a, atol=1e-12)
        assert h.off_axis_max_ < 1e-12 and h.n_input_ == len(q) and h.status_ == "learned"
        # Fitting the angles themselves gives the same range.
        g = HingeConstraint().fit(angles=a)
        assert (g.lo_, g.hi_) == pytest.approx((h.lo_, h.hi_), abs=1e-9)
        # Just outside either end: invalid, by that much.
        out = turns([0, 0, 1], np.radians([h.lo_ - 0.5, h.hi_ + 0.25]))
        assert not h.is_valid(out).any()
        np.testing.assert_allclose(h.signed_distance(out, degrees=True), [0.5, 0.25], atol=1e-9)
        np.testing.assert_allclose(h.outside_deg(out), [0.5, 0.25], atol=1e-9)
        assert (h.outside_deg(q) == 0).all()


def test_a_range_across_the_half_turn_is_one_interval(rng):
    a = np.radians(rng.uniform(170, 195, 200))
    a = np.where(a > math.pi, a - TAU, a)  # as stored: 170 to 180, then -180 to -165
    h = HingeConstraint().fit(angles=np.concatenate([a, np.radians([170.0, -165.0])]))
    # 170 to 195 degrees, written with its middle in (-180, 180]: -190 to -165.
    assert (h.lo_, h.hi_) == pytest.approx((-190.0, -165.0), abs=1e-9)
    np.testing.assert_array_equal(h.is_valid(turns([0, 0, 1], np.radians([180, -175, 175, 0, 160, -160]))),
                                  [True, True, True, False, False, False])
    # The nearer end on the circle: -150 is 15 past 195 (-165).
    np.testing.assert_allclose(h.signed_distance(turns([0, 0, 1], np.radians([-150.0, 150.0])), degrees=True), [15, 20])


@needs_clips
def test_calibration_holds_out_each_clip_and_reaches_the_recall(hinge_data):
    for name, (q, a, labels) in hinge_data.items():
        h = HingeConstraint().fit(q)
        h.calibrate(0.99, groups=labels)
        # Each clip held out from the range of the other eleven (plain
        # min/max: no range here crosses +-180), in degrees outside it.
        pooled = []
        for g in np.unique(labels):
            rest, held = np.degrees(a[labels != g]), np.degrees(a[labels == g])
            pooled.append(np.maximum.reduce([rest.min() - held, held - rest.max(), np.zeros_like(held)]))
        pooled = np.concatenate(pooled)
        assert h.margin == pytest.approx(np.quantile(pooled, 0.99, method="higher"), abs=1e-9)
        assert np.mean(pooled <= h.margin + 1e-9) >= 0.99
        assert h.calibration_ == {"recall": 0.99, "parts": 12, "split": "groups", "margin": h.margin,
                                  "margin_deg": h.margin, "held_out": len(q)}
        # At that margin, the models fitted without each clip accept at
        # least 99% of the clips' frames.
        accepted = [HingeConstraint(margin=h.margin).fit(q[labels != g]).is_valid(q[labels == g])
                    for g in np.unique(labels)]
        assert np.mean(np.concatenate(accepted)) >= 0.99
        if name == "left_knee":
            assert h.margin > 1.0  # some clips bend the knee beyond all the others
        # Contiguous blocks when no groups are given.
        b = HingeConstraint().fit(q).calibrate(0.99, folds=4)
        assert b.calibration_["parts"] == 4 and b.calibration_["split"] == "4 contiguous blocks"
    with pytest.raises(InvalidParameterError, match="one label"):
        HingeConstraint().fit(q).calibrate(groups=np.zeros(len(q)))
    with pytest.raises(InvalidParameterError, match="expected one label per row"):
        HingeConstraint().fit(q).calibrate(groups=labels[:-1])


def test_a_model_file_round_trips_exactly(tmp_path, rng):
    a = rng.uniform(-2.0, -0.2, 500)
    q = turns([0.6, 0.0, 0.8], a)
    h = HingeConstraint(axis=(0.6, 0.0, 0.8), off_axis_tol=2.0).fit(q).calibrate(0.95, folds=5)
    save_model(h, tmp_path / "knee.json")
    back = load_model(tmp_path / "knee.json")
    assert type(back) is HingeConstraint
    assert back.to_dict() == h.to_dict()
    assert back.margin == h.margin and back.off_axis_tol == h.off_axis_tol
    np.testing.assert_allclose(back.axis, h.axis, atol=1e-15)
    probe = np.ascontiguousarray(np.concatenate([random_quats(rng, 500), turns([0.6, 0, 0.8], rng.uniform(-3, 3, 500))]))
    for method in ("is_valid", "correct", "signed_distance", "hinge_angle", "off_axis_angle", "outside_deg"):
        np.testing.assert_array_equal(getattr(back, method)(probe), getattr(h, method)(probe), err_msg=method)
    assert back.is_valid(probe).any() and not back.is_valid(probe).all()
    assert HingeConstraint.load(tmp_path / "knee.json").to_dict() == h.to_dict()
    # The file keeps the range, not the angles: calibrating needs a refit.
    assert back.angles_ is None
    with pytest.raises(NotFittedError, match="fit it again"):
        back.calibrate()


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("lo"), "missing field `lo`"),
    (lambda d: d.update(hi="x"), "field `hi` is 'x'"),
    (lambda d: d.update(lo=10.0, hi=5.0), "fields `lo` and `hi`"),
    (lambda d: d.update(lo=-200.0, hi=200.0), "fields `lo` and `hi`"),
    (lambda d: d.update(status="static"), "field `status`"),
    (lambda d: d["params"].update(axis=[0, 0]), "field `params.axis`"),
    (lambda d: d["params"].update(axis=[0, 0, 0]), "params.axis"),
    (lambda d: d["params"].update(margin=-1.0), "margin"),
    (lambda d: d.update(n_input=0), "field `n_input`"),
])
def test_broken_model_documents_name_the_field(edit, message):
    doc = HingeConstraint().fit(angles=[-1.0, -0.5]).to_dict()
    edit(doc)
    with pytest.raises(ModelFileError, match=message):
        HingeConstraint.from_dict(doc, path="knee.json")


def test_quaternion_orders_and_rotations_give_the_same_answers(rng):
    q = np.ascontiguousarray(np.concatenate([turns([0, 0, 1], rng.uniform(-3, 3, 50)), random_quats(rng, 50)]))
    h = HingeConstraint().fit(angles=[-1.5, 0.2])
    for method in ("is_valid", "signed_distance", "hinge_angle"):
        want = getattr(h, method)(q)
        np.testing.assert_array_equal(getattr(h, method)(q[:, [3, 0, 1, 2]], scalar_first=True), want)
        # (scipy normalises a Rotation's quaternion again: the last bit may differ.)
        np.testing.assert_allclose(getattr(h, method)(Rotation.from_quat(q)), want, atol=1e-12)
    np.testing.assert_array_equal(h.correct(q[:, [3, 0, 1, 2]], scalar_first=True), h.correct(q)[:, [3, 0, 1, 2]])
    assert h.is_valid(q[0]).shape == () and h.correct(q[0]).shape == (4,)


def test_margin_and_tolerance_may_change_after_fitting():
    h = HingeConstraint().fit(angles=np.radians([-90.0, -10.0]))
    probe = turns([0, 0, 1], np.radians([-95.0, -5.0]))
    assert not h.is_valid(probe).any()
    h.margin = 6.0
    assert h.is_valid(probe).all()
    assert h.limits_deg() == pytest.approx((-96.0, -4.0))
    swung = (Rotation.from_rotvec([1.5 * math.pi / 180, 0, 0]) * Rotation.from_quat(probe)).as_quat()
    assert not h.is_valid(swung).any()
    h.set_params(off_axis_tol=2.0)
    assert h.is_valid(swung).all()
    h.margin = 300.0  # wider than the circle: every hinge angle
    assert h.limits_deg() == (-180.0, 180.0)
    assert h.is_valid(turns([0, 0, 1], [math.pi, 0.0, 2.0])).all()


def test_fit_refuses_bad_input():
    with pytest.raises(InvalidParameterError, match="exactly one"):
        HingeConstraint().fit()
    with pytest.raises(InvalidParameterError, match="exactly one"):
        HingeConstraint().fit(turns([0, 0, 1], [0.1]), angles=[0.1])
    with pytest.raises(InvalidQuaternionError, match="finite"):
        HingeConstraint().fit(angles=[0.1, math.nan])
    with pytest.raises(InvalidQuaternionError, match="non-empty 1-D"):
        HingeConstraint().fit(angles=[[0.1, 0.2]])
    with pytest.raises(InvalidParameterError, match="margin"):
        HingeConstraint(margin=-1.0).fit(angles=[0.1])
    with pytest.raises(InvalidParameterError, match="off_axis_tol"):
        HingeConstraint(off_axis_tol=200.0).fit(angles=[0.1])
    with pytest.raises(InvalidQuaternionError):
        HingeConstraint(axis=(0, 0, 0)).fit(angles=[0.1])
    with pytest.raises(NotFittedError):
        HingeConstraint().is_valid([0.0, 0.0, 0.0, 1.0])
