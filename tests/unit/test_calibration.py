"""``LearnedConstraint.calibrate`` on motion-like data: a smooth trajectory
of orientations, densely sampled in time, where a frame's neighbours in
time are far closer than any other pass of the trajectory. Held-out parts
must be contiguous blocks (or explicit groups): interleaved folds would
hold out frames whose neighbours are trained on, and give a far too small
margin.

The held-out recall is recomputed here by refitting each part by hand. The
maps use ``reach=7`` on an 8 x 8 lattice, a candidate search that covers
every node, so a hull distance does not depend on the map's seed and the
refits here give the same distances as calibrate's own, whatever seeds
either uses.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js

N = 1200
FOLDS = 5
PARAMS = dict(rows=8, cols=8, reach=7, random_state=5)


@pytest.fixture(scope="module")
def trajectory():
    # A Lissajous path of rotation vectors (up to about 60 degrees), 1200
    # frames: consecutive frames are about 1.5 degrees apart, passes of the
    # path much farther.
    t = np.arange(N) / N
    rotvec = np.stack([0.9 * np.sin(2 * np.pi * 7 * t + 0.3), 0.7 * np.sin(2 * np.pi * 5 * t),
                       0.5 * np.sin(2 * np.pi * 3 * t + 1.0)], axis=1)
    return Rotation.from_rotvec(rotvec).as_quat()


def _contiguous_labels(n, parts):
    """Block labels built from ``array_split`` (not from calibrate's formula)."""
    return np.concatenate([np.full(len(b), i) for i, b in enumerate(np.array_split(np.arange(n), parts))])


def _held_out_scores(q, labels, seed):
    """For each part: refit on the rest, and the held-out rows' hull
    distances in units of that refit's ``h_``; pooled, and the refits."""
    scores, refits = [], []
    for i, g in enumerate(np.unique(labels)):
        held = labels == g
        part = js.LearnedConstraint(**{**PARAMS, "random_state": seed + i}).fit(q[~held])
        scores.append(part.hull_distance(q[held]) / part.h_)
        refits.append((part, held))
    return np.concatenate(scores), refits


def _degrees(model):
    return float(np.degrees(model.margin * model.h_))


def test_calibrate_reaches_the_requested_recall_on_held_out_contiguous_blocks(trajectory):
    q = trajectory
    labels = _contiguous_labels(N, FOLDS)
    scores, refits = _held_out_scores(q, labels, seed=1000)
    assert len(scores) == N
    for recall in (0.8, 0.95):
        lc = js.LearnedConstraint(**PARAMS).fit(q).calibrate(recall, folds=FOLDS)
        assert lc.calibration_ == {"recall": recall, "parts": FOLDS, "split": f"{FOLDS} contiguous blocks",
                                   "margin": lc.margin, "margin_deg": float(np.degrees(lc.margin * lc.h_)),
                                   "held_out": N}
        # The margin is one of the held-out scores recomputed here, and at
        # it `recall` of the held-out rows are accepted, not more than two
        # rows beyond that (np.quantile's "higher" rule may pick the next
        # score up).
        assert lc.margin in scores
        assert recall <= np.mean(scores <= lc.margin) <= recall + 2 / N
        # The same through the public answer: each refit at that margin
        # accepts its held-out block (up to the rounding of margin * h_ on
        # the one sample at the quantile).
        accepted = 0
        for part, held in refits:
            part.margin = lc.margin
            accepted += int(part.is_valid(q[held]).sum())
        assert abs(accepted / N - np.mean(scores <= lc.margin)) <= 1 / N
        assert recall - 1 / N <= accepted / N <= recall + 0.01


def test_folds_equal_explicit_groups_of_the_same_contiguous_blocks(trajectory):
    q = trajectory
    by_folds = js.LearnedConstraint(**PARAMS).fit(q).calibrate(0.9, folds=FOLDS)
    by_groups = js.LearnedConstraint(**PARAMS).fit(q).calibrate(0.9, groups=_contiguous_labels(N, FOLDS))
    assert _degrees(by_folds) == _degrees(by_groups)
    assert by_folds.calibration_["recall"] == by_groups.calibration_["recall"] == 0.9
    # ...and the same held-out recall, measured on refits made here.
    scores, _ = _held_out_scores(q, _contiguous_labels(N, FOLDS), seed=4000)
    assert np.mean(scores <= by_folds.margin) == np.mean(scores <= by_groups.margin) >= 0.9
    assert by_groups.calibration_["split"] == "groups" and by_groups.calibration_["parts"] == FOLDS
    # Group labels need not be 0..k-1 nor sorted by value: strings in blocks.
    names = np.array(["walk", "jump", "kick", "run", "sit"])[_contiguous_labels(N, FOLDS)]
    by_names = js.LearnedConstraint(**PARAMS).fit(q).calibrate(0.9, groups=names)
    assert _degrees(by_names) == pytest.approx(_degrees(by_folds), rel=1e-12)


def test_interleaved_parts_give_a_far_smaller_margin_on_trajectory_data(trajectory):
    q = trajectory
    contiguous = js.LearnedConstraint(**PARAMS).fit(q).calibrate(0.9, folds=FOLDS)
    interleaved = js.LearnedConstraint(**PARAMS).fit(q).calibrate(0.9, groups=np.arange(N) % FOLDS)
    # Interleaved held-out frames lie between trained neighbours (inside
    # their hulls); contiguous blocks are several degrees from the rest.
    assert _degrees(contiguous) > 5.0
    assert _degrees(interleaved) < _degrees(contiguous) / 20
    # The contiguous margin does accept held-out blocks; the interleaved one
    # accepts only a small part of them.
    scores, _ = _held_out_scores(q, _contiguous_labels(N, FOLDS), seed=2000)
    assert np.mean(scores <= interleaved.margin) < 0.2


def test_explicit_groups_of_unequal_size_are_each_held_out(trajectory):
    q = trajectory
    labels = np.repeat([7, 3, 11], [600, 200, 400])  # three takes of different length
    lc = js.LearnedConstraint(**PARAMS).fit(q).calibrate(0.9, groups=labels)
    assert lc.calibration_["parts"] == 3 and lc.calibration_["held_out"] == N
    scores, _ = _held_out_scores(q, labels, seed=3000)
    assert lc.margin in scores
    assert 0.9 <= np.mean(scores <= lc.margin) <= 0.9 + 2 / N


def test_held_out_parts_beyond_every_hull_give_the_margin_that_accepts_the_rest():
    # Two takes of a few frames each that share no pose, on a large map:
    # most held-out rows find no sample near their winning node, so no
    # margin accepts them (hull distance infinite). The margin is then the
    # one that accepts the others, and the share accepted is recorded.
    turn = [0.0, 0.0, np.sin(np.radians(60)), np.cos(np.radians(60))]
    q = np.concatenate([js.sample_cone(6, 3, rng=1), js.multiply(turn, js.sample_cone(6, 3, rng=2))])
    lc = js.LearnedConstraint(30, 30, random_state=0).fit(q)
    held = [js.LearnedConstraint(30, 30, random_state=0).fit(q[g]).hull_distance(q[~g])
            for g in (np.arange(12) < 6, np.arange(12) >= 6)]
    assert not np.isfinite(np.concatenate(held)).all()  # the case is exercised
    lc.calibrate(0.99, groups=np.repeat([0, 1], 6))
    cal = lc.calibration_
    assert np.isfinite(lc.margin) and 0 <= cal["recall_reached"] < 0.99
