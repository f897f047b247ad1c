"""One model queried from 8 threads at once gives the single-thread answers;
numerical edges from Python."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import jointsom as js


@pytest.fixture(scope="module")
def models():
    train = js.sample_cone(3000, 90, rng=0)
    return (js.QuaternionSOM(20, 20, random_state=0).fit(train),
            js.LearnedConstraint(15, 15, random_state=0).fit(train),
            js.ConeConstraint(90))


def test_eight_threads_at_once_match_one_thread(models):
    som, lc, cone = models
    chunks = [js.sample_sphere(3000, rng=10 + i) for i in range(8)]
    calls = [som.winner, som.correct, lc.is_valid, lc.correct, lc.signed_distance, cone.correct]

    def work(q):
        return [f(q) for f in calls]

    want = [work(q) for q in chunks]
    for _ in range(3):
        with ThreadPoolExecutor(8) as ex:
            got = list(ex.map(work, chunks))
        for w, g in zip(want, got):
            for a, b in zip(w, g):
                np.testing.assert_array_equal(a, b)


def test_single_quaternions_from_many_threads(models):
    som, lc, _ = models
    qs = js.sample_sphere(400, rng=3)
    want = [(som.winner(q), bool(lc.is_valid(q))) for q in qs]
    with ThreadPoolExecutor(8) as ex:
        got = list(ex.map(lambda q: (som.winner(q), bool(lc.is_valid(q))), qs))
    assert got == want


EDGE = np.array([
    [0.0, 0.0, 0.0, 1.0],            # identity
    [0.0, 0.0, 0.0, -1.0],           # -identity
    [1.0, 0.0, 0.0, 0.0],            # 180 degrees about the rest axis (twist only)
    [0.0, 1.0, 0.0, 0.0],            # 180 degrees about y: limb exactly opposite +x
    [0.0, 0.0, 1.0, 0.0],            # 180 degrees about z: limb exactly opposite +x
    [0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)],  # limb exactly on a 90-degree cone's boundary
    [5e-324, 0.0, 0.0, 1.0],         # denormal component
    [0.0, 1e-310, 0.0, 1.0],
])


def test_q_and_minus_q_give_the_same_answers(models):
    som, lc, cone = models
    for q in EDGE:
        assert som.winner(q) == som.winner(-q)
        assert lc.is_valid(q) == lc.is_valid(-q)
        assert cone.is_valid(q) == cone.is_valid(-q)
        a, b = cone.correct(q), cone.correct(-q)
        assert abs(abs(a @ b) - 1) < 1e-12  # the same rotation
        np.testing.assert_allclose(js.quat.limb(q), js.quat.limb(-q), atol=1e-15)


def test_edges_give_finite_unit_answers(models):
    som, lc, cone = models
    for f in (som.correct, lc.correct, cone.correct, js.quat.canonical):
        out = f(EDGE)
        assert np.isfinite(out).all()
        np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1, atol=1e-12)
    s, t = js.quat.swing_twist(EDGE)
    assert np.isfinite(s).all() and np.isfinite(t).all()
    np.testing.assert_allclose(np.abs(np.sum(js.quat.multiply(s, t) * EDGE, axis=1)), 1, atol=1e-12)
    # On the boundary: valid, and returned bit for bit.
    assert cone.is_valid(EDGE[5])
    np.testing.assert_array_equal(cone.correct(EDGE[5]), EDGE[5])
    # Opposite the rest axis: corrected onto the cone, valid, deterministic.
    for q in EDGE[3:5]:
        c = cone.correct(q)
        assert cone.is_valid(c)
        np.testing.assert_array_equal(c, cone.correct(q))


def test_huge_and_denormal_components_normalise_exactly():
    q = np.array([[1e308, 1e308, 0, 0], [5e-324, 5e-324, 0, 0], [1e-200, 0, 0, 1e-200]])
    with pytest.warns(js.NonUnitQuaternionWarning):
        u = js.quat.canonical(q)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1, atol=1e-15)
    np.testing.assert_allclose(np.abs(u[0]), [np.sqrt(0.5), np.sqrt(0.5), 0, 0], atol=1e-15)
    np.testing.assert_allclose(np.abs(u[1]), [np.sqrt(0.5), np.sqrt(0.5), 0, 0], atol=1e-15)
