"""The paper's headline result, reproduced as the issue's acceptance states:
900 nodes, 5000 patterns, 90 degrees, 10 seeds."""

import pytest

from jointsom.paper.experiments import reproduce


@pytest.fixture(scope="module")
def headline():
    return reproduce(reps=10)


def test_headline_3d_error_is_within_the_papers_band(headline):
    p = headline["paper"]
    assert 0.048 <= p["e3_rms"] <= 0.065, p["e3_rms"]
    assert 0.040 <= p["e3_mean"] <= 0.060, p["e3_mean"]
    assert p["epochs_mean"] < 200


def test_valid_inputs_are_corrected_less_than_invalid_ones(headline):
    # The paper's discussion: valid points are moved (correction error) and
    # invalid ones over-corrected into the region; the second is larger.
    s = headline["summary"]
    assert 0 < s["valid_e3_mean"]["mean"] < s["invalid_e3_mean"]["mean"]


def test_runs_are_reproducible():
    a = reproduce(reps=1, nodes=100, patterns=500, seed=3)["paper"]["runs"][0]
    b = reproduce(reps=1, nodes=100, patterns=500, seed=3)["paper"]["runs"][0]
    a.pop("seconds"), b.pop("seconds")
    assert a == b
