"""Model files keep everything: every model kind that ``jointsom.io``
saves, fitted with a non-default value of every parameter, comes back from
its file with the same parameters, the same fitted state and the same
answers, bit for bit; and saving the loaded model writes the same bytes.

The tables below give one non-default value per parameter; a parameter
added to a model's ``__init__`` without an entry here fails
``test_the_tables_give_every_parameter_a_non_default_value``.
"""

import inspect

import numpy as np
import pytest

import jointsom as js
from jointsom.io import MODEL_KINDS, load_model, save_model

#: QuaternionSOM: a non-default value for every parameter.
_SOM_VALUES = {
    "rows": 3, "cols": 4, "layers": 2,
    "lr_initial": 0.8, "lr_min": 0.05, "lr_factor": 0.7, "lr_period": 5,
    "radius_initial": 2.5, "radius_min": 0.5, "radius_factor": 0.6, "radius_period": 4,
    "max_epochs": 150, "tol": 0.01, "init_range": 0.05,
    "sign": "strict", "align_signs": False,
    "random_state": 23, "progress": "auto",
}
#: LearnedConstraint: a non-default value for every parameter. ``margin``
#: is then replaced by :meth:`calibrate` (asserted to be non-default too).
_LEARNED_VALUES = {
    "rows": 4, "cols": 3, "layers": 2,
    "k": 10, "margin": 0.8, "reach": 2, "max_iter": 7,
    "mode": "paper", "axis": (0.0, 0.0, -1.0), "tol": 0.05, "min_spacing": 0.2, "static_tol": 0.5,
    "random_state": 17, "progress": "auto",
}
#: Parameters a model file does not store, and what a loaded model has
#: instead: ``progress`` is how a fit is displayed, not part of the model.
_NOT_STORED = {"progress": False}
#: Fitted attributes of a map that its file does not store: diagnostics of
#: the last fit (a loaded map has ``training_winners_`` None, no ``changed_last_``).
_SOM_NOT_STORED = {"changed_last_", "training_winners_"}

#: The engine-style limits: a non-default value for every parameter.
_SWING_VALUES = {"axis": (0.0, 1.0, 0.0), "shape": "cone", "margin": 2.5, "recall": 0.95}
_EULER_VALUES = {"order": "XZY", "margin": 1.5}
_HINGE_VALUES = {"axis": (0.0, 1.0, 0.0), "margin": 2.5, "off_axis_tol": 0.5}

_KINDS = {
    "QuaternionSOM": (js.QuaternionSOM, _SOM_VALUES),
    "LearnedConstraint": (js.LearnedConstraint, _LEARNED_VALUES),
    "SwingTwistLimit": (js.SwingTwistLimit, _SWING_VALUES),
    "EulerBoxLimit": (js.EulerBoxLimit, _EULER_VALUES),
    "HingeConstraint": (js.HingeConstraint, _HINGE_VALUES),
}


def test_every_model_kind_the_files_hold_has_a_table():
    assert set(MODEL_KINDS) == set(_KINDS)


def _defaults(cls):
    return {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items() if k != "self"}


def _differs(a, b):
    if isinstance(a, (tuple, list, np.ndarray)) or isinstance(b, (tuple, list, np.ndarray)):
        return not np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return a != b or type(a) is not type(b)


