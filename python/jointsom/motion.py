"""Recorded motion: BVH files (any rig) and DeepMimic motion clips, read
into per-joint local rotations as unit quaternions, **scalar-last**
``(x, y, z, w)``.

BVH: each joint's rotation channels, in the order the file lists them, are
composed as intrinsic rotations (``Zrotation Yrotation Xrotation`` is
``Rz(z) Ry(y) Rx(x)``, i.e. ``scipy``'s ``from_euler("ZYX", [z, y, x],
degrees=True)``), relative to the parent joint. The limb's rest axis of a
joint is its child bone's direction in the joint's frame, from the offsets.

The parser is strict: a malformed file raises :class:`MotionFileError`
with the line number. A :class:`BvhMotion` keeps the file's text, so that
:meth:`BvhMotion.write` gives back the file byte for byte, with only the
tokens that :meth:`BvhMotion.set_local_quaternions` changed rewritten.
"""

from __future__ import annotations

import copy as _copy
import difflib
import json
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _core
from ._validation import as_quats
from .errors import MotionFileError, RestAxisWarning, UnknownJointError
from .io import atomic_write, read_quaternions

__all__ = [
    "MotionFileError", "UnknownJointError", "BvhJoint", "BvhMotion", "read_bvh", "read_deepmimic",
    "DEEPMIMIC_JOINTS", "DEEPMIMIC_REST_AXES", "JointTrack", "load_joint", "MOTION_FORMATS", "infer_format",
    "joint_names", "hierarchy_difference",
]


_AXES = {"Xrotation": 0, "Yrotation": 1, "Zrotation": 2}
_POSITIONS = {"Xposition", "Yposition", "Zposition"}


@dataclass
class BvhJoint:
    name: str
    parent: int | None
    offset: np.ndarray
    channels: list[str]
    children: list[int] = field(default_factory=list)
    end_site: np.ndarray | None = None
    first_channel: int = 0


