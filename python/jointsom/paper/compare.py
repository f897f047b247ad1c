"""``jointsom compare``: the learned constraint against the baselines, on
regions with exact ideals, with the same training and test data for all.

Per method and region: 3D error (mean, RMS) and rotation-angle error
(degrees) against the ideal correction, fraction of valid inputs changed,
fraction of invalid inputs accepted, and microseconds per ``correct`` query.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from .. import _core
from .._validation import check_choice, check_int
from ..constraint import ConeConstraint, ConeMinusConeConstraint, EllipticConeConstraint, SwingTwistConstraint
from ..learned import LearnedConstraint
from ..quat import X_AXIS, from_limb, multiply
from ..sampling import sample_cone_directions, sample_sphere
from .baselines import AnalyticBaseline, NearestSampleBaseline, OneClassSVMBaseline, PaperBaseline, TangentBaseline

__all__ = ["REGIONS", "compare", "METHODS"]

METHODS = ("learned", "paper", "knn", "ocsvm", "tangent", "analytic")


def _region(name):
    """(ideal, bounding cone degrees, twist range degrees or None, lattice)."""
    if name == "cone":
        return ConeConstraint(90), 90.0, None, (30, 30, 1)
    if name == "ellipse":
        return EllipticConeConstraint(90, 45), 90.0, None, (30, 30, 1)
    if name == "kidney":
        return ConeMinusConeConstraint.kidney(), 80.0, None, (30, 30, 1)
    if name == "swingtwist":
        return SwingTwistConstraint(80, -40, 40), 80.0, (-40.0, 40.0), (10, 10, 9)
    raise AssertionError(name)


REGIONS = ("cone", "ellipse", "kidney", "swingtwist")


def sample_region(name, n, rng):
    """n valid training orientations, uniform in the region (limbs uniform by
    area, twist uniform where it is constrained; otherwise zero twist)."""
    ideal, cap, twist, _ = _region(name)
    out = np.empty((0, 4))
    while len(out) < n:
        v = sample_cone_directions(n, cap, rng)
        q = from_limb(v)
        if twist is not None:
            tau = np.radians(rng.uniform(*twist, len(q)))
            q = multiply(q, np.column_stack([np.sin(tau / 2), np.zeros((len(q), 2)), np.cos(tau / 2)]))
        out = np.concatenate([out, q[ideal.is_valid(q)]])
    return np.ascontiguousarray(out[:n])


def _methods(lattice, seed):
    return {
        "learned": LearnedConstraint(*lattice, k=32 if lattice[2] > 1 else 16, random_state=seed),
        "paper": PaperBaseline(*lattice, random_state=seed),
        "knn": NearestSampleBaseline(),
        "ocsvm": OneClassSVMBaseline(),
        "tangent": TangentBaseline(),
        "analytic": AnalyticBaseline(),
    }


def run_region(name, seed, *, n_train=5000, n_test=20_000, methods=METHODS, plot=None):
    """One seed of one region: {method: metrics}. ``plot``: a PNG path for
    the region plot of the learned constraint (training limbs, prototypes,
    true and learned boundaries, corrections)."""
    ideal, _, twist, lattice = _region(name)
    rng = np.random.default_rng(np.random.SeedSequence([seed, REGIONS.index(name)]))
    train = sample_region(name, n_train, rng)
    test = (Rotation.random(n_test, random_state=rng).as_quat() if twist is not None
            else sample_sphere(n_test, rng))
    want = ideal.correct(test)
    valid = ideal.is_valid(test)
    out = {}
    for mname, model in _methods(lattice, seed).items():
        if mname not in methods:
            continue
        model.fit(train)
        t0 = time.perf_counter()
        got = np.asarray(model.correct(test))
        dt = time.perf_counter() - t0
        e3 = np.linalg.norm(_core.quat_to_limbs(np.ascontiguousarray(got), X_AXIS)
                            - _core.quat_to_limbs(want, X_AXIS), axis=1)
        ang = np.degrees(_core.quat_angle_between(np.ascontiguousarray(got), want))
        out[mname] = {
            "e3_mean": float(e3.mean()),
            "e3_rms": float(np.sqrt((e3**2).mean())),
            "angle_deg_mean": float(ang.mean()),
            "valid_changed": float((got[valid] != test[valid]).any(axis=1).mean()),
            "invalid_accepted": float(np.asarray(model.is_valid(test[~valid])).mean()),
            "us_per_query": dt / len(test) * 1e6,
        }
    if plot is not None and "learned" in methods:
        from .figures import region_plot  # matplotlib: only when a plot is asked for

        learned = _methods(lattice, seed)["learned"].fit(train)
        region_plot(plot, train=train, learned=learned, ideal=ideal, test=test,
                    title=f"{name}: learned constraint (seed {seed})")
    return out


def compare(region="cone", reps=10, *, seed=0, n_train=5000, n_test=20_000, methods=METHODS, plot=None) -> dict:
    """Mean over ``reps`` seeds: ``{"region", "reps", "methods": {name: metrics}}``.
    ``plot``: PNG path of the region plot of the first seed."""
    check_choice(region, "region", set(REGIONS))
    reps = check_int(reps, "reps", 1)
    runs = [run_region(region, seed + r, n_train=n_train, n_test=n_test, methods=methods,
                       plot=plot if r == 0 else None) for r in range(reps)]
    agg = {m: {k: float(np.mean([run[m][k] for run in runs])) for k in runs[0][m]} for m in runs[0]}
    return {"region": region, "reps": reps, "n_train": n_train, "n_test": n_test, "methods": agg}


def format_table(result) -> str:
    keys = ("e3_mean", "e3_rms", "angle_deg_mean", "valid_changed", "invalid_accepted", "us_per_query")
    lines = [f"region {result['region']}: {result['reps']} seed(s), {result['n_train']} training, "
             f"{result['n_test']} test orientations",
             f"{'method':<10}" + "".join(f"{k:>18}" for k in keys)]
    for m, v in result["methods"].items():
        lines.append(f"{m:<10}" + "".join(f"{v[k]:>18.4g}" for k in keys))
    return "\n".join(lines)
