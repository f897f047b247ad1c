"""The learned constraint's documented attributes, computed independently,
and properties of its corrections that hold whatever the algorithm:

- ``is_valid(correct(q))``;
- ``correct(q) == q`` bit for bit when ``q`` is valid;
- ``dot(correct(q), q) >= 0`` (the answer in the hemisphere of ``q``);
- the correction is no farther from ``q`` than ``q``'s nearest training
  sample (that sample is valid, and the correction is documented as the
  nearest valid point, or up to ``1e-3 * h_`` past it inside the region),
  for queries near the data (see the measured limits at
  :data:`NEAREST_WITHIN` and the pinned failures at the end);
- batches give the single-query answers (the batch hints change nothing).

Brute force is numpy and scipy over all pairs of samples; nothing here
repeats the core's algorithm.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import jointsom as js

#: How far past the boundary a correction may go, in h_ (the documented
#: 1e-3, with a relative 1e-9 and rounding on top).
OVERSHOOT = 1.00001e-3


def slack(lc):
    """How far (in h_) a correction may lie beyond the nearest valid point:
    the overshoot; at margin 0, the documented known limit of ``correct``
    (a long step landing up to about 0.7 h_ deeper). There the hulls of
    swing-only data are flat, and queries in their plane (x = 0) landed up
    to 0.54 h_ deeper than their nearest sample (186 of 4169 within 8 h_)."""
    return 0.7 if lc.margin == 0 else OVERSHOOT


PROPS = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow])


def pairwise_angles(q):
    """Rotation angle between every pair of rows, by scipy (diagonal inf)."""
    r = Rotation.from_quat(q)
    a = np.stack([(r[i].inv() * r).magnitude() for i in range(len(q))])
    np.fill_diagonal(a, np.inf)
    return a


def angles(q, targets):
    """Rotation angle from one q to every target, by scipy."""
    return (Rotation.from_quat(targets).inv() * Rotation.from_quat(q)).magnitude()


def nearest_angle(q, samples):
    """Rotation angle from each row of q to its nearest sample: candidates
    by the 4-D dot product (the angle falls as |dot| grows), the angle of
    the best three by scipy."""
    q = np.atleast_2d(q)
    top = np.argsort(-np.abs(q @ samples.T), axis=1)[:, :3]
    r = Rotation.from_quat(q)
    return np.min([(Rotation.from_quat(samples[top[:, j]]).inv() * r).magnitude() for j in range(3)], axis=0)


def moved_by(q, c):
    return (Rotation.from_quat(q).inv() * Rotation.from_quat(c)).magnitude()


# -- data ------------------------------------------------------------------------------


@functools.cache
def cone_data():
    """401 limb directions in a 60-degree cone (an odd count: one median),
    every third row negated and a few off unit length."""
    q = js.sample_cone(401, 60, rng=1)
    q[::3] *= -1
    q[5:9] *= 1.5
    return q


def unit(q):
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@functools.cache
def swing_twist_data():
    """Swing up to 50 degrees and twist in [-40, 40] degrees: a 3-D set."""
    ideal = js.SwingTwistConstraint(50, -40, 40)
    q = Rotation.random(20_000, random_state=5).as_quat()
    return np.ascontiguousarray(q[ideal.is_valid(q)][:900])


@functools.cache
def kidney_data():
    q = js.sample_cone(3000, 80, rng=9)
    return np.ascontiguousarray(q[js.ConeMinusConeConstraint.kidney().is_valid(q)][:500])


@functools.cache
def fitted(name):
    if name.startswith("cone"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", js.NonUnitQuaternionWarning)  # (the rows off unit length)
            return js.LearnedConstraint(8, 8, margin=float(name.split("-")[1]), random_state=0).fit(cone_data())
    if name == "kidney":
        return js.LearnedConstraint(8, 8, random_state=1).fit(kidney_data())
    if name.startswith("swing-twist"):
        margin = float(name.split("-")[2])
        return js.LearnedConstraint(6, 6, 4, k=32, margin=margin, random_state=2).fit(swing_twist_data())
    raise KeyError(name)


# -- documented attributes ---------------------------------------------------------------


def test_samples_are_the_training_rotations_unit_aligned_and_scalar_last():
    data = cone_data()
    lc = fitted("cone-0.5")
    s = lc.samples_
    assert s.shape == data.shape and s.dtype == np.float64 and s.flags.c_contiguous
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0, rtol=0, atol=1e-15)
    # The same rotations, row by row: +-1 times the normalised input.
    u = unit(data)
    sign = np.sign((s * u).sum(axis=1))
    np.testing.assert_allclose(s, sign[:, None] * u, rtol=0, atol=1e-15)
    assert (sign == -1).any()  # the negated rows of the input were flipped back...
    # ... into one hemisphere: rotations at most 60 degrees from the identity
    # are at most 120 degrees apart, so aligned 4-vectors have dot >= 1/2.
    assert (s @ s.T).min() > 0.49
    # Scalar-last even when fitted from scalar-first input or Rotation objects.
    with pytest.warns(js.NonUnitQuaternionWarning):
        first = js.LearnedConstraint(8, 8, random_state=0).fit(data[:, [3, 0, 1, 2]], scalar_first=True)
    np.testing.assert_array_equal(first.samples_, s)
    rot = js.LearnedConstraint(8, 8, random_state=0).fit(Rotation.from_quat(data))
    np.testing.assert_allclose(rot.samples_, s, rtol=0, atol=1e-15)


def test_h_and_locality_are_the_nearest_neighbour_statistics_of_the_samples():
    lc = fitted("cone-0.5")
    a = pairwise_angles(lc.samples_)
    a.sort(axis=1)
    # h_: the median angle from each sample to its nearest other sample.
    assert lc.h_ == pytest.approx(np.median(a[:, 0]), rel=1e-12)
    # locality_: the 95th percentile of the angle to the k-th nearest. (The
    # core searches the k nearest among the samples of the nodes within
    # `reach` of each sample's winner; on this map they hold every sample's
    # true k nearest, checked here, so the two statistics must agree.)
    order = np.argsort(pairwise_angles(lc.samples_), axis=1)[:, : lc.k]
    rc = np.stack(np.divmod(np.arange(lc.rows * lc.cols), lc.cols), axis=1)
    win = rc[lc.som_.winner(lc.samples_)]
    assert (np.abs(rc[lc.owners_][order] - win[:, None, :]).max(axis=(1, 2)) <= lc.reach).all()
    assert lc.locality_ == pytest.approx(np.percentile(a[:, lc.k - 1], 95, method="lower"), rel=1e-12)
    assert lc.h_ < lc.locality_ < 10 * lc.h_


def test_the_map_and_owners_are_a_plain_som_fit_on_the_samples():
    lc = fitted("cone-0.5")
    som = lc.som_
    assert isinstance(som, js.QuaternionSOM) and som.shape_ == (8, 8, 1)
    assert (som.tol, som.random_state) == (lc.tol, lc.random_state)
    alone = js.QuaternionSOM(8, 8, random_state=0, tol=lc.tol).fit(lc.samples_)
    np.testing.assert_array_equal(som.prototypes_, alone.prototypes_)
    assert lc.owners_.dtype == np.uint32 and lc.owners_.shape == (len(lc.samples_),)
    np.testing.assert_array_equal(lc.owners_, alone.training_winners_)
    assert lc.n_features_in_ == 4
    np.testing.assert_array_equal(lc.axis_, [1.0, 0.0, 0.0])
    assert js.LearnedConstraint(4, 4, axis=(0, 3, 4)).fit(lc.samples_).axis_.tolist() == [0.0, 0.6, 0.8]


def test_calibration_is_none_after_fit_and_records_what_calibrate_measured():
    lc = js.LearnedConstraint(6, 6, random_state=3).fit(unit(cone_data()))
    assert lc.calibration_ is None
    lc.calibrate(0.9, folds=4)
    n = len(lc.samples_)
    assert lc.calibration_ == {"recall": 0.9, "parts": 4, "split": "4 contiguous blocks",
                               "margin": lc.margin, "margin_deg": float(np.degrees(lc.margin * lc.h_)),
                               "held_out": n}
    groups = np.arange(n) % 3
    lc.calibrate(0.8, groups=groups)
    assert lc.calibration_["split"] == "groups" and lc.calibration_["parts"] == 3
    assert lc.calibration_["held_out"] == n and lc.calibration_["margin"] == lc.margin
    assert lc.fit(unit(cone_data())).calibration_ is None


def test_som_attributes_describe_the_training_run():
    data = unit(cone_data())
    som = js.QuaternionSOM(5, 6, random_state=11).fit(data)
    protos = som.prototypes_
    assert protos.shape == (30, 4) and som.shape_ == (5, 6, 1)
    # Not normalised: nodes are running means of unit rows.
    norms = np.linalg.norm(protos, axis=1)
    assert norms.max() <= 1.0 + 1e-12 and norms.min() < 1.0 - 1e-6
    assert (som.seed_, som.n_train_, som.n_features_in_) == (11, len(data), 4)
    assert isinstance(som.fit_seconds_, float) and som.fit_seconds_ >= 0
    w = som.training_winners_
    assert w.shape == (len(data),) and w.dtype == np.uint32 and w.max() < 30
    # Converged by the paper's rule (tol 0): no winner changed in the last
    # epoch, and only from the final neighbourhood on (epoch 30).
    assert som.converged_ and som.changed_last_ == 0 and 31 <= som.n_epochs_ < som.max_epochs


@pytest.mark.parametrize("max_epochs", [45, 60])
def test_changed_last_counts_the_winners_that_changed_in_the_last_epoch(max_epochs):
    # Cut short of convergence: the run one epoch shorter is this run's
    # prefix (same seed), so its last winners are this run's second-to-last.
    data = js.sample_cone(1200, 90, rng=2)
    full = js.QuaternionSOM(4, 4, random_state=5, max_epochs=max_epochs).fit(data)
    cut = js.QuaternionSOM(4, 4, random_state=5, max_epochs=max_epochs - 1).fit(data)
    assert not full.converged_ and full.n_epochs_ == max_epochs
    assert full.changed_last_ == int((full.training_winners_ != cut.training_winners_).sum()) > 0


# -- properties of corrections --------------------------------------------------------------

MODELS = ["cone-0.0", "cone-0.5", "cone-2.0", "kidney", "swing-twist-0.5", "swing-twist-2.0"]

#: How far from its nearest training sample (in h_) a query may be for the
#: "no farther than the nearest sample" property: within it the property
#: held (up to ``slack``) for every one of 20,000 measured queries per model
#: (near the data, in its plane and anywhere). Beyond it some corrections
#: end on a boundary point farther than the nearest sample: see the pinned
#: failures at the end.
NEAREST_WITHIN = 8.0

unit_floats = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def query(draw):
    """(model name, one unit quaternion): anywhere on the sphere (a third of
    them with x = 0: the plane of the swing-only data), or near a training
    sample (within 12 h_, either sign)."""
    name = draw(st.sampled_from(MODELS))
    lc = fitted(name)
    if draw(st.booleans()):
        v = np.array([draw(unit_floats) for _ in range(4)])
        if draw(st.integers(0, 2)) == 0:
            v[0] = 0.0
        if np.linalg.norm(v) < 1e-3:
            v = np.array([0.0, 0.0, 0.0, 1.0])
    else:
        s = lc.samples_[draw(st.integers(0, len(lc.samples_) - 1))]
        d = np.array([draw(unit_floats) for _ in range(3)])
        d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-3 else np.array([0.0, 1.0, 0.0])
        step = Rotation.from_rotvec(d * draw(st.floats(0.0, 12.0)) * lc.h_)
        v = (Rotation.from_quat(s) * step).as_quat()
        if draw(st.booleans()):
            v = -v
    return name, np.ascontiguousarray(v / np.linalg.norm(v))


@PROPS
@given(query())
def test_corrections_are_valid_unchanged_when_valid_and_in_the_query_hemisphere(case):
    name, q = case
    lc = fitted(name)
    c = lc.correct(q)
    assert c.shape == (4,) and np.isfinite(c).all()
    assert lc.is_valid(c), (name, q, c)
    if lc.is_valid(q):
        assert c.tobytes() == q.tobytes()
    assert np.dot(c, q) >= 0.0
    np.testing.assert_allclose(np.linalg.norm(c), 1.0, atol=1e-12)
    # A valid answer is its own correction.
    assert lc.correct(c).tobytes() == c.tobytes()


@PROPS
@given(query())
def test_a_correction_is_no_farther_than_the_nearest_training_sample(case):
    name, q = case
    lc = fitted(name)
    near = nearest_angle(q, lc.samples_)[0]
    assert near == pytest.approx(angles(q, lc.samples_).min(), abs=1e-15)
    if near > NEAREST_WITHIN * lc.h_:
        return
    moved = angles(q, lc.correct(q)[None])[0]
    assert moved <= near + slack(lc) * lc.h_, (name, moved / lc.h_, near / lc.h_)


@st.composite
def walk(draw):
    """(model name, a batch): a walk of steps up to h_ long from a query (a
    recorded motion: neighbouring frames close together, as the batch
    hints expect), through the boundary and back."""
    name, q = draw(query())
    h = fitted(name).h_
    step = st.tuples(unit_floats, unit_floats, unit_floats, st.floats(0.0, 1.0))
    steps = draw(st.lists(step, min_size=1, max_size=120))
    r = Rotation.from_quat(q)
    out = [q]
    for x, y, z, t in steps:
        d = np.array([x, y, z])
        if np.linalg.norm(d) > 1e-3:
            r = r * Rotation.from_rotvec(d / np.linalg.norm(d) * t * h)
        out.append(r.as_quat())
    return name, np.array(out)


scattered = st.tuples(st.sampled_from(MODELS), st.lists(query(), min_size=1, max_size=24)).map(
    lambda c: (c[0], np.array([q for _, q in c[1]])))


@PROPS
@given(st.one_of(scattered, walk()))
def test_batches_answer_as_single_queries(batch):
    name, q = batch
    lc = fitted(name)
    batch_c, batch_v = lc.correct(q), lc.is_valid(q)
    for i, row in enumerate(q):
        assert lc.correct(row).tobytes() == batch_c[i].tobytes()
        assert lc.is_valid(row) == batch_v[i]


def test_properties_hold_on_a_dense_sweep():
    # The same properties without Hypothesis' choice of cases: 4000
    # queries per model, near the data, in its plane and anywhere.
    rng = np.random.default_rng(4)
    for name in MODELS:
        lc = fitted(name)
        s = lc.samples_[rng.integers(0, len(lc.samples_), 2000)]
        d = rng.normal(size=(2000, 3))
        r = (d / np.linalg.norm(d, axis=1, keepdims=True)) * rng.uniform(0, 12, (2000, 1)) * lc.h_
        flat = rng.normal(size=(1000, 4))
        flat[:, 0] = 0.0  # in the plane of the swing-only data
        q = np.concatenate([(Rotation.from_quat(s) * Rotation.from_rotvec(r)).as_quat(), unit(flat),
                            Rotation.random(1000, random_state=int(rng.integers(1 << 30))).as_quat()])
        q[::2] *= -1
        c = lc.correct(q)
        valid = lc.is_valid(q)
        assert lc.is_valid(c).all(), name
        np.testing.assert_array_equal(c[valid], q[valid])
        assert ((c * q).sum(axis=1) >= 0).all(), name
        near = nearest_angle(q, lc.samples_)
        moved = moved_by(q, c)
        check = near <= NEAREST_WITHIN * lc.h_
        assert check.sum() > 1000
        assert (moved[check] <= near[check] + slack(lc) * lc.h_).all(), (name, ((moved - near)[check] / lc.h_).max())


# -- pinned failures of "no farther than the nearest sample" ---------------------------------


@pytest.mark.xfail(strict=True, reason="learned/correct.rs correct(): far queries end on a boundary point farther than "
                   "their nearest training sample (up to ~1.4 h_ farther on this map)")
def test_far_queries_are_corrected_no_farther_than_their_nearest_sample():
    lc = js.LearnedConstraint(10, 10, random_state=1).fit(js.sample_cone(601, 60, rng=3))
    q = Rotation.random(20_000, random_state=2).as_quat()
    near = nearest_angle(q, lc.samples_)
    moved = moved_by(q, lc.correct(q))
    assert (moved <= near + OVERSHOOT * lc.h_).all()


@pytest.mark.xfail(strict=True, reason="learned/correct.rs correct(): at margin 0, ~3% of invalid 3-D queries within 8 h_ "
                   "of the data land deeper than their nearest sample (the docstring's known limit says rarely)")
def test_margin_zero_corrections_land_deeper_than_the_nearest_sample_only_rarely():
    # correct()'s docstring: "rarely (0 to 4 of about 2000 invalid cone
    # queries per trained map) a long step lands past a boundary that its
    # path crossed earlier, up to about 0.7 * h_ deeper".
    lc = js.LearnedConstraint(6, 6, 4, k=32, margin=0.0, random_state=2).fit(swing_twist_data())
    rng = np.random.default_rng(0)
    s = lc.samples_[rng.integers(0, len(lc.samples_), 3000)]
    d = rng.normal(size=(3000, 3))
    q = (Rotation.from_quat(s) * Rotation.from_rotvec(
        d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0, 8, (3000, 1)) * lc.h_)).as_quat()
    q = q[~lc.is_valid(q)]
    near = nearest_angle(q, lc.samples_)
    moved = moved_by(q, lc.correct(q))
    assert len(q) > 1000
    assert (moved <= near + 0.7 * lc.h_).all()  # the documented depth holds...
    assert np.mean(moved > near + OVERSHOOT * lc.h_) <= 4 / 2000  # ... the documented rarity does not
