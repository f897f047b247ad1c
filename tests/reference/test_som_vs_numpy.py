"""The Rust SOM against a plain NumPy loop of the same protocol."""

import numpy as np
import pytest

import jointsom as js
from jointsom import _core
from tests.conftest import random_quats
from tests.reference.numpy_som import train_numpy


@pytest.mark.parametrize("rows,cols,n,range_deg,seed", [(6, 6, 300, 90, 1), (10, 10, 500, 60, 2), (5, 8, 200, 150, 3),
                                                            (4, 4, 200, 90, 4)])
def test_training_matches_numpy_bit_for_bit(rows, cols, n, range_deg, seed):
    data = js.sample_cone(n, range_deg, rng=seed)
    model = js.QuaternionSOM(rows, cols, random_state=seed, max_epochs=400).fit(data)
    init, orders = _core.training_plan(rows * cols, 0.1, n, model.n_epochs_, seed)
    w, epochs, converged = train_numpy(data, rows, cols, init, orders)
    assert epochs == model.n_epochs_
    assert converged == model.converged_
    np.testing.assert_array_equal(model.prototypes_, w)


def test_winners_match_numpy_argmin(rng):
    data = js.sample_cone(1000, 90, rng=4)
    model = js.QuaternionSOM(12, 12, random_state=4, sign="strict").fit(data)
    q = random_quats(rng, 5000)
    w = model.prototypes_
    d = ((q[:, None, :] - w[None]) ** 2).sum(-1)
    np.testing.assert_array_equal(model.winner(q), d.argmin(1))
    np.testing.assert_allclose(model.distance(q), np.sqrt(d.min(1)), rtol=1e-12)


def test_nearest_sign_mode_matches_numpy_over_both_signs(rng):
    data = js.sample_cone(1000, 90, rng=5)
    model = js.QuaternionSOM(12, 12, random_state=5).fit(data)
    q = random_quats(rng, 3000)
    w = model.prototypes_
    dp = ((q[:, None, :] - w[None]) ** 2).sum(-1).min(1)
    dm = ((-q[:, None, :] - w[None]) ** 2).sum(-1).min(1)
    np.testing.assert_allclose(model.distance(q) ** 2, np.minimum(dp, dm), rtol=1e-12)
    np.testing.assert_array_equal(model.winner(q), model.winner(-q))


def test_quantization_and_topographic_error_match_numpy():
    data = js.sample_cone(800, 90, rng=6)
    model = js.QuaternionSOM(10, 10, random_state=6, sign="strict").fit(data)
    w = model.prototypes_
    d = ((data[:, None, :] - w[None]) ** 2).sum(-1)
    assert model.quantization_error(data) == pytest.approx(np.sqrt(d.min(1)).mean(), rel=1e-12)
    best2 = np.argsort(d, axis=1, kind="stable")[:, :2]
    r, c = np.divmod(best2, 10)
    cheb = np.maximum(np.abs(r[:, 0] - r[:, 1]), np.abs(c[:, 0] - c[:, 1]))
    assert model.topographic_error(data) == pytest.approx((cheb > 1).mean(), abs=1e-12)
