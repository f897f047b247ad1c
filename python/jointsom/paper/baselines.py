"""Baselines the learned constraint is compared with, all fitted on the
same training orientations and answering ``is_valid`` and ``correct``.
Quaternions are scalar-last ``(x, y, z, w)``.

- :class:`PaperBaseline`: the paper's SOM (winner prototype); validity by the
  threshold its discussion suggests (the largest training distance to the
  winner).
- :class:`NearestSampleBaseline`: nearest training sample; valid within the
  largest nearest-neighbour distance of the samples.
- :class:`OneClassSVMBaseline`: scikit-learn's one-class SVM for validity,
  bisection along the geodesic from the nearest sample for the correction.
- :class:`TangentBaseline`: Johnson's tangent-space method: log map about
  the mean, valid within the largest training deviation, corrected toward
  the mean onto that radius.
- :class:`AnalyticBaseline`: a cone about the rest axis (half-angle = the
  largest training swing) plus the observed twist range, corrected by
  clamping swing and twist separately, as engine joint limits do.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .. import _core
from .._optional import import_optional
from .._validation import as_axis, as_quats
from ..constraint import SwingTwistConstraint
from ..quat import X_AXIS, align_hemisphere
from ..som import QuaternionSOM

__all__ = ["PaperBaseline", "NearestSampleBaseline", "OneClassSVMBaseline", "TangentBaseline", "AnalyticBaseline"]


def _mean_quat(q):
    _, vecs = np.linalg.eigh(q.T @ q)
    m = vecs[:, -1]
    return np.ascontiguousarray(m if m[3] >= 0 else -m)


def _signed_to(q, ref):
    """Rows of q flipped onto the hemisphere of ref."""
    return np.where((q @ ref)[:, None] < 0, -q, q)


def _rotvec(mu, q):
    """Rotation vectors of mu* q (sign aligned), shape (n, 3): the core's log map at mu."""
    return _core.quat_log_at(tuple(float(v) for v in mu), np.ascontiguousarray(q, dtype=np.float64))


def _exp(mu, t):
    """mu turned by the rotation vectors t: the core's exp map at mu."""
    return _core.quat_exp_at(tuple(float(v) for v in mu), np.ascontiguousarray(t, dtype=np.float64))


def _slerp(a, b, t):
    b = _signed_to_rows(b, a)
    dot = np.clip((a * b).sum(1), -1, 1)
    ang = np.arccos(dot)
    s = np.sin(ang)
    with np.errstate(invalid="ignore", divide="ignore"):
        wa = np.where(s > 1e-12, np.sin((1 - t) * ang) / s, 1 - t)
        wb = np.where(s > 1e-12, np.sin(t * ang) / s, t)
    out = wa[:, None] * a + wb[:, None] * b
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _signed_to_rows(b, a):
    return np.where(((a * b).sum(1))[:, None] < 0, -b, b)


class PaperBaseline:
    def __init__(self, rows=30, cols=30, layers=1, random_state=None):
        self.rows, self.cols, self.layers, self.random_state = rows, cols, layers, random_state

    def fit(self, q):
        self.som_ = QuaternionSOM(self.rows, self.cols, self.layers, random_state=self.random_state).fit(q)
        self.threshold_ = float(np.max(self.som_.distance(q)))
        return self

    def is_valid(self, q):
        return self.som_.distance(q) <= self.threshold_

    def correct(self, q):
        return self.som_.correct(q)


class NearestSampleBaseline:
    def fit(self, q):
        self.samples_ = align_hemisphere(as_quats(q)[0])
        self.tree_ = cKDTree(np.concatenate([self.samples_, -self.samples_]))
        d, _ = cKDTree(self.samples_).query(self.samples_, k=2)
        self.radius_ = float(d[:, 1].max())
        return self

    def _nearest(self, q):
        d, i = self.tree_.query(q)
        return d, self.samples_[i % len(self.samples_)]

    def is_valid(self, q):
        return self._nearest(as_quats(q)[0])[0] <= self.radius_

    def correct(self, q):
        q = as_quats(q)[0]
        d, s = self._nearest(q)
        return np.where((d <= self.radius_)[:, None], q, s)


class OneClassSVMBaseline:
    def __init__(self, nu=0.01, gamma="scale", bisection_steps=30):
        self.nu, self.gamma, self.bisection_steps = nu, gamma, bisection_steps

    def fit(self, q):
        OneClassSVM = import_optional("sklearn.svm", extra="paper", purpose="The one-class SVM baseline").OneClassSVM

        self.samples_ = align_hemisphere(as_quats(q)[0])
        self.mean_ = _mean_quat(self.samples_)
        self.svm_ = OneClassSVM(nu=self.nu, gamma=self.gamma).fit(self.samples_)
        self.tree_ = cKDTree(self.samples_)
        return self

    def _score(self, q):
        return self.svm_.decision_function(_signed_to(q, self.mean_))

    def is_valid(self, q):
        return self._score(as_quats(q)[0]) >= 0

    def correct(self, q):
        q = as_quats(q)[0]
        out = q.copy()
        bad = self._score(q) < 0
        if bad.any():
            qb = _signed_to(q[bad], self.mean_)
            inside = self.samples_[self.tree_.query(qb)[1]]
            lo, hi = np.zeros(len(qb)), np.ones(len(qb))  # fraction from the sample to q
            for _ in range(self.bisection_steps):
                mid = 0.5 * (lo + hi)
                ok = self._score(_slerp(inside, qb, mid)) >= 0
                lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
            out[bad] = _slerp(inside, qb, lo)
        return out


class TangentBaseline:
    def fit(self, q):
        self.samples_ = align_hemisphere(as_quats(q)[0])
        self.mean_ = _mean_quat(self.samples_)
        self.radius_ = float(np.linalg.norm(_rotvec(self.mean_, self.samples_), axis=1).max())
        return self

    def is_valid(self, q):
        return np.linalg.norm(_rotvec(self.mean_, as_quats(q)[0]), axis=1) <= self.radius_ * (1 + 1e-12)

    def correct(self, q):
        q = as_quats(q)[0]
        t = _rotvec(self.mean_, q)
        n = np.linalg.norm(t, axis=1)
        bad = n > self.radius_
        out = q.copy()
        if bad.any():
            moved = _exp(self.mean_, t[bad] * (self.radius_ / n[bad])[:, None])
            out[bad] = _signed_to_rows(moved, q[bad])
        return out


class AnalyticBaseline:
    """Engine-style joint limit fitted to the data: a swing cone about the
    rest axis (half-angle = the largest training swing) and the observed
    twist range, corrected by clamping swing and twist separately (what
    PhysX, Unity or Unreal joint limits do)."""

    def __init__(self, axis=X_AXIS):
        self.axis = axis

    def fit(self, q):
        q = as_quats(q)[0]
        ax = tuple(as_axis(self.axis))
        limbs = _core.quat_to_limbs(q, ax)
        ang = np.arctan2(np.linalg.norm(np.cross(limbs, ax), axis=1), limbs @ np.asarray(ax))
        self.half_angle_deg_ = float(np.degrees(ang.max()))
        tw = np.degrees(_core.quat_twist_angle(q, ax))
        self.twist_range_deg_ = (float(tw.min()), float(tw.max()))
        self._limit = SwingTwistConstraint(min(self.half_angle_deg_, 180.0), *self.twist_range_deg_, axis=ax)
        return self

    def is_valid(self, q):
        return self._limit.is_valid(q)

    def correct(self, q):
        return self._limit.clamp_separately(q)
