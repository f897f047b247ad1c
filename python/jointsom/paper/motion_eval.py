"""Learned constraints on real recordings, checked on motion they never saw.

For both shoulders of CMU 01_01 (``LeftArm``, ``RightArm``: one long clip,
held out in contiguous blocks) and of the DeepMimic humanoid3d clips
(``left_shoulder``, ``right_shoulder``: one clip held out at a time), every
method is fitted on the training parts and scored on the held-out part. Two
numbers describe a constraint: **recall**, the fraction of held-out frames
it accepts, and **volume**, the fraction of uniformly random orientations it
accepts (smaller is tighter). Each method has a score (valid when the score
is at most a threshold), so one fit gives its whole recall-volume curve:

- ``learned``: :meth:`LearnedConstraint.hull_distance` / ``h`` (the curve
  runs over ``margin``; the dot is the default margin 0.5);
- ``analytic``: the engine-style reference (PhysX, Unity, Unreal joints): a
  swing cone about the rest axis and a twist range fitted to the training
  frames; the score is how far swing or twist is beyond them (degrees), so
  the curve grows or shrinks both limits together and its dot is the
  fitted limit;
- ``nearest``, ``tangent``, ``paper``, ``ocsvm``: the baselines of
  :mod:`jointsom.paper.baselines`, each with its own distance as the score.

The acceptance checks: at the volume of the fitted analytic limit, the
learned constraint accepts at least as many held-out frames; at 95%
recall it accepts less volume. ``sparse`` repeats the learned and analytic
curves with 100, 300 and all training frames, with the margin calibrated
(:meth:`LearnedConstraint.calibrate`, 99%) on the training frames alone.
Quaternions are scalar-last throughout.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import _core
from .._validation import as_quats
from ..errors import DataFileError
from ..io import atomic_write
from ..learned import LearnedConstraint
from ..motion import load_joint
from .baselines import AnalyticBaseline, NearestSampleBaseline, OneClassSVMBaseline, PaperBaseline, TangentBaseline, _rotvec

__all__ = ["evaluate_motion", "format_motion_table", "recall_volume_curve", "DATASETS"]

#: (name, relative path glob, joint, held-out split)
DATASETS = (
    ("CMU 01_01 LeftArm", "mocap/cmu/01_01.bvh", "LeftArm", "blocks"),
    ("CMU 01_01 RightArm", "mocap/cmu/01_01.bvh", "RightArm", "blocks"),
    ("DeepMimic left_shoulder", "mocap/deepmimic/humanoid3d_*.txt", "left_shoulder", "files"),
    ("DeepMimic right_shoulder", "mocap/deepmimic/humanoid3d_*.txt", "right_shoulder", "files"),
)
LATTICE = (10, 10, 9)
RECALL_TARGET = 0.95
SPARSE_LEVELS = (100, 300, None)


def _files(data: Path, pattern: str) -> list[Path]:
    found = sorted(p for p in data.glob(pattern) if "character" not in p.name)
    if not found:
        raise DataFileError(f"{data / pattern}: no motion files found; pass --data pointing at the shared data folder "
                            "(the one holding mocap/cmu and mocap/deepmimic).")
    return found


# -- scores: valid when score <= threshold ---------------------------------------------


class _Learned:
    name = "learned"

    def __init__(self, seed, axis):
        self.seed, self.axis = seed, axis

    def fit(self, q):
        self.model = LearnedConstraint(*LATTICE, axis=self.axis, random_state=self.seed).fit(q)
        self.fitted = self.model.margin
        return self

    def score(self, q):
        return self.model.hull_distance(q) / self.model.h_


class _Analytic:
    name = "analytic"

    def __init__(self, seed, axis):
        self.axis = axis
        self.fitted = 0.0

    def fit(self, q):
        self.base = AnalyticBaseline(axis=self.axis).fit(q)
        return self

    def score(self, q):
        ax = tuple(self.axis)
        limbs = _core.quat_to_limbs(np.ascontiguousarray(q), ax)
        swing = np.degrees(np.arctan2(np.linalg.norm(np.cross(limbs, ax), axis=1), limbs @ np.asarray(ax)))
        tw = np.degrees(_core.quat_twist_angle(np.ascontiguousarray(q), ax))
        lo, hi = self.base.twist_range_deg_
        return np.maximum.reduce([swing - self.base.half_angle_deg_, lo - tw, tw - hi])


class _Nearest:
    name = "nearest sample"

    def __init__(self, seed, axis):
        pass

    def fit(self, q):
        self.base = NearestSampleBaseline().fit(q)
        self.fitted = self.base.radius_
        return self

    def score(self, q):
        return self.base._nearest(q)[0]


class _Tangent:
    name = "tangent"

    def __init__(self, seed, axis):
        pass

    def fit(self, q):
        self.base = TangentBaseline().fit(q)
        self.fitted = self.base.radius_
        return self

    def score(self, q):
        return np.linalg.norm(_rotvec(self.base.mean_, q), axis=1)


class _Paper:
    name = "paper"

    def __init__(self, seed, axis):
        self.seed = seed

    def fit(self, q):
        self.base = PaperBaseline(random_state=self.seed).fit(q)
        self.fitted = self.base.threshold_
        return self

    def score(self, q):
        return np.asarray(self.base.som_.distance(q))


class _OCSVM:
    name = "one-class SVM"

    def __init__(self, seed, axis):
        self.fitted = 0.0

    def fit(self, q):
        self.base = OneClassSVMBaseline().fit(q)
        return self

    def score(self, q):
        return -self.base._score(q)


METHODS = (_Learned, _Analytic, _Nearest, _Tangent, _Paper, _OCSVM)


# -- curves -----------------------------------------------------------------------------


def recall_volume_curve(held, rand, extra=(), points=240):
    """Recall (pooled over held-out parts) and volume (mean over the parts'
    models) at thresholds spread over both score sets. ``held``, ``rand``:
    per-part score arrays."""
    hp = np.sort(np.concatenate(held))
    rs = [np.sort(r) for r in rand]
    finite = lambda a: a[np.isfinite(a)]
    levels = [np.quantile(finite(hp), np.linspace(0, 1, points))]
    rp = finite(np.concatenate(rs))
    if len(rp):
        levels.append(np.quantile(rp, np.geomspace(1e-5, 1, points)))
    t = np.unique(np.concatenate([*levels, np.asarray(extra, dtype=float)]))
    return t, _recall(hp, t), _volume(rs, t)


def _recall(sorted_held, t):
    return np.searchsorted(sorted_held, t, side="right") / len(sorted_held)


def _volume(sorted_rand, t):
    return np.mean([np.searchsorted(r, t, side="right") / len(r) for r in sorted_rand], axis=0)


def _at_volume(curve, v):
    """The best recall with volume <= v (no interpolation)."""
    _, rec, vol = curve
    ok = vol <= v + 1e-12
    return float(rec[ok].max()) if ok.any() else 0.0


def _at_recall(curve, r):
    """The least volume with recall >= r."""
    _, rec, vol = curve
    ok = rec >= r - 1e-12
    return float(vol[ok].min()) if ok.any() else 1.0


def _pack(curve, keep=200):
    t, r, v = curve
    idx = np.unique(np.linspace(0, len(t) - 1, min(keep, len(t))).round().astype(int))
    return {"threshold": [float(x) for x in t[idx]], "recall": [float(x) for x in r[idx]], "volume": [float(x) for x in v[idx]]}


# -- datasets ---------------------------------------------------------------------------


def _parts(track, split, blocks, max_parts):
    n = len(track.quaternions)
    labels = track.file_index if split == "files" else np.arange(n) * blocks // n
    uniq = np.unique(labels)
    return labels, uniq[:max_parts] if max_parts else uniq


def evaluate_motion(data, out=None, *, quick=False, seed=0, n_random=100_000, progress=None):
    """Run the held-out evaluation; write ``motion.json``, ``motion.md``,
    ``motion-curves.png`` and ``motion-sparse.png`` into ``out`` when given.

    ``data`` is the folder holding ``mocap/cmu/01_01.bvh`` and
    ``mocap/deepmimic/humanoid3d_*.txt`` (required: the recordings are not
    part of jointsom). ``quick``: one CMU and one DeepMimic shoulder, 3
    held-out parts, the learned and analytic methods and two sparse levels
    (a smoke test)."""
    data = Path(data)
    t0 = time.perf_counter()
    n_random = 20_000 if quick else int(n_random)
    rand = Rotation.random(n_random, random_state=seed).as_quat()
    sets = DATASETS[::2] if quick else DATASETS
    methods = METHODS[:2] if quick else METHODS
    levels = (100, None) if quick else SPARSE_LEVELS
    results = []
    for name, pattern, joint, split in sets:
        track = load_joint(_files(data, pattern), joint)
        q, _ = as_quats(track.quaternions, name=name)
        axis = track.rest_axis
        labels, parts = _parts(track, split, 5, 3 if quick else None)
        scores = {m.name: ([], [], []) for m in methods}
        for i, g in enumerate(parts):
            held = labels == g
            train, test = q[~held], q[held]
            for M in methods:
                m = M(seed + 101 * i, axis).fit(train)
                s = scores[M.name]
                s[0].append(m.score(test))
                s[1].append(m.score(rand))
                s[2].append(m.fitted)
            if progress:
                progress(f"{name}: part {i + 1} of {len(parts)}")
        ds = {"name": name, "joint": joint, "files": [Path(f).name for f in track.files], "frames": int(len(q)),
              "parts": int(len(parts)), "split": "one clip held out at a time" if split == "files"
              else "5 contiguous blocks, one held out at a time", "rest_axis": [float(v) for v in axis], "methods": {}}
        curves = {}
        for M in methods:
            held_s, rand_s, fitted = scores[M.name]
            fixed = M.name in ("learned", "analytic", "one-class SVM")
            extra = [fitted[0]] if fixed else []
            c = recall_volume_curve(held_s, rand_s, extra)
            curves[M.name] = c
            if fixed:
                f = fitted[0]
                fp = {"threshold": float(f), "recall": float(_recall(np.sort(np.concatenate(held_s)), np.array([f]))[0]),
                      "volume": float(_volume([np.sort(r) for r in rand_s], np.array([f]))[0])}
            else:  # thresholds fitted per part: count each part at its own
                acc_h = np.concatenate([h <= f for h, f in zip(held_s, fitted)])
                acc_r = np.mean([(r <= f).mean() for r, f in zip(rand_s, fitted)])
                fp = {"threshold": float(np.mean(fitted)), "recall": float(acc_h.mean()), "volume": float(acc_r)}
            ds["methods"][M.name] = {"curve": _pack(c), "fitted": fp,
                                     "volume_at_recall_95": _at_recall(c, RECALL_TARGET)}
        a = ds["methods"]["analytic"]["fitted"]
        for mname, m in ds["methods"].items():
            m["recall_at_analytic_volume"] = _at_volume(curves[mname], a["volume"])
        lm = ds["methods"]["learned"]
        ds["acceptance"] = {
            "analytic_volume": a["volume"],
            "analytic_recall": a["recall"],
            "learned_recall_at_analytic_volume": lm["recall_at_analytic_volume"],
            "recall_ok": lm["recall_at_analytic_volume"] >= a["recall"],
            "analytic_volume_at_95": ds["methods"]["analytic"]["volume_at_recall_95"],
            "learned_volume_at_95": lm["volume_at_recall_95"],
            "volume_ok": lm["volume_at_recall_95"] < ds["methods"]["analytic"]["volume_at_recall_95"],
        }
        ds["sparse"] = _sparse(q, labels, parts, axis, rand, seed, levels, quick)
        results.append(ds)
    result = {
        "config": {"random_orientations": n_random, "seed": seed, "lattice": list(LATTICE), "quick": quick,
                   "recall_target": RECALL_TARGET, "seconds": round(time.perf_counter() - t0, 1)},
        "datasets": results,
    }
    if out is not None:
        write_motion_report(out, result)
    return result


def _sparse(q, labels, parts, axis, rand, seed, levels, quick):
    out = []
    for n_train in levels:
        held_l, rand_l, held_a, rand_a, fa_h, fa_r, cal_h, cal_r, hs, margins = ([] for _ in range(10))
        for i, g in enumerate(parts):
            held = labels == g
            train, test = q[~held], q[held]
            if n_train is not None and n_train < len(train):
                train = train[np.linspace(0, len(train) - 1, n_train).round().astype(int)]
            lm = _Learned(seed + 7 + 101 * i, axis).fit(train)
            sh, sr = lm.score(test), lm.score(rand)
            held_l.append(sh)
            rand_l.append(sr)
            hs.append(lm.model.h_)
            lm.model.calibrate(0.99, folds=3 if quick else 5)
            margins.append(lm.model.margin)
            cal_h.append(sh <= lm.model.margin)
            cal_r.append((sr <= lm.model.margin).mean())
            am = _Analytic(0, axis).fit(train)
            ah, ar = am.score(test), am.score(rand)
            held_a.append(ah)
            rand_a.append(ar)
            fa_h.append(ah <= 0)
            fa_r.append((ar <= 0).mean())
        lc = recall_volume_curve(held_l, rand_l)
        ac = recall_volume_curve(held_a, rand_a)
        fav = float(np.mean(fa_r))
        out.append({
            "n_train": "all" if n_train is None else n_train,
            "h_deg": float(np.degrees(np.mean(hs))),
            "learned": _pack(lc),
            "analytic": _pack(ac),
            "analytic_fitted": {"recall": float(np.concatenate(fa_h).mean()), "volume": fav},
            "learned_recall_at_analytic_volume": _at_volume(lc, fav),
            "calibrated": {"margin_h": float(np.mean(margins)),
                           "margin_deg": float(np.degrees(np.mean(np.asarray(margins) * np.asarray(hs)))),
                           "recall": float(np.concatenate(cal_h).mean()), "volume": float(np.mean(cal_r))},
            "default_margin": {"recall": float(np.mean(np.concatenate(held_l) <= 0.5)),
                               "volume": float(np.mean([(r <= 0.5).mean() for r in rand_l]))},
        })
    return out


# -- report -----------------------------------------------------------------------------


def _f(x):
    return f"{x:.3f}" if x >= 0.01 or x == 0 else f"{x:.2e}"


def format_motion_table(result) -> str:
    lines = []
    for ds in result["datasets"]:
        a = ds["acceptance"]
        lines += [f"{ds['name']}: {ds['frames']} frames, {ds['parts']} held-out parts ({ds['split']})",
                  f"  {'method':<16}{'fitted recall':>14}{'fitted volume':>15}{'recall @ analytic vol':>23}{'volume @ 95%':>14}"]
        for mname, m in ds["methods"].items():
            lines.append(f"  {mname:<16}{_f(m['fitted']['recall']):>14}{_f(m['fitted']['volume']):>15}"
                         f"{_f(m['recall_at_analytic_volume']):>23}{_f(m['volume_at_recall_95']):>14}")
        lines.append(f"  acceptance: learned recall {_f(a['learned_recall_at_analytic_volume'])} >= analytic "
                     f"{_f(a['analytic_recall'])} at volume {_f(a['analytic_volume'])}: {'yes' if a['recall_ok'] else 'NO'}; "
                     f"volume at 95% recall {_f(a['learned_volume_at_95'])} < {_f(a['analytic_volume_at_95'])}: "
                     f"{'yes' if a['volume_ok'] else 'NO'}")
        lines.append(f"  sparse: {'frames':>6}{'h (deg)':>9}{'margin (h)':>12}{'margin (deg)':>14}{'recall':>8}{'volume':>9}"
                     f"{'default 0.5h recall':>21}{'analytic recall/volume':>24}")
        for sp in ds["sparse"]:
            c, d, af = sp["calibrated"], sp["default_margin"], sp["analytic_fitted"]
            lines.append(f"          {str(sp['n_train']):>6}{sp['h_deg']:>9.3g}{c['margin_h']:>12.3g}{c['margin_deg']:>14.3g}"
                         f"{_f(c['recall']):>8}{_f(c['volume']):>9}{_f(d['recall']):>21}{_f(af['recall']) + ' / ' + _f(af['volume']):>24}")
        lines.append("")
    lines.append(f"{result['config']['random_orientations']} uniform random orientations; {result['config']['seconds']} s")
    return "\n".join(lines)


def motion_markdown(result) -> list[str]:
    md = ["## Recorded motion: held-out recall against volume", "",
          "From `jointsom evaluate-motion --out DIR` (motion.json, motion-curves.png, motion-sparse.png). "
          "Recall: held-out frames accepted; volume: uniformly random orientations accepted "
          f"({result['config']['random_orientations']}). Learned: {LATTICE[0]} x {LATTICE[1]} x {LATTICE[2]} map, "
          "curve over the margin. Analytic: swing cone plus twist range fitted to the training frames "
          "(engine-style joint limit), curve over growing or shrinking both limits.", ""]
    for ds in result["datasets"]:
        a = ds["acceptance"]
        md += [f"### {ds['name']} ({ds['frames']} frames; {ds['split']}, {ds['parts']} parts)", "",
               "| method | recall as fitted | volume as fitted | recall at the analytic's volume | volume at 95% recall |",
               "| --- | ---: | ---: | ---: | ---: |"]
        md += [f"| {mname} | {_f(m['fitted']['recall'])} | {_f(m['fitted']['volume'])} | "
               f"{_f(m['recall_at_analytic_volume'])} | {_f(m['volume_at_recall_95'])} |" for mname, m in ds["methods"].items()]
        md += ["", f"Acceptance: at the analytic's volume {_f(a['analytic_volume'])} the learned constraint accepts "
               f"{_f(a['learned_recall_at_analytic_volume'])} of held-out frames against {_f(a['analytic_recall'])} "
               f"(**{'met' if a['recall_ok'] else 'not met'}**); at 95% recall it accepts volume "
               f"{_f(a['learned_volume_at_95'])} against {_f(a['analytic_volume_at_95'])} "
               f"(**{'met' if a['volume_ok'] else 'not met'}**).", "",
               "| training frames | h (deg) | calibrated margin (h) | (deg) | held-out recall | volume | recall at default margin 0.5 | analytic recall / volume |",
               "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for sp in ds["sparse"]:
            c, d, af = sp["calibrated"], sp["default_margin"], sp["analytic_fitted"]
            md.append(f"| {sp['n_train']} | {sp['h_deg']:.3g} | {c['margin_h']:.3g} | {c['margin_deg']:.3g} | {_f(c['recall'])} | "
                      f"{_f(c['volume'])} | {_f(d['recall'])} | {_f(af['recall'])} / {_f(af['volume'])} |")
        md.append("")
    md += ["![curves](motion-curves.png)", "", "![sparse](motion-sparse.png)", ""]
    return md


def write_motion_report(out, result):
    from .figures import motion_curves_plot, sparse_plot  # matplotlib: only when writing

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "motion.json", "w", encoding="utf-8") as f:
        json.dump(result, f, indent=1)
    motion_curves_plot(out / "motion-curves.png", result)
    sparse_plot(out / "motion-sparse.png", result)
    with atomic_write(out / "motion.md", "w", encoding="utf-8") as f:
        f.write("# jointsom: learned joint constraints on recorded motion\n\n" + "\n".join(motion_markdown(result)) + "\n")
