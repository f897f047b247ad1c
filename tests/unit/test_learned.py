"""The learned constraint (local tangent-space hulls over the SOM index)."""

import numpy as np
import pytest

import jointsom as js


@pytest.fixture(scope="module")
def cone_case():
    train = js.sample_cone(3000, 90, rng=0)
    test = js.sample_sphere(4000, rng=1)
    lc = js.LearnedConstraint(20, 20, random_state=0).fit(train)
    return lc, train, test, js.ConeConstraint(90)


def test_valid_inputs_unchanged_invalid_ones_onto_the_learned_boundary(cone_case):
    lc, train, test, ideal = cone_case
    out = lc.correct(test)
    mine = lc.is_valid(test)
    np.testing.assert_array_equal(out[mine], test[mine])
    assert lc.is_valid(out).all()
    # Corrected rows sit on the learned boundary: just inside it.
    sd = lc.signed_distance(out[~mine])
    assert np.all(sd <= 1e-9) and np.all(sd > -0.05 * lc.h_)
    # Every training sample is valid.
    assert lc.is_valid(train).mean() > 0.999


def test_accuracy_against_the_true_cone(cone_case):
    lc, _, test, ideal = cone_case
    m = js.evaluate(lc, test, ideal)
    paper = js.evaluate(lc.som_, test, ideal)
    assert m["e3_mean"] < 0.015 < paper["e3_mean"]
    valid = ideal.is_valid(test)
    out = lc.correct(test)
    assert (out[valid] != test[valid]).any(axis=1).mean() < 0.02
    assert lc.is_valid(test[~valid]).mean() < 0.02


def test_signed_distance_grows_with_depth_and_distance(cone_case):
    lc, _, _, _ = cone_case
    swing = lambda deg: js.from_limb([np.cos(np.radians(deg)), np.sin(np.radians(deg)), 0.0])
    d = [float(lc.signed_distance(swing(a))) for a in (0, 30, 60, 85, 100, 130)]
    assert d == sorted(d) and d[2] < 0 < d[4]
    assert d[0] == pytest.approx(-np.radians(90), abs=0.1)
    assert d[5] == pytest.approx(np.radians(40), abs=0.05)


def test_margin_orders_the_region(cone_case):
    _, train, test, _ = cone_case
    acc = [js.LearnedConstraint(20, 20, margin=m, random_state=0).fit(train).is_valid(test).mean() for m in (0.0, 0.5, 2.0)]
    assert acc[0] < acc[1] < acc[2]


def test_paper_mode_keeps_the_paper_correction(cone_case):
    lc, train, test, _ = cone_case
    paper = js.LearnedConstraint(20, 20, mode="paper", random_state=0).fit(train)
    np.testing.assert_array_equal(paper.correct(test), lc.som_.correct(test))


def test_twist_never_seen_is_invalid(cone_case):
    lc, train, _, _ = cone_case
    twisted = js.multiply(train[:200], [np.sin(0.4), 0.0, 0.0, np.cos(0.4)])  # 46 degrees of twist
    assert lc.is_valid(twisted).mean() < 0.05


def test_errors():
    with pytest.raises(js.NotFittedError):
        js.LearnedConstraint().is_valid([0, 0, 0, 1])
    with pytest.raises(js.InvalidParameterError, match="margin"):
        js.LearnedConstraint(margin=-1).fit(js.sample_cone(50, 90, rng=0))
    with pytest.raises(js.InvalidParameterError, match="mode"):
        js.LearnedConstraint(mode="best").fit(js.sample_cone(50, 90, rng=0))
