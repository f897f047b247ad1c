"""Limits for a whole rig, learned from takes: fit, check every joint of a
new take, and clean it.

:class:`SkeletonConstraint` holds the rig (joint names, parents, offsets,
channel orders) and one limit per rotating joint, each with a status:

``learned``
    A :class:`~jointsom.LearnedConstraint` of the joint's local rotations
    (a :class:`~jointsom.hinge.HingeConstraint` for a one-angle joint such
    as DeepMimic's knees and elbows), its margin calibrated by holding out
    whole takes.
``static``
    The joint does not move in the takes (every rotation within
    ``static_tol`` degrees of their mean): valid within ``static_tol`` of a
    recorded rotation.
``root``
    A joint with position channels: its rotation is the actor's heading,
    so it is not limited (``limit_root=True`` learns it like any other).
``skipped``
    A joint without rotation channels.
``excluded``
    Left out by ``joints`` / ``exclude``: not limited.

Rotations are each joint's local rotation relative to its parent, as the
take's format defines it (BVH: the joint's Euler channels composed in file
order, intrinsic), scalar-last ``(x, y, z, w)``. The file format is in
``docs/model-format.md``.
"""

from __future__ import annotations

import base64
import fnmatch
import json
import math
import os
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _core
from ._validation import as_quats, check_float, check_int, output_quats, output_rows, seed_from
from ._version import __version__
from .base import BaseEstimator
from .errors import InvalidParameterError, ModelFileError, MotionFileError, NotFittedError, RigMismatchError
from .io import atomic_write
from .learned import LearnedConstraint
from .quat import align_hemisphere

__all__ = ["SkeletonConstraint", "SkeletonCheck", "Rig", "RigJoint", "read_take", "rotation_speed",
           "SKELETON_FORMAT", "SKELETON_SCHEMA_VERSION", "STATUSES", "DEFAULT_BLEND", "fold_labels", "fit_joint"]

SKELETON_FORMAT = "jointsom-skeleton"
#: Version of the skeleton file layout (``docs/model-format.md``).
SKELETON_SCHEMA_VERSION = 1
#: The statuses a joint's limit can have, in the order summaries list them.
STATUSES = ("learned", "static", "root", "skipped", "excluded")
#: Uniform random rotations behind ``accepts_`` (a fixed set: the share is
#: comparable between joints and models).
ACCEPT_SAMPLES = 20_000
_ACCEPT_SEED = 20_240_601
#: Skeleton files larger than this are refused before parsing.
MAX_SKELETON_BYTES = 512 * 1024 * 1024
#: Seconds over which ``clean`` fades each correction in and out. Each
#: shared Character Creator take cleaned by a model fitted on the others:
#: without blending, a corrected joint's fastest turn reached 6 times the
#: fastest in the take; with 0.1 s, 4.3 times at worst (one upper arm; the
#: median joint 1.00), about what 0.05 and 0.2 s give (``make bench``,
#: BENCHMARKS.md, "Pops"; docs/design/skeleton-limits.md).
DEFAULT_BLEND = 0.1
#: Degrees: the default cap on a joint's calibrated margin. Measured by
#: ``jointsom evaluate-skeleton`` on the shared takes (held-out takes,
#: upper arms, forearms, thighs and calves): calibrated at 99% recall with
#: no cap, 95.0% of the injected impossible rotations were flagged (82.9%
#: on the Character Creator rig, whose upper arms' margins reach 49 and 87
#: degrees); one margin of 10 degrees for every joint flagged 99.9% with a
#: median false-flag share of 0.5% (docs/design/skeleton-limits.md).
MAX_MARGIN = 10.0
#: The rotation frame every quaternion of a skeleton model is in.
ROTATION_FRAME = ("each joint's local rotation relative to its parent, as the take's format composes it (BVH: the "
                  "joint's rotation channels in file order, intrinsic, degrees; right-handed), scalar-last x, y, z, w")


# -- the rig ----------------------------------------------------------------------------


@dataclass(frozen=True)
class RigJoint:
    """One joint of a rig: what a take and a model must agree on."""

    name: str
    parent: int | None
    offset: tuple[float, float, float]
    channels: tuple[str, ...]
    #: ``"ball"`` (any rotation), ``"hinge"`` (one angle), ``"root"``
    #: (position channels) or ``"none"`` (no rotation channels).
    kind: str


