"""Figure 2 sweeps: grids, results.csv, resume, executors (local and a real
Dask scheduler on loopback) and the computed claims."""

import csv
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import jointsom as js
from jointsom.paper import experiments as ex
from jointsom.paper.report import build_report, claims


def tiny_grid(experiment, quick):
    # Small, fast configurations with the shape of the real panels.
    if experiment == "fig2a":
        return [dict(nodes=n, patterns=120, range_deg=float(r), boundary_ratio=None) for n in (9, 16) for r in (30, 90, 150)]
    if experiment == "fig2c":
        return [dict(nodes=s * s, patterns=120, range_deg=90.0, boundary_ratio=None) for s in (3, 4, 5)]
    raise AssertionError(experiment)


def test_paper_grids_have_the_issue_sizes():
    assert [len(ex.grid(e)) for e in ex.EXPERIMENTS] == [51, 30, 11, 6]
    assert [len(ex.grid(e, quick=True)) for e in ex.EXPERIMENTS] == [18, 10, 6, 3]
    assert {c["nodes"] for c in ex.grid("fig2c")} == {s * s for s in range(10, 31, 2)}
    assert [c["boundary_ratio"] for c in ex.grid("fig2d")] == [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
    with pytest.raises(js.InvalidParameterError, match="Unknown experiment"):
        ex.grid("fig3")


def test_run_seeds_depend_on_config_and_rep_only():
    k = ex.config_key(ex.grid("fig2d")[0])
    assert k == "nodes=900;patterns=5000;range=90;ratio=0.25"
    assert ex.run_seed(0, k, 1) == ex.run_seed(0, k, 1)
    assert len({ex.run_seed(0, k, r) for r in range(10)} | {ex.run_seed(1, k, 0)}) == 11


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _strip(rows):
    return sorted(({k: v for k, v in r.items() if k != "seconds"} for r in rows), key=lambda r: (r["experiment"], r["config"], r["rep"]))


def test_sweep_writes_one_row_per_run_and_shares_common_configs(tmp_path):
    rows = ex.sweep(["fig2a", "fig2c"], reps=2, out=tmp_path, workers=2, grid_fn=tiny_grid)
    assert len(rows) == (6 + 3) * 2
    on_disk = _rows(tmp_path / "results.csv")
    assert len(on_disk) == 18 and list(on_disk[0]) == list(ex.RESULT_FIELDS)
    # 16 nodes / 120 patterns / 90 degrees is in both panels: one run, two rows.
    shared = [r for r in on_disk if r["config"] == "nodes=16;patterns=120;range=90;ratio=none" and r["rep"] == "0"]
    assert {r["experiment"] for r in shared} == {"fig2a", "fig2c"}
    assert shared[0]["e3_mean"] == shared[1]["e3_mean"] and shared[0]["seed"] == shared[1]["seed"]
    # Same seed, same result as a direct run.
    direct = ex.run_once(nodes=16, patterns=120, range_deg=90.0, seed=int(shared[0]["seed"]))
    assert float(shared[0]["e3_mean"]) == direct["e3_mean"]


def test_existing_results_need_resume(tmp_path):
    ex.sweep(["fig2c"], reps=1, out=tmp_path, workers=1, grid_fn=tiny_grid)
    before = (tmp_path / "results.csv").read_bytes()
    with pytest.raises(js.DataFileError, match="--resume"):
        ex.sweep(["fig2c"], reps=1, out=tmp_path, workers=1, grid_fn=tiny_grid)
    assert (tmp_path / "results.csv").read_bytes() == before


def test_resume_recomputes_only_what_is_missing_and_repairs_a_torn_line(tmp_path, monkeypatch):
    full = tmp_path / "full"
    ex.sweep(["fig2a"], reps=2, out=full, workers=2, grid_fn=tiny_grid)
    part = tmp_path / "part"
    part.mkdir()
    lines = (full / "results.csv").read_text().splitlines(keepends=True)
    # Keep the header and 5 rows, then half of the next line (a killed writer).
    (part / "results.csv").write_text("".join(lines[:6]) + lines[6][: len(lines[6]) // 2])
    kept = _rows(part / "results.csv")[:5]
    ex.sweep(["fig2a"], reps=2, out=part, workers=2, resume=True, grid_fn=tiny_grid)
    after = _rows(part / "results.csv")
    assert len(after) == 12
    assert after[:5] == kept  # untouched, including their seconds
    assert _strip(after) == _strip(_rows(full / "results.csv"))
    # Resuming a complete sweep computes nothing and adds nothing: no
    # executor is even started, and the file keeps its bytes.
    before = (part / "results.csv").read_bytes()

    def no_executor(*args, **kwargs):
        raise AssertionError("a complete sweep was resumed with work left to do")

    monkeypatch.setattr("jointsom.executors.make_executor", no_executor)
    ex.sweep(["fig2a"], reps=2, out=part, workers=2, resume=True, grid_fn=tiny_grid)
    assert (part / "results.csv").read_bytes() == before


def test_dask_executor_runs_the_same_sweep(tmp_path, dask_cluster):
    local, remote = tmp_path / "local", tmp_path / "dask"
    ex.sweep(["fig2c"], reps=2, out=local, workers=1, grid_fn=tiny_grid)
    ex.sweep(["fig2c"], reps=2, out=remote, executor=f"dask://127.0.0.1:{dask_cluster}", grid_fn=tiny_grid)
    assert _strip(_rows(remote / "results.csv")) == _strip(_rows(local / "results.csv"))


def test_bad_executor_specs():
    from jointsom.executors import make_executor

    for spec, match in [("slurm", "local or dask"), ("dask://", "HOST:PORT")]:
        with pytest.raises(js.InvalidParameterError, match=match):
            make_executor(spec)


def _synthetic(trend, noise=0.0, seed=0):
    """Rows whose errors follow `trend` exactly (plus noise)."""
    rng = np.random.default_rng(seed)
    rows = []

    def add(exp, rep, **kw):
        cfg = dict(nodes=900, patterns=5000, range_deg=90.0, boundary_ratio=None) | kw
        e = trend(exp, cfg) * (1 + noise * rng.standard_normal())
        row = {k: e for k in ex.RESULT_FIELDS} | cfg
        rows.append(row | {"experiment": exp, "config": ex.config_key(cfg), "rep": rep, "e3_mean": e,
                           "e3_rms": e * 1.1, "mse": e * e, "epochs": 60, "seconds": 0.1})
    for rep in range(5):
        for n in (100, 400, 900):
            for r in range(10, 171, 20):
                add("fig2a", rep, nodes=n, range_deg=float(r))
            for p in range(500, 5001, 500):
                add("fig2b", rep, nodes=n, patterns=p)
        for s in range(10, 31, 4):
            add("fig2c", rep, nodes=s * s)
        for b in (0.25, 0.5, 1, 2, 4, 8):
            add("fig2d", rep, boundary_ratio=float(b))
    return rows


def paper_like(exp, c):
    e = 0.05 * (c["range_deg"] / 90) * (900 / c["nodes"]) ** 0.5 * (1 + 2000 / c["patterns"]) / (1 + 2000 / 5000)
    if c["boundary_ratio"] is not None:
        e *= 1 + 1 / (1 + c["boundary_ratio"])
    return e


def test_claims_hold_on_data_that_follows_the_paper():
    verdicts = [c["verdict"] for c in claims(_synthetic(paper_like, noise=0.01))]
    assert verdicts[:4] == ["holds"] * 4
    assert verdicts[4] in ("holds", "partly holds", "does not hold")


def test_claims_fail_on_data_that_contradicts_the_paper():
    def contrary(exp, c):
        e = 0.05 * (90 / c["range_deg"]) * (c["nodes"] / 900) * (c["patterns"] / 5000) ** 2
        if c["boundary_ratio"] is not None:
            e *= 1 + c["boundary_ratio"]
        return e

    verdicts = [c["verdict"] for c in claims(_synthetic(contrary, noise=0.01))]
    assert verdicts[:4] == ["does not hold"] * 4


def test_report_files(tmp_path):
    rows = _synthetic(paper_like, noise=0.02)
    rep = build_report(tmp_path, rows)
    for p in ex.EXPERIMENTS:
        assert (tmp_path / f"{p}.png").stat().st_size > 1000 and (tmp_path / f"{p}.svg").exists()
    md = (tmp_path / "report.md").read_text()
    html = (tmp_path / "report.html").read_text()
    for c in rep["claims"]:
        assert c["verdict"] in md and c["claim"] in md
    assert "data:image/png;base64," in html and md.count("![fig2") == 4


def test_cli_experiment_quick_smoke(tmp_path):
    """The issue's CI smoke test: the real grid, --quick."""
    out = tmp_path / "q"
    r = subprocess.run([sys.executable, "-m", "jointsom", "experiment", "all", "--quick", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for p in ("fig2a.png", "fig2b.png", "fig2c.png", "fig2d.png", "results.csv", "report.md", "report.html"):
        assert (out / p).exists(), p
    rows = _rows(out / "results.csv")
    assert len(rows) == (18 + 10 + 6 + 3) * 2
    assert len(r.stdout.strip().splitlines()) == 5  # one verdict line per claim
