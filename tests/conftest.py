import numpy as np
import pytest


def assert_quaternion_equal(a, b, atol=1e-12):
    """Equal as rotations: q and -q count as the same (pytransform3d's habit)."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    assert a.shape == b.shape, (a.shape, b.shape)
    d = np.minimum(np.abs(a - b).max(axis=1), np.abs(a + b).max(axis=1))
    worst = int(np.argmax(d))
    assert d[worst] <= atol, f"row {worst}: {a[worst]} vs {b[worst]} (diff {d[worst]:.3g})"


def random_quats(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_unit_vectors(rng, n):
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
