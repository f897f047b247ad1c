"""The paper's experiments. ``reproduce`` trains and scores the headline
configuration (900 nodes, 5000 patterns, 90 degrees) over several seeds."""

from __future__ import annotations

import math
import platform
import time

import numpy as np

from .. import executors
from .._validation import check_float, check_int
from .._version import __version__
from ..constraint import ConeConstraint
from ..errors import DataFileError, InvalidParameterError
from ..io import CsvLog
from ..metrics import evaluate
from ..sampling import sample_cone, sample_sphere
from ..som import QuaternionSOM

__all__ = ["reproduce", "run_once", "PAPER_E3", "grid_shape", "grid", "config_key", "EXPERIMENTS", "sweep"]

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


# -- Figure 2 sweeps ---------------------------------------------------------------

#: The paper's Figure 2 panels (caption order: (b) patterns, (c) nodes).
EXPERIMENTS = ("fig2a", "fig2b", "fig2c", "fig2d")

#: Fields of one row of results.csv, in order.
RESULT_FIELDS = (
    "experiment", "config", "rep", "nodes", "patterns", "range_deg", "boundary_ratio", "seed",
    "epochs", "converged", "seconds", "mse", "mse_per_component", "e3_mean", "e3_rms",
    "valid_e3_mean", "valid_e3_rms", "valid_mse", "invalid_e3_mean", "invalid_e3_rms", "invalid_mse",
    "n_valid", "n_invalid",
)


def _every_other(values, quick):
    return values[::2] if quick else values


def grid(experiment: str, quick: bool = False) -> list[dict]:
    """The configurations of one panel: dicts of nodes, patterns, range_deg,
    boundary_ratio. Not varied: 900 nodes, 5000 patterns, 90 degrees.
    ``quick`` keeps every other grid point (first and last kept where the
    count is odd)."""
    if experiment == "fig2a":
        return [dict(nodes=n, patterns=5000, range_deg=float(r), boundary_ratio=None)
                for n in _every_other([100, 400, 900], quick) for r in _every_other(list(range(10, 171, 10)), quick)]
    if experiment == "fig2b":
        return [dict(nodes=n, patterns=p, range_deg=90.0, boundary_ratio=None)
                for n in _every_other([100, 400, 900], quick) for p in _every_other(list(range(500, 5001, 500)), quick)]
    if experiment == "fig2c":
        return [dict(nodes=s * s, patterns=5000, range_deg=90.0, boundary_ratio=None)
                for s in _every_other(list(range(10, 31, 2)), quick)]
    if experiment == "fig2d":
        return [dict(nodes=900, patterns=5000, range_deg=90.0, boundary_ratio=r)
                for r in _every_other([0.25, 0.5, 1.0, 2.0, 4.0, 8.0], quick)]
    raise InvalidParameterError(f"Unknown experiment {experiment!r}; expected one of {', '.join(EXPERIMENTS)} or all.")


def config_key(cfg: dict) -> str:
    """A stable text key of a configuration (the ``config`` column)."""
    ratio = "none" if cfg["boundary_ratio"] is None else f"{cfg['boundary_ratio']:g}"
    return f"nodes={cfg['nodes']};patterns={cfg['patterns']};range={cfg['range_deg']:g};ratio={ratio}"


def run_seed(base_seed: int, key: str, rep: int) -> int:
    """The seed of one run: a function of the configuration and repetition
    only, so a configuration shared by two panels is the same run."""
    import zlib

    ss = np.random.SeedSequence([base_seed, zlib.crc32(key.encode()), rep])
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def _estimated_cost(cfg: dict) -> float:
    # Maps with many patterns per node rarely converge and run all 10,000
    # epochs; start those first so the pool is not left waiting on them.
    epochs = 10_000 if cfg["patterns"] / cfg["nodes"] > 8 else 60
    return epochs * cfg["patterns"] * (cfg["nodes"] + 50)


def _task(item):
    """One run, in a worker process (top level: picklable)."""
    cfg, rep, seed = item
    return run_once(nodes=cfg["nodes"], patterns=cfg["patterns"], range_deg=cfg["range_deg"],
                    boundary_ratio=cfg["boundary_ratio"], seed=seed)


