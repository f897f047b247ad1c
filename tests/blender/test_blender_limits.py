"""The Blender export evaluated by Blender itself (the ``bpy`` module).

Blender's BVH importer builds the armature from a take of the Character
Creator rig, the exported script adds its Limit Rotation constraints, and
on 100 frames of a take the limits were not fitted on, every bone's pose as
Blender evaluates it must be jointsom's own Euler-box clamp
(``EulerBoxLimit.correct``) of the same frame in the bone's local space.

Not in the default run (``make test-blender`` runs it, setting
``JOINTSOM_BLENDER=1``): the ``bpy`` wheel on PyPI is Blender itself, a
374 MB download (821 MB installed) for CPython 3.11 only, and it declares
``numpy<2.0``, which the project's environment (numpy 2) does not meet; it
is installed with ``--no-deps`` and then works for this test (Blender's
BVH importer and constraints do not use numpy; Blender prints that one of
its own modules failed to import numpy 2, and that it has no audio).
"""

import glob
import os
import runpy
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jointsom.export import blender_rest_rotations, export_skeleton
from jointsom.limits import EulerBoxLimit
from jointsom.motion import read_bvh
from jointsom.skeleton import SkeletonConstraint

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap"
CC = sorted(glob.glob(str(DATA / "iclone-cmu" / "*.bvh")))

pytestmark = [
    pytest.mark.skipif(os.environ.get("JOINTSOM_BLENDER") != "1",
                       reason="Blender (bpy) tests run with JOINTSOM_BLENDER=1 (make test-blender)"),
    pytest.mark.skipif(not CC, reason="the shared motion data is not here"),
]


def _some_frames(src, dst, n):
    """``dst``: the take ``src`` with ``n`` of its frames, evenly spread."""
    lines = Path(src).read_text().splitlines(keepends=True)
    top = next(i for i, line in enumerate(lines) if line.strip().startswith("Frame Time"))
    head, rows = lines[: top + 1], [r for r in lines[top + 1:] if r.strip()]
    count = next(i for i, line in enumerate(head) if line.strip().startswith("Frames"))
    head[count] = f"Frames: {n}\n"
    keep = np.linspace(0, len(rows) - 1, n).astype(int)
    Path(dst).write_text("".join(head + [rows[i] for i in keep]))


def _box(lim):
    """The script's limits of one bone as an :class:`EulerBoxLimit` in the
    same space (Blender's order reversed: EulerBoxLimit's intrinsic order);
    an axis not limited gets the whole circle."""
    seq = lim["euler_order"][::-1]
    low = [lim[a.lower()][0] if lim[a.lower()] else -180.0 for a in seq]
    high = [lim[a.lower()][1] if lim[a.lower()] else 180.0 for a in seq]
    return EulerBoxLimit.from_dict({"params": {"order": seq, "margin": 0.0}, "mean_deg": [(a + b) / 2 for a, b in
                                    zip(low, high)], "low_deg": low, "high_deg": high, "n_input": 0,
                                    "calibration": None})


def _local(ob, name):
    """A pose bone's evaluated rotation in its local space (after constraints), (x, y, z, w)."""
    pb = ob.pose.bones[name]
    m = np.array(ob.convert_space(pose_bone=pb, matrix=pb.matrix, from_space="POSE", to_space="LOCAL"))
    return Rotation.from_matrix(m[:3, :3]).as_quat()


def _same(a, b):
    return min(np.abs(a - b).max(), np.abs(a + b).max())


def test_blender_clamps_every_bone_as_jointsoms_euler_box_does(tmp_path):
    bpy = pytest.importorskip("bpy")
    model = SkeletonConstraint(progress=False).fit(CC[:3])
    summary = export_skeleton(model, CC[:3], "blender", tmp_path / "limits.py", samples=1000)
    held = tmp_path / "held.bvh"
    _some_frames(CC[3], held, 100)
    take = read_bvh(held)
    rests = blender_rest_rotations(take)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=str(held))  # the defaults: native Euler orders, -Z forward, Y up
    (arm,) = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    ns = runpy.run_path(str(tmp_path / "limits.py"), run_name="jointsom_limits")
    assert ns["apply"](arm) == summary["summary"]["limited"] == len(ns["LIMITS"])  # the rest check passed
    boxes = {name: _box(lim) for name, lim in ns["LIMITS"].items()}
    scene = bpy.context.scene

    def pose(frame):
        scene.frame_set(frame)
        return arm.evaluated_get(bpy.context.evaluated_depsgraph_get())

    clamped, worst = 0, 0.0
    for f in range(100):
        ob = pose(f + 1)  # the importer puts the take's frame f at Blender's frame f + 1
        for name, box in boxes.items():
            r = Rotation.from_matrix(rests[name])
            q = (r.inv() * Rotation.from_quat(model.rotations(take, name)[f]) * r).as_quat()
            want = box.correct(q)
            worst = max(worst, _same(_local(ob, name), want))
            clamped += _same(q, want) > 1e-6
    assert worst < 1e-4, worst  # Blender evaluates in single precision
    assert clamped >= 100, clamped  # the held-out take leaves the limits on many bone-frames

    # With the constraints muted the pose is the take's rotation in the bone's space: the rests are the importer's.
    for name in boxes:
        for c in arm.pose.bones[name].constraints:
            c.mute = True
    for f in (0, 37, 99):
        ob = pose(f + 1)
        for name in boxes:
            r = Rotation.from_matrix(rests[name])
            q = (r.inv() * Rotation.from_quat(model.rotations(take, name)[f]) * r).as_quat()
            assert _same(_local(ob, name), q) < 1e-4, (name, f)
