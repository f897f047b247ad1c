"""``LearnedConstraint.signed_distance`` and ``hull_distance`` along
geodesics through the learned boundary.

The contract (``learned.py``, ``jointsom_core::learned``): outside the local
hulls the signed distance is the hull distance less ``margin * h_``
(negative in the margin band); inside them (hull distance below
``1e-3 * h_``) it is minus ``margin * h_`` and the angle to the nearest
boundary sample; ``is_valid`` is ``hull_distance <= margin * h_`` (within
``BOUNDARY_TOL``). The data are a 60-degree cone of limb directions, so the
true boundary is known: a swing of ``theta`` about an axis perpendicular to
the rest axis is ``theta - 60 degrees`` from it.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js

R_DEG = 60.0
STEP = 0.002  # radians between points on a path (about h / 18)
THETAS = np.arange(0.0, np.radians(95.0), STEP)
AZIMUTHS = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
INSIDE = 1e-3  # hull distances below INSIDE * h_ count as inside (jointsom_core::learned::INSIDE)


@pytest.fixture(scope="module", params=[0.0, 0.5, 2.0], ids=lambda m: f"margin{m}")
def fitted(request):
    train = js.sample_cone(601, R_DEG, rng=3)
    return js.LearnedConstraint(10, 10, margin=request.param, random_state=0).fit(train)


def radial_path(azimuth):
    """From the cone's centre (the identity) straight out through its rim:
    swings of THETAS about a rest-perpendicular axis, scalar-last."""
    axis = np.array([0.0, -np.sin(azimuth), np.cos(azimuth)])
    return Rotation.from_rotvec(THETAS[:, None] * axis).as_quat()


@pytest.fixture(scope="module")
def paths(fitted):
    """Per azimuth: (q, signed distance, hull distance, is_valid)."""
    out = []
    for az in AZIMUTHS:
        q = radial_path(az)
        out.append((q, fitted.signed_distance(q), fitted.hull_distance(q), fitted.is_valid(q)))
    return out


def angles_to_nearest(q, targets):
    """Rotation angle from each q to its nearest target, by scipy."""
    t = Rotation.from_quat(targets)
    return np.array([(t.inv() * Rotation.from_quat(x)).magnitude().min() for x in q])


def test_sign_changes_exactly_where_validity_changes(fitted, paths):
    for q, sd, _, valid in paths:
        np.testing.assert_array_equal(valid, sd <= js.BOUNDARY_TOL)
        # Each path starts inside (the data's centre) and ends outside.
        assert valid[0] and not valid[-1]
    rnd = Rotation.random(3000, random_state=5).as_quat()
    np.testing.assert_array_equal(fitted.is_valid(rnd), fitted.signed_distance(rnd) <= js.BOUNDARY_TOL)


def test_hull_distance_within_the_margin_iff_valid(fitted, paths):
    near = (Rotation.from_quat(fitted.samples_[::3])
            * Rotation.from_rotvec(np.random.default_rng(2).normal(size=(201, 3)) * 0.05)).as_quat()
    rnd = Rotation.random(3000, random_state=6).as_quat()
    for q in [p[0] for p in paths] + [near, rnd]:
        lim = fitted.margin * fitted.h_ + js.BOUNDARY_TOL
        np.testing.assert_array_equal(fitted.hull_distance(q) <= lim, fitted.is_valid(q))


@pytest.mark.parametrize("margin", [0.5, 2.0])
def test_continuous_where_validity_changes(margin):
    # With a margin the boundary lies in the band outside the hulls, where
    # the value is the hull distance less the margin: consecutive points
    # STEP apart differ by at most about STEP there (measured: 1.0 STEP).
    train = js.sample_cone(601, R_DEG, rng=3)
    lc = js.LearnedConstraint(10, 10, margin=margin, random_state=0).fit(train)
    crossings = 0
    for az in AZIMUTHS:
        q = radial_path(az)
        sd, valid = lc.signed_distance(q), lc.is_valid(q)
        for i in np.flatnonzero(valid[1:] != valid[:-1]):
            crossings += 1
            assert abs(sd[i + 1] - sd[i]) <= 2 * STEP, (az, i, sd[i], sd[i + 1])
            assert sd[i] <= 0 < sd[i + 1] or sd[i + 1] <= 0 < sd[i]
    assert crossings >= len(AZIMUTHS)


def test_monotone_along_radial_paths_within_h(fitted, paths):
    # Moving straight out of a convex region never gets deeper, up to the
    # documented accuracy h_ (the inside value jumps up by the depth of the
    # nearest boundary sample where the hulls end; measured at most 0.53 h_
    # downwards anywhere).
    for _, sd, _, _ in paths:
        drop = np.maximum.accumulate(sd) - sd
        assert drop.max() <= fitted.h_, drop.max() / fitted.h_
    # And over the whole path it rises by the path's length past the region.
    for _, sd, _, _ in paths:
        assert sd[-1] - sd[0] > np.radians(95.0) - 4 * fitted.h_


def test_inside_the_hulls_minus_margin_and_the_depth_of_the_nearest_boundary_sample(fitted, paths):
    boundary = fitted._inner.boundary_samples()
    mh = fitted.margin * fitted.h_
    inside = 0
    for q, sd, hd, _ in paths:
        m = hd < INSIDE * fitted.h_
        inside += m.sum()
        np.testing.assert_allclose(sd[m], -(mh + angles_to_nearest(q[m], boundary)), rtol=0, atol=1e-12)
        # Outside the hulls: the hull distance less the margin.
        np.testing.assert_allclose(sd[~m], hd[~m] - mh, rtol=0, atol=1e-15)
    assert inside > len(AZIMUTHS) * 300  # most of each path lies inside


def test_boundary_samples_are_the_samples_on_the_rim(fitted):
    # The depth is measured to these: training samples (bit for bit) lying
    # along the true rim of the cone, all the samples right at it included.
    boundary = fitted._inner.boundary_samples()
    samples = fitted.samples_
    idx = [int(np.flatnonzero((samples == b).all(axis=1))[0]) for b in boundary]
    assert len(set(idx)) == len(boundary) > 20
    swing = js.ConeConstraint(R_DEG).swing_angle(samples, degrees=False)
    rim = np.radians(R_DEG)
    assert swing[idx].min() > rim - 2.5 * fitted.h_
    at_rim = np.flatnonzero(swing > rim - 0.25 * fitted.h_)
    assert len(at_rim) > 5 and set(at_rim) <= set(idx)


def test_close_to_the_true_cone_distance(fitted, paths):
    # Against the exact distance theta - 60 degrees, after adding back the
    # margin: outside within 2.5 h_ (the samples lie up to ~2 h_ inside the
    # true rim), inside within 3.5 h_ (the depth is to the nearest boundary
    # sample, and those lie up to ~2 h_ inside the rim, ~4 h_ apart).
    truth = THETAS - np.radians(R_DEG)
    for _, sd, hd, valid in paths:
        err = (sd + fitted.margin * fitted.h_ - truth) / fitted.h_
        assert np.abs(err[~valid]).max() <= 2.5
        assert np.abs(err).max() <= 3.5
