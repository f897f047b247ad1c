import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js
from jointsom import _core


@pytest.fixture(scope="module")
def cone_data():
    return js.sample_cone(1500, 90, rng=11)


@pytest.fixture(scope="module")
def fitted(cone_data):
    return js.QuaternionSOM(12, 12, random_state=3).fit(cone_data)


def test_same_seed_bit_identical_prototypes(cone_data):
    a = js.QuaternionSOM(12, 12, random_state=42).fit(cone_data)
    b = js.QuaternionSOM(12, 12, random_state=42).fit(cone_data)
    np.testing.assert_array_equal(a.prototypes_, b.prototypes_)
    assert a.n_epochs_ == b.n_epochs_
    c = js.QuaternionSOM(12, 12, random_state=43).fit(cone_data)
    assert not np.array_equal(a.prototypes_, c.prototypes_)


def test_generator_random_state_is_recorded_and_replayable(cone_data):
    a = js.QuaternionSOM(8, 8, random_state=np.random.default_rng(5)).fit(cone_data)
    b = js.QuaternionSOM(8, 8, random_state=a.seed_).fit(cone_data)
    np.testing.assert_array_equal(a.prototypes_, b.prototypes_)


def test_fit_returns_self_and_sets_learned_state(cone_data):
    m = js.QuaternionSOM(6, 7, random_state=0)
    assert m.fit(cone_data) is m
    assert m.prototypes_.shape == (42, 4)
    assert m.shape_ == (6, 7, 1)
    assert 2 <= m.n_epochs_ < 10_000 and m.converged_
    assert m.training_winners_.shape == (1500,)
    np.testing.assert_array_equal(m.training_winners_, m.winner(cone_data) if m.sign == "strict" else m.training_winners_)


def test_small_map_spreads_instead_of_stopping_as_one_point(cone_data):
    # Every radius-4 neighbourhood covers a 4 x 4 map: at lr = 1 all nodes
    # land on each pattern and the tied winners never change. Convergence
    # counts only from the final neighbourhood (epoch 30), by which time
    # the nodes have spread over the data.
    m = js.QuaternionSOM(4, 4, random_state=0, max_epochs=300).fit(cone_data)
    assert m.n_epochs_ > 30
    assert np.ptp(m.prototypes_, axis=0).max() > 0.3
    assert len(np.unique(m.training_winners_)) > 8


def test_tol_stops_training_that_the_paper_rule_never_stops():
    # 50 rows per node: at the final learning rate some rows on the borders
    # between nodes change winner every epoch, so the paper's rule (none)
    # never holds; a tolerance stops at the first settled epoch, and the map
    # is the strict run cut there.
    data = js.sample_cone(5000, 90, rng=4)
    strict = js.QuaternionSOM(10, 10, random_state=0, max_epochs=150).fit(data)
    assert strict.n_epochs_ == 150 and not strict.converged_
    loose = js.QuaternionSOM(10, 10, tol=0.02, random_state=0, max_epochs=150).fit(data)
    changes = []  # the same run's winner changes per epoch, from the binding's progress callback
    _core.Som.train(*loose._checked_params(), data, loose.seed_, lambda e, m, lr, r, c: changes.append(c) or True, 0.02)
    assert loose.converged_ and 30 < loose.n_epochs_ < 150
    first = next(t for t in range(30, len(changes)) if changes[t] <= 0.02 * len(data))
    assert loose.n_epochs_ == first + 1
    cut = js.QuaternionSOM(10, 10, random_state=0, max_epochs=loose.n_epochs_).fit(data)
    np.testing.assert_array_equal(loose.prototypes_, cut.prototypes_)
    learned = js.LearnedConstraint(10, 10, tol=0.02, random_state=0).fit(data)
    assert learned.som_.tol == 0.02 and learned.som_.n_epochs_ == loose.n_epochs_


def test_max_epochs_caps_training(cone_data):
    m = js.QuaternionSOM(6, 6, random_state=0, max_epochs=3).fit(cone_data)
    assert m.n_epochs_ == 3 and not m.converged_


def test_correct_returns_normalised_winning_prototype(fitted, rng):
    q = Rotation.random(300, random_state=1).as_quat()
    c = fitted.correct(q)
    w = fitted.prototypes_[fitted.winner(q)]
    np.testing.assert_allclose(c, w / np.linalg.norm(w, axis=1, keepdims=True), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, atol=1e-14)


def test_nearest_sign_makes_q_and_minus_q_agree(fitted, cone_data):
    q = cone_data[:200]
    np.testing.assert_array_equal(fitted.winner(q), fitted.winner(-q))
    np.testing.assert_array_equal(fitted.correct(q), fitted.correct(-q))
    strict = js.QuaternionSOM(12, 12, random_state=3, sign="strict").fit(cone_data)
    # The paper's strict mode sends -q far away from the map.
    assert np.all(strict.distance(-q) > 1.0)
    assert np.all(strict.distance(q) < 0.5)


