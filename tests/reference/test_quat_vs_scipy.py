"""Rotation math cross-checked against scipy.spatial.transform.Rotation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

import jointsom as js
from tests.conftest import assert_quaternion_equal, random_quats, random_unit_vectors

N = 2000
TOL = 1e-12


def test_multiply_matches_scipy_composition(rng):
    a, b = random_quats(rng, N), random_quats(rng, N)
    want = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert_quaternion_equal(js.multiply(a, b), want, TOL)


def test_multiply_is_hamilton_not_just_up_to_sign(rng):
    # i * j = k in Hamilton's convention: scalar-last (1,0,0,0)*(0,1,0,0) = (0,0,1,0).
    np.testing.assert_array_equal(js.multiply([1, 0, 0, 0], [0, 1, 0, 0]), [0, 0, 1, 0])


def test_rotate_matches_scipy_apply(rng):
    q, v = random_quats(rng, N), rng.standard_normal((N, 3))
    np.testing.assert_allclose(js.rotate(q, v), Rotation.from_quat(q).apply(v), atol=TOL)


def test_rotate_broadcasts_one_quaternion(rng):
    q, v = random_quats(rng, 1)[0], rng.standard_normal((10, 3))
    np.testing.assert_allclose(js.rotate(q, v), Rotation.from_quat(q).apply(v), atol=TOL)


def test_conjugate_is_scipy_inverse(rng):
    q = random_quats(rng, N)
    assert_quaternion_equal(js.conjugate(q), Rotation.from_quat(q).inv().as_quat(), TOL)


def test_angle_between_matches_scipy_magnitude(rng):
    a, b = random_quats(rng, N), random_quats(rng, N)
    want = (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()
    np.testing.assert_allclose(js.angle_between(a, b), want, atol=1e-10)
    np.testing.assert_allclose(js.angle_between(a, -a), 0.0, atol=1e-7)


def test_normalize_and_canonical_match_scipy(rng):
    q = random_quats(rng, N) * rng.uniform(0.1, 10, (N, 1))
    np.testing.assert_allclose(js.normalize(q), q / np.linalg.norm(q, axis=1, keepdims=True), atol=TOL)
    u = js.normalize(q)
    np.testing.assert_allclose(js.canonical(u), Rotation.from_quat(u).as_quat(canonical=True), atol=TOL)


def test_canonical_rule_when_w_is_zero():
    got = js.canonical([[0.0, -1.0, 0.0, 0.0], [-0.6, 0.8, 0.0, 0.0]])
    np.testing.assert_array_equal(got, [[0.0, 1.0, 0.0, 0.0], [0.6, -0.8, 0.0, 0.0]])


def test_scalar_first_and_rotation_inputs(rng):
    q = random_quats(rng, 50)
    wxyz = q[:, [3, 0, 1, 2]]
    r = Rotation.from_quat(q)
    np.testing.assert_allclose(js.limb(wxyz, scalar_first=True), js.limb(q), atol=0)
    np.testing.assert_allclose(js.limb(r), js.limb(q), atol=TOL)
    out = js.multiply(wxyz, wxyz, scalar_first=True)
    assert_quaternion_equal(out[:, [1, 2, 3, 0]], js.multiply(q, q), 0)
    single = js.conjugate(Rotation.from_quat(q[0]))
    assert single.shape == (4,)


def test_limb_and_shortest_arc_match_scipy(rng):
    v = random_unit_vectors(rng, N)
    q = js.from_limb(v)
    assert np.all(q[:, 0] == 0.0) and np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(Rotation.from_quat(q).apply([1.0, 0, 0]), v, atol=TOL)
    # Independent construction: rotation vector along x cross v, angle between them.
    x = np.array([1.0, 0, 0])
    c = np.cross(x, v)
    angle = np.arctan2(np.linalg.norm(c, axis=1), v @ x)
    rotvec = c / np.linalg.norm(c, axis=1, keepdims=True) * angle[:, None]
    assert_quaternion_equal(q, Rotation.from_rotvec(rotvec).as_quat(), 1e-12)
    np.testing.assert_allclose(js.limb(q), v, atol=TOL)


def test_shortest_arc_about_any_axis(rng):
    axis = random_unit_vectors(rng, 1)[0]
    v = random_unit_vectors(rng, 500)
    q = js.from_limb(v, axis=axis)
    np.testing.assert_allclose(Rotation.from_quat(q).apply(axis), v, atol=TOL)
    # The arc's axis is perpendicular to both vectors.
    rv = Rotation.from_quat(q).as_rotvec()
    np.testing.assert_allclose(rv @ axis, 0.0, atol=1e-12)


def test_swing_twist_recomposes_and_separates(rng):
    axis = random_unit_vectors(rng, 1)[0]
    q = random_quats(rng, N)
    s, t = js.swing_twist(q, axis=axis)
    assert_quaternion_equal(js.multiply(s, t), q, 1e-12)
    rs, rt = Rotation.from_quat(s), Rotation.from_quat(t)
    # twist rotates about axis; swing about a perpendicular axis; swing places the limb.
    np.testing.assert_allclose(rt.apply(axis), np.broadcast_to(axis, (N, 3)), atol=1e-12)
    np.testing.assert_allclose(rs.as_rotvec() @ axis, 0.0, atol=1e-12)
    np.testing.assert_allclose(rs.apply(axis), Rotation.from_quat(q).apply(axis), atol=1e-12)
    assert np.all(s[:, 3] >= 0)


def test_twist_angle_of_composed_rotation(rng):
    angles = rng.uniform(-np.pi, np.pi, 200)
    twist = Rotation.from_rotvec(np.outer(angles, [1.0, 0, 0]))
    swing = Rotation.from_rotvec(np.column_stack([np.zeros(200), rng.uniform(-1, 1, (200, 2))]))
    q = (swing * twist).as_quat()
    got = js.twist_angle(q)
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - angles))), 0.0, atol=1e-12)


unit_quat = arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False)).filter(
    lambda a: np.linalg.norm(a) > 1e-3
)


@settings(max_examples=300, deadline=None)
@given(unit_quat, unit_quat, arrays(np.float64, 3, elements=st.floats(-10, 10, allow_nan=False)))
def test_composition_property(a, b, v):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    lhs = js.rotate(js.multiply(a, b), v)
    rhs = js.rotate(a, js.rotate(b, v))
    np.testing.assert_allclose(lhs, rhs, atol=1e-11)
    np.testing.assert_allclose(lhs, Rotation.from_quat(a).apply(Rotation.from_quat(b).apply(v)), atol=1e-11)


@settings(max_examples=300, deadline=None)
@given(unit_quat)
def test_double_cover_property(q):
    q = q / np.linalg.norm(q)
    v = np.array([0.3, -0.5, 0.8])
    np.testing.assert_allclose(js.rotate(q, v), js.rotate(-q, v), atol=1e-13)
    assert js.angle_between(q, -q) == pytest.approx(0.0, abs=1e-7)


def test_core_log_and_exp_maps_match_scipy_rotvec():
    from jointsom import _core

    rng = np.random.default_rng(11)
    q = rng.standard_normal((2000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    mu = q[0]
    t = _core.quat_log_at(tuple(mu), q)
    want = (Rotation.from_quat(mu).inv() * Rotation.from_quat(q)).as_rotvec()
    assert np.allclose(t, want, atol=1e-12)
    assert np.linalg.norm(t, axis=1).max() <= np.pi + 1e-12  # the sign nearest mu: the shorter way round
    back = _core.quat_exp_at(tuple(mu), t)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", back, q)), 1.0, atol=1e-12)
    with pytest.raises(js.InvalidQuaternionError, match="p: expected a unit quaternion"):
        _core.quat_log_at((0.0, 0.0, 0.0, 2.0), q)
