"""The estimators' shared base (parameters, repr, the fitted check), their
own document format (``to_dict`` / ``from_dict``) and their docstrings."""

from __future__ import annotations

import doctest
import inspect
import json
import re

import numpy as np
import pytest

import jointsom as js
from jointsom import base, constraint, learned, som
from jointsom.base import BaseEstimator

ESTIMATORS = (js.QuaternionSOM, js.LearnedConstraint)


@pytest.fixture(scope="module")
def data():
    return js.sample_cone(400, 70, rng=5), js.sample_sphere(300, rng=6)


@pytest.fixture(scope="module")
def fitted(data):
    train, _ = data
    return {
        "QuaternionSOM": js.QuaternionSOM(5, 4, max_epochs=80, random_state=1).fit(train),
        "LearnedConstraint": js.LearnedConstraint(5, 4, k=8, random_state=2).fit(train),
    }


# -- one base class ------------------------------------------------------------------------


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_the_estimators_share_the_base_class_methods(cls):
    assert issubclass(cls, BaseEstimator)
    for name in ("get_params", "set_params", "__repr__", "_check_fitted"):
        assert getattr(cls, name) is getattr(BaseEstimator, name), f"{cls.__name__} redefines {name}"


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_get_params_follows_the_signature_in_its_order(cls):
    # The order is the model file's: QuaternionSOM writes its params in it.
    names = [n for n in inspect.signature(cls).parameters]
    est = cls()
    assert list(est.get_params()) == names
    est.__dict__["rows"] = 7
    assert est.get_params()["rows"] == 7


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_set_params_sets_known_names_and_rejects_an_unknown_one_without_setting_any(cls):
    est = cls()
    assert est.set_params(rows=5, cols=6) is est and (est.rows, est.cols) == (5, 6)
    with pytest.raises(js.InvalidParameterError, match=rf"Unknown parameter 'bogus' of {cls.__name__}; expected one of rows, cols, layers"):
        est.set_params(rows=9, bogus=1)
    assert est.rows == 5


def test_repr_shows_the_parameters_that_differ_from_the_defaults():
    assert repr(js.QuaternionSOM()) == "QuaternionSOM()"
    assert repr(js.QuaternionSOM(10, 10, sign="strict", tol=0.01)) == "QuaternionSOM(rows=10, cols=10, tol=0.01, sign='strict')"
    assert repr(js.LearnedConstraint()) == "LearnedConstraint()"
    # An axis equal to the default, given as an array, is the default.
    assert repr(js.LearnedConstraint(axis=np.array([1.0, 0.0, 0.0]))) == "LearnedConstraint()"
    assert (repr(js.LearnedConstraint(3, margin=0.8, axis=(0, 0, -1), random_state=4))
            == "LearnedConstraint(rows=3, margin=0.8, axis=(0, 0, -1), random_state=4)")
    assert repr(js.LearnedConstraint(axis=None)) == "LearnedConstraint(axis=None)"
    rng = np.random.default_rng(0)
    assert repr(js.QuaternionSOM(random_state=rng)) == f"QuaternionSOM(random_state={rng!r})"


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_an_unfitted_estimator_says_how_to_fit_or_load_it(cls):
    with pytest.raises(js.NotFittedError, match=rf"This {cls.__name__} is not fitted yet; call fit\(q\) or "
                                                rf"{cls.__name__}.load\(path\) first."):
        cls().correct([0.0, 0.0, 0.0, 1.0])
    with pytest.raises(js.NotFittedError):
        cls().to_dict()


# -- to_dict / from_dict --------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["QuaternionSOM", "LearnedConstraint"])
def test_the_model_file_is_the_head_then_the_models_own_dict(tmp_path, fitted, kind):
    model = fitted[kind]
    js.save_model(model, tmp_path / "m.json", metadata={"joint": "J"})
    doc = json.loads((tmp_path / "m.json").read_text())
    head = ["format", "schema_version", "model", "written_by", "quaternion_order"]
    body = json.loads(json.dumps(model.to_dict()))
    assert list(doc) == head + list(body) + ["source"]
    assert {k: doc[k] for k in body} == body
    assert doc["model"] == kind and doc["source"] == {"joint": "J"}


