"""The paper's experiments. ``reproduce`` trains and scores the headline
configuration (900 nodes, 5000 patterns, 90 degrees) over several seeds."""

from __future__ import annotations

import math
import platform
import time

import numpy as np

from . import __version__
from ._validation import check_float, check_int
from .errors import InvalidParameterError
from .constraint import ConeConstraint
from .metrics import evaluate
from .sampling import sample_cone, sample_sphere
from .som import QuaternionSOM

__all__ = ["reproduce", "run_once", "PAPER_E3", "grid_shape"]

#: The paper's headline 3D error (900 nodes, 5000 patterns, 90 degrees).
PAPER_E3 = 5.63e-2
#: Size of the test set of uniform-sphere directions.
N_TEST = 20_000


def grid_shape(nodes: int) -> tuple[int, int]:
    """Rows and columns of a square grid of ``nodes`` nodes."""
    nodes = check_int(nodes, "nodes", 1)
    side = math.isqrt(nodes)
    if side * side != nodes:
        raise InvalidParameterError(
            f"Expected nodes to be a perfect square (the paper's grids are square: 100, 400, 900), got {nodes}."
        )
    return side, side


def run_once(*, nodes=900, patterns=5000, range_deg=90.0, seed=0, boundary_ratio=None, n_test=N_TEST,
             sign="strict", progress=False) -> dict:
    """One run of the protocol: sample, train, test on a fresh uniform-sphere set.

    Returns a flat dict (config, seed, epochs, converged, seconds and the
    metrics of :func:`jointsom.evaluate`).
    """
    rows, cols = grid_shape(nodes)
    patterns = check_int(patterns, "patterns", 1)
    range_deg = check_float(range_deg, "range", 0.0, 180.0)
    ss = np.random.SeedSequence(check_int(seed, "seed", 0))
    train_ss, test_ss, som_ss = ss.spawn(3)
    train = sample_cone(patterns, range_deg, np.random.default_rng(train_ss), boundary_ratio=boundary_ratio)
    test = sample_sphere(n_test, np.random.default_rng(test_ss))
    som_seed = int(som_ss.generate_state(1, dtype=np.uint64)[0])
    model = QuaternionSOM(rows, cols, sign=sign, random_state=som_seed, progress=progress)
    t0 = time.perf_counter()
    model.fit(train)
    seconds = time.perf_counter() - t0
    m = evaluate(model, test, ConeConstraint(range_deg))
    return {
        "nodes": nodes,
        "patterns": patterns,
        "range_deg": range_deg,
        "boundary_ratio": boundary_ratio,
        "seed": seed,
        "som_seed": som_seed,
        "epochs": model.n_epochs_,
        "converged": model.converged_,
        "seconds": seconds,
        "mse": m["mse"],
        "mse_per_component": m["mse_per_component"],
        "e3_mean": m["e3_mean"],
        "e3_rms": m["e3_rms"],
        "valid_e3_mean": m["valid"]["e3_mean"],
        "valid_e3_rms": m["valid"]["e3_rms"],
        "valid_mse": m["valid"]["mse"],
        "invalid_e3_mean": m["invalid"]["e3_mean"],
        "invalid_e3_rms": m["invalid"]["e3_rms"],
        "invalid_mse": m["invalid"]["mse"],
        "n_valid": m["valid"]["n"],
        "n_invalid": m["invalid"]["n"],
    }


SUMMARY_KEYS = (
    "e3_mean", "e3_rms", "valid_e3_mean", "invalid_e3_mean", "valid_e3_rms", "invalid_e3_rms",
    "mse", "mse_per_component", "valid_mse", "invalid_mse", "epochs", "seconds",
)


def reproduce(*, reps=10, nodes=900, patterns=5000, range_deg=90.0, seed=0, progress=False, on_run=None) -> dict:
    """The headline experiment over ``reps`` seeds (``seed``, ``seed + 1``, ...).

    Returns ``{"config": ..., "paper": {"e3_mean", "e3_rms", "mse",
    "epochs_mean", ..., "runs": [...]}, "summary": {metric: {"mean", "sd"}}}``.
    """
    reps = check_int(reps, "reps", 1)
    runs = []
    for r in range(reps):
        run = run_once(nodes=nodes, patterns=patterns, range_deg=range_deg, seed=seed + r, progress=progress)
        runs.append(run)
        if on_run is not None:
            on_run(run)
    summary = {}
    for k in SUMMARY_KEYS:
        v = np.array([run[k] for run in runs], dtype=float)
        summary[k] = {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else 0.0}
    return {
        "config": {
            "reps": reps,
            "nodes": nodes,
            "grid": list(grid_shape(nodes)),
            "patterns": patterns,
            "range_deg": float(range_deg),
            "seed": seed,
            "n_test": N_TEST,
            "sign": "strict",
            "jointsom": __version__,
            "python": platform.python_version(),
            "machine": platform.machine(),
        },
        "paper": {
            "reference_e3": PAPER_E3,
            "e3_mean": summary["e3_mean"]["mean"],
            "e3_rms": summary["e3_rms"]["mean"],
            "mse": summary["mse"]["mean"],
            "mse_per_component": summary["mse_per_component"]["mean"],
            "epochs_mean": summary["epochs"]["mean"],
            "converged_fraction": float(np.mean([run["converged"] for run in runs])),
            "runs": runs,
        },
        "summary": summary,
    }