def test_single_quaternion_and_scalar_first(fitted, cone_data):
    q = cone_data[7]
    assert isinstance(fitted.winner(q), (int, np.integer))
    assert fitted.correct(q).shape == (4,)
    wxyz = q[[3, 0, 1, 2]]
    np.testing.assert_array_equal(fitted.correct(wxyz, scalar_first=True), fitted.correct(q)[[3, 0, 1, 2]])
    assert fitted.winner(Rotation.from_quat(q)) == fitted.winner(q)


def _numpy_topographic_error(model, q):
    """Share of rows whose best and second-best nodes (by 4-D distance, the
    sign nearer the map, ties to the lower index) are not lattice
    neighbours (Chebyshev distance > 1)."""
    w = model.prototypes_
    dp = ((q[:, None, :] - w[None]) ** 2).sum(-1)
    dm = ((-q[:, None, :] - w[None]) ** 2).sum(-1)
    d = np.where((dm.min(1) < dp.min(1))[:, None], dm, dp) if model.sign == "nearest" else dp
    best2 = np.argsort(d, axis=1, kind="stable")[:, :2]
    rows, cols, _ = model.shape_
    r, c = np.divmod(best2, cols)
    far = np.maximum(np.abs(r[:, 0] - r[:, 1]), np.abs(c[:, 0] - c[:, 1])) > 1
    return int(far.sum()) / len(q)


def test_quality_measures_are_sensible(fitted, cone_data):
    qe = fitted.quantization_error(cone_data)
    assert 0 < qe < 0.1
    # An ordered map folds little over its own data, but not nowhere: a
    # 12 x 12 sheet over a cap of directions has 108 of 1500 rows whose two
    # best nodes are apart.
    te = fitted.topographic_error(cone_data)
    assert te == _numpy_topographic_error(fitted, cone_data)
    assert 0.02 < te < 0.2
    # Rotations from the whole sphere (both signs) lie far from the map.
    rnd = Rotation.random(2000, random_state=1).as_quat()
    te_rnd = fitted.topographic_error(rnd)
    assert te_rnd == _numpy_topographic_error(fitted, rnd)
    assert te_rnd > 2 * te
    # A 1 x 24 chain must fold to cover a 2-D cap: neighbours on the cap
    # sit on distant links of the chain.
    for sign in ("nearest", "strict"):
        chain = js.QuaternionSOM(1, 24, sign=sign, random_state=3).fit(cone_data)
        te_chain = chain.topographic_error(cone_data)
        assert te_chain == _numpy_topographic_error(chain, cone_data)
        assert te_chain > 0.3


def test_align_signs_flips_a_straddling_dataset(cone_data):
    flipped = cone_data.copy()
    flipped[::2] *= -1
    a = js.QuaternionSOM(8, 8, random_state=1).fit(cone_data)
    b = js.QuaternionSOM(8, 8, random_state=1).fit(flipped)
    np.testing.assert_array_equal(a.prototypes_, b.prototypes_)
    np.testing.assert_array_equal(js.align_hemisphere(cone_data), cone_data)


def test_not_fitted():
    m = js.QuaternionSOM()
    with pytest.raises(js.NotFittedError, match="not fitted"):
        m.correct([0, 0, 0, 1])
    with pytest.raises(js.NotFittedError):
        m.prototypes_


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(rows=0), "rows >= 1"),
        (dict(cols=2.5), "cols as an integer"),
        (dict(lr_factor=2.0), "lr_factor"),
        (dict(lr_period=0), "lr_period"),
        (dict(max_epochs=-1), "max_epochs"),
        (dict(init_range=0.0), "init_range"),
        (dict(sign="both"), "sign"),
        (dict(random_state="seed"), "random_state"),
        (dict(lr_min=0.9, lr_initial=0.5), "lr_min"),
        (dict(tol=1.0), "tol"),
        (dict(tol=-0.01), "tol"),
        (dict(tol=float("nan")), "tol"),
        (dict(tol="0.1"), "tol as a real number"),
    ],
)
def test_bad_parameters_raise_at_fit(kwargs, match, cone_data):
    m = js.QuaternionSOM(**kwargs)  # __init__ only stores
    with pytest.raises(js.InvalidParameterError, match=match):
        m.fit(cone_data[:20])


def test_bad_training_data(cone_data):
    with pytest.raises(js.InvalidQuaternionError, match="empty"):
        js.QuaternionSOM(4, 4).fit(np.zeros((0, 4)))
    bad = cone_data[:10].copy()
    bad[3] = np.nan
    with pytest.raises(js.InvalidQuaternionError, match="row 3"):
        js.QuaternionSOM(4, 4).fit(bad)


def test_get_set_params_and_repr():
    m = js.QuaternionSOM(10, 10, random_state=1)
    assert m.get_params()["rows"] == 10
    assert m.set_params(rows=5) is m and m.rows == 5
    assert "rows=5" in repr(m)
    with pytest.raises(js.InvalidParameterError, match="Unknown parameter"):
        m.set_params(bogus=1)


