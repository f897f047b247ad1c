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
    # Corrected rows sit on the learned boundary: just inside it (steps go
    # up to 1e-3 h past it). A known limit: a long step onto the local hull
    # of a far query's neighbours can land past a region boundary that the
    # path crossed earlier (the correction is then not the nearest point;
    # 0 to 4 of these ~2000 rows on maps trained with seeds 0-5, up to about
    # 0.7 h further from the query than the first valid point on its path).
    sd = lc.signed_distance(out[~mine])
    assert np.all(sd <= 1e-9)
    assert np.mean(sd < -1.5e-3 * lc.h_) < 0.005
    assert np.median(sd) > -1.5e-3 * lc.h_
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


# -- any rest axis, margin after fit, calibration, model files ------------------


def test_any_rest_axis_matches_the_true_cone_about_it():
    axis = np.array([0.3, -0.9, 0.3]) / np.linalg.norm([0.3, -0.9, 0.3])
    train = js.sample_cone(3000, 60, rng=2, axis=axis)
    test = js.sample_sphere(3000, rng=3, axis=axis)
    lc = js.LearnedConstraint(20, 20, axis=axis, random_state=0).fit(train)
    ideal = js.ConeConstraint(60, axis=axis)
    assert (lc.is_valid(test) == ideal.is_valid(test)).mean() > 0.97
    np.testing.assert_allclose(lc.limbs(), js.quat.limb(lc.samples_, axis), atol=1e-12)
    assert np.all(np.degrees(np.arccos(np.clip(lc.limbs() @ axis, -1, 1))) <= 60 + 1e-9)


def test_far_queries_are_invalid_even_when_data_surrounds_them():
    # An arc of limb directions 80 degrees around the rest axis: the rest
    # orientation sees samples on all sides but is far from every one.
    phi = np.linspace(-2.5, 2.5, 2000)
    limbs = np.column_stack([np.full_like(phi, np.cos(np.radians(80))), np.sin(np.radians(80)) * np.cos(phi),
                             np.sin(np.radians(80)) * np.sin(phi)])
    lc = js.LearnedConstraint(10, 10, margin=2.0, random_state=0).fit(js.quat.from_limb(limbs))
    assert not lc.is_valid([0, 0, 0, 1.0])
    assert lc.hull_distance([0, 0, 0, 1.0], degrees=True) > 60
    assert lc.locality_ > 0 and np.isfinite(lc.locality_)


def test_margin_can_change_after_fit_and_matches_a_refit(cone_case):
    lc, train, test, _ = cone_case
    other = js.LearnedConstraint(20, 20, margin=3.0, random_state=0).fit(train)
    d = lc.hull_distance(test)
    old = lc.margin
    try:
        lc.margin = 3.0
        np.testing.assert_array_equal(lc.is_valid(test), other.is_valid(test))
        np.testing.assert_array_equal(lc.is_valid(test), d <= 3.0 * lc.h_ + 1e-12)
        with pytest.raises(js.InvalidParameterError, match="margin"):
            lc.margin = -1.0
            lc.is_valid(test)
    finally:
        lc.margin = old


def test_calibrate_is_reproducible_counts_its_parts_and_checks_its_arguments():
    rng = np.random.default_rng(4)
    train = js.sample_cone(1200, 70, rng=rng)
    a = js.LearnedConstraint(10, 10, random_state=5).fit(train).calibrate(0.9, folds=4)
    b = js.LearnedConstraint(10, 10, random_state=5).fit(train).calibrate(0.9, folds=4)
    assert a.margin == b.margin and a.calibration_["parts"] == 4 and a.calibration_["held_out"] == 1200
    # Explicit groups: one part per label (tests/unit/test_calibration.py refits the
    # parts by hand and checks the held-out recall).
    groups = np.arange(1200) * 3 // 1200
    c = js.LearnedConstraint(10, 10, random_state=5).fit(train).calibrate(0.9, groups=groups)
    assert c.calibration_["parts"] == 3 and c.margin > 0
    with pytest.raises(js.InvalidParameterError, match="one label"):
        a.calibrate(0.9, groups=np.zeros(1200))
    with pytest.raises(js.InvalidParameterError, match="one label per row given to fit"):
        a.calibrate(0.9, groups=np.zeros(5))
    with pytest.raises(js.InvalidParameterError, match="recall"):
        a.calibrate(1.5)


def test_model_file_round_trip_gives_identical_answers(cone_case, tmp_path):
    lc, _, test, _ = cone_case
    lc.save(tmp_path / "lc.json")
    back = js.LearnedConstraint.load(tmp_path / "lc.json")
    assert isinstance(back, js.LearnedConstraint) and back.h_ == lc.h_ and back.locality_ == lc.locality_
    np.testing.assert_array_equal(back.is_valid(test), lc.is_valid(test))
    np.testing.assert_array_equal(back.correct(test), lc.correct(test))
    np.testing.assert_array_equal(back.signed_distance(test), lc.signed_distance(test))
    assert js.load_model(tmp_path / "lc.json").__class__ is js.LearnedConstraint
    with pytest.raises(js.ModelFileError, match="not a QuaternionSOM"):
        js.QuaternionSOM.load(tmp_path / "lc.json")


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(h=d["h"] * 1.5), r"field `h`.*changed after"),
        (lambda d: d["owners"].__setitem__(0, 10**6), r"field `owners`"),
        (lambda d: d["samples"].__setitem__(0, [1.0, 1.0, 0.0, 0.0]), r"row 0 has norm"),
        (lambda d: d["samples"].__setitem__(1, [1.0, 0.0]), r"field `samples`"),
        (lambda d: d["params"].__setitem__("axis", [0, 0]), r"params.axis"),
        (lambda d: d["params"].__setitem__("margin", "wide"), r"params.margin"),
        (lambda d: d["som"].pop("prototypes"), r"som.prototypes"),
        (lambda d: d.update(schema_version=1), r"expected one of 'QuaternionSOM'"),
    ],
)
def test_damaged_learned_model_files_are_refused(cone_case, tmp_path, edit, message):
    import json

    lc = cone_case[0]
    lc.save(tmp_path / "lc.json")
    doc = json.loads((tmp_path / "lc.json").read_text())
    edit(doc)
    (tmp_path / "lc.json").write_text(json.dumps(doc))
    with pytest.raises(js.ModelFileError, match=message):
        js.load_model(tmp_path / "lc.json")
