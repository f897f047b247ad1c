"""Recorded motion: BVH files (any rig) and DeepMimic motion clips, read
into per-joint local rotations as unit quaternions, **scalar-last**
``(x, y, z, w)``.

BVH: each joint's rotation channels, in the order the file lists them, are
composed as intrinsic rotations (``Zrotation Yrotation Xrotation`` is
``Rz(z) Ry(y) Rx(x)``, i.e. ``scipy``'s ``from_euler("ZYX", [z, y, x],
degrees=True)``), relative to the parent joint. The limb's rest axis of a
joint is its child bone's direction in the joint's frame, from the offsets.

The parser is strict: a malformed file raises :class:`MotionFileError`
with the line number.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _core
from .errors import DataFileError

__all__ = [
    "MotionFileError", "BvhJoint", "BvhMotion", "read_bvh", "read_deepmimic", "DEEPMIMIC_JOINTS",
    "DEEPMIMIC_REST_AXES", "JointTrack", "load_joint", "MOTION_FORMATS", "infer_format",
]


class MotionFileError(DataFileError):
    """A motion file that does not follow its format (with the line number)."""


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
    """A parsed BVH file: joints in file order and the frames."""

    path: Path
    joints: list[BvhJoint]
    frame_time: float
    frames: np.ndarray  # (n_frames, n_channels), degrees for rotations

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    def joint(self, name: str) -> BvhJoint:
        for j in self.joints:
            if j.name == name:
                return j
        raise MotionFileError(
            f"{self.path}: no joint named {name!r}; the file has: {', '.join(self.joint_names)}."
        )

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

    def rest_axis(self, name: str) -> np.ndarray:
        """The child bone's direction in the joint's frame (first child
        joint, or the End Site), normalised."""
        j = self.joint(name)
        off = self.joints[j.children[0]].offset if j.children else j.end_site
        m = None if off is None else float(np.abs(off).max())
        if off is None or not m > 0:
            raise MotionFileError(f"{self.path}: joint {name!r} has no child bone with a non-zero offset.")
        off = off / m  # scale first: huge offsets must not overflow the norm
        return off / np.linalg.norm(off)


def _read_text(path) -> str:
    """The file as UTF-8 text; other bytes give a MotionFileError with the line."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise MotionFileError(
            f"{path}, line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text; motion files are text."
        ) from None


class _Lines:
    def __init__(self, path):
        self.path = path
        self.lines = _read_text(path).splitlines()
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
        Truncated files, bad keywords, wrong channel counts, non-numeric
        values, with the line number.
    """
    path = Path(path)
    lines = _Lines(path)
    if lines.next_tokens("HIERARCHY") != ["HIERARCHY"]:
        raise lines.error("expected HIERARCHY")
    joints: list[BvhJoint] = []
    n_channels = 0

    def parse_joint(toks, parent):
        nonlocal n_channels
        if len(toks) < 2:
            raise lines.error(f"expected a joint name after {toks[0]}")
        j = BvhJoint(name=" ".join(toks[1:]), parent=parent, offset=np.zeros(3), channels=[])
        idx = len(joints)
        joints.append(j)
        if lines.next_tokens("{") != ["{"]:
            raise lines.error("expected {")
        while True:
            t = lines.next_tokens("OFFSET, CHANNELS, JOINT, End Site or }")
            if t[0] == "OFFSET":
                j.offset = _finite(lines, _floats(lines, t[1:], 3, "OFFSET"), "OFFSET")
            elif t[0] == "CHANNELS":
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
            elif t[0] == "JOINT":
                j.children.append(len(joints))
                parse_joint(t, idx)
            elif t[:2] == ["End", "Site"]:
                if lines.next_tokens("{") != ["{"]:
                    raise lines.error("expected {")
                o = lines.next_tokens("OFFSET")
                if o[0] != "OFFSET":
                    raise lines.error("expected OFFSET in End Site")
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
    n_frames = int(t[1])
    t = lines.next_tokens("Frame Time:")
    if t[:2] != ["Frame", "Time:"] or len(t) != 3 or not _is_number(t[2]):
        raise lines.error("expected 'Frame Time: SECONDS'")
    frame_time = float(t[2])
    frames = np.empty((n_frames, n_channels))
    for f in range(n_frames):
        toks = lines.next_tokens(f"frame {f + 1} of {n_frames}")
        frames[f] = _floats(lines, toks, n_channels, f"frame {f + 1} ({n_channels} channels)")
    if not np.isfinite(frames).all():
        r = int(np.flatnonzero(~np.isfinite(frames).all(axis=1))[0])
        raise MotionFileError(f"{path}: frame {r + 1} holds a non-finite value.")
    return BvhMotion(path=path, joints=joints, frame_time=frame_time, frames=frames)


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
        Not JSON, no "Frames", a frame of the wrong width or with
        non-numbers, an unknown joint.
    """
    path = Path(path)
    if joint not in DEEPMIMIC_JOINTS:
        raise MotionFileError(f"{path}: no joint {joint!r} in the DeepMimic humanoid; expected one of "
                              f"{', '.join(DEEPMIMIC_JOINTS)}.")
    try:
        doc = json.loads(_read_text(path))
    except RecursionError:
        raise MotionFileError(f"{path}: nested too deeply to be a DeepMimic clip.") from None
    except json.JSONDecodeError as exc:
        raise MotionFileError(f"{path}, line {exc.lineno}: not valid JSON ({exc.msg}).") from None
    frames = doc.get("Frames") if isinstance(doc, dict) else None
    if not isinstance(frames, list) or not frames:
        raise MotionFileError(f"{path}: expected a JSON object with a non-empty \"Frames\" list.")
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

    def metadata(self) -> dict:
        return {
            "joint": self.joint,
            "files": self.files,
            "formats": self.formats,
            "frames": int(len(self.quaternions)),
            "rest_axis": None if self.rest_axis is None else [float(v) for v in self.rest_axis],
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
    agree), the humanoid3d one for DeepMimic (:data:`DEEPMIMIC_REST_AXES`),
    None for CSV/NPY tracks.

    Raises
    ------
    MotionFileError
        Unknown format or joint, malformed file (with the line number),
        files whose rest axes disagree.
    DataFileError
        Malformed CSV or NPY tracks.
    """
    from .io import read_quaternions

    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise MotionFileError("no motion files given; expected at least one .bvh, DeepMimic, .csv or .npy file.")
    if format is not None and format not in MOTION_FORMATS:
        raise MotionFileError(f"unknown motion format {format!r}; expected one of {', '.join(MOTION_FORMATS)}.")
    qs, fmts, axis, axis_from = [], [], None, None
    for p in paths:
        fmt = format or infer_format(p)
        fmts.append(fmt)
        this_axis = None
        if fmt in ("bvh", "deepmimic") and not joint:
            raise MotionFileError(f"{p}: a {fmt} file holds many joints; name one (--joint NAME).")
        if fmt == "bvh":
            m = read_bvh(p)
            q = m.local_quaternions(joint)
            this_axis = m.rest_axis(joint)
        elif fmt == "deepmimic":
            q = read_deepmimic(p, joint)
            a = DEEPMIMIC_REST_AXES.get(joint)
            this_axis = None if a is None else np.asarray(a)
        else:
            q = read_quaternions(p)
            if scalar_first:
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
    )
