import numpy as np
import pytest

import jointsom as js


def test_ideal_model_scores_zero():
    test = js.sample_sphere(2000, rng=0)
    cone = js.ConeConstraint(90)
    m = js.evaluate(cone, test, cone)
    assert m["mse"] == 0 and m["e3_mean"] == 0 and m["e3_rms"] == 0
    assert m["valid"]["n"] + m["invalid"]["n"] == 2000


def test_identity_model_error_is_only_on_invalid_inputs():
    test = js.sample_sphere(4000, rng=1)
    cone = js.ConeConstraint(90)
    m = js.evaluate(lambda q: q, test, cone)
    assert m["valid"]["e3_mean"] == 0
    # Independent: tip distance between v and its projection onto the boundary circle.
    v = js.limb(test)
    inv = v[:, 0] < 0
    proj = np.column_stack([np.zeros(inv.sum()), v[inv, 1:] / np.linalg.norm(v[inv, 1:], axis=1, keepdims=True)])
    want = np.linalg.norm(v[inv] - proj, axis=1)
    assert m["invalid"]["e3_mean"] == pytest.approx(want.mean(), rel=1e-10)
    assert m["invalid"]["e3_rms"] == pytest.approx(np.sqrt((want**2).mean()), rel=1e-10)
    assert m["mse_per_component"] == pytest.approx(m["mse"] / 4)


def test_sign_flip_of_the_model_output_does_not_count_as_error():
    test = js.sample_sphere(500, rng=2)
    cone = js.ConeConstraint(90)
    m = js.evaluate(lambda q: -cone.correct(q), test, cone)
    assert m["mse"] == 0


def test_wrong_number_of_corrections_is_an_error():
    test = js.sample_sphere(10, rng=3)
    with pytest.raises(js.InvalidParameterError, match="returned 9 corrections for 10"):
        js.evaluate(lambda q: q[:-1], test, js.ConeConstraint(90))