@dataclass
class BvhMotion:
    """A parsed BVH file: joints in file order, the frames, and the text
    they were read from.

    ``frames`` is ``(n_frames, n_channels)``, one column per channel in
    file order (degrees for rotations), and read-only: change rotations
    with :meth:`set_local_quaternions`, which records the cells it changes
    so that :meth:`write` rewrites those tokens and no others.
    """

    path: Path
    joints: list[BvhJoint]
    frame_time: float
    frames: np.ndarray  # (n_frames, n_channels), degrees for rotations
    #: The file's text up to and including the ``Frame Time:`` line.
    _header: str | None = field(default=None, repr=False, compare=False)
    #: Every line after it, each with its line ending (blank ones too).
    _body: list[str] = field(default_factory=list, repr=False, compare=False)
    #: Frame -> index into ``_body`` of the line that holds its row.
    _row_line: np.ndarray | None = field(default=None, repr=False, compare=False)
    #: (n_frames, n_channels) cells set to a new value, or None before the first.
    _changed: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def n_frames(self) -> int:
        return int(len(self.frames))

    def rotation_order(self, name: str) -> str:
        """The joint's rotation channels in file order as axes, e.g.
        ``"ZYX"`` for ``Zrotation Yrotation Xrotation``; ``""`` if it has none."""
        return "".join(c[0] for c in self.joint(name).channels if c in _AXES)

    def has_position(self, name: str) -> bool:
        """Whether the joint has position channels (a root, usually)."""
        return any(c in _POSITIONS for c in self.joint(name).channels)

    def joint(self, name: str) -> BvhJoint:
        for j in self.joints:
            if j.name == name:
                return j
        raise _unknown_joint(f"{self.path}: no joint named {name!r}", name, self.joint_names, "the file has")

    def euler_degrees(self, name: str) -> tuple[str, np.ndarray]:
        """(axis order such as "ZYX", angles (n_frames, k) in degrees) of a joint."""
        j = self.joint(name)
        rot = [(i, c) for i, c in enumerate(j.channels) if c in _AXES]
        order = "".join(c[0] for _, c in rot)
        cols = [j.first_channel + i for i, _ in rot]
        return order, self.frames[:, cols]

    def local_quaternions(self, name: str) -> np.ndarray:
        """Rotation of the joint relative to its parent, per frame:
        ``(n_frames, 4)`` scalar-last unit quaternions."""
        order, ang = self.euler_degrees(name)
        n = len(self.frames)
        q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        for k, axis in enumerate(order):
            half = np.radians(ang[:, k]) / 2
            step = np.zeros((n, 4))
            step[:, "XYZ".index(axis)] = np.sin(half)
            step[:, 3] = np.cos(half)
            q = _core.quat_multiply(np.ascontiguousarray(q), step)
        return q

    def set_local_quaternions(self, name: str, q, frames=None, *, scalar_first: bool = False) -> None:
        """Set the joint's rotation on ``frames`` to ``q``, as Euler angles
        in its own channels.

        The angles are the ones :meth:`local_quaternions` composes back into
        ``q`` (intrinsic, channels in file order). Of the triples that give
        the same rotation (the two solutions of a three-axis sequence, and
        any multiple of 360 degrees per channel) each frame gets the one
        nearest to its current angles, so a corrected run has no 360-degree
        jumps and stays continuous with the frames around it. At gimbal
        lock (the middle angle within 1e-10 rad of it), where only the sum
        or difference of the first and third angles is defined, they are
        split nearest to the current ones. A little off the lock Euler
        angles are ill-conditioned: a small change of rotation can need a
        large change of the first and third angles, and the exact ones are
        set.

        One rotation channel: the angle of ``q``'s twist about that axis
        (swing-twist decomposition), the nearest rotation the joint can
        take. Two: the nearest rotation the pair can give (exact when
        ``q`` is one of them).

        Each angle is stored as the float its written text reads back to
        (see :meth:`write`), so :meth:`local_quaternions` then returns
        exactly what a reader of the written file gets. An angle within
        1e-10 degrees of the current one (round-off: setting a joint to its
        own rotations) keeps the current value and its text.

        Parameters
        ----------
        name : str
            The joint.
        q : array_like, shape (len(frames), 4), or Rotation
            Unit quaternions, **scalar-last** ``(x, y, z, w)`` (scipy's
            order; ``scalar_first=True`` for ``(w, x, y, z)``).
        frames : array_like of int, optional
            Distinct frame indices in ``[0, n_frames)``; all frames when
            omitted. Empty: nothing changes.

        Raises
        ------
        MotionFileError
            The joint has no rotation channels, or a sequence other than
            one axis, two different axes, or three with no axis twice in a
            row (``ZYX``, ``ZXZ``).
        InvalidQuaternionError
            Malformed quaternions (see :func:`jointsom.as_quats`).
        ValueError
            ``frames`` not distinct frame indices, or not as many as ``q``.
        """
        j = self.joint(name)
        n = self.n_frames
        if frames is None:
            idx = np.arange(n)
        else:
            idx = np.asarray(frames)
            if idx.ndim != 1 or (idx.size and (idx.dtype.kind not in "iu")):
                raise ValueError(f"Expected frames as a 1-D array of frame indices (integers), got dtype {idx.dtype} "
                                 f"and shape {idx.shape}.")
            idx = idx.astype(np.intp)
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                bad = int(idx[(idx < 0) | (idx >= n)][0])
                raise ValueError(f"frame {bad} is out of range: {self.path} has {n} frames (indices 0 to {n - 1}).")
            if len(np.unique(idx)) != len(idx):
                raise ValueError("frames holds an index twice; expected distinct frame indices, one per row of q.")
        if not len(idx):
            return
        rot = [(i, c) for i, c in enumerate(j.channels) if c in _AXES]
        axes = [_AXES[c] for _, c in rot]
        _check_sequence(self.path, j, axes)
        q, _ = as_quats(q, scalar_first=scalar_first, name="q")
        if len(q) != len(idx):
            raise ValueError(f"Expected one quaternion per frame: {len(idx)} frames but q has {len(q)} rows.")
        cols = np.array([j.first_channel + i for i, _ in rot])
        current = self.frames[np.ix_(idx, cols)]
        new = _euler_nearest(q, axes, current)
        # Angles within _KEEP_DEG of the current ones are the current ones
        # plus round-off: they keep their value and their text.
        rows, k = np.nonzero(np.abs(new - current) > _KEEP_DEG)
        if not len(rows):
            return
        values = np.array([float(_angle_text(v)) for v in new[rows, k].tolist()])
        moved = values != current[rows, k]  # the text's precision can round back to the current value
        rows, k, values = rows[moved], k[moved], values[moved]
        if not len(rows):
            return
        frames_w = self.frames
        frames_w.flags.writeable = True
        try:
            frames_w[idx[rows], cols[k]] = values
        finally:
            frames_w.flags.writeable = False
        if self._changed is None:
            self._changed = np.zeros(self.frames.shape, dtype=bool)
        self._changed[idx[rows], cols[k]] = True

    def write(self, path) -> None:
        """Write the BVH file, atomically (:func:`jointsom.io.atomic_write`).

        Everything is the text as read, byte for byte (line endings,
        white space, number formats, blank lines), except the tokens that
        :meth:`set_local_quaternions` changed: within such a row every other
        token and all white space stay as they were. A changed angle is
        written with 12 significant digits, trailing zeros kept
        (``'%#.12g'``), or in fixed point with 12 decimals where that would
        need an exponent (below 1e-4 in magnitude): the rounding, under
        5e-10 degrees for angles below 1000, is far below what motion
        capture resolves, and no exponent meets a reader that only knows
        plain decimals. The in-memory frames hold what the text reads back to.

        Raises
        ------
        ValueError
            A motion that was not read from a file (it has no text to keep).
        """
        if self._header is None or self._row_line is None:
            raise ValueError("This BvhMotion was not read from a file (read_bvh), so there is no text to write back.")
        body = self._body
        changed_rows = {} if self._changed is None else {
            int(r): np.flatnonzero(self._changed[r]) for r in np.flatnonzero(self._changed.any(axis=1))}
        out = list(body)
        for r, cols in changed_rows.items():
            li = int(self._row_line[r])
            out[li] = _replace_tokens(body[li], cols, [_angle_text(v) for v in self.frames[r, cols].tolist()])
        with atomic_write(path, "w", encoding="utf-8", newline="") as f:
            f.write(self._header)
            f.writelines(out)

    def copy(self) -> "BvhMotion":
        """A deep copy sharing nothing mutable: clean the copy, keep the original."""
        frames = self.frames.copy()
        frames.flags.writeable = False
        return BvhMotion(
            path=self.path, joints=_copy.deepcopy(self.joints), frame_time=self.frame_time, frames=frames,
            _header=self._header, _body=list(self._body),
            _row_line=None if self._row_line is None else self._row_line.copy(),
            _changed=None if self._changed is None else self._changed.copy(),
        )

    def rest_axis(self, name: str) -> np.ndarray:
        """The bone's direction in the joint's frame, normalised: towards
        the child chosen by :meth:`rest_axis_choice`.

        Raises
        ------
        MotionFileError
            A joint without a child bone of non-zero length (a leaf such
            as an eye): it has no direction; pass one explicitly.
        """
        choice = self.rest_axis_choice(name)
        if choice is None:
            raise MotionFileError(f"{self.path}: joint {name!r} has no child bone with a non-zero offset, so it has no "
                                  "rest axis; give one (--axis X,Y,Z) or fit without (the rotations need none).")
        return choice.axis

    def rest_axis_choice(self, name: str) -> "RestAxis | None":
        """Which child bone the joint points at, or None for a leaf.

        The child with the longest offset: twist and "share" helper bones
        sit at the joint itself (offsets of about 1e-4), so the longest
        child is the next real joint of the chain (an upper arm's forearm,
        not its twist bone). A child shorter than 1e-3 of the file's
        longest offset is looked through: its own children count, at their
        offsets from it (a head's facial bone at the head, with the eyes
        and jaw below it). An End Site counts as a child. On lengths within
        1%, the child with more joints below it wins (a chain over a
        helper).

        When other children at least 75% as long point more than 15
        degrees away (a hand's fingers, a chest's neck and clavicles, a
        pelvis's thighs), the choice is *ambiguous*: the axis is then the
        mean direction of that group (``alternatives`` names the others),
        the bone's overall direction rather than one finger's.
        """
        j = self.joint(name)
        tiny = 1e-3 * self._longest_offset()
        kids = []  # (name, offset from the joint, joints below it)
        todo = [(c, np.zeros(3)) for c in j.children]
        while todo:
            c, base = todo.pop(0)
            off = base + np.asarray(self.joints[c].offset, float)
            below = self.joints[c]
            if np.isfinite(off).all() and float(np.abs(off).max()) <= tiny and (below.children or below.end_site is not None):
                todo.extend((g, off) for g in below.children)
                if below.end_site is not None:
                    kids.append((f"{below.name} End Site", off + np.asarray(below.end_site, float), 0))
                continue
            kids.append((below.name, off, self._descendants(c)))
        if j.end_site is not None:
            kids.append(("End Site", np.asarray(j.end_site, float), 0))
        # Scale first: huge offsets must not overflow the norm.
        scale = max((float(np.abs(o).max()) for _, o, _ in kids), default=0.0)
        if not scale > 0 or not np.isfinite(scale):
            return None
        lengths = [float(np.linalg.norm(o / scale)) for _, o, _ in kids]
        dirs = [o / scale / n if n > 0 else o * 0 for (_, o, _), n in zip(kids, lengths)]
        longest = max(lengths)
        best = max(range(len(kids)), key=lambda i: (lengths[i] >= 0.99 * longest, kids[i][2], lengths[i], -i))
        axis = dirs[best]
        group = [i for i in range(len(kids)) if i != best and lengths[i] >= 0.75 * lengths[best]
                 and np.degrees(np.arccos(np.clip(float(dirs[i] @ axis), -1.0, 1.0))) > 15.0]
        if group:
            mean = np.sum([dirs[i] for i in range(len(kids)) if lengths[i] >= 0.75 * lengths[best]], axis=0)
            if np.linalg.norm(mean) > 1e-6:
                axis = mean / np.linalg.norm(mean)
        return RestAxis(axis=axis, child=kids[best][0], alternatives=[kids[i][0] for i in group])

    def _longest_offset(self) -> float:
        offs = [j.offset for j in self.joints] + [j.end_site for j in self.joints if j.end_site is not None]
        vals = [float(np.abs(o).max()) for o in offs if np.isfinite(o).all()]
        return max(vals, default=0.0)

    def _descendants(self, index: int) -> int:
        todo, n = list(self.joints[index].children), 0
        while todo:
            n += 1
            todo.extend(self.joints[todo.pop()].children)
        return n

    def rest_axis_note(self, name: str) -> str:
        """How the rest axis of ``name`` was chosen, for messages."""
        c = self.rest_axis_choice(name)
        if c is None:
            return "no child bone (a leaf): no rest axis"
        if c.alternatives:
            return f"the mean direction of {c.child}, {', '.join(c.alternatives)} and their like (ambiguous)"
        return f"towards {c.child}"


