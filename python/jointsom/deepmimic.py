"""DeepMimic motion clips as whole takes of the humanoid3d rig: every
joint's local rotations, hinge angles for the one-angle joints, and an
exact writer for corrected clips.

A clip is JSON, ``{"Loop": ..., "Frames": [[44 numbers], ...]}``; each
frame holds its duration (seconds), the root position (3), then for root,
chest, neck, right_hip a rotation quaternion stored **scalar-first**
``(w, x, y, z)``, the right knee's angle (radians, one number), the right
ankle's and right shoulder's quaternions, the right elbow's angle, and the
same for the left side. Everything this module returns is **scalar-last**
``(x, y, z, w)`` as in ``scipy.spatial.transform.Rotation``.

The rig is DeepMimic's ``humanoid3d`` character (``humanoid3d_character.txt``
in xbpeng/DeepMimic: joint names, parents and ``Attach`` offsets, kept in
:data:`HUMANOID3D`). Knees and elbows are *revolute* joints, which DeepMimic
turns about their local z axis: its ``cKinTree::ChildParentTransRevolute``
builds ``A * RotateMat(tVector(0, 0, 1, 0), theta)`` from the attach
transform ``A`` (no rotation in humanoid3d: every ``AttachTheta`` is 0) and
the stored angle ``theta``. So a hinge joint's local rotation is the turn
by its angle about ``+z``.

Writing keeps the file: every number not changed keeps its exact text and
everything else (``"Loop"``, layout, white space) is kept byte for byte;
only the changed numbers' text is replaced.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _core
from ._validation import as_quats
from .errors import InvalidParameterError, MotionFileError
from .io import atomic_write
from .motion import DEEPMIMIC_REST_AXES, _read_text, _unknown_joint

__all__ = ["DeepMimicJoint", "DeepMimicMotion", "read_deepmimic_clip", "HUMANOID3D", "HINGE_AXIS", "FRAME_WIDTH"]

#: The axis DeepMimic's revolute joints (knees, elbows) turn about, in the
#: joint's frame: local +z.
HINGE_AXIS = (0.0, 0.0, 1.0)

#: Numbers per frame of a humanoid3d clip.
FRAME_WIDTH = 44

#: The humanoid3d rig in clip order: ``(name, parent, kind, first column of
#: the joint in a frame, offset from the parent)``. Parents, kinds
#: (``"none"`` root with position and rotation, ``"spherical"`` ball,
#: ``"revolute"`` hinge) and offsets (``AttachX/Y/Z``) are those of
#: ``humanoid3d_character.txt``; its fixed wrists have no numbers in a
#: clip and are left out.
HUMANOID3D = (
    ("root", None, "root", 4, (0.0, 0.0, 0.0)),
    ("chest", "root", "ball", 8, (0.0, 0.236151, 0.0)),
    ("neck", "chest", "ball", 12, (0.0, 0.223894, 0.0)),
    ("right_hip", "root", "ball", 16, (0.0, 0.0, 0.084887)),
    ("right_knee", "right_hip", "hinge", 20, (0.0, -0.421546, 0.0)),
    ("right_ankle", "right_knee", "ball", 21, (0.0, -0.409870, 0.0)),
    ("right_shoulder", "chest", "ball", 25, (-0.02405, 0.24350, 0.18311)),
    ("right_elbow", "right_shoulder", "hinge", 29, (0.0, -0.274788, 0.0)),
    ("left_hip", "root", "ball", 30, (0.0, 0.0, -0.084887)),
    ("left_knee", "left_hip", "hinge", 34, (0.0, -0.421546, 0.0)),
    ("left_ankle", "left_knee", "ball", 35, (0.0, -0.409870, 0.0)),
    ("left_shoulder", "chest", "ball", 39, (-0.02405, 0.24350, -0.18311)),
    ("left_elbow", "left_shoulder", "hinge", 43, (0.0, -0.274788, 0.0)),
)

#: The channels of each kind of joint (what a rig comparison sees):
#: the root's position and rotation, a ball joint's rotation quaternion, a
#: hinge's one angle.
_CHANNELS = {"root": ["position", "rotation"], "ball": ["rotation"], "hinge": ["hinge"]}

_WHAT = 'a DeepMimic clip (JSON with a "Frames" list)'
_NUMBER = re.compile(r"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?")
_SPACE = " \t\n\r"
_TAU = 2.0 * math.pi


@dataclass
class DeepMimicJoint:
    """One joint of the humanoid3d rig.

    ``parent`` is the index of the parent joint in the rig's joint list
    (None for the root); ``offset`` is the joint's position in its parent's
    frame (the character file's ``Attach`` fields); ``channels`` is
    ``["position", "rotation"]`` for the root, ``["rotation"]`` for a ball
    joint (a quaternion), ``["hinge"]`` for a hinge (one angle); ``kind``
    is ``"root"``, ``"ball"`` or ``"hinge"``; ``column`` is the first of
    the joint's numbers in a frame.
    """

    name: str
    parent: int | None
    offset: np.ndarray
    channels: list[str]
    kind: str
    column: int


def _rig() -> list[DeepMimicJoint]:
    names = [j[0] for j in HUMANOID3D]
    return [DeepMimicJoint(name=name, parent=None if parent is None else names.index(parent),
                           offset=np.array(offset, dtype=np.float64), channels=list(_CHANNELS[kind]), kind=kind,
                           column=column)
            for name, parent, kind, column, offset in HUMANOID3D]


class DeepMimicMotion:
    """A DeepMimic clip of the humanoid3d rig, read by
    :func:`read_deepmimic_clip`: the joints in clip order and the frames,
    with the interface the skeleton code uses for BVH takes as well.

    Attributes
    ----------
    path : Path
        The file read.
    joints : list of DeepMimicJoint
        root, chest, neck, right_hip, right_knee, right_ankle,
        right_shoulder, right_elbow, left_hip, left_knee, left_ankle,
        left_shoulder, left_elbow.
    frames : ndarray of shape (n_frames, 44)
        The numbers of every frame as read (and as changed by
        :meth:`set_local_quaternions`).
    """

    def __init__(self, path, joints, frames, text, spans):
        self.path = Path(path)
        self.joints = joints
        self.frames = frames
        # The file's text, each number's (start, end) in it (row-major over
        # the frames), and the numbers as read: a number is written anew
        # only where it differs from what was read.
        self._text = text
        self._spans = spans
        self._read = frames.copy()

    def __repr__(self):
        return f"DeepMimicMotion(path={str(self.path)!r}, n_frames={self.n_frames}, frame_time={self.frame_time!r})"

    # -- the rig ------------------------------------------------------------------------
    @property
    def joint_names(self) -> list[str]:
        """Every joint, in clip order."""
        return [j.name for j in self.joints]

    def joint(self, name: str) -> DeepMimicJoint:
        """The joint called ``name``.

        Raises
        ------
        UnknownJointError
            No such joint (the message offers close names).
        """
        for j in self.joints:
            if j.name == name:
                return j
        raise _unknown_joint(f"{self.path}: no joint {name!r} in the DeepMimic humanoid", name, self.joint_names,
                             "its joints are")

    def kind(self, name: str) -> str:
        """``"root"``, ``"ball"`` or ``"hinge"``."""
        return self.joint(name).kind

    def has_position(self, name: str) -> bool:
        """Whether the joint has position numbers (the root only)."""
        return self.joint(name).kind == "root"

    def hinge_axis(self, name: str) -> np.ndarray | None:
        """The hinge axis of a hinge joint in its own frame (``+z``, see the
        module documentation); None for the root and ball joints."""
        return np.array(HINGE_AXIS) if self.joint(name).kind == "hinge" else None

    def rest_axis(self, name: str) -> np.ndarray | None:
        """The limb's rest axis (:data:`jointsom.motion.DEEPMIMIC_REST_AXES`),
        None for joints it does not list."""
        self.joint(name)
        a = DEEPMIMIC_REST_AXES.get(name)
        return None if a is None else np.array(a, dtype=np.float64)

    # -- frames -------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return int(len(self.frames))

    @property
    def frame_times(self) -> np.ndarray:
        """Each frame's duration in seconds, as stored (the last is often 0)."""
        return self.frames[:, 0].copy()

    @property
    def frame_time(self) -> float:
        """Seconds per frame: the frames' duration, or their median when
        they differ (a clip's last frame usually has duration 0)."""
        d = self.frames[:, 0]
        return float(d[0]) if (d == d[0]).all() else float(np.median(d))

    def hinge_angles(self, name: str) -> np.ndarray:
        """A hinge joint's angle per frame, radians, as stored.

        Raises
        ------
        InvalidParameterError
            A joint that is not a hinge.
        """
        j = self.joint(name)
        if j.kind != "hinge":
            raise InvalidParameterError(f"{self.path}: joint {name!r} is a {j.kind} joint, not a hinge; its rotations "
                                        "are local_quaternions(name).")
        return self.frames[:, j.column].copy()

    def local_quaternions(self, name: str) -> np.ndarray:
        """The joint's rotation relative to its parent, per frame: ``(n_frames,
        4)`` **scalar-last** quaternions. Root and ball joints as stored
        (reordered from the file's ``(w, x, y, z)``, not normalised: some
        recorded quaternions are not unit length); hinge joints the turn
        about :data:`HINGE_AXIS` by the stored angle."""
        j = self.joint(name)
        c = j.column
        if j.kind == "hinge":
            half = self.frames[:, c] / 2
            s = np.sin(half)
            return np.ascontiguousarray(np.column_stack([HINGE_AXIS[0] * s, HINGE_AXIS[1] * s, HINGE_AXIS[2] * s,
                                                         np.cos(half)]))
        return np.ascontiguousarray(self.frames[:, [c + 1, c + 2, c + 3, c]])

    def set_local_quaternions(self, name: str, q, frames=None) -> None:
        """Replace the joint's rotation on ``frames`` by ``q``.

        Parameters
        ----------
        name : str
            The joint.
        q : array_like of shape (len(frames), 4), or Rotation
            Rotations, **scalar-last** ``(x, y, z, w)``; normalised where
            not unit length (with a warning).
        frames : array_like of int, optional
            Frame indices (0-based); all frames when None.

        A root or ball joint stores the quaternion as ``(w, x, y, z)``, with
        the sign (``q`` or ``-q``, the same rotation) nearer the recorded
        one. A hinge stores the hinge angle of ``q`` (its twist about
        :data:`HINGE_AXIS`; any off-axis part is dropped), chosen among its
        values modulo 2 pi as the one nearest the recorded angle, so a
        corrected run has no jumps of a whole turn. A number whose new value
        equals the one read keeps its text when written.

        Raises
        ------
        InvalidParameterError
            Frame indices out of range or not integers, or a number of rows
            that differs from the number of frames.
        InvalidQuaternionError
            Rotations that are not finite non-zero ``(n, 4)`` rows.
        """
        j = self.joint(name)
        rows = self._frame_index(frames)
        arr, _ = as_quats(q, name="q")
        if len(arr) != len(rows):
            raise InvalidParameterError(f"{self.path}: joint {name!r}: {len(arr)} rotations for {len(rows)} frames; "
                                        "expected one rotation per frame.")
        c = j.column
        if j.kind == "hinge":
            t = _core.quat_twist_angle(np.ascontiguousarray(arr), HINGE_AXIS)
            recorded = self.frames[rows, c]
            self.frames[rows, c] = t + _TAU * np.round((recorded - t) / _TAU)
            return
        wxyz = arr[:, [3, 0, 1, 2]]
        flip = (wxyz * self.frames[rows, c:c + 4]).sum(axis=1) < 0
        wxyz[flip] *= -1.0
        self.frames[rows[:, None], np.arange(c, c + 4)] = wxyz

    def _frame_index(self, frames) -> np.ndarray:
        if frames is None:
            return np.arange(self.n_frames)
        f = np.asarray(frames)
        if f.ndim != 1 or (f.size and f.dtype.kind not in "iu"):
            raise InvalidParameterError(f"{self.path}: frames must be a 1-D array of frame indices (integers), got "
                                        f"shape {f.shape} and dtype {f.dtype}.")
        f = f.astype(np.intp)
        bad = (f < 0) | (f >= self.n_frames)
        if bad.any():
            raise InvalidParameterError(f"{self.path}: frame index {int(f[bad][0])} is out of range; the clip has "
                                        f"{self.n_frames} frames (0 to {self.n_frames - 1}).")
        return f

    def changed_frames(self, name: str | None = None) -> np.ndarray:
        """Indices of the frames whose numbers (of joint ``name``, or any)
        differ from those read."""
        diff = self.frames != self._read
        if name is not None:
            j = self.joint(name)
            width = 1 if j.kind == "hinge" else 4
            diff = diff[:, j.column:j.column + width]
        return np.flatnonzero(diff.any(axis=1))

    # -- writing ------------------------------------------------------------------------
    def write(self, path) -> None:
        """Write the clip to ``path`` atomically (:func:`jointsom.io.atomic_write`).

        Everything but the changed numbers is the file as read, byte for
        byte (a clip read and written unchanged is identical). A changed
        number is written as the shortest text that reads back as exactly
        the stored value (Python's ``repr`` of the float: up to 17
        significant digits, and never fewer than the value needs), so the
        written clip gives, bit for bit, the rotations this object holds: a
        corrected rotation checked valid here is valid when read back.
        """
        changed = np.flatnonzero((self.frames != self._read).ravel())
        values = self.frames.ravel()
        parts, at = [], 0
        for k in changed:
            start, end = self._spans[k]
            parts.append(self._text[at:start])
            parts.append(repr(float(values[k])))
            at = end
        parts.append(self._text[at:])
        data = "".join(parts).encode("utf-8")
        with atomic_write(path, "wb") as f:
            f.write(data)

    def copy(self) -> "DeepMimicMotion":
        """A deep copy that shares nothing mutable (clean a copy, keep the
        original)."""
        out = DeepMimicMotion(self.path, _rig(), self.frames.copy(), self._text, self._spans.copy())
        out._read = self._read.copy()
        return out


def read_deepmimic_clip(path) -> DeepMimicMotion:
    """Read a DeepMimic clip of the humanoid3d rig as a whole take.

    Raises
    ------
    MotionFileError
        An empty file, not UTF-8 or not JSON (with the line), a jointsom
        model instead of a clip, no non-empty ``"Frames"`` list, a frame
        that is not a list of 44 numbers, a non-finite number (NaN,
        Infinity, or too large for a float) or a negative duration; naming
        the file, the frame (from 1) and, for a bad number, its position
        and joint.
    """
    path = Path(path)
    text = _read_text(path, _WHAT)
    try:
        doc = json.loads(text)
    except RecursionError:
        raise MotionFileError(f"{path}: nested too deeply to be a DeepMimic clip.") from None
    except json.JSONDecodeError as exc:
        raise MotionFileError(f"{path}, line {exc.lineno}: not valid JSON ({exc.msg}); expected {_WHAT}.") from None
    if isinstance(doc, dict) and doc.get("format") == "jointsom-model":
        raise MotionFileError(f"{path}: this is a jointsom model, not a motion clip; expected {_WHAT}.")
    frames = doc.get("Frames") if isinstance(doc, dict) else None
    if not isinstance(frames, list) or not frames:
        raise MotionFileError(f"{path}: expected a JSON object with a non-empty \"Frames\" list.")
    for i, fr in enumerate(frames):
        if not isinstance(fr, list) or len(fr) != FRAME_WIDTH:
            n = f"{len(fr)} values" if isinstance(fr, list) else f"a {type(fr).__name__}"
            raise MotionFileError(f"{path}: frame {i + 1} has {n}; expected a list of {FRAME_WIDTH} numbers "
                                  "(humanoid3d layout).")
        for k, v in enumerate(fr):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise MotionFileError(f"{path}: frame {i + 1}, value {k + 1} ({_column_name(k)}) is {v!r}, not a "
                                      "number.")
    arr = np.asarray(frames, dtype=np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        i, k = (int(v[0]) for v in np.nonzero(~finite))
        raise MotionFileError(f"{path}: frame {i + 1}, value {k + 1} ({_column_name(k)}) is {float(arr[i, k])!r}; expected "
                              "finite numbers.")
    if (arr[:, 0] < 0).any():
        i = int(np.flatnonzero(arr[:, 0] < 0)[0])
        raise MotionFileError(f"{path}: frame {i + 1} has duration {float(arr[i, 0])!r} seconds; expected 0 or more.")
    spans = _number_spans(text, path, arr.size)
    return DeepMimicMotion(path, _rig(), arr, text, spans)


def _column_name(k: int) -> str:
    """What number ``k`` of a frame is, for messages."""
    if k == 0:
        return "duration"
    if k < 4:
        return "root position"
    for name, _, kind, c, _ in HUMANOID3D:
        if c <= k < c + (1 if kind == "hinge" else 4):
            return f"{name} angle" if kind == "hinge" else f"{name} quaternion"
    return "unknown"


def _skip(text: str, i: int) -> int:
    while i < len(text) and text[i] in _SPACE:
        i += 1
    return i


def _number_spans(text: str, path, count: int) -> np.ndarray:
    """The ``(start, end)`` of each number of the clip's ``"Frames"`` in
    ``text`` (already parsed as valid JSON), row-major, shape (count, 2).
    The value of the last ``"Frames"`` key of the top-level object counts,
    as for ``json.loads``."""
    decoder = json.JSONDecoder()
    i = _skip(text, 0) + 1  # past the "{" of the top-level object
    found = None
    while True:
        i = _skip(text, i)
        if text[i] == "}":
            break
        key, i = json.decoder.scanstring(text, i + 1)
        i = _skip(text, _skip(text, i) + 1)  # past the ":"
        _, end = decoder.raw_decode(text, i)
        if key == "Frames":
            found = (i, end)
        i = _skip(text, end)
        if text[i] == ",":
            i += 1
    start, end = found
    # The array holds lists of numbers only (checked by the caller), so its
    # number tokens are exactly the frames' numbers, in order.
    spans = np.array([m.span() for m in _NUMBER.finditer(text, start, end)], dtype=np.int64).reshape(-1, 2)
    if len(spans) != count:
        raise MotionFileError(f"{path}: found {len(spans)} numbers in \"Frames\" but the clip holds {count}; the file "
                              "uses a number format jointsom cannot rewrite exactly.")
    return spans
