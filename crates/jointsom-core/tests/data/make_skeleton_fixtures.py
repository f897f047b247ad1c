"""Writes the skeleton fixtures of this folder (run once, from the repo root:
``.venv/bin/python crates/jointsom-core/tests/data/make_skeleton_fixtures.py``).

Each fixture is a skeleton model fitted by Python on small synthetic takes
(seeded; written to a temporary folder, not kept), the queries, and
Python's answers to them:

``skeleton_bvh.json``
    A BVH rig with every status: ``Hips`` (root), ``Spine`` and ``LeftLeg``
    (learned), ``Neck`` (static), ``Prop`` (position channels only:
    skipped), ``LeftFoot`` (excluded).
``skeleton_deepmimic.json``
    DeepMimic's humanoid3d rig: ``right_knee`` a learned hinge,
    ``left_knee`` a static hinge (its angle never changes), ``chest`` a
    learned ball joint, ``root``, and the other joints excluded.
``*.requests.bin`` / ``*.answers.bin``
    The queries and Python's answers in the layout of
    ``crates/jointsom-ffi/tests/c/answer_queries.c`` (records of int32
    joint, uint32 n, n x 4 doubles; answers: per record is_valid,
    signed_distance, correct, each an int32 0 and its output), read by
    ``crates/jointsom-core/tests/skeleton.rs`` and ``tests/unit/test_ffi.py``.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[3] / "python"))

from jointsom.errors import NonUnitQuaternionWarning  # noqa: E402
from jointsom.skeleton import SkeletonConstraint  # noqa: E402

BVH_HEAD = """HIERARCHY
ROOT Hips
{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Neck
    {
      OFFSET 0.0 10.0 0.0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0.0 5.0 0.0
      }
    }
    JOINT Prop
    {
      OFFSET 5.0 0.0 0.0
      CHANNELS 3 Xposition Yposition Zposition
      End Site
      {
        OFFSET 1.0 0.0 0.0
      }
    }
  }
  JOINT LeftLeg
  {
    OFFSET 3.0 0.0 0.0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT LeftFoot
    {
      OFFSET 0.0 -10.0 0.0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0.0 0.0 3.0
      }
    }
  }
}
MOTION
"""


def bvh_take(path, frames, phase):
    """A take whose Spine and LeftLeg sweep wide smooth ranges, whose Neck
    holds one rotation (noise far below static_tol) and whose Prop moves."""
    rng = np.random.default_rng(int(phase * 1000))
    t = np.arange(frames) * 0.05 + phase
    rows = []
    for i, s in enumerate(t):
        hips = [s, 90.0, 0.5 * s, 30 * math.sin(0.3 * s), 5.0, 2.0]
        spine = [40 * math.sin(1.1 * s), 25 * math.sin(0.7 * s + 1), 15 * math.sin(1.9 * s + 2)]
        neck = list(np.array([10.0, -5.0, 3.0]) + rng.uniform(-0.02, 0.02, 3))
        prop = [5.0 + math.sin(s), 0.0, 0.0]
        leg = [20 * math.sin(0.9 * s), 5 * math.sin(2.3 * s), 60 * math.sin(0.5 * s) - 20]
        foot = [10 * math.sin(s), 0.0, 30 * math.sin(1.3 * s)]
        rows.append(" ".join(f"{v:.6f}" for v in hips + spine + neck + prop + leg + foot))
    path.write_text(BVH_HEAD + f"Frames: {frames}\nFrame Time: 0.033333\n" + "\n".join(rows) + "\n")


def deepmimic_take(path, frames, phase):
    """A humanoid3d clip: the chest and right knee move, the left knee holds
    one angle, the other joints move a little."""
    t = np.arange(frames) * 0.05 + phase

    def quat_wxyz(axis, deg):
        a = np.radians(deg) / 2
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        return [math.cos(a), *(axis * math.sin(a))]

    out = []
    for s in t:
        chest = quat_wxyz([math.sin(0.7 * s), 1.0, 0.3 * math.cos(s)], 30 * math.sin(1.3 * s))
        small = quat_wxyz([0.2, 1.0, 0.1], 5 * math.sin(s))
        frame = [0.0333, 0.1 * s, 0.9, 0.0, *quat_wxyz([0, 1, 0], 20 * math.sin(0.2 * s)), *chest, *small, *small,
                 math.radians(-60 + 55 * math.sin(0.8 * s)), *small, *small, math.radians(20 + 10 * math.sin(s)),
                 *small, math.radians(-30.0), *small, *small, math.radians(15 + 5 * math.sin(s))]
        assert len(frame) == 44
        out.append(frame)
    path.write_text(json.dumps({"Loop": "none", "Frames": out}))


def queries(model, name, rng, n=48):
    """Rotations to ask joint ``name`` about: its training rotations (exact
    and turned a few degrees), uniform random ones, and rows that are not
    unit length (normalised first) or barely off it (used as given)."""
    limit = model.limits_[name]
    base = getattr(limit, "samples_", None)
    if hasattr(limit, "lo_"):  # a hinge: turns about its axis within, near and beyond its range
        lo, hi = limit.limits_deg()
        angles = np.concatenate([rng.uniform(lo, hi, 32), rng.uniform(lo - 40, hi + 40, 32)])
        half = np.radians(angles)[:, None] / 2
        base = np.column_stack([np.asarray(limit.axis_) * np.sin(half), np.cos(half)])
    elif base is None:
        base = rng.standard_normal((16, 4))
    base = base / np.linalg.norm(base, axis=1, keepdims=True)
    pick = base[rng.integers(0, len(base), 24)]
    turned = pick[8:].copy()
    axis = rng.standard_normal((len(turned), 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = np.radians(rng.uniform(1, 12, len(turned)))[:, None] / 2
    d = np.column_stack([axis * np.sin(half), np.cos(half)])
    x1, y1, z1, w1 = d.T
    x2, y2, z2, w2 = turned.T
    turned = np.column_stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                              w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2])
    rand = rng.standard_normal((n - 24 - 5, 4))
    rand /= np.linalg.norm(rand, axis=1, keepdims=True)
    special = np.array([[0.0, 0.0, 0.0, 1.0], -pick[0], 2.5 * pick[1], 0.25 * rand[0], pick[2] * (1 + 4e-7)])
    return np.ascontiguousarray(np.vstack([pick[:8], turned, rand, special]))


def answers(model, records):
    """Python's answers in the answer layout (see the module docstring);
    a record of one row is asked as one quaternion (Python's single path)."""
    out = bytearray()
    for joint, q in records:
        name = model.joint_names_[joint]
        arg = q[0] if len(q) == 1 else q
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NonUnitQuaternionWarning)
            valid = np.atleast_1d(np.asarray(model.is_valid(name, arg))).astype(np.uint8)
            dist = np.atleast_1d(np.asarray(model.signed_distance(name, arg), dtype="<f8"))
            fixed = np.atleast_2d(np.asarray(model.correct(name, arg), dtype="<f8"))
        for part in (valid, dist, fixed):
            out += struct.pack("<i", 0) + part.tobytes()
    return bytes(out)