def _row(experiment, cfg, rep, run):
    row = {"experiment": experiment, "config": config_key(cfg), "rep": rep}
    row.update({k: run[k] for k in RESULT_FIELDS if k in run})
    row["seed"] = run["seed"]
    return row


def parse_row(row: dict) -> dict:
    """A results.csv row (all strings) as typed values."""
    out = dict(row)
    for k in ("rep", "nodes", "patterns", "epochs", "n_valid", "n_invalid"):
        out[k] = int(row[k])
    out["seed"] = int(row["seed"])
    out["converged"] = row["converged"] == "true"
    out["boundary_ratio"] = None if row["boundary_ratio"] == "" else float(row["boundary_ratio"])
    for k in RESULT_FIELDS:
        if k not in out or isinstance(out[k], (int, bool)) or out[k] is None:
            continue
        if k not in ("experiment", "config"):
            out[k] = float(row[k])
    return out


def sweep(experiments, *, reps=10, out, executor="local", workers=None, resume=False, quick=False,
          base_seed=0, progress=False, grid_fn=None) -> list[dict]:
    """Run the Figure 2 sweeps, appending one row per run to ``out/results.csv``.

    Parameters
    ----------
    experiments : list of str
        Panels from :data:`EXPERIMENTS`.
    reps : int
        Repetitions per configuration (``quick`` uses 2).
    out : path
        Output folder (created if missing).
    executor : "local" or "dask://HOST:PORT"
    workers : int, optional
        Local processes (default: all cores).
    resume : bool
        Keep the rows already in ``results.csv`` and compute only the
        missing runs. Without it an existing results file is an error, so
        nothing already computed is overwritten.
    quick : bool
        Every other grid point and 2 repetitions.
    grid_fn : callable, optional
        ``grid_fn(experiment, quick) -> list of configurations``; default
        :func:`grid` (the paper's). Lets a study sweep its own grid.

    Returns
    -------
    list of dict
        Every row of the requested panels, typed.
    """
    from pathlib import Path

    reps = 2 if quick else check_int(reps, "reps", 1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = CsvLog(out / "results.csv", RESULT_FIELDS)
    if log.path.exists() and log.path.stat().st_size > 0 and not resume:
        raise DataFileError(
            f"{log.path} already exists; pass --resume to continue it, or choose another --out folder."
        )
    existing = log.read_rows()
    done = {(r["experiment"], r["config"], int(r["rep"])) for r in existing}
    by_run = {(r["config"], int(r["rep"])): r for r in existing}

    grid_fn = grid if grid_fn is None else grid_fn
    wanted = []  # (experiment, cfg, rep)
    for e in experiments:
        for cfg in grid_fn(e, quick):
            for rep in range(reps):
                if (e, config_key(cfg), rep) not in done:
                    wanted.append((e, cfg, rep))
    # One task per distinct (configuration, rep); a configuration shared by
    # several panels (900 nodes, 5000 patterns, 90 degrees) runs once.
    tasks: dict[tuple, list] = {}
    for e, cfg, rep in wanted:
        tasks.setdefault((config_key(cfg), rep), [cfg, []])[1].append(e)

    bar = None
    with log:
        # Rows whose run is already in the file under another panel: copy them.
        for (key, rep), (cfg, exps) in list(tasks.items()):
            if (key, rep) in by_run:
                src = by_run[(key, rep)]
                for e in exps:
                    log.append({**src, "experiment": e})
                del tasks[(key, rep)]
        items = sorted(
            ((cfg, rep, run_seed(base_seed, key, rep)) for (key, rep), (cfg, _) in tasks.items()),
            key=lambda it: -_estimated_cost(it[0]),
        )
        if items:
            if progress:
                import sys

                from tqdm import tqdm

                bar = tqdm(total=len(items), desc="runs", unit="run", file=sys.stderr, smoothing=0.05)
            try:
                with executors.make_executor(executor, workers) as ex:
                    for (cfg, rep, _seed), run in ex.map_unordered(_task, items):
                        for e in tasks[(config_key(cfg), rep)][1]:
                            log.append(_row(e, cfg, rep, run))
                        if bar is not None:
                            bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
    rows = [parse_row(r) for r in log.read_rows()]
    return [r for r in rows if r["experiment"] in experiments]