@dataclass(frozen=True)
class Rig:
    """A rig: its format (``"bvh"`` or ``"deepmimic"``) and joints in file order."""

    format: str
    joints: tuple[RigJoint, ...]

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @classmethod
    def of(cls, take) -> "Rig":
        fmt = "deepmimic" if hasattr(take, "hinge_angles") else "bvh"
        joints = []
        for j in take.joints:
            joints.append(RigJoint(name=j.name, parent=j.parent, offset=tuple(float(v) for v in j.offset),
                                   channels=tuple(j.channels), kind=_kind_of(take, j)))
        return cls(format=fmt, joints=tuple(joints))

    def difference(self, other: "Rig", a: str = "the model", b: str = "the take") -> str | None:
        """None when ``other`` is the same rig, else one sentence naming the
        first difference (joint names and order, parents, channels,
        offsets to within 1e-6 of the largest offset)."""
        from .motion import hierarchy_difference

        if self.format != other.format:
            return f"{a} is a {self.format} rig but {b} is {other.format}"
        return hierarchy_difference(self, other, labels=(a, b))

    def to_dict(self) -> dict:
        return {"format": self.format,
                "joints": [{"name": j.name, "parent": j.parent, "offset": list(j.offset), "channels": list(j.channels),
                            "kind": j.kind} for j in self.joints]}

    @classmethod
    def from_dict(cls, doc, path) -> "Rig":
        if not isinstance(doc, dict) or doc.get("format") not in ("bvh", "deepmimic") or not isinstance(doc.get("joints"), list):
            raise ModelFileError(f"{path}: field `rig` must hold `format` ('bvh' or 'deepmimic') and a `joints` list.")
        joints = []
        for i, j in enumerate(doc["joints"]):
            try:
                parent = j["parent"]
                ok = (isinstance(j["name"], str) and (parent is None or (type(parent) is int and 0 <= parent < i))
                      and len(j["offset"]) == 3 and all(isinstance(c, str) for c in j["channels"])
                      and j["kind"] in ("ball", "hinge", "root", "none"))
                offset = tuple(float(v) for v in j["offset"])
            except (KeyError, TypeError, ValueError):
                ok = False
            if not ok or not all(math.isfinite(v) for v in offset):
                raise ModelFileError(f"{path}: field `rig.joints[{i}]` must hold name, parent (an earlier joint's index "
                                     "or null), offset (3 numbers), channels (strings) and kind.")
            if any(x.name == j["name"] for x in joints):
                raise ModelFileError(f"{path}: field `rig.joints[{i}]` repeats the joint name {j['name']!r}; each "
                                     "joint of a rig has its own name.")
            joints.append(RigJoint(name=j["name"], parent=parent, offset=offset, channels=tuple(j["channels"]),
                                   kind=j["kind"]))
        return cls(format=doc["format"], joints=tuple(joints))


def _kind_of(take, joint) -> str:
    if hasattr(take, "kind"):  # DeepMimic: root, ball or hinge
        return take.kind(joint.name)
    rot = [c for c in joint.channels if c.endswith("rotation")]
    if not rot:
        return "none"
    if any(c.endswith("position") for c in joint.channels):
        return "root"
    return "ball"


def read_take(path, format: str | None = None):
    """A take of a whole rig: a :class:`~jointsom.motion.BvhMotion` for
    ``.bvh``, a :class:`~jointsom.deepmimic.DeepMimicMotion` for a DeepMimic
    clip (``.txt`` / ``.json``); ``format`` overrides the suffix."""
    from .motion import infer_format, read_bvh

    fmt = format or infer_format(path)
    if fmt == "bvh":
        return read_bvh(path)
    if fmt == "deepmimic":
        from .deepmimic import read_deepmimic_clip

        return read_deepmimic_clip(path)
    raise MotionFileError(f"{path}: a {fmt} file holds one quaternion track, not a take of a rig; skeleton commands "
                          "read BVH files and DeepMimic clips.")


def _takes(takes) -> list:
    if isinstance(takes, (str, Path)) or hasattr(takes, "joints"):
        takes = [takes]
    out = [read_take(t) if isinstance(t, (str, Path)) else t for t in takes]
    if not out:
        raise InvalidParameterError("no takes given; expected at least one BVH file or DeepMimic clip.")
    return out


def _unit_rows(q, take, name) -> np.ndarray:
    """The joint's rotations normalised; a zero or non-finite row is an error
    naming the file and frame."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=1)
    bad = ~(np.isfinite(n) & (n > 1e-12))
    if bad.any():
        f = int(np.flatnonzero(bad)[0])
        raise MotionFileError(f"{take.path}: joint {name!r}, frame {f}: the rotation is zero or not finite; expected a "
                              "rotation (a unit quaternion).")
    return np.ascontiguousarray(q / n[:, None])


def rotation_speed(q, frame_time: float, *, scalar_first: bool = False) -> np.ndarray:
    """Angular speed between consecutive rotations, degrees per second
    (``len(q) - 1`` values): the rotation angle from frame to frame over the
    frame time. ``q``: (n, 4) quaternions (either order: the angle between
    two rotations does not depend on it) or a ``Rotation``."""
    frame_time = check_float(frame_time, "frame_time", 0.0, None, lo_open=True)
    q, _ = as_quats(q, scalar_first=scalar_first)
    if len(q) < 2:
        return np.zeros(0)
    return np.degrees(_steps(q[1:], q[:-1])) / frame_time


# -- fitting one joint (a picklable task, for any executor) -------------------------------


def _joint_seed(random_state: int, name: str) -> int:
    """A joint's seed: from the model's and the joint's name, so that a
    joint's limit does not depend on which other joints are fitted."""
    return int(np.random.SeedSequence([random_state, zlib.crc32(name.encode("utf-8"))]).generate_state(1)[0])


def _accept_set() -> np.ndarray:
    rng = np.random.default_rng(_ACCEPT_SEED)
    q = rng.standard_normal((ACCEPT_SAMPLES, 4))
    return np.ascontiguousarray(q / np.linalg.norm(q, axis=1, keepdims=True))


def fit_joint(task: dict) -> dict:
    """Fit one joint's limit: the task a skeleton fit sends to its executor
    (a plain dict in and out, so that it crosses process and network
    boundaries). Returns the joint's entry of the skeleton document."""
    try:
        return _fit_joint(task)
    except Exception:
        raise
    except BaseException as exc:  # a panic of the Rust core (not picklable): keep its message
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        raise RuntimeError(f"joint {task['name']!r}: the Rust core stopped ({exc}); this is a bug in jointsom, "
                           "please report it with the take.") from None