@dataclass
class RestAxis:
    """A BVH joint's rest axis and where it came from."""

    axis: np.ndarray
    #: The child joint's name (or "End Site").
    child: str
    #: Other children about as long that point elsewhere (empty: clear);
    #: when there are any, ``axis`` is the group's mean direction.
    alternatives: list[str]


# -- Euler angles from quaternions, nearest to the recorded ones -------------------------

#: A new angle this close (degrees) to the current one keeps the current
#: value and text: the Euler round-off is about 1e-13 degrees.
_KEEP_DEG = 1e-10
#: Within this many radians of gimbal lock the first and third angles are
#: split nearest to the current ones; the rotation moves by at most twice
#: this distance.
_LOCK_TOL = 1e-10


def _check_sequence(path, joint: BvhJoint, axes: list[int]) -> None:
    """The rotation channel sequences set_local_quaternions can invert."""
    if not axes:
        raise MotionFileError(f"{path}: joint {joint.name!r} has no rotation channels (channels: "
                              f"{' '.join(joint.channels) or 'none'}); it cannot be given a rotation.")
    if len(axes) > 3 or any(a == b for a, b in zip(axes, axes[1:])):
        rotations = " ".join(c for c in joint.channels if c in _AXES)
        raise MotionFileError(
            f"{path}: joint {joint.name!r} has rotation channels {rotations}: an axis twice in a row or more than "
            "three rotations, which no unique angles invert. Expected one axis, two different axes, or three with "
            "no axis repeated back to back (such as ZYX or ZXZ)."
        )


