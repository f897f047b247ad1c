import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js
from tests.conftest import random_quats


def test_validity_is_the_papers_acos_rule(rng):
    q = random_quats(rng, 5000)
    cone = js.ConeConstraint(70)
    v = js.limb(q)
    np.testing.assert_array_equal(cone.is_valid(q), np.degrees(np.arccos(np.clip(v[:, 0], -1, 1))) <= 70)


def test_correct_keeps_valid_bit_identical_and_clamps_invalid(rng):
    q = random_quats(rng, 5000)
    cone = js.ConeConstraint(60)
    c = cone.correct(q)
    valid = cone.is_valid(q)
    np.testing.assert_array_equal(c[valid], q[valid])
    assert cone.is_valid(c).all()
    np.testing.assert_allclose(cone.swing_angle(c[~valid]), 60.0, atol=1e-9)
    # Same swing direction (azimuth about the axis), same twist, same hemisphere.
    v0, v1 = js.limb(q[~valid]), js.limb(c[~valid])
    np.testing.assert_allclose(np.arctan2(v0[:, 2], v0[:, 1]), np.arctan2(v1[:, 2], v1[:, 1]), atol=1e-9)
    dt = js.twist_angle(q[~valid]) - js.twist_angle(c[~valid])
    np.testing.assert_allclose(np.angle(np.exp(1j * dt)), 0.0, atol=1e-9)
    assert np.all((c[~valid] * q[~valid]).sum(axis=1) > 0)


def test_correction_is_the_nearest_limb_on_the_boundary(rng):
    # For shortest-arc inputs the ideal is the boundary point on the same great circle.
    v = rng.standard_normal((500, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v = v[v[:, 0] < 0]
    q = js.from_limb(v)
    c = js.limb(js.ConeConstraint(90).correct(q))
    want = np.column_stack([np.zeros(len(v)), v[:, 1:] / np.linalg.norm(v[:, 1:], axis=1, keepdims=True)])
    np.testing.assert_allclose(c, want, atol=1e-12)


def test_other_rest_axis(rng):
    axis = np.array([0.0, 0.0, 1.0])
    cone = js.ConeConstraint(45, axis=axis)
    q = random_quats(rng, 2000)
    ang = np.degrees(np.arccos(np.clip(Rotation.from_quat(q).apply(axis) @ axis, -1, 1)))
    np.testing.assert_array_equal(cone.is_valid(q), ang <= 45)
    np.testing.assert_allclose(cone.swing_angle(cone.correct(q)[ang > 45]), 45, atol=1e-9)


def test_opposite_limb_and_boundary_limb():
    cone = js.ConeConstraint(90)
    opposite = js.from_limb([-1.0, 0.0, 0.0])
    assert not cone.is_valid(opposite)
    assert cone.swing_angle(cone.correct(opposite)) == pytest.approx(90.0, abs=1e-9)
    on = js.from_limb([0.0, 1.0, 0.0])
    assert cone.is_valid(on)
    np.testing.assert_array_equal(cone.correct(on), on)


def test_sign_does_not_change_validity(rng):
    q = random_quats(rng, 1000)
    cone = js.ConeConstraint(80)
    np.testing.assert_array_equal(cone.is_valid(q), cone.is_valid(-q))
    np.testing.assert_allclose(js.angle_between(cone.correct(q), cone.correct(-q)), 0.0, atol=1e-7)


@pytest.mark.parametrize("angle", [-1, 181, float("nan"), "90"])
def test_bad_range(angle):
    with pytest.raises(js.InvalidParameterError, match="max_angle_deg"):
        js.ConeConstraint(angle)