@pytest.mark.parametrize("kind", ["QuaternionSOM", "LearnedConstraint"])
def test_from_dict_of_to_dict_gives_the_same_answers_bit_for_bit(fitted, data, kind):
    model = fitted[kind]
    _, q = data
    back = type(model).from_dict(json.loads(json.dumps(model.to_dict())))
    assert type(back) is type(model)
    assert json.dumps(back.to_dict()) == json.dumps(model.to_dict())
    for method in ("correct", "is_valid", "signed_distance", "winner", "distance"):
        if hasattr(model, method):
            a, b = np.asarray(getattr(model, method)(q)), np.asarray(getattr(back, method)(q))
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), method


def test_from_dict_names_the_broken_field_with_its_prefix(fitted):
    doc = json.loads(json.dumps(fitted["LearnedConstraint"].to_dict()))
    del doc["som"]["params"]["lr_min"]
    with pytest.raises(js.ModelFileError, match=r"^walk\.json: missing field `som\.params\.lr_min`"):
        js.LearnedConstraint.from_dict(doc, path="walk.json")
    doc = json.loads(json.dumps(fitted["QuaternionSOM"].to_dict()))
    doc["lattice"]["rows"] = 0
    with pytest.raises(js.ModelFileError, match=r"^model: field `lattice\.rows` is 0"):
        js.QuaternionSOM.from_dict(doc)


def test_save_model_refuses_an_object_that_is_not_a_model(tmp_path):
    with pytest.raises(TypeError, match="save_model writes QuaternionSOM or LearnedConstraint or .* models, got ConeConstraint"):
        js.save_model(js.ConeConstraint(60), tmp_path / "c.json")
    assert list(tmp_path.iterdir()) == []


# -- docstrings -----------------------------------------------------------------------------

PUBLIC_CLASSES = (js.QuaternionSOM, js.LearnedConstraint, js.ConeConstraint, js.EllipticConeConstraint,
                  js.ConeMinusConeConstraint, js.SwingTwistConstraint)


@pytest.mark.parametrize("cls", PUBLIC_CLASSES, ids=lambda c: c.__name__)
def test_public_classes_document_every_parameter_with_its_default(cls):
    doc = inspect.getdoc(cls)
    assert "Parameters\n----------\n" in doc, f"{cls.__name__} has no Parameters section"
    # ... up to the next section's heading (a line underlined with dashes).
    section = re.split(r"\n[^\n]+\n-{3,}\n", doc.split("Parameters\n----------\n", 1)[1])[0]
    documented = {}
    for line in section.splitlines():
        m = re.match(r"^(\w+(?:, \w+)*) : (.*)$", line)
        if m:
            default = re.search(r"default=(.+)$", m.group(2))
            for name in m.group(1).split(", "):
                documented[name] = default.group(1) if default else None
    sig = {k: p.default for k, p in inspect.signature(cls).parameters.items()}
    assert set(documented) == set(sig), f"documented {sorted(documented)}, signature {sorted(sig)}"
    for name, default in sig.items():
        if default is inspect.Parameter.empty:
            assert documented[name] is None, f"{name} has no default but its doc gives one"
            continue
        assert documented[name] is not None, f"{name}: no default= in the docstring"
        value = eval(documented[name], {"X_AXIS": js.X_AXIS, "MODEL_SCHEMA_VERSION": js.io.MODEL_SCHEMA_VERSION})
        assert type(value) is type(default) and value == default, f"{name}: documented {documented[name]}, is {default!r}"


@pytest.mark.parametrize("cls", PUBLIC_CLASSES + (BaseEstimator,), ids=lambda c: c.__name__)
def test_public_class_examples_run_as_doctests(cls):
    assert "Examples\n--------\n>>>" in inspect.getdoc(cls), f"{cls.__name__} has no Examples section"
    finder = doctest.DocTestFinder(recurse=False)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in finder.find(cls, cls.__name__, globs={}):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize("module", [base, som, learned, constraint], ids=lambda m: m.__name__)
def test_every_docstring_example_in_the_estimator_modules_runs(module):
    failed, attempted = doctest.testmod(module, optionflags=doctest.ELLIPSIS, report=False)
    assert failed == 0 and attempted > 0