def _fit_joint(task: dict) -> dict:
    p = task["params"]
    # (A copy: an array that crossed a network may be a read-only view of its buffer.)
    q = np.array(task["q"], dtype=np.float64, order="C")
    kind = task["kind"]
    groups = task["groups"]
    if kind == "hinge":
        from .hinge import HingeConstraint

        limit = HingeConstraint(axis=task["hinge_axis"], off_axis_tol=p["static_tol"]).fit(q)
        if limit.hi_ - limit.lo_ <= p["static_tol"]:
            # A hinge that does not move: valid within static_tol of its angles.
            limit.margin = p["static_tol"]
            doc = limit.to_dict()
            return {"name": task["name"], "status": "static", "kind": kind, "frames": int(len(q)),
                    "margin_deg": float(limit.margin), "accepts": float(np.mean(limit.is_valid(_accept_set()))),
                    "model": type(limit).__name__, "limit": doc}
    else:
        limit = LearnedConstraint(p["rows"], p["cols"], k=p["k"], axis=task["axis"], tol=p["tol"],
                                  min_spacing=p["min_spacing"], static_tol=p["static_tol"], random_state=task["seed"])
        limit.fit(q)
    if getattr(limit, "status_", "learned") == "learned":
        # The parts held out are those of the rows kept after thinning (a
        # take repeated adds no row, so its copies hold none).
        kept = getattr(limit, "kept_", None)
        if groups is not None and len(np.unique(groups if kept is None else groups[kept])) >= 2:
            limit.calibrate(p["recall"], groups=groups)
        else:
            n = len(limit.samples_) if getattr(limit, "samples_", None) is not None else limit.n_input_
            limit.calibrate(p["recall"], folds=min(p["folds"], max(2, n)))
        _cap_margin(limit, p.get("max_margin"))
    doc = limit.to_dict()
    if "som" in doc:  # timing is not part of the model: refits give identical files
        doc["som"]["training"]["fit_seconds"] = 0.0
    status = "static" if getattr(limit, "status_", "learned") == "static" else "learned"
    accepts = float(np.mean(limit.is_valid(_accept_set())))
    return {"name": task["name"], "status": status, "kind": kind, "frames": int(len(q)),
            "margin_deg": _margin_deg(limit), "accepts": accepts, "model": type(limit).__name__, "limit": doc}


def _cap_margin(limit, cap) -> None:
    """At most ``cap`` degrees of margin (see ``MAX_MARGIN``); the
    calibration records the margin it asked for."""
    if cap is None or limit.calibration_ is None:
        return
    asked = _margin_deg(limit)
    if asked <= cap:
        return
    if isinstance(limit, LearnedConstraint):
        limit.margin = float(cap / np.degrees(limit.h_))
    else:
        limit.margin = float(cap)
    limit.calibration_ = {**limit.calibration_, "margin": float(limit.margin), "margin_deg": float(cap),
                          "capped_from_deg": float(asked)}


def _margin_deg(limit) -> float:
    if type(limit).__name__ == "HingeConstraint":
        return float(limit.margin)
    if limit.status_ == "static":
        return float(limit.static_tol)
    return float(np.degrees(limit.margin * limit.h_))


def fold_labels(takes, folds: int) -> np.ndarray | None:
    """One label per frame: each take its own part when there are at most
    ``folds`` takes; more takes are dealt into ``folds`` parts of about
    equal frames (largest first), so the calibration's cost does not grow
    with the number of takes. None for one take (contiguous blocks)."""
    sizes = [t.n_frames for t in takes]
    if len(takes) < 2:
        return None
    if len(takes) <= folds:
        part = list(range(len(takes)))
    else:
        part, load = [0] * len(takes), [0] * folds
        for i in sorted(range(len(takes)), key=lambda i: (-sizes[i], i)):
            f = min(range(folds), key=lambda f: (load[f], f))
            part[i] = f
            load[f] += sizes[i]
    return np.repeat(np.asarray(part), sizes)


# -- the model ------------------------------------------------------------------------------


