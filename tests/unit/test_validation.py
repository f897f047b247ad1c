"""Bad quaternion input: each case one clear, specific error."""

import warnings

import numpy as np
import pytest

import jointsom as js


@pytest.mark.parametrize(
    "bad,match",
    [
        ([[0.0, 0.0, np.nan, 1.0]], r"row 0 .* NaN or infinity"),
        ([[0.0, 0.0, 0.0, 1.0], [np.inf, 0.0, 0.0, 1.0]], r"row 1 .* NaN or infinity"),
        ([[0.0, 0.0, 0.0, 0.0]], r"row 0 is all zeros"),
        (np.zeros((5, 3)), r"shape \(n, 4\) or \(4,\), got shape \(5, 3\)"),
        (np.zeros((0, 4)), r"at least one quaternion .* empty"),
        ([], r"at least one quaternion .* empty"),
        (np.zeros((2, 2, 4)), r"got shape \(2, 2, 4\)"),
        ([[1, 0, 0], [1, 0, 0, 0]], r"(?i)could not read|ragged"),
    ],
)
def test_bad_quaternions_raise_invalid_quaternion_error(bad, match):
    with pytest.raises(js.InvalidQuaternionError, match=match):
        js.limb(bad)
    assert issubclass(js.InvalidQuaternionError, ValueError)


@pytest.mark.parametrize("bad", ["1,0,0,0", np.array([[1 + 1j, 0, 0, 0]]), np.array([["a", "b", "c", "d"]])])
def test_non_numeric_quaternions_raise_type_error(bad):
    with pytest.raises(js.QuaternionTypeError, match="numeric"):
        js.limb(bad)
    assert issubclass(js.QuaternionTypeError, TypeError)


def test_error_message_names_convention():
    with pytest.raises(js.InvalidQuaternionError, match=r"scalar-last \(x, y, z, w\)"):
        js.limb(np.zeros((5, 3)))


def test_non_unit_rows_are_normalised_with_one_counting_warning():
    q = np.array([[0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0], [0.0, 3.0, 0.0, 0.0]])
    with pytest.warns(js.NonUnitQuaternionWarning, match=r"2 of 3 quaternions"):
        out = js.canonical(q)
    np.testing.assert_array_equal(out, [[0, 0, 0, 1], [0, 0, 0, 1], [0, 1, 0, 0]])


def test_unit_rows_raise_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        js.limb(js.sample_cone(100, 90, rng=0))


def test_integer_input_is_accepted():
    np.testing.assert_array_equal(js.limb([0, 0, 0, 1]), [1.0, 0.0, 0.0])


def test_normalize_rejects_zero_and_keeps_input():
    q = np.array([[0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 0.0]])
    before = q.copy()
    with pytest.raises(js.InvalidQuaternionError, match="row 1"):
        js.normalize(q)
    np.testing.assert_array_equal(q, before)


def test_huge_and_denormal_quaternions_normalise():
    out = js.normalize([[1e300, 0.0, 0.0, 1e300], [0.0, 5e-324, 0.0, 0.0]])
    np.testing.assert_allclose(out, [[2**-0.5, 0, 0, 2**-0.5], [0, 1, 0, 0]], atol=1e-15)


def test_bad_axis_is_a_parameter_error():
    with pytest.raises(js.InvalidQuaternionError, match="all zeros"):
        js.limb([0, 0, 0, 1], axis=[0, 0, 0])
    with pytest.raises(js.InvalidParameterError, match="one 3-vector"):
        js.limb([0, 0, 0, 1], axis=[[1, 0, 0], [0, 1, 0]])
