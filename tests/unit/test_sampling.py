import numpy as np
import pytest
from scipy import stats

import jointsom as js


def test_cone_samples_are_inside_uniform_by_area_and_one_hemisphere():
    q = js.sample_cone(20000, 90, rng=0)
    assert q.shape == (20000, 4)
    assert np.all(q[:, 0] == 0.0) and np.all(q[:, 3] >= 0)
    v = js.limb(q)
    angle = np.degrees(np.arccos(np.clip(v[:, 0], -1, 1)))
    assert angle.max() <= 90 + 1e-9
    # Uniform by area on the cap: cos(angle) is uniform on [cos R, 1].
    assert stats.kstest(v[:, 0], stats.uniform(loc=0.0, scale=1.0).cdf).pvalue > 1e-3
    # And the azimuth is uniform.
    phi = np.arctan2(v[:, 2], v[:, 1])
    assert stats.kstest(phi, stats.uniform(loc=-np.pi, scale=2 * np.pi).cdf).pvalue > 1e-3


def test_cone_about_another_axis():
    axis = np.array([0.0, 0.6, 0.8])
    q = js.sample_cone(5000, 30, rng=1, axis=axis)
    v = js.limb(q, axis=axis)
    assert np.degrees(np.arccos(np.clip(v @ axis, -1, 1))).max() <= 30 + 1e-9
    assert np.degrees(np.arccos(np.clip(v @ axis, -1, 1))).max() > 29


def test_boundary_ratio_splits_the_bands():
    n, ratio = 9000, 2.0
    q = js.sample_cone(n, 90, rng=2, boundary_ratio=ratio)
    angle = np.degrees(np.arccos(np.clip(js.limb(q)[:, 0], -1, 1)))
    boundary = angle > 45
    assert boundary.sum() == round(n * ratio / (1 + ratio))
    inner = np.cos(np.radians(angle[~boundary]))
    assert stats.kstest(inner, stats.uniform(loc=np.cos(np.radians(45)), scale=1 - np.cos(np.radians(45))).cdf).pvalue > 1e-3
    # Shuffled: the first half has about the same share of boundary rows.
    assert abs(boundary[: n // 2].mean() - 2 / 3) < 0.05


def test_same_seed_same_samples_different_seed_different():
    np.testing.assert_array_equal(js.sample_cone(100, 90, rng=7), js.sample_cone(100, 90, rng=7))
    assert not np.array_equal(js.sample_cone(100, 90, rng=7), js.sample_cone(100, 90, rng=8))
    g = np.random.default_rng(3)
    assert js.sample_sphere(10, g).shape == (10, 4)


def test_sphere_directions_are_uniform_and_skip_the_antipode():
    v = js.sample_sphere_directions(30000, rng=3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
    assert np.abs(v.mean(axis=0)).max() < 0.02
    assert stats.kstest(v[:, 0], stats.uniform(loc=-1, scale=2).cdf).pvalue > 1e-3
    q = js.sample_sphere(20000, rng=4)
    valid = js.ConeConstraint(90).is_valid(q)
    assert 0.48 < valid.mean() < 0.52


@pytest.mark.parametrize("kwargs,match", [
    (dict(n=0, max_angle_deg=90), "n >= 1"),
    (dict(n=10, max_angle_deg=200), "max_angle_deg"),
    (dict(n=10, max_angle_deg=90, boundary_ratio=-1), "boundary_ratio"),
    (dict(n=10, max_angle_deg=90, boundary_ratio=1, split=1.0), "split"),
    (dict(n=10, max_angle_deg=90, rng="x"), "rng"),
])
def test_bad_sampling_parameters(kwargs, match):
    with pytest.raises(js.InvalidParameterError, match=match):
        js.sample_cone(**kwargs)