class SkeletonConstraint(BaseEstimator):
    """Limits for every joint of a rig, learned from takes.

    Parameters
    ----------
    joints : list of str or None, default=None
        Glob patterns (``fnmatch``, case-sensitive) of the joints to limit;
        None: every joint. The others get status ``"excluded"``.
    exclude : list of str or None, default=None
        Glob patterns of joints to leave out.
    recall : float, default=0.99
        Share of held-out frames each joint's calibrated margin accepts.
    max_margin : float or None, default=MAX_MARGIN (10)
        Degrees: no joint's margin exceeds this, whatever the calibration
        asks. A take of a motion the others never show can ask for a margin
        that accepts most of the rotation space (an upper arm's reached 87
        degrees on the shared Character Creator takes and accepted 79% of
        all rotations); capped, such a limit still flags what lies far
        from every recording. None: no cap. See ``MAX_MARGIN``.
    folds : int, default=5
        At most this many held-out parts: each take is a part when there
        are at most ``folds`` takes, more takes are dealt into ``folds``
        parts; one take is cut into ``folds`` contiguous blocks.
    min_spacing : float, default=0.5
        Degrees. Rotations closer than this to an earlier kept one are
        dropped before learning (:class:`~jointsom.LearnedConstraint`'s
        ``min_spacing``). It bounds a joint's samples by the size of its
        range of motion rather than by the frames recorded, so the model
        grows far less than linearly with takes; see
        ``docs/model-format.md`` for the size and what it costs in accuracy.
    static_tol : float, default=1.0
        Degrees: a joint whose rotations all lie within this of their mean
        is ``static``; also the hinge joints' off-axis tolerance.
    limit_root : bool, default=False
        Learn the root joint's rotation too (it is the actor's heading and
        usually left free).
    rows, cols, k, tol
        The per-joint map and hull size (:class:`~jointsom.LearnedConstraint`).
    random_state : int, default=0
        Seeds every joint (each joint's seed comes from this and its name).
    progress : bool or "auto", default="auto"
        A progress bar over the joints on stderr.

    Attributes
    ----------
    rig_ : Rig
    joint_names_ : list of str
        Every joint, in the rig's order.
    status_, kind_, limits_, frames_, margin_deg_, accepts_ : dict
        Per joint name: the status (see the module docstring), the kind
        (``"ball"``, ``"hinge"``, ``"root"``, ``"none"``), the fitted limit
        (None without one), training frames, margin in degrees and the
        share of uniform random rotations it accepts (an over-permissive
        limit shows as a large share).
    takes_ : list of dict
        The training takes (file name and frames).
    """

    def __init__(self, *, joints=None, exclude=None, recall=0.99, max_margin=MAX_MARGIN, folds=5, min_spacing=0.5,
                 static_tol=1.0, limit_root=False, rows=30, cols=30, k=16, tol=0.02, random_state=0, progress="auto"):
        self.joints = joints
        self.exclude = exclude
        self.recall = recall
        self.max_margin = max_margin
        self.folds = folds
        self.min_spacing = min_spacing
        self.static_tol = static_tol
        self.limit_root = limit_root
        self.rows, self.cols, self.k, self.tol = rows, cols, k, tol
        self.random_state = random_state
        self.progress = progress

    # -- fitting ----------------------------------------------------------------------
    def _fit_params(self) -> dict:
        return {"recall": check_float(self.recall, "recall", 0.0, 1.0, lo_open=True),
                "max_margin": None if self.max_margin is None else check_float(self.max_margin, "max_margin", 0.0, 180.0,
                                                                               lo_open=True),
                "folds": check_int(self.folds, "folds", 2),
                "min_spacing": check_float(self.min_spacing, "min_spacing", 0.0, 90.0),
                "static_tol": check_float(self.static_tol, "static_tol", 0.0, 90.0, lo_open=True),
                "rows": check_int(self.rows, "rows", 1), "cols": check_int(self.cols, "cols", 1),
                "k": check_int(self.k, "k", 1), "tol": check_float(self.tol, "tol", 0.0, 1.0),
                "limit_root": bool(self.limit_root), "random_state": seed_from(self.random_state)}

    def _selected(self, names) -> set[str]:
        """The joints ``joints`` / ``exclude`` keep; a pattern that matches
        no joint is an error (a typo would otherwise go unnoticed)."""
        from .motion import _unknown_joint

        def match(patterns, what):
            if patterns is None:
                return None
            patterns = [patterns] if isinstance(patterns, str) else list(patterns)
            hit = set()
            for pat in patterns:
                m = {n for n in names if fnmatch.fnmatchcase(n, pat)}
                if not m:
                    raise _unknown_joint(f"{what} {pat!r} matches no joint of the rig", pat, names, "the rig has")
                hit |= m
            return hit

        keep = match(self.joints, "--joints pattern")
        drop = match(self.exclude, "--exclude pattern") or set()
        return {n for n in names if (keep is None or n in keep) and n not in drop}

    def fit(self, takes, *, executor=None):
        """Learn every joint's limit from ``takes`` (paths or parsed takes
        of one rig). ``executor`` runs the joints (a
        :class:`~jointsom.executors.LocalExecutor` or
        :class:`~jointsom.executors.DaskExecutor`, entered by the caller);
        None fits them here, one after the other. Returns ``self``."""
        params = self._fit_params()
        takes = _takes(takes)
        rig = Rig.of(takes[0])
        for t in takes[1:]:
            diff = rig.difference(Rig.of(t), str(takes[0].path), str(t.path))
            if diff:
                raise RigMismatchError(f"{t.path}: not the rig of {takes[0].path}: {diff}. Fit each rig on its own.")
        selected = self._selected(rig.names)
        groups = fold_labels(takes, params["folds"])
        entries, tasks = {}, []
        for j in rig.joints:
            frames = int(sum(t.n_frames for t in takes))
            if j.kind == "none":
                entries[j.name] = _bare(j.name, "skipped", j.kind, frames)
            elif j.kind == "root" and not params["limit_root"]:
                entries[j.name] = _bare(j.name, "root", j.kind, frames)
            elif j.name not in selected:
                entries[j.name] = _bare(j.name, "excluded", j.kind, frames)
            else:
                q = np.concatenate([_unit_rows(t.local_quaternions(j.name), t, j.name) for t in takes])
                tasks.append({"name": j.name, "kind": "hinge" if j.kind == "hinge" else "ball", "q": q,
                              "groups": groups, "params": params, "seed": _joint_seed(params["random_state"], j.name),
                              "axis": _rest_axis(takes[0], j.name),
                              "hinge_axis": takes[0].hinge_axis(j.name) if j.kind == "hinge" else None})
        for entry in self._run(tasks, executor):
            entries[entry["name"]] = entry
        doc = {"params": params, "rig": rig.to_dict(),
               "takes": [{"file": Path(str(t.path)).name, "frames": int(t.n_frames)} for t in takes],
               "joints": [entries[j.name] for j in rig.joints]}
        self._set_state(doc, "model")
        return self

    def _run(self, tasks, executor):
        bar = _bar(self.progress, len(tasks))
        try:
            if executor is None:
                for t in sorted(tasks, key=lambda t: -len(t["q"])):
                    if bar is not None:
                        bar.set_postfix_str(t["name"], refresh=False)
                    yield fit_joint(t)
                    if bar is not None:
                        bar.update(1)
            else:
                # Largest first, so the last joints to finish are short ones.
                for task, entry in executor.map_unordered(fit_joint, sorted(tasks, key=lambda t: -len(t["q"]))):
                    if bar is not None:
                        bar.set_postfix_str(task["name"], refresh=False)
                        bar.update(1)
                    yield entry
        finally:
            if bar is not None:
                bar.close()

    def _set_state(self, doc, path):
        """The fitted state from a skeleton document (the fit builds its
        limits through this too, so a loaded model is the fitted one)."""
        self.rig_ = Rig.from_dict(doc["rig"], path)
        self.joint_names_ = self.rig_.names
        self.takes_ = doc["takes"]
        self._params_doc = doc["params"]
        self.status_, self.kind_, self.limits_, self.frames_, self.margin_deg_, self.accepts_ = {}, {}, {}, {}, {}, {}
        self._doc_joints = doc["joints"]
        if [e.get("name") for e in doc["joints"]] != self.joint_names_:
            raise ModelFileError(f"{path}: field `joints` must list every joint of `rig` once, in the rig's order.")
        for e in doc["joints"]:
            name = e["name"]
            if e.get("status") not in STATUSES:
                raise ModelFileError(f"{path}: joint {name!r} has status {e.get('status')!r}; expected one of "
                                     f"{', '.join(STATUSES)}.")
            self.status_[name] = e["status"]
            self.kind_[name] = e["kind"]
            self.frames_[name] = e["frames"]
            self.margin_deg_[name] = e.get("margin_deg")
            self.accepts_[name] = e.get("accepts")
            limit = None
            if e["status"] in ("learned", "static"):
                cls = _limit_class(e.get("model"))
                if cls is None:
                    raise ModelFileError(f"{path}: joint {name!r} has model {e.get('model')!r}; expected "
                                         "'LearnedConstraint' or 'HingeConstraint'.")
                limit = cls.from_dict(e["limit"], path=f"{path}, joint {name!r}")
            self.limits_[name] = limit

    def _fitted_limit(self, name):
        if not hasattr(self, "limits_"):
            raise NotFittedError("This SkeletonConstraint is not fitted yet: call fit(takes) or SkeletonConstraint.load(path).")
        if name not in self.limits_:
            from .motion import _unknown_joint

            raise _unknown_joint(f"no joint {name!r} in the skeleton", name, self.joint_names_, "the rig has")
        return self.limits_[name]

    # -- one joint ----------------------------------------------------------------------
    def rotations(self, take, name) -> np.ndarray:
        """The joint's local rotations in ``take``, normalised, ``(n, 4)``
        scalar-last: what the model checks."""
        return _unit_rows(take.local_quaternions(name), take, name)

    def is_valid(self, name, q, *, scalar_first: bool = False):
        """Whether each rotation of joint ``name`` is within its limit
        (always True for a joint without one)."""
        limit = self._fitted_limit(name)
        if limit is None:
            arr, single = as_quats(q, scalar_first=scalar_first)
            return output_rows(np.ones(len(arr), dtype=bool), single)
        return limit.is_valid(q, scalar_first=scalar_first)

    def correct(self, name, q, *, scalar_first: bool = False):
        """Rotations of joint ``name`` moved onto its limit (valid ones
        unchanged, bit for bit; unchanged for a joint without a limit)."""
        limit = self._fitted_limit(name)
        if limit is None:
            arr, single = as_quats(q, scalar_first=scalar_first)
            return output_quats(arr, single, scalar_first)
        return limit.correct(q, scalar_first=scalar_first)

    def outside_deg(self, name, q, *, scalar_first: bool = False):
        """Degrees each rotation of joint ``name`` lies outside its limit,
        0 inside (and for joints without a limit). Exactly 0 where
        :meth:`is_valid` is True and positive where it is False."""
        limit = self._fitted_limit(name)
        arr, single = as_quats(q, scalar_first=scalar_first)
        if limit is None:
            return output_rows(np.zeros(len(arr)), single)
        valid = np.asarray(limit.is_valid(arr))
        if isinstance(limit, LearnedConstraint):
            tol = limit.static_tol if limit.status_ == "static" else np.degrees(limit.margin * limit.h_)
            d = limit.hull_distance(arr, degrees=True) - tol
        else:
            d = np.asarray(limit.signed_distance(arr, degrees=True))
        out = np.where(valid, 0.0, np.maximum(d, 1e-9))
        return output_rows(out, single)

    def signed_distance(self, name, q, *, scalar_first: bool = False):
        """Signed degrees to the joint's limit boundary, negative inside
        (``-inf`` for a joint without a limit)."""
        limit = self._fitted_limit(name)
        if limit is None:
            arr, single = as_quats(q, scalar_first=scalar_first)
            return output_rows(np.full(len(arr), -np.inf), single)
        return limit.signed_distance(q, degrees=True, scalar_first=scalar_first)

    # -- whole takes ----------------------------------------------------------------------
    def check(self, takes, *, joints=None) -> "SkeletonCheck":
        """Every limited joint of every take: which frames are outside and
        by how many degrees. Each take must have the model's rig.

        Raises
        ------
        RigMismatchError
            A take whose joints, parents, channels or offsets differ from
            the model's; the message names the first difference.
        """
        self._check_fitted("limits_")
        takes = _takes(takes)
        for t in takes:
            diff = self.rig_.difference(Rig.of(t), "the model", str(t.path))
            if diff:
                raise RigMismatchError(f"{t.path}: not the model's rig: {diff}.")
        names = self._joint_subset(joints)
        outside = {}
        for name in names:
            if self.limits_[name] is None:
                continue
            q = np.concatenate([self.rotations(t, name) for t in takes])
            outside[name] = self.outside_deg(name, q)
        return SkeletonCheck(self, takes, outside)

    def report(self, takes) -> dict:
        """The violation report of ``takes`` (the ``jointsom report`` JSON)."""
        return self.check(takes).report()

    def _joint_subset(self, patterns):
        if patterns is None:
            return list(self.joint_names_)
        saved = self.joints, self.exclude
        try:
            self.joints, self.exclude = patterns, None
            keep = self._selected(self.joint_names_)
        finally:
            self.joints, self.exclude = saved
        return [n for n in self.joint_names_ if n in keep]

    def clean(self, take, *, joints=None, blend: float = DEFAULT_BLEND):
        """A copy of ``take`` with every invalid rotation corrected onto the
        learned boundary, and its report.

        Only the frames the report lists change (with ``blend`` seconds on
        each side of every invalid run, where the correction fades in and
        out); every other number of the take stays as read. Each corrected
        rotation is checked again as the written file will read it back
        (Euler angles at the writer's precision) and pushed further inside
        until that reading is valid, with no tolerance.

        Returns
        -------
        (cleaned take, report)
            The report is :meth:`report`'s for the input, plus per joint
            ``"changed_runs"`` ``[[file_index, first_frame, last_frame], ...]``.
        """
        blend = check_float(blend, "blend", 0.0, None)
        if isinstance(take, (str, Path)):
            take = read_take(take)
        chk = self.check([take], joints=joints)
        report = chk.report()
        out = take.copy()
        window = int(round(blend / take.frame_time)) if take.frame_time > 0 else 0
        for name in report["ranking"]:
            entry = report["joints"][name]
            entry["changed_runs"] = []
            if name not in chk.outside or entry["invalid_frames"] == 0:
                continue
            invalid = chk.outside[name] > 0
            q = self.rotations(take, name)
            new, changed = _blended_correction(self, name, q, invalid, window)
            frames = np.flatnonzero(changed)
            _set_valid(self, out, name, new[frames], frames)
            entry["changed_runs"] = [[0, a, b] for a, b in _runs(changed)]
        for name, entry in report["joints"].items():
            entry.setdefault("changed_runs", [])
        return out, report

    # -- files -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The skeleton document (``docs/model-format.md``), arrays packed."""
        self._check_fitted("limits_")
        return {"format": SKELETON_FORMAT, "schema_version": SKELETON_SCHEMA_VERSION,
                "written_by": f"jointsom {__version__}", "quaternion_order": "xyzw", "rotation_frame": ROTATION_FRAME,
                "params": self._params_doc, "rig": self.rig_.to_dict(), "takes": self.takes_,
                "joints": [_pack(e) for e in self._doc_joints]}

    def save(self, path) -> None:
        """Write the fitted skeleton as one versioned JSON file, atomically."""
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        with atomic_write(path, "w", encoding="utf-8") as f:
            f.write(text)
            f.write("\n")

    @classmethod
    def load(cls, path) -> "SkeletonConstraint":
        """Read a skeleton file written by :meth:`save`; every field is
        checked and every limit rebuilt exactly as fitted."""
        path = Path(path)
        size = path.stat().st_size
        if size > MAX_SKELETON_BYTES:
            raise ModelFileError(f"{path}: {size} bytes is larger than the {MAX_SKELETON_BYTES}-byte limit.")
        try:
            doc = json.loads(path.read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ModelFileError(f"{path}: not a jointsom skeleton file (not JSON: {exc}); expected the file "
                                 "jointsom fit-skeleton writes.") from None
        return cls.from_dict(doc, path=path)

    @classmethod
    def from_dict(cls, doc, *, path="skeleton") -> "SkeletonConstraint":
        if not isinstance(doc, dict) or doc.get("format") != SKELETON_FORMAT:
            got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
            hint = (" (a one-joint model: use jointsom check / LearnedConstraint.load)" if got == "jointsom-model" else "")
            raise ModelFileError(f"{path}: field `format` is {got!r}; expected {SKELETON_FORMAT!r}{hint}.")
        version = doc.get("schema_version")
        if version != SKELETON_SCHEMA_VERSION:
            raise ModelFileError(f"{path}: skeleton schema version {version!r}; this jointsom reads version "
                                 f"{SKELETON_SCHEMA_VERSION}.")
        if doc.get("quaternion_order", "xyzw") != "xyzw":
            raise ModelFileError(f"{path}: field `quaternion_order` is {doc['quaternion_order']!r}; skeleton files "
                                 "store scalar-last 'xyzw' quaternions.")
        for key in ("params", "rig", "takes", "joints"):
            if key not in doc:
                raise ModelFileError(f"{path}: missing field `{key}`; the file is not a complete skeleton model.")
        p = doc["params"]
        if not isinstance(p, dict):
            raise ModelFileError(f"{path}: field `params` must be an object.")
        known = {k: p[k] for k in ("recall", "max_margin", "folds", "min_spacing", "static_tol", "limit_root", "rows", "cols", "k",
                                   "tol", "random_state") if k in p}
        model = cls(**known)
        joints = doc["joints"]
        if not isinstance(joints, list):
            raise ModelFileError(f"{path}: field `joints` must be a list.")
        body = dict(doc, joints=[_unpack(e, f"{path}: joints[{i}]") for i, e in enumerate(joints)])
        try:
            model._set_state(body, path)
        except (KeyError, TypeError) as exc:
            raise ModelFileError(f"{path}: a joint entry lacks a field or has the wrong type ({exc}).") from None
        return model

    def summary(self) -> list[dict]:
        """One row per joint: name, status, frames, margin in degrees and
        the share of uniform random rotations accepted."""
        return [{"joint": n, "status": self.status_[n], "frames": self.frames_[n], "margin_deg": self.margin_deg_[n],
                 "accepts": self.accepts_[n]} for n in self.joint_names_]


def _limit_class(name):
    if name == "LearnedConstraint":
        return LearnedConstraint
    if name == "HingeConstraint":
        from .hinge import HingeConstraint

        return HingeConstraint
    return None


def _bare(name, status, kind, frames) -> dict:
    return {"name": name, "status": status, "kind": kind, "frames": frames, "margin_deg": None, "accepts": None,
            "model": None, "limit": None}


def _rest_axis(take, name):
    """The joint's rest axis for the limb views (None for a leaf)."""
    if hasattr(take, "rest_axis_choice"):
        import warnings

        from .errors import RestAxisWarning

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RestAxisWarning)
            c = take.rest_axis_choice(name)
        return None if c is None else [float(v) for v in c.axis]
    a = take.rest_axis(name)
    return None if a is None else [float(v) for v in a]