def _same_bits(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, f"{what}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
    assert a.tobytes() == b.tobytes(), f"{what} differs after the round trip"


def _same_value(a, b, what):
    """Equal and of the same type; tuples (an axis, a shape) compared as float arrays, bit for bit."""
    if isinstance(a, (np.ndarray, tuple, list)):
        _same_bits(np.asarray(a, dtype=float), np.asarray(b, dtype=float), what)
    elif isinstance(a, float):
        assert isinstance(b, float) and np.float64(a).tobytes() == np.float64(b).tobytes(), f"{what}: {a!r} vs {b!r}"
    else:
        assert a == b and type(a) is type(b), f"{what}: {a!r} vs {b!r}"


@pytest.mark.parametrize("kind", list(_KINDS))
def test_the_tables_give_every_parameter_a_non_default_value(kind):
    cls, values = _KINDS[kind]
    defaults = _defaults(cls)
    assert set(cls().get_params()) == set(defaults), "get_params and __init__ disagree on the parameters"
    assert set(values) == set(defaults), f"no non-default value for {set(defaults) ^ set(values)}"
    same = [k for k in values if not _differs(values[k], defaults[k])]
    assert not same, f"these table values are the defaults: {same}"
    # ...and each value reaches the estimator.
    est = cls(**values)
    for k, v in values.items():
        _same_value(v, est.get_params()[k], k)


@pytest.fixture(scope="module")
def data():
    train = js.sample_cone(500, 70, rng=31)
    rng = np.random.default_rng(32)
    # Queries inside and outside, both signs, and the training rows.
    query = np.concatenate([js.sample_sphere(300, rng=rng), js.sample_cone(100, 60, rng=rng), -train[:50], train[:50]])
    return train, query


def _som_answers(m, q):
    return {
        "winner": m.winner(q), "distance": m.distance(q), "correct": m.correct(q),
        "correct scalar_first": m.correct(q[:, [3, 0, 1, 2]], scalar_first=True),
        "quantization_error": np.float64(m.quantization_error(q)),
        "topographic_error": np.float64(m.topographic_error(q)),
    }


def _learned_answers(m, q):
    return {
        "is_valid": m.is_valid(q), "correct": m.correct(q), "signed_distance": m.signed_distance(q),
        "hull_distance": m.hull_distance(q), "limbs": m.limbs(q), "limbs of the samples": m.limbs(),
        "is_valid one": np.asarray(m.is_valid(q[0])), "correct one": m.correct(q[0]),
    }


def _check_params(model, back, values):
    got = back.get_params()
    for k, v in values.items():
        want = _NOT_STORED.get(k, model.get_params()[k])
        _same_value(want, got[k], f"parameter {k}")


def _check_som_state(model, back, where):
    for attr in ("seed_", "n_epochs_", "converged_", "n_train_", "fit_seconds_", "n_features_in_", "shape_"):
        _same_value(getattr(model, attr), getattr(back, attr), f"{where}{attr}")
    _same_bits(model.prototypes_, back.prototypes_, f"{where}prototypes_")
    stored = {k for k in vars(model) if k.endswith("_") and not k.startswith("_")} - _SOM_NOT_STORED
    assert stored <= {"seed_", "n_epochs_", "converged_", "n_train_", "fit_seconds_", "n_features_in_"}, (
        f"{where}: fitted attributes this test does not compare: {stored}")
    assert back.training_winners_ is None


def _round_trip(tmp_path, model, source):
    save_model(model, tmp_path / "a.json", metadata=source)
    back = load_model(tmp_path / "a.json")
    assert type(back) is type(model)
    assert back.source_ == source
    save_model(back, tmp_path / "b.json", metadata=back.source_)
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    return back


def test_quaternion_som_round_trips_every_parameter_and_answer(tmp_path, data):
    train, query = data
    model = js.QuaternionSOM(**_SOM_VALUES).fit(train)
    assert model.seed_ == 23
    back = _round_trip(tmp_path, model, {"files": ["walk.bvh"], "joint": "LeftArm"})
    _check_params(model, back, _SOM_VALUES)
    _check_som_state(model, back, "")
    want, got = _som_answers(model, query), _som_answers(back, query)
    for name in want:
        _same_bits(want[name], got[name], name)
    assert js.QuaternionSOM.load(tmp_path / "a.json").sign == "strict"


@pytest.mark.parametrize("overrides", [{}, {"mode": "learned"}], ids=["every value non-default", "learned correction"])
def test_learned_constraint_round_trips_every_parameter_state_and_answer(tmp_path, data, overrides):
    train, query = data
    values = {**_LEARNED_VALUES, **overrides}
    model = js.LearnedConstraint(**values).fit(train).calibrate(0.97, folds=3)
    assert model.margin != _defaults(js.LearnedConstraint)["margin"] and model.margin != values["margin"]
    back = _round_trip(tmp_path, model, {"files": ["a.bvh", "b.bvh"], "joint": "RightArm", "frames": 500})
    _check_params(model, back, values)

    # Fitted state of the constraint and of its map.
    _same_value(model.margin, back.margin, "margin")
    assert back.calibration_ == model.calibration_ and back.calibration_["recall"] == 0.97
    for attr in ("h_", "locality_", "n_features_in_", "status_", "spread_", "n_input_"):
        _same_value(getattr(model, attr), getattr(back, attr), attr)
    for attr in ("samples_", "owners_", "axis_", "kept_"):
        _same_bits(getattr(model, attr), getattr(back, attr), attr)
    _same_bits(back.axis_, np.array([0.0, 0.0, -1.0]), "axis_")
    fitted = {k for k in vars(model) if k.endswith("_") and not k.startswith("_")}
    assert fitted == {"axis_", "som_", "samples_", "owners_", "h_", "locality_", "n_features_in_", "calibration_",
                      "status_", "spread_", "n_input_", "kept_"}, (
        f"fitted attributes this test does not compare: {fitted}")
    for k in ("rows", "cols", "layers", "tol", "random_state"):
        _same_value(model.som_.get_params()[k], back.som_.get_params()[k], f"som_.{k}")
    _check_som_state(model.som_, back.som_, "som_.")

    want, got = _learned_answers(model, query), _learned_answers(back, query)
    for name in want:
        _same_bits(want[name], got[name], name)
    # The answers depend on the stored margin: at the default they differ.
    assert (back.set_params(margin=0.5).is_valid(query) != want["is_valid"]).any()


@pytest.mark.parametrize("kind", ["SwingTwistLimit", "EulerBoxLimit", "HingeConstraint"])
def test_engine_limits_round_trip_every_parameter_and_answer(tmp_path, data, kind):
    train, query = data
    cls, values = _KINDS[kind]
    model = cls(**values).fit(train)
    back = _round_trip(tmp_path, model, {"files": ["a.bvh"], "joint": "LeftArm"})
    _check_params(model, back, values)
    # The files hold the limits, not the training rows (samples_ / angles_,
    # which only calibrate() needs).
    fitted = sorted(k for k in vars(model) if k.endswith("_") and not k.startswith("_"))
    for attr in fitted:
        if attr in ("samples_", "angles_", "groups_"):
            assert getattr(back, attr, None) is None, attr
        elif attr != "calibration_":
            _same_value(getattr(model, attr), getattr(back, attr), attr)
    for name in ("is_valid", "correct", "signed_distance"):
        _same_bits(getattr(model, name)(query), getattr(back, name)(query), name)
