"""jointsom compare: baselines and the learned constraint in one harness."""

import json
import subprocess
import sys

import numpy as np
import pytest

import jointsom as js
from jointsom.paper import baselines as bl
from jointsom.paper.compare import METHODS, run_region, sample_region


@pytest.mark.parametrize("name", ["cone", "kidney", "swingtwist"])
def test_region_samples_are_valid(name):
    from jointsom.paper.compare import _region

    q = sample_region(name, 500, np.random.default_rng(0))
    assert q.shape == (500, 4) and _region(name)[0].is_valid(q).all()


@pytest.mark.parametrize("cls", [bl.NearestSampleBaseline, bl.OneClassSVMBaseline, bl.TangentBaseline, bl.AnalyticBaseline])
def test_baselines_keep_valid_inputs_and_return_unit_quaternions(cls):
    train = js.sample_cone(800, 60, rng=0)
    test = js.sample_sphere(500, rng=1)
    m = cls().fit(train)
    out = np.asarray(m.correct(test))
    ok = np.asarray(m.is_valid(test))
    np.testing.assert_array_equal(out[ok], test[ok])
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-9)
    assert m.is_valid(train).mean() > 0.95


def test_tangent_and_analytic_fit_the_cone_they_are_given():
    train = js.sample_cone(3000, 60, rng=2)
    a = bl.AnalyticBaseline().fit(train)
    assert 59 < a.half_angle_deg_ <= 60 and a.twist_range_deg_ == (0.0, 0.0)
    t = bl.TangentBaseline().fit(train)
    assert np.degrees(t.radius_) == pytest.approx(60, abs=2)


def test_run_region_reports_every_method_and_the_learned_one_beats_the_paper():
    res = run_region("kidney", 0, n_train=2000, n_test=3000)
    assert set(res) == set(METHODS)
    for m in res.values():
        assert set(m) == {"e3_mean", "e3_rms", "angle_deg_mean", "valid_changed", "invalid_accepted", "us_per_query"}
    assert res["learned"]["e3_mean"] < res["paper"]["e3_mean"]
    assert res["paper"]["valid_changed"] == 1.0


def test_cli_compare_json():
    r = subprocess.run([sys.executable, "-m", "jointsom", "compare", "--region", "cone", "--reps", "1", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["region"] == "cone" and set(doc["methods"]) == set(METHODS)
    assert doc["methods"]["learned"]["e3_mean"] < 0.015


def test_cli_compare_out_writes_json_and_plot_and_the_report_includes_them(tmp_path):
    r = subprocess.run([sys.executable, "-m", "jointsom", "compare", "--region", "kidney", "--reps", "1",
                        "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in ("compare-kidney.json", "compare-kidney.png", "compare-kidney.svg"):
        assert (tmp_path / name).stat().st_size > 0, name
    from jointsom.paper.report import build_report

    build_report(tmp_path, rows=[])
    md = (tmp_path / "report.md").read_text()
    assert "Beyond the paper" in md and "compare-kidney.png" in md and "| learned |" in md
    assert (tmp_path / "report.html").read_text().count("data:image/png") == 1