def _bar(progress, total):
    if progress is False or total == 0:
        return None
    if progress == "auto" and not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="joints", unit="joint", file=sys.stderr, leave=False)


# -- checking whole takes ---------------------------------------------------------------------


class SkeletonCheck:
    """What :meth:`SkeletonConstraint.check` found: per limited joint, the
    degrees outside of every frame of every take (0 where valid)."""

    def __init__(self, model, takes, outside):
        self.model = model
        self.takes = takes
        self.outside = outside
        self.lengths = [int(t.n_frames) for t in takes]
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)])

    def per_file(self, name) -> list[np.ndarray]:
        o = self.outside[name]
        return [o[a:b] for a, b in zip(self.starts[:-1], self.starts[1:])]

    def report(self) -> dict:
        """The report document (schema in the ``jointsom report`` help and
        ``docs/model-format.md``)."""
        m = self.model
        files = [str(t.path) for t in self.takes]
        total = int(self.starts[-1])
        joints = {}
        for name in m.joint_names_:
            if name not in self.outside:
                joints[name] = {"status": m.status_[name], "frames": total, "invalid_frames": 0,
                                "invalid_fraction": 0.0, "worst": None, "runs": []}
                continue
            o = self.outside[name]
            bad = o > 0
            n_bad = int(bad.sum())
            worst = None
            if n_bad:
                i = int(np.argmax(o))
                f = int(np.searchsorted(self.starts, i, side="right") - 1)
                worst = {"file": files[f], "frame": i - int(self.starts[f]), "outside_deg": float(o[i])}
            runs = []
            for f, part in enumerate(self.per_file(name)):
                runs.extend([f, a, b] for a, b in _runs(part > 0))
            joints[name] = {"status": m.status_[name], "frames": total, "invalid_frames": n_bad,
                            "invalid_fraction": n_bad / total if total else 0.0, "worst": worst, "runs": runs}
        order = {n: i for i, n in enumerate(m.joint_names_)}
        ranking = sorted(m.joint_names_, key=lambda n: (-joints[n]["invalid_fraction"],
                                                        -(joints[n]["worst"] or {"outside_deg": 0})["outside_deg"],
                                                        order[n]))
        return {"frames": total, "files": files, "ranking": ranking, "joints": {n: joints[n] for n in ranking}}