def test_three_d_lattice_trains(cone_data):
    m = js.QuaternionSOM(4, 4, 3, random_state=0).fit(cone_data)
    assert m.prototypes_.shape == (48, 4) and m.shape_ == (4, 4, 3)


def test_progress_callback_runs_and_interrupts_cleanly(cone_data, monkeypatch):
    from jointsom import som as som_mod

    calls = []

    class Boom(som_mod._Progress):
        def __call__(self, *a):
            calls.append(a)
            if len(calls) == 3:
                raise KeyboardInterrupt
            return True

    monkeypatch.setattr(som_mod, "_Progress", Boom)
    m = js.QuaternionSOM(6, 6, random_state=0)
    with pytest.raises(KeyboardInterrupt):
        m.fit(cone_data)
    assert len(calls) == 3
    with pytest.raises(js.NotFittedError):
        m.prototypes_


def test_single_call_fast_path_answers_as_the_array_path(fitted, rng):
    # A (4,) float64 array takes a fast path (checks in Rust); anything
    # else, or a row that needs normalising or is bad, the array path.
    # Same answers and types either way.
    import warnings

    lc = js.LearnedConstraint(12, 12, random_state=3).fit(js.sample_cone(1500, 90, rng=11))
    qs = np.vstack([Rotation.random(200, random_state=5).as_quat(), js.sample_sphere(200, rng=6)])
    # (Lists and tuples of four Python floats or ints take it too; the
    # array path's own single-row answer: `m.winner(q[None])[0]`.)
    for m in (fitted, js.QuaternionSOM(12, 12, sign="strict", random_state=3).fit(js.sample_cone(1500, 90, rng=11))):
        w, c = m.winner(qs), m.correct(qs)
        for i, q in enumerate(qs):
            for one in (q, q.tolist(), tuple(q.tolist())):
                got = m.winner(one)
                assert type(got) is type(m.winner(q[None])[0]) and got == w[i]
                cq = m.correct(one)
                assert type(cq) is np.ndarray and cq.shape == (4,)
                np.testing.assert_array_equal(cq, c[i])
    v, c = lc.is_valid(qs), lc.correct(qs)
    assert 0 < v.sum() < len(v)
    for i, q in enumerate(qs):
        for one in (q, q.tolist(), tuple(q.tolist())):
            got = lc.is_valid(one)
            assert type(got) is type(lc.is_valid(q[None])[0]) and got == v[i]
            np.testing.assert_array_equal(lc.correct(one), c[i])
    # Ints are numbers; bools, strings and oversized ints are the array
    # path's errors; a non-unit list warns once per call and is normalised.
    assert fitted.winner([0, 0, 0, 1]) == fitted.winner(np.array([0.0, 0.0, 0.0, 1.0]))
    np.testing.assert_array_equal(lc.correct((0, 0, 0, 1)), lc.correct(np.array([0.0, 0.0, 0.0, 1.0])))
    for f in (fitted.winner, lc.is_valid, lc.correct):
        with pytest.raises(js.QuaternionTypeError, match="bool"):
            f([False, False, False, True])
        with pytest.raises(js.QuaternionTypeError):
            f([0.0, 0.0, 0.0, "1"])
        with pytest.raises(js.InvalidQuaternionError):
            f([0, 0, 0, 10**400])
        with pytest.raises(js.InvalidQuaternionError, match="NaN"):
            f([0.0, float("nan"), 0.0, 1.0])
        with pytest.raises(js.InvalidQuaternionError, match="zero"):
            f([0, 0, 0, 0])
        with pytest.warns(js.NonUnitQuaternionWarning):
            f([0.0, 0.0, 0.0, 3.0])
    # Rows the fast path hands on: non-unit (normalised, one warning),
    # non-finite (the array path's error), a strided view, scalar-first.
    q = qs[0]
    with pytest.warns(js.NonUnitQuaternionWarning):
        assert fitted.winner(q * 3.0) == fitted.winner(q)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert lc.is_valid(q * (1 + 1e-9)) == lc.is_valid(q)
    for f in (fitted.winner, fitted.correct, lc.is_valid, lc.correct):
        with pytest.raises(js.InvalidQuaternionError, match="NaN"):
            f(np.array([0.0, np.nan, 0.0, 1.0]))
        with pytest.raises(js.InvalidQuaternionError, match="zero"):
            f(np.zeros(4))
    strided = np.repeat(q, 2)[::2]
    assert not strided.flags.c_contiguous and fitted.winner(strided) == fitted.winner(q)
    np.testing.assert_array_equal(fitted.correct(q[[3, 0, 1, 2]], scalar_first=True), fitted.correct(q)[[3, 0, 1, 2]])
    with pytest.raises(js.NotFittedError):
        js.QuaternionSOM().winner(q)
    with pytest.raises(js.NotFittedError):
        js.LearnedConstraint().is_valid(q)
