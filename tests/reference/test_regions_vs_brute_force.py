"""Exact ideals of the non-circular regions against NumPy brute force."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js


def _dense_directions(n=400_000, seed=0):
    v = np.random.default_rng(seed).standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _angle(u, v):
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), (u * v).sum(-1))


@pytest.mark.parametrize(
    "make,inside",
    [
        (lambda: js.EllipticConeConstraint(100, 40, toward=[0, 1, 1]), None),
        (lambda: js.ConeMinusConeConstraint.kidney(), None),
    ],
)
def test_swing_region_correction_is_the_nearest_region_limb(make, inside):
    c = make()
    test = js.sample_sphere(300, rng=5)
    cloud = _dense_directions()
    cloud = cloud[c.is_valid(js.from_limb(cloud))]
    got = c.correct(test)
    assert c.is_valid(got).all()
    valid = c.is_valid(test)
    np.testing.assert_array_equal(got[valid], test[valid])
    v, g = js.limb(test[~valid]), js.limb(got[~valid])
    moved = _angle(v, g)
    brute = np.array([_angle(x, cloud).min() for x in v])
    # Never farther than any valid limb, and within the cloud's spacing.
    assert np.all(moved <= brute + 1e-9)
    assert np.all(brute - moved < 0.01)
    # The rotation itself moved exactly the limb arc (no extra twist).
    np.testing.assert_allclose(js.angle_between(test[~valid], got[~valid]), moved, atol=1e-9)
    sd = c.signed_distance(test)
    assert np.all(sd[valid] <= 1e-12) and np.all(sd[~valid] > 0)
    np.testing.assert_allclose(sd[~valid], moved, atol=1e-9)


def test_elliptic_cone_validity_rule():
    c = js.EllipticConeConstraint(60, 20)
    v = _dense_directions(20000, seed=1)
    q = js.from_limb(v)
    theta = np.arccos(np.clip(v[:, 0], -1, 1))
    phi = np.arctan2(v[:, 2], v[:, 1])
    want = (theta * np.cos(phi) / np.radians(60)) ** 2 + (theta * np.sin(phi) / np.radians(20)) ** 2 <= 1
    assert (c.is_valid(q) == want).mean() > 0.9999


def test_swing_twist_validity_and_nearest_against_random_search():
    c = js.SwingTwistConstraint(70, -20, 45)
    q = Rotation.random(60, random_state=3).as_quat()
    sw, tw = c.angles(q)
    np.testing.assert_array_equal(c.is_valid(q), (sw <= 70) & (tw >= -20) & (tw <= 45))
    got = c.correct(q)
    assert c.is_valid(got).all()
    # Random search over valid orientations: none is nearer than ours.
    rng = np.random.default_rng(4)
    cand_v = js.sample_cone_directions(40000, 70, rng)
    tau = np.radians(rng.uniform(-20, 45, len(cand_v)))
    cand = js.multiply(js.from_limb(cand_v), np.column_stack([np.sin(tau / 2), np.zeros((len(tau), 2)), np.cos(tau / 2)]))
    for i in np.flatnonzero(~c.is_valid(q)):
        ours = js.angle_between(q[i], got[i])
        best = js.angle_between(np.broadcast_to(q[i], cand.shape), cand).min()
        assert ours <= best + 1e-9
        assert ours <= js.angle_between(q[i], c.clamp_separately(q[i])) + 1e-12


def test_region_parameter_errors():
    with pytest.raises(js.InvalidParameterError, match="b_deg"):
        js.EllipticConeConstraint(30, 0)
    with pytest.raises(js.InvalidParameterError, match="twist_min"):
        js.SwingTwistConstraint(30, 20, 10)
    with pytest.raises(js.InvalidParameterError, match="hole"):
        js.ConeMinusConeConstraint(20, [1, 0, 0], 90)