def _runs(mask) -> list[tuple[int, int]]:
    """``(first, last)`` (inclusive) of each run of True in ``mask``."""
    m = np.asarray(mask, dtype=np.int8)
    if not m.any():
        return []
    d = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


# -- cleaning -----------------------------------------------------------------------------------


def _blended_correction(model, name, q, invalid, window):
    """Corrected rotations of one joint over a take, and which frames
    changed. Invalid frames get ``correct`` (kept as smooth as the
    recording within a run: :func:`_follow_the_motion`); with ``window > 0`` the
    correction of each run's first (last) frame fades in over the
    ``window`` frames before it (out over those after it): frame ``k``
    frames away gets the fraction ``smoothstep(1 - k / (window + 1))`` of
    the rotation that took the run's end onto the boundary, applied on the
    parent's side. Frames that blending moves outside are corrected too."""
    n = len(q)
    new = q.copy()
    bad = np.flatnonzero(invalid)
    new[bad] = model.correct(name, q[bad])
    _follow_the_motion(model, name, q, new, invalid)
    changed = invalid.copy()
    if window > 0:
        runs = _runs(invalid)
        # The nearest run's end decides each blended frame (ties: the earlier run).
        best = np.full(n, np.inf)
        for a, b in runs:
            for edge, frames in ((a, np.arange(max(0, a - window), a)), (b, np.arange(b + 1, min(n, b + 1 + window)))):
                frames = frames[~invalid[frames]]
                if not len(frames):
                    continue
                k = np.abs(frames - edge)
                closer = k < best[frames]
                frames, k = frames[closer], k[closer]
                if not len(frames):
                    continue
                best[frames] = k
                delta = _core.quat_multiply(np.ascontiguousarray(new[[edge]]),
                                            _core.quat_conjugate(np.ascontiguousarray(q[[edge]])))
                s = 1.0 - k / (window + 1.0)
                s = s * s * (3 - 2 * s)
                step = _power(np.repeat(delta, len(frames), axis=0), s)
                new[frames] = _core.quat_multiply(step, np.ascontiguousarray(q[frames]))
                changed[frames] = True
        moved = np.flatnonzero(changed & ~invalid)
        if len(moved):
            still = ~np.asarray(model.is_valid(name, new[moved]))
            if still.any():
                new[moved[still]] = model.correct(name, new[moved[still]])
    return new, changed