def requests(records):
    out = bytearray()
    for joint, q in records:
        out += struct.pack("<iI", joint, len(q)) + np.ascontiguousarray(q, dtype="<f8").tobytes()
    return bytes(out)


def write(model, stem, seed):
    rng = np.random.default_rng(seed)
    model.save(HERE / f"{stem}.json")
    model = SkeletonConstraint.load(HERE / f"{stem}.json")  # answer as a reader of the file would
    records = []
    for j, name in enumerate(model.joint_names_):
        q = queries(model, name, rng)
        records.append((j, q))
        records.append((j, q[:1]))  # one quaternion
        records.append((j, q[24:25]))  # one random quaternion
    (HERE / f"{stem}.requests.bin").write_bytes(requests(records))
    (HERE / f"{stem}.answers.bin").write_bytes(answers(model, records))


def main():
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        takes = [tmp / "a.bvh", tmp / "b.bvh"]
        bvh_take(takes[0], 220, 0.0)
        bvh_take(takes[1], 180, 40.0)
        bvh = SkeletonConstraint(exclude=["LeftFoot"], rows=6, cols=6, k=12, random_state=1, progress=False).fit(takes)
        assert [bvh.status_[n] for n in bvh.joint_names_] == ["root", "learned", "static", "skipped", "learned", "excluded"]
        write(bvh, "skeleton_bvh", 11)

        clips = [tmp / "a.txt", tmp / "b.txt"]
        deepmimic_take(clips[0], 160, 0.0)
        deepmimic_take(clips[1], 140, 30.0)
        dm = SkeletonConstraint(joints=["right_knee", "left_knee", "chest"], rows=6, cols=6, k=12, random_state=2,
                                progress=False).fit(clips)
        st = dm.status_
        assert (st["right_knee"], st["left_knee"], st["chest"], st["root"]) == ("learned", "static", "learned", "root")
        write(dm, "skeleton_deepmimic", 12)


if __name__ == "__main__":
    main()