def _wrap_near(angle: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``angle`` plus the multiple of 360 that brings it nearest to ``ref`` (degrees)."""
    return angle + 360.0 * np.round((ref - angle) / 360.0)


def _euler_nearest(q: np.ndarray, axes: list[int], current: np.ndarray) -> np.ndarray:
    """Angles in degrees, shape (n, len(axes)), whose intrinsic composition
    about ``axes`` (0 = x, 1 = y, 2 = z) is ``q`` (the nearest such rotation
    for one or two axes), each row nearest to ``current``'s."""
    if len(axes) == 1:
        e = (float(axes[0] == 0), float(axes[0] == 1), float(axes[0] == 2))
        twist = np.degrees(np.asarray(_core.quat_twist_angle(q, e)))
        return _wrap_near(twist, current[:, 0])[:, None]
    if len(axes) == 2:
        return _two_axes(q, axes, current)
    return _three_axes(q, axes, current)


def _levi_civita(i: int, j: int, k: int) -> int:
    return (i - j) * (j - k) * (k - i) // 2


def _two_axes(q, axes, current):
    """q_a(alpha) q_b(beta) nearest to q. With p = q_a(alpha)^-1 q, the best
    beta is p's twist about b and |<q, q_a q_b>|^2 = p_w^2 + p_b^2, a
    quadratic form in (cos, sin)(alpha / 2) whose top eigenvector gives
    alpha in closed form."""
    a, b = axes
    c = 3 - a - b
    eps = _levi_civita(a, b, c)
    w, qa, qb, qc = q[:, 3], q[:, a], q[:, b], eps * q[:, c]
    p_ = w * w + qb * qb
    q_ = qa * qa + qc * qc
    r_ = w * qa + qb * qc
    alpha = np.arctan2(2 * r_, p_ - q_)
    # Every alpha is as near (a degenerate form): keep the current one.
    flat = np.hypot(2 * r_, p_ - q_) <= 1e-12 * (p_ + q_)
    alpha = np.where(flat, np.radians(current[:, 0]), alpha)
    ch, sh = np.cos(alpha / 2), np.sin(alpha / 2)
    beta = 2 * np.arctan2(ch * qb + sh * qc, ch * w + sh * qa)
    out = np.degrees(np.column_stack([alpha, beta]))
    return _wrap_near(out, current)


def _three_axes(q, axes, current):
    """The quaternion method of Bernardes and Viollet (PLoS ONE 17(11),
    2022), as scipy's ``as_euler`` uses it, for the intrinsic sequence
    ``axes``; then the nearer of the two solutions, per channel the nearest
    turn, and at gimbal lock the nearest split."""
    i, j, k = axes[::-1]  # intrinsic i-j-k is extrinsic k-j-i
    symmetric = i == k
    if symmetric:
        k = 3 - i - j
    sign = _levi_civita(i, j, k)
    w = q[:, 3]
    if symmetric:
        a, b, c, d = w, q[:, i], q[:, j], q[:, k] * sign
    else:
        a, b, c, d = w - q[:, j], q[:, i] + q[:, k] * sign, q[:, j] + w, q[:, k] * sign - q[:, i]
    mid = 2 * np.arctan2(np.hypot(c, d), np.hypot(a, b))  # in [0, pi]
    half_sum, half_diff = np.arctan2(b, a), np.arctan2(d, c)
    first, third = half_sum + half_diff, half_sum - half_diff  # intrinsic order
    lock_sum = mid <= _LOCK_TOL  # c = d = 0: only half_sum is defined
    lock_diff = np.pi - mid <= _LOCK_TOL  # a = b = 0: only half_diff is defined
    if not symmetric:
        first = first * sign
        mid = mid - np.pi / 2
    one = np.degrees(np.column_stack([first, mid, third]))
    # The other solution: (first + 180, 180 - mid, third + 180) for three
    # different axes, (first + 180, -mid, third + 180) for a sequence like ZXZ.
    two = one + [180.0, 0.0, 180.0]
    two[:, 1] = (180.0 - one[:, 1]) if not symmetric else -one[:, 1]
    one, two = _wrap_near(one, current), _wrap_near(two, current)
    d1 = ((one - current) ** 2).sum(axis=1)
    d2 = ((two - current) ** 2).sum(axis=1)
    out = np.where((d2 < d1)[:, None], two, one)
    lock = lock_sum | lock_diff
    if lock.any():
        # At the lock the rotation is R_first(f + s t) R_mid: only f + s t is
        # defined (mod 360), with s = e_first . (R_mid e_third) = +-1. Move
        # the current (f, t) along that line to the nearest solution.
        s_sym = 1.0 if symmetric else float(sign)
        s = np.where(lock_sum, s_sym, -s_sym)[lock]
        f, t = out[lock, 0], out[lock, 2]
        cf, ct = current[lock, 0], current[lock, 2]
        gap = (f + s * t) - (cf + s * ct)
        gap = gap - 360.0 * np.round(gap / 360.0)
        out[lock, 0] = cf + gap / 2
        out[lock, 2] = ct + s * gap / 2
    return out


def _angle_text(v: float) -> str:
    """How a changed angle is written: 12 significant digits, trailing
    zeros kept (so every changed number shows at least 10), in fixed point
    with 12 decimals where ``%g`` would use an exponent (BVH readers
    expect plain decimals; 1e-12 degrees is far below any use)."""
    t = "%#.12g" % v
    if "e" in t:
        t = "%.12f" % v
    return t


_TOKEN_SPLIT = re.compile(r"(\s+)")


def _replace_tokens(line: str, cols, texts) -> str:
    """``line`` with its whitespace-separated tokens number ``cols``
    replaced by ``texts``; the white space between them kept as it is."""
    pieces = _TOKEN_SPLIT.split(line)  # token, space, token, ... (a leading '' before leading space)
    first = 2 if pieces and pieces[0] == "" else 0
    for c, t in zip(cols, texts):
        pieces[first + 2 * int(c)] = t
    return "".join(pieces)


#: Joint lists up to this long are printed in full in an unknown-joint error.
_LIST_MAX = 12


def _unknown_joint(head: str, name: str, names: list[str], has: str) -> UnknownJointError:
    """The error for a joint name that is not in ``names``: close names
    first (one that differs only in case before any other), the whole list
    only when it is short (a Character Creator rig has about 100 joints)."""
    by_lower = {}
    for n in names:
        by_lower.setdefault(n.lower(), n)
    key = str(name).lower()
    same_case = [n for n in names if n.lower() == key]
    close = [by_lower[m] for m in difflib.get_close_matches(key, list(by_lower), n=3, cutoff=0.6)]
    suggestions = same_case or close  # a name that differs only in case is the answer; offer it alone
    msg = head
    if suggestions:
        quoted = [repr(s) for s in suggestions]
        msg += f"; did you mean {' or '.join([', '.join(quoted[:-1]), quoted[-1]] if len(quoted) > 1 else quoted)}?"
        if same_case:
            msg += " (joint names are case-sensitive)"
        msg += f" {has[0].upper()}{has[1:]}"
    else:
        msg += f"; {has}"
    if len(names) <= _LIST_MAX:
        msg += f": {', '.join(names)}."
    else:
        msg += (f" {len(names)} joints; list them with --list-joints (in Python: "
                "jointsom.motion.joint_names(path)).")
    return UnknownJointError(msg, joint=name, available=names, suggestions=suggestions)


def _read_text(path, what: str = "a motion file") -> str:
    """The file as UTF-8 text; other bytes give a MotionFileError with the
    line, an empty (or blank) file one that says so."""
    data = Path(path).read_bytes()
    if not data.strip():
        raise MotionFileError(f"{path}: the file is empty{'' if not data else ' (only white space)'}; "
                              f"expected {what}.")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise MotionFileError(
            f"{path}, line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text; motion files are text."
        ) from None


class _Lines:
    def __init__(self, path, what):
        self.path = path
        # Kept with their endings, so that the text can be written back as
        # read; ``split()`` and ``strip()`` see the same tokens either way.
        self.lines = _read_text(path, what).splitlines(keepends=True)
        self.i = 0

    def error(self, msg, line=None):
        return MotionFileError(f"{self.path}, line {line or self.i}: {msg}")

    def next_tokens(self, what):
        while self.i < len(self.lines):
            self.i += 1
            toks = self.lines[self.i - 1].split()
            if toks:
                return toks
        raise self.error(f"the file ends early (truncated): expected {what}", len(self.lines))


def _floats(lines, toks, n, what):
    if len(toks) != n:
        raise lines.error(f"expected {n} numbers for {what}, got {len(toks)}")
    try:
        return np.array([float(t) for t in toks])
    except ValueError:
        bad = next(t for t in toks if not _is_number(t))
        raise lines.error(f"{bad!r} is not a number ({what})") from None


def _finite(lines, v, what):
    if not np.isfinite(v).all():
        raise lines.error(f"{what} holds a non-finite value ({' '.join(map(str, v))}); expected finite numbers")
    return v


def _is_number(t):
    try:
        float(t)
        return True
    except ValueError:
        return False


def read_bvh(path) -> BvhMotion:
    """Parse a BVH file strictly.

    Raises
    ------
    MotionFileError
        Empty or truncated files, bad keywords, a joint without its OFFSET
        or CHANNELS line, wrong channel counts, non-numeric values, a
        ``Frames:`` count that differs from the rows that follow; with the
        line number (and the joint, where there is one).
    """
    path = Path(path)
    lines = _Lines(path, "a BVH file (HIERARCHY, then MOTION)")
    if lines.next_tokens("HIERARCHY") != ["HIERARCHY"]:
        raise lines.error("expected HIERARCHY")
    joints: list[BvhJoint] = []
    n_channels = 0

    def parse_joint(toks, parent):
        nonlocal n_channels
        if len(toks) < 2:
            raise lines.error(f"expected a joint name after {toks[0]}")
        j = BvhJoint(name=" ".join(toks[1:]), parent=parent, offset=np.zeros(3), channels=[])
        declared = lines.i
        idx = len(joints)
        joints.append(j)
        if lines.next_tokens("{") != ["{"]:
            raise lines.error("expected {")
        # The format's order, which every writer follows: OFFSET, CHANNELS,
        # then the children. A missing line is an error, never a default
        # (a zero offset would surface later as another joint's problem).
        t = lines.next_tokens(f"the OFFSET of joint {j.name!r}")
        if t[0] != "OFFSET":
            raise lines.error(f"joint {j.name!r} (line {declared}) has no OFFSET line: expected 'OFFSET X Y Z' "
                              f"first in its braces, got {' '.join(t)!r}")
        j.offset = _finite(lines, _floats(lines, t[1:], 3, "OFFSET"), "OFFSET")
        t = lines.next_tokens(f"the CHANNELS of joint {j.name!r}")
        if t[0] != "CHANNELS":
            raise lines.error(f"joint {j.name!r} (line {declared}) has no CHANNELS line: expected 'CHANNELS N ...' "
                              f"after its OFFSET, got {' '.join(t)!r}")
        try:
            k = int(t[1])
        except (IndexError, ValueError):
            raise lines.error("expected a channel count after CHANNELS") from None
        names = t[2:]
        if len(names) != k:
            raise lines.error(f"CHANNELS says {k} channels but names {len(names)}")
        for c in names:
            if c not in _AXES and c not in _POSITIONS:
                raise lines.error(f"unknown channel {c!r}; expected X/Y/Z position or rotation")
        j.channels = names
        j.first_channel = n_channels
        n_channels += k
        while True:
            t = lines.next_tokens(f"JOINT, End Site or }} in joint {j.name!r}")
            if t[0] in ("OFFSET", "CHANNELS"):
                raise lines.error(f"a second {t[0]} line in joint {j.name!r} (line {declared}); expected one, "
                                  "before the joint's children")
            elif t[0] == "JOINT":
                j.children.append(len(joints))
                parse_joint(t, idx)
            elif t[:2] == ["End", "Site"]:
                if lines.next_tokens("{") != ["{"]:
                    raise lines.error("expected {")
                o = lines.next_tokens("OFFSET")
                if o[0] != "OFFSET":
                    raise lines.error(f"expected OFFSET in the End Site of joint {j.name!r}")
                j.end_site = _finite(lines, _floats(lines, o[1:], 3, "OFFSET"), "OFFSET")
                if lines.next_tokens("}") != ["}"]:
                    raise lines.error("expected } closing End Site")
            elif t == ["}"]:
                return
            else:
                raise lines.error(f"unexpected {' '.join(t)!r} in joint {j.name!r}")

    t = lines.next_tokens("ROOT")
    if t[0] != "ROOT":
        raise lines.error("expected ROOT")
    parse_joint(t, None)
    t = lines.next_tokens("MOTION")
    if t != ["MOTION"]:
        raise lines.error("expected MOTION after the hierarchy")
    t = lines.next_tokens("Frames:")
    if len(t) != 2 or t[0] != "Frames:" or not t[1].isdigit():
        raise lines.error("expected 'Frames: N'")
    n_frames, count_line = int(t[1]), lines.i
    t = lines.next_tokens("Frame Time:")
    if t[:2] != ["Frame", "Time:"] or len(t) != 3 or not _is_number(t[2]):
        raise lines.error("expected 'Frame Time: SECONDS'")
    frame_time = float(t[2])
    start = lines.i
    body = lines.lines[start:]
    fast = _rows_at_once(body, n_frames, n_channels)
    if fast is not None:
        frames, row_line = fast
        lines.i = len(lines.lines)
    else:
        # Row by row: slower, but it says which line is wrong and why.
        first_frame = None
        frames = np.empty((n_frames, n_channels))
        row_line = np.empty(n_frames, dtype=np.intp)
        for f in range(n_frames):
            try:
                toks = lines.next_tokens(f"frame {f + 1} of {n_frames}")
            except MotionFileError:
                raise lines.error(f"the file ends early (truncated): the header (line {count_line}) says Frames: "
                                  f"{n_frames} but only {f} frame rows follow; the file was cut short or the count "
                                  f"is wrong", len(lines.lines)) from None
            frames[f] = _floats(lines, toks, n_channels, f"frame {f + 1} ({n_channels} channels)")
            row_line[f] = lines.i - 1 - start
            first_frame = first_frame or lines.i
    rest = [(i + 1, line.split()) for i, line in enumerate(lines.lines[lines.i:], start=lines.i) if line.strip()]
    if rest:
        rows = all(len(t) == n_channels and all(map(_is_number, t)) for _, t in rest)
        if rows:
            n = n_frames + len(rest)
            raise lines.error(f"the header says Frames: {n_frames} but {n} frame rows follow (lines "
                              f"{first_frame or rest[0][0]} to {rest[-1][0]}); set it to Frames: {n}", count_line)
        raise lines.error(f"unexpected {' '.join(rest[0][1])[:40]!r} after the last of the {n_frames} frames that "
                          f"the header (line {count_line}) announces; expected the end of the file", rest[0][0])
    if not np.isfinite(frames).all():
        r = int(np.flatnonzero(~np.isfinite(frames).all(axis=1))[0])
        raise MotionFileError(f"{path}: frame {r + 1} holds a non-finite value.")
    frames.flags.writeable = False
    return BvhMotion(path=path, joints=joints, frame_time=frame_time, frames=frames,
                     _header="".join(lines.lines[:start]), _body=body, _row_line=row_line)


def _rows_at_once(body: list[str], n_frames: int, n_channels: int):
    """``(frames, row line of each frame)`` when the lines after ``Frame
    Time:`` are exactly ``n_frames`` rows of ``n_channels`` numbers (blank
    lines aside), else None (the row-by-row reader then finds the error).

    numpy's text reader converts as ``float()`` does (correctly rounded)
    and accepts a subset of what it accepts (no ``1_000``, no non-ASCII
    digits): a file it refuses takes the row-by-row path, which gives the
    same numbers or the same error as before.
    """
    if n_frames == 0 or n_channels == 0:
        return None
    row_line = [k for k, line in enumerate(body) if not line.isspace()]
    if len(row_line) != n_frames:
        return None
    rows = body if len(row_line) == len(body) else [body[k] for k in row_line]
    try:
        # No comment character: a '#' is not a number in a BVH row.
        frames = np.loadtxt(rows, dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        return None
    if frames.shape != (n_frames, n_channels):
        return None
    return np.ascontiguousarray(frames), np.asarray(row_line, dtype=np.intp)


def hierarchy_difference(a, b, *, labels: tuple[str, str] = ("a", "b")) -> str | None:
    """None when ``a`` and ``b`` have the same rig, else one sentence naming
    the first difference.

    The same rig: the same joint names in the same order, the same
    parents, the same channels in the same order, and offsets (and End
    Sites, where both sides have them) equal to within 1e-6 of the largest
    offset of either. Joints are numbered from 0 in file order, as
    ``BvhJoint.parent`` numbers them.

    Parameters
    ----------
    a, b : BvhMotion or any object with ``.joints``
        Each joint has ``.name``, ``.parent`` (index of the parent joint,
        or None for a root; a parent's name is accepted too), ``.offset``
        (three numbers) and ``.channels`` (channel names); ``.end_site`` is
        compared when both have it. A stored model's rig description works.
    labels : (str, str)
        How the sentence names ``a`` and ``b`` (``("the model", "take.bvh")``).

    Examples
    --------
    >>> from types import SimpleNamespace as J
    >>> def rig(*names):
    ...     return J(joints=[J(name=n, parent=None if i == 0 else i - 1, offset=(0, -i, 0), channels=["Xrotation"])
    ...                      for i, n in enumerate(names)])
    >>> hierarchy_difference(rig("Hip", "Thigh", "Calf"), rig("Hip", "Thigh", "Calf")) is None
    True
    >>> hierarchy_difference(rig("Hip", "Thigh", "Calf"), rig("Hip", "Thigh", "Knee"))
    "joint 2 is 'Calf' in a but 'Knee' in b"
    """
    la, lb = labels
    ja, jb = list(a.joints), list(b.joints)

    def parent_name(joints, j):
        p = j.parent
        if p is None:
            return None
        if isinstance(p, str):
            return p
        return joints[int(p)].name if 0 <= int(p) < len(joints) else f"#{int(p)}"

    def vec(v):
        return None if v is None else np.asarray(v, dtype=np.float64).reshape(-1)

    def shown(v):
        return "none" if v is None else repr([float(x) for x in v])

    sites = [(vec(getattr(x, "end_site", None)), vec(getattr(y, "end_site", None)))
             for x, y in zip(ja, jb) if hasattr(x, "end_site") and hasattr(y, "end_site")]
    sizes = [float(np.abs(vec(j.offset)).max(initial=0.0)) for j in ja + jb]
    sizes += [float(np.abs(v).max(initial=0.0)) for pair in sites for v in pair if v is not None]
    tol = 1e-6 * max(sizes, default=0.0)

    def differ(u, v):
        return u.shape != v.shape or bool(np.abs(u - v).max(initial=0.0) > tol)

    for i, (x, y) in enumerate(zip(ja, jb)):
        if x.name != y.name:
            return f"joint {i} is {x.name!r} in {la} but {y.name!r} in {lb}"
        px, py = parent_name(ja, x), parent_name(jb, y)
        if px != py:
            px, py = (("no parent (a root)" if p is None else f"parent {p!r}") for p in (px, py))
            return f"joint {x.name!r} has {px} in {la} but {py} in {lb}"
        cx, cy = list(x.channels), list(y.channels)
        if cx != cy:
            return (f"joint {x.name!r} has channels {' '.join(cx) or '(none)'} in {la} but "
                    f"{' '.join(cy) or '(none)'} in {lb}")
        ox, oy = vec(x.offset), vec(y.offset)
        if differ(ox, oy):
            return f"joint {x.name!r} has offset {shown(ox)} in {la} but {shown(oy)} in {lb}"
        if hasattr(x, "end_site") and hasattr(y, "end_site"):
            ex, ey = vec(x.end_site), vec(y.end_site)
            if (ex is None) != (ey is None) or (ex is not None and differ(ex, ey)):
                return f"joint {x.name!r} has End Site {shown(ex)} in {la} but {shown(ey)} in {lb}"
    if len(ja) != len(jb):
        longer, label = (ja, la) if len(ja) > len(jb) else (jb, lb)
        extra = longer[min(len(ja), len(jb))]
        return (f"{la} has {len(ja)} joints but {lb} has {len(jb)}: joint {min(len(ja), len(jb))} "
                f"({extra.name!r}) is only in {label}")
    return None


#: DeepMimic humanoid3d frame layout: joint -> first column of its (w, x, y, z) quaternion.
DEEPMIMIC_JOINTS = {
    "root": 4, "chest": 8, "neck": 12, "right_hip": 16, "right_ankle": 21, "right_shoulder": 25,
    "left_hip": 30, "left_ankle": 35, "left_shoulder": 39,
}
_DEEPMIMIC_WIDTH = 44
#: Rest axes (the child body's direction in the joint frame) of the
#: humanoid3d joints that have a child joint, from
#: ``humanoid3d_character.txt`` (elbows and knees hang along -y, the neck
#: above the chest along +y).
DEEPMIMIC_REST_AXES = {
    "root": (0.0, 1.0, 0.0), "chest": (0.0, 1.0, 0.0), "right_hip": (0.0, -1.0, 0.0), "left_hip": (0.0, -1.0, 0.0),
    "right_shoulder": (0.0, -1.0, 0.0), "left_shoulder": (0.0, -1.0, 0.0),
}


def read_deepmimic(path, joint: str) -> np.ndarray:
    """One joint's rotations from a DeepMimic motion clip, as
    ``(n_frames, 4)`` scalar-last quaternions (the file stores ``(w, x, y,
    z)``; rows are returned as stored, not normalised).

    Raises
    ------
    MotionFileError
        An empty file, not JSON, a jointsom model instead of a clip, no
        "Frames", a frame of the wrong width or with non-numbers.
    UnknownJointError
        A joint the humanoid3d layout does not have (a ``MotionFileError``).
    """
    path = Path(path)
    what = 'a DeepMimic clip (JSON with a "Frames" list)'
    try:
        doc = json.loads(_read_text(path, what))
    except RecursionError:
        raise MotionFileError(f"{path}: nested too deeply to be a DeepMimic clip.") from None
    except json.JSONDecodeError as exc:
        raise MotionFileError(f"{path}, line {exc.lineno}: not valid JSON ({exc.msg}); expected {what}.") from None
    if isinstance(doc, dict) and doc.get("format") == "jointsom-model":
        raise MotionFileError(f"{path}: this is a jointsom model, not a motion clip; expected {what}. Commands "
                              "that take both name the model first: jointsom check MODEL FILE...")
    frames = doc.get("Frames") if isinstance(doc, dict) else None
    if not isinstance(frames, list) or not frames:
        raise MotionFileError(f"{path}: expected a JSON object with a non-empty \"Frames\" list.")
    if joint not in DEEPMIMIC_JOINTS:
        raise _unknown_joint(f"{path}: no joint {joint!r} in the DeepMimic humanoid", joint, list(DEEPMIMIC_JOINTS),
                             "its joints are")
    for i, fr in enumerate(frames):
        if not isinstance(fr, list) or len(fr) != _DEEPMIMIC_WIDTH:
            n = len(fr) if isinstance(fr, list) else type(fr).__name__
            raise MotionFileError(f"{path}: frame {i + 1} has {n} values; expected {_DEEPMIMIC_WIDTH} (humanoid3d layout).")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in fr):
            raise MotionFileError(f"{path}: frame {i + 1} holds a value that is not a number.")
    arr = np.asarray(frames, dtype=float)
    c = DEEPMIMIC_JOINTS[joint]
    wxyz = arr[:, c:c + 4]
    return np.ascontiguousarray(wxyz[:, [1, 2, 3, 0]])


#: Motion file formats, and the suffixes they are inferred from.
MOTION_FORMATS = {"bvh": (".bvh",), "deepmimic": (".txt", ".json"), "csv": (".csv",), "npy": (".npy",)}


def infer_format(path) -> str:
    """The motion format of ``path`` from its suffix (``.bvh``, ``.csv``,
    ``.npy``; ``.txt``/``.json`` are DeepMimic clips)."""
    suffix = Path(path).suffix.lower()
    for fmt, suffixes in MOTION_FORMATS.items():
        if suffix in suffixes:
            return fmt
    raise MotionFileError(
        f"{path}: cannot tell the format from the suffix {suffix!r}; expected .bvh, .csv, .npy or a DeepMimic "
        ".txt/.json clip, or pass format= (--format) as one of bvh, deepmimic, csv, npy."
    )


def joint_names(path, format: str | None = None) -> list[str]:
    """The joint names a motion file offers, in file order: every BVH
    joint, the humanoid3d joints for a DeepMimic clip (:data:`DEEPMIMIC_JOINTS`),
    none for a CSV or NPY quaternion track (one track, no joints).

    Raises
    ------
    MotionFileError
        Unknown format, or a BVH file that does not parse.
    """
    fmt = format or infer_format(path)
    if fmt not in MOTION_FORMATS:
        raise MotionFileError(f"unknown motion format {fmt!r}; expected one of {', '.join(MOTION_FORMATS)}.")
    if fmt == "bvh":
        return read_bvh(path).joint_names
    if fmt == "deepmimic":
        read_deepmimic(path, "root")  # the layout is fixed; the file must still be a clip
        return list(DEEPMIMIC_JOINTS)
    return []


@dataclass
class JointTrack:
    """One joint's rotations from one or more motion files, concatenated.

    ``quaternions`` are scalar-last ``(x, y, z, w)`` as read (not yet
    normalised: the functions that take them normalise and count non-unit
    rows in one warning); ``file_index`` and ``frame`` give each row's file
    (into ``files``) and frame number within it.
    """

    joint: str | None
    files: list[str]
    formats: list[str]
    quaternions: np.ndarray
    file_index: np.ndarray
    frame: np.ndarray
    rest_axis: np.ndarray | None
    #: How a BVH rest axis was chosen (``"towards CC_Base_R_Forearm"``;
    #: see :meth:`BvhMotion.rest_axis_choice`), else None.
    rest_axis_note: str | None = None

    def metadata(self) -> dict:
        return {
            "joint": self.joint,
            "files": self.files,
            "formats": self.formats,
            "frames": int(len(self.quaternions)),
            "rest_axis": None if self.rest_axis is None else [float(v) for v in self.rest_axis],
            "rest_axis_note": self.rest_axis_note,
        }


def load_joint(paths, joint: str | None = None, *, format: str | None = None, scalar_first: bool = False) -> JointTrack:
    """Read one joint's rotations from motion files of any supported format.

    Parameters
    ----------
    paths : path or list of paths
        BVH files (any rig), DeepMimic clips, CSV (header ``qx,qy,qz,qw``)
        or NPY ``(n, 4)`` quaternion tracks. Files may mix formats.
    joint : str
        The joint's name (required for BVH and DeepMimic; CSV and NPY hold
        one track each and ignore it).
    format : {"bvh", "deepmimic", "csv", "npy"}, optional
        Inferred from each suffix when omitted.
    scalar_first : bool
        NPY rows are ``(w, x, y, z)``.

    The rest axis is the BVH child bone's direction (all BVH files must
    agree; see :meth:`BvhMotion.rest_axis_choice`, which warns with a
    :class:`~jointsom.errors.RestAxisWarning` when several children
    qualify), the humanoid3d one for DeepMimic
    (:data:`DEEPMIMIC_REST_AXES`), None for CSV/NPY tracks and for joints
    without a child bone (leaves such as eyes: the rotations need no axis).

    Raises
    ------
    MotionFileError
        Unknown format or joint, malformed file (with the line number),
        files whose rest axes disagree.
    DataFileError
        Malformed CSV or NPY tracks.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise MotionFileError("no motion files given; expected at least one .bvh, DeepMimic, .csv or .npy file.")
    if format is not None and format not in MOTION_FORMATS:
        raise MotionFileError(f"unknown motion format {format!r}; expected one of {', '.join(MOTION_FORMATS)}.")
    qs, fmts, axis, axis_from, note = [], [], None, None, None
    for p in paths:
        fmt = format or infer_format(p)
        fmts.append(fmt)
        this_axis = None
        if fmt in ("bvh", "deepmimic") and not joint:
            raise MotionFileError(f"{p}: a {fmt} file holds many joints; name one (--joint NAME).")
        if fmt == "bvh":
            m = read_bvh(p)
            q = m.local_quaternions(joint)
            choice = m.rest_axis_choice(joint)
            this_axis = None if choice is None else choice.axis
            if note is None:
                note = m.rest_axis_note(joint)
                if choice is not None and choice.alternatives:
                    warnings.warn(f"{p}: joint {joint!r} has several child bones about as long pointing different ways "
                                  f"({', '.join([choice.child, *choice.alternatives])}); its rest axis is their mean "
                                  f"direction {np.round(choice.axis, 4).tolist()}. Pass --axis X,Y,Z (axis=...) to "
                                  "choose another.", RestAxisWarning, stacklevel=2)
        elif fmt == "deepmimic":
            q = read_deepmimic(p, joint)
            a = DEEPMIMIC_REST_AXES.get(joint)
            this_axis = None if a is None else np.asarray(a)
        else:
            q = read_quaternions(p)
            if scalar_first and fmt == "npy":  # CSV columns are named: never reordered
                q = np.ascontiguousarray(q[:, [1, 2, 3, 0]])
        if this_axis is not None:
            if axis is None:
                axis, axis_from = this_axis, p
            elif not np.allclose(axis, this_axis, atol=1e-6):
                raise MotionFileError(
                    f"{p}: joint {joint!r} has rest axis {np.round(this_axis, 6).tolist()} but {axis_from} gives "
                    f"{np.round(axis, 6).tolist()}; the files come from different rigs. Fit them separately."
                )
        qs.append(np.asarray(q, dtype=np.float64))
    lengths = [len(q) for q in qs]
    return JointTrack(
        joint=joint,
        files=[str(p) for p in paths],
        formats=fmts,
        quaternions=np.ascontiguousarray(np.concatenate(qs)),
        file_index=np.repeat(np.arange(len(paths)), lengths),
        frame=np.concatenate([np.arange(n) for n in lengths]),
        rest_axis=axis,
        rest_axis_note=note,
    )