def _steps(a, b) -> np.ndarray:
    """Rotation angle between the rows of ``a`` and ``b`` (radians)."""
    return 2 * np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", a, b)), 0.0, 1.0))


def _follow_the_motion(model, name, q, new, invalid):
    """Keep a corrected run as smooth as the recording: the nearest valid
    rotation of consecutive invalid frames can lie on far apart parts of a
    non-convex boundary, so a frame whose corrected rotation would turn
    from the previous frame's faster than the joint ever turns in the take
    gets instead the previous corrected rotation moved by the recorded
    frame-to-frame motion (``q[t] q[t-1]*``, on the parent's side), put
    onto the boundary if that leaves the limit. Changes ``new`` in place."""
    if len(q) < 2 or not invalid.any():
        return
    fastest = float(_steps(q[1:], q[:-1]).max())
    one = np.empty((1, 4))
    for a, b in _runs(invalid):
        if a == 0:
            continue
        steps = _steps(new[a:b + 1], new[a - 1:b])
        if steps.max() <= fastest:
            continue
        for t in range(a, b + 1):
            if _steps(new[t:t + 1], new[t - 1:t])[0] <= max(fastest, _steps(q[t:t + 1], q[t - 1:t])[0]):
                continue
            delta = _core.quat_multiply(np.ascontiguousarray(q[t:t + 1]), _core.quat_conjugate(np.ascontiguousarray(q[t - 1:t])))
            one[:] = _core.quat_multiply(delta, np.ascontiguousarray(new[t - 1:t]))
            one /= np.linalg.norm(one)
            new[t] = one[0] if model.is_valid(name, one)[0] else model.correct(name, one)[0]


def _power(delta, s):
    """``delta ** s`` (the rotation ``s`` of the way along), rowwise: the
    core's exp of ``s`` times its log at the identity."""
    one = (0.0, 0.0, 0.0, 1.0)
    t = _core.quat_log_at(one, np.ascontiguousarray(delta)) * np.asarray(s, dtype=np.float64)[:, None]
    return _core.quat_exp_at(one, np.ascontiguousarray(t))


def _set_valid(model, take, name, q, frames, attempts=4):
    """Write ``q`` into ``take`` on ``frames`` such that the take, read back
    as written, is valid there: rows the written text makes invalid are
    corrected again from what it reads as; a row still invalid after
    ``attempts`` rounds gets its nearest training rotation."""
    take.set_local_quaternions(name, q, frames)
    limit = model.limits_[name]
    todo = frames
    for _ in range(attempts):
        back = _unit_rows(take.local_quaternions(name)[todo], take, name)
        bad = ~np.asarray(limit.is_valid(back))
        if not bad.any():
            return
        todo = todo[bad]
        take.set_local_quaternions(name, np.asarray(limit.correct(back[bad])), todo)
    back = _unit_rows(take.local_quaternions(name)[todo], take, name)
    bad = ~np.asarray(limit.is_valid(back))
    if bad.any():
        samples = np.asarray(limit.samples_) if hasattr(limit, "samples_") else None
        if samples is None:
            raise MotionFileError(f"joint {name!r}: {int(bad.sum())} corrected frames are not valid as written.")
        rows = back[bad]
        nearest = samples[np.argmax(np.abs(rows @ samples.T), axis=1)]
        take.set_local_quaternions(name, nearest, todo[bad])


# -- the array packing of skeleton files ---------------------------------------------------------

#: Arrays of at least this many numbers are stored packed (base64 bytes).
_PACK_MIN = 16
_DTYPES = {"<f8": np.float64, "<u4": np.uint32, "<i8": np.int64}


def _pack(obj):
    """``obj`` with every long numeric list (nested, rectangular) replaced
    by ``{"dtype", "shape", "data"}``: little-endian bytes in C order,
    base64 (``docs/model-format.md``)."""
    if isinstance(obj, dict):
        return {k: _pack(v) for k, v in obj.items()}
    if isinstance(obj, list) and obj:
        arr = _numeric(obj)
        if arr is not None and arr.size >= _PACK_MIN:
            if arr.dtype.kind == "f":
                dtype = "<f8"
            elif arr.min() >= 0 and arr.max() < 2**32:
                dtype = "<u4"
            else:
                dtype = "<i8"
            data = np.ascontiguousarray(arr.astype(_DTYPES[dtype]).astype(dtype)).tobytes()
            return {"dtype": dtype, "shape": list(arr.shape), "data": base64.b64encode(data).decode("ascii")}
        return [_pack(v) for v in obj]
    return obj


def _numeric(obj):
    first = obj[0]
    while isinstance(first, list) and first:
        first = first[0]
    if isinstance(first, bool) or not isinstance(first, (int, float)):
        return None
    try:
        arr = np.asarray(obj)
    except ValueError:
        return None
    if arr.dtype.kind not in "fiu" or arr.ndim == 0:
        return None
    # A list mixing ints and floats must come back as it went (ints stay ints).
    if arr.dtype.kind == "f" and any(type(v) is int for v in _flat(obj)):
        return None
    return arr


def _flat(obj):
    for v in obj:
        if isinstance(v, list):
            yield from _flat(v)
        else:
            yield v


def _unpack(obj, where):
    if isinstance(obj, dict):
        if set(obj) == {"dtype", "shape", "data"}:
            dtype, shape = obj["dtype"], obj["shape"]
            if dtype not in _DTYPES or not (isinstance(shape, list) and all(isinstance(s, int) and s >= 0 for s in shape)):
                raise ModelFileError(f"{where}: a packed array must have dtype one of {', '.join(_DTYPES)} and a shape "
                                     f"of non-negative integers, got {dtype!r} and {shape!r}.")
            try:
                raw = base64.b64decode(obj["data"], validate=True)
            except (TypeError, ValueError):
                raise ModelFileError(f"{where}: a packed array's data is not base64.") from None
            n = int(np.prod(shape)) if shape else 1
            if len(raw) != n * np.dtype(dtype).itemsize:
                raise ModelFileError(f"{where}: a packed array of shape {shape} and dtype {dtype} needs "
                                     f"{n * np.dtype(dtype).itemsize} bytes, its data has {len(raw)}.")
            arr = np.frombuffer(raw, dtype=dtype).reshape(shape)
            return arr.astype(_DTYPES[dtype]).tolist()
        return {k: _unpack(v, where) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unpack(v, where) for v in obj]
    return obj


def default_workers() -> int:
    """Worker processes for a local fit: the machine's cores."""
    return os.cpu_count() or 1
