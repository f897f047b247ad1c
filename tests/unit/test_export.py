"""Exported limit shapes (jointsom.export): the engine JSON, the USD file and
the Blender script, their numbers read back, and their recall and volume
against independent computations (scipy, plain uniform sampling, hand
derivations)."""

import glob
import json
import math
import runpy
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jointsom.errors import InvalidParameterError, OutputFormatError, RigMismatchError
from jointsom.export import blender_rest_rotations, export_shapes, export_skeleton, summary_table, usd_name
from jointsom.motion import read_bvh
from jointsom.skeleton import SkeletonConstraint, read_take

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap"
CC = sorted(glob.glob(str(DATA / "iclone-cmu" / "*.bvh")))
DM = sorted(p for p in glob.glob(str(DATA / "deepmimic" / "humanoid3d_*.txt")) if "character" not in p)
needs_data = pytest.mark.skipif(not CC, reason="the shared motion data is not here")

#: The CC joints the fixture limits: upper arm, forearm, thigh, calf (learned) and the pelvis (static).
CC_JOINTS = ["CC_Base_L_Upperarm", "CC_Base_L_Forearm", "CC_Base_L_Thigh", "CC_Base_L_Calf", "CC_Base_Pelvis"]
SAMPLES = 20_000
TOL = 1e-9  # radians of slack on a boundary, as the limits have (LIMIT_TOL is 1e-10)


# -- a rig written for the tests -------------------------------------------------------------

RIG = """HIERARCHY
ROOT Hips
{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Hand
    {
      OFFSET 10.0 0.0 0.0
      CHANNELS 3 Zrotation Yrotation Xrotation
      JOINT Finger
      {
        OFFSET 3.0 0.0 0.0
        CHANNELS 0
        End Site
        {
          OFFSET 2.0 0.0 0.0
        }
      }
    }
  }
  JOINT Leg
  {
    OFFSET 0.0 -5.0 0.0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0.0 -10.0 0.0
    }
  }
}
MOTION
"""


def _rig_take(path, arm, leg, seed=0):
    """A take of RIG: the root moving at random, Arm and Leg with the given
    (n, 3) channels (Z, Y, X in degrees), the Hand still. Arm's bone points
    along +x, Leg's along -y (towards its End Site)."""
    n = len(arm)
    rng = np.random.default_rng(seed)
    root = np.column_stack([rng.uniform(-5, 5, (n, 3)), rng.uniform(-180, 180, n), rng.uniform(-30, 30, (n, 2))])
    rows = np.hstack([root, arm, np.zeros((n, 3)), leg])
    body = "\n".join(" ".join(f"{v:.6f}" for v in r) for r in rows)
    Path(path).write_text(RIG + f"Frames: {n}\nFrame Time: 0.0333333\n" + body + "\n")
    return read_bvh(path)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """RIG with Arm and Leg turning about all three channels at random,
    fitted: Hips root, Arm and Leg learned, Hand static, Finger skipped."""
    folder = tmp_path_factory.mktemp("rig")
    rng = np.random.default_rng(7)
    n = 600
    arm = np.column_stack([rng.uniform(-30, 40, n), rng.uniform(-20, 25, n), rng.uniform(-50, 35, n)])
    leg = np.column_stack([rng.uniform(-10, 15, n), rng.uniform(-40, 30, n), rng.uniform(-60, 20, n)])
    path = folder / "rig.bvh"
    take = _rig_take(path, arm, leg)
    model = SkeletonConstraint(progress=False).fit([path])
    assert model.status_ == {"Hips": "root", "Arm": "learned", "Hand": "static", "Finger": "skipped", "Leg": "learned"}
    return {"model": model, "path": path, "take": take, "arm": arm, "leg": leg, "folder": folder}


@pytest.fixture(scope="module")
def cc(tmp_path_factory):
    """Four learned limbs and a static joint of the CC rig fitted on three
    takes (every other joint excluded), exported in the three formats."""
    folder = tmp_path_factory.mktemp("export")
    model = SkeletonConstraint(joints=CC_JOINTS, progress=False).fit(CC[:3])
    out = {"model": model, "folder": folder, "takes": [read_bvh(p) for p in CC[:3]]}
    for fmt, name in (("engine-json", "limits.json"), ("usd", "limits.usda"), ("blender", "limits.py")):
        out[fmt] = export_skeleton(model, out["takes"], fmt, folder / name, samples=SAMPLES)
        out[fmt + "-path"] = folder / name
    return out


def _training(model, takes, name):
    return np.concatenate([model.rotations(t, name) for t in takes])


# -- an independent reading of the engine JSON (scipy only) -----------------------------------


def _wrap(a):
    return a - 2 * np.pi * np.round(a / (2 * np.pi))


def _json_inside(entry, q):
    """Which rotations ``q`` the engine-json entry accepts, read as its
    convention says: r = conj(frame_parent) * q * frame_child, r = swing *
    twist about +x, the swing's rotation vector (0, sy, sz) in the ellipse
    with half-angles swing_y, swing_z and the twist angle in [twist_min,
    twist_max]."""
    r = (Rotation.from_quat(entry["frame_parent"]).inv() * Rotation.from_quat(q)
         * Rotation.from_quat(entry["frame_child"])).as_quat()
    r[r[:, 3] < 0] *= -1
    tw = 2 * np.arctan2(r[:, 0], r[:, 3])
    swing = (Rotation.from_quat(r) * Rotation.from_rotvec(tw[:, None] * np.array([1.0, 0.0, 0.0])).inv()).as_rotvec()
    a, b = math.radians(entry["swing_y_deg"]), math.radians(entry["swing_z_deg"])
    if a == b == 0:
        sw_ok = np.hypot(swing[:, 1], swing[:, 2]) <= TOL
    else:
        sw_ok = np.hypot(swing[:, 1] / a, swing[:, 2] / b) <= 1 + TOL
    lo, hi = math.radians(entry["twist_min_deg"]), math.radians(entry["twist_max_deg"])
    tw_ok = np.abs(_wrap(tw - (lo + hi) / 2)) <= (hi - lo) / 2 + TOL
    return sw_ok & tw_ok


def _entries(path):
    doc = json.loads(Path(path).read_text())
    return doc, {e["name"]: e for e in doc["joints"]}


# -- engine-json -----------------------------------------------------------------------------------


@needs_data
def test_engine_json_frames_put_the_twist_on_x_and_accept_what_the_file_says(cc):
    doc, entries = _entries(cc["engine-json-path"])
    assert doc["format"] == "jointsom-joint-limits" and doc["schema_version"] == 1
    assert "+x" in doc["convention"]["twist_axis"] and doc["convention"]["quaternion_order"].startswith("x, y, z, w")
    assert [e["name"] for e in doc["joints"]] == cc["model"].joint_names_
    for name in CC_JOINTS:
        e = entries[name]
        assert e["limit"] == "swing-twist" and e["status"] == cc["model"].status_[name]
        child, parent, centre = (Rotation.from_quat(e[k]) for k in ("frame_child", "frame_parent", "centre"))
        # The child frame's +x is the twist axis, +y and +z the swing axes; the parent frame is centre * child.
        np.testing.assert_allclose(child.apply(np.eye(3)), [e["twist_axis"], *e["swing_axes"]], atol=1e-12)
        assert (centre * child).approx_equal(parent, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(e["twist_axis"]), 1.0, atol=1e-12)
        # The training rotations this reading accepts are the share the file states.
        q = _training(cc["model"], cc["takes"], name)
        assert np.mean(_json_inside(e, q)) == pytest.approx(e["recall"]["training"], abs=0.5 / len(q))


@needs_data
def test_each_shape_keeps_at_least_keep_of_the_training_rotations_and_not_much_more(cc):
    _, entries = _entries(cc["engine-json-path"])
    for name in CC_JOINTS:
        e = entries[name]
        q = _training(cc["model"], cc["takes"], name)
        kept = float(np.mean(_json_inside(e, q)))
        assert kept >= 0.99, (name, kept)
        if e["status"] == "learned":  # (a static joint's shape is widened by static_tol on purpose)
            assert kept < 0.995, (name, kept)  # trimmed to the quantile, not stretched to the extremes
    for row in cc["blender"]["joints"]:
        if row["limit"] != "free":
            assert row["recall"]["training"] >= 0.99, row["name"]
            if row["status"] == "learned":
                assert row["recall"]["training"] < 0.995, row["name"]


def test_a_pure_twist_keeps_the_keep_quantile_of_its_angles(tmp_path):
    rng = np.random.default_rng(3)
    n = 600
    x = rng.uniform(-70.0, 50.0, n)
    arm = np.column_stack([np.zeros(n), np.zeros(n), x])  # Arm turns about its bone (+x) only
    leg = np.column_stack([rng.uniform(-10, 10, (n, 3))])
    _rig_take(tmp_path / "twist.bvh", arm, leg)
    model = SkeletonConstraint(progress=False).fit([tmp_path / "twist.bvh"])
    summary = export_skeleton(model, [tmp_path / "twist.bvh"], "engine-json", tmp_path / "twist.json", keep=0.9,
                              samples=2000)
    e = _entries(tmp_path / "twist.json")[1]["Arm"]
    np.testing.assert_allclose(e["twist_axis"], [1, 0, 0], atol=1e-9)
    assert e["swing_y_deg"] == e["swing_z_deg"] == 0.0
    # Keep 90%: the most angles trimmed from each end that leave 90% (30 of 600; no ties here).
    k = max(k for k in range(n // 2) if (n - 2 * k) / n >= 0.9)
    assert k == 30
    c = Rotation.from_quat(e["centre"]).as_rotvec()
    np.testing.assert_allclose(c[1:], 0.0, atol=1e-12)
    ends = np.array([e["twist_min_deg"], e["twist_max_deg"]]) + math.degrees(c[0])
    np.testing.assert_allclose(ends, np.sort(x)[[k, n - 1 - k]], atol=2e-6)  # the file's six decimals
    arm_row = next(j for j in summary["joints"] if j["name"] == "Arm")
    assert arm_row["recall"]["training"] == pytest.approx((n - 2 * k) / n, abs=1e-12)


def _uniform_reference(inside_shape, inside_learned, n, seed):
    q = Rotation.random(n, random_state=seed).as_quat()
    s, m = np.asarray(inside_shape(q)), np.asarray(inside_learned(q))
    return s, m


def _close(est, ref, n_ref, n_est, what):
    """``est`` (importance sampled with weights at most 2 over n_est draws)
    against a plain uniform estimate ``ref`` from n_ref draws, within 4.5
    standard errors of both."""
    p = max(ref, est, 1.0 / n_ref)
    se = math.sqrt(p * (1 - p) / n_ref + 2 * p / n_est)
    assert abs(est - ref) <= 4.5 * se + 1e-12, (what, est, ref, se)


@needs_data
def test_swing_twist_recall_and_volume_match_plain_uniform_sampling(cc):
    _, entries = _entries(cc["engine-json-path"])
    model = cc["model"]
    n_ref = 400_000
    for k, name in enumerate(CC_JOINTS):
        e = entries[name]
        s, m = _uniform_reference(lambda q: _json_inside(e, q), lambda q: model.is_valid(name, q), n_ref, 100 + k)
        est_n = e["sampling"]["uniform"] + e["sampling"]["in_balls"]
        _close(e["volume"]["shape"], s.mean(), n_ref, est_n, (name, "shape"))
        _close(e["volume"]["learned"], m.mean(), n_ref, est_n, (name, "learned"))
        _close(e["volume"]["shape_not_learned"], (s & ~m).mean(), n_ref, est_n, (name, "extra"))
        if m.sum() >= 2000:  # enough learned hits for a recall to compare
            ref = (s & m).sum() / m.sum()
            _close(e["recall"]["learned"], ref, int(m.sum()), int(e["sampling"]["learned_hits"]), (name, "recall"))
        assert e["recall"]["learned_training"] == pytest.approx(
            np.mean(model.is_valid(name, _training(model, cc["takes"], name))))


def _blender_inside(lim, q):
    """Which bone-space rotations ``q`` a Limit Rotation with the script's
    ``lim`` leaves alone, read from Blender's source: the Euler solution
    with the smaller sum of absolute angles (``mat3_normalized_to_eulO``),
    each limited axis's angle on the arc from min to max (``clamp_angle``)."""
    order = lim["euler_order"]
    e1 = Rotation.from_quat(q).as_euler(order.lower())  # Blender's XYZ: X first, scipy's extrinsic xyz
    e2 = _wrap(np.column_stack([e1[:, 0] + np.pi, np.pi - e1[:, 1], e1[:, 2] + np.pi]))
    e = np.where((np.abs(e1).sum(axis=1) > np.abs(e2).sum(axis=1))[:, None], e2, e1)
    ok = np.ones(len(q), dtype=bool)
    for k, axis in enumerate(order.lower()):
        if lim[axis] is not None:
            lo, hi = np.radians(lim[axis])
            t = np.mod(e[:, k] - lo, 2 * np.pi)
            ok &= (t <= hi - lo + TOL) | (t >= 2 * np.pi - TOL)
    return ok


def _check_blender_numbers(model, takes, script, summary, names, seed):
    take = takes[0]
    rests = blender_rest_rotations(take)
    ns = _run_blender_script(script, _StubArmature(rests, take))
    rows = {j["name"]: j for j in summary["joints"]}
    n_ref = 400_000
    for k, name in enumerate(names):
        lim, row = ns["LIMITS"][name], rows[name]
        r = Rotation.from_matrix(rests[name])

        def shape(q, lim=lim, r=r):
            return _blender_inside(lim, (r.inv() * Rotation.from_quat(q) * r).as_quat())

        q = _training(model, takes, name)
        assert np.mean(shape(q)) == pytest.approx(row["recall"]["training"], abs=0.5 / len(q))
        s, m = _uniform_reference(shape, lambda x: model.is_valid(name, x), n_ref, seed + k)
        est_n = row["sampling"]["uniform"] + row["sampling"]["in_balls"]
        _close(row["volume"]["shape"], s.mean(), n_ref, est_n, (name, "box"))
        _close(row["volume"]["shape_not_learned"], (s & ~m).mean(), n_ref, est_n, (name, "extra"))
        if m.sum() >= 2000:
            ref = (s & m).sum() / m.sum()
            _close(row["recall"]["learned"], ref, int(m.sum()), int(row["sampling"]["learned_hits"]), (name, "recall"))


@needs_data
def test_blender_box_recall_and_volume_match_plain_uniform_sampling(cc):
    _check_blender_numbers(cc["model"], cc["takes"], cc["blender-path"], cc["blender"], CC_JOINTS, 200)


def test_blender_box_numbers_hold_for_bones_that_do_not_point_along_y(rig, tmp_path):
    """Arm's bone points along +x and Leg's along -y: their local spaces are
    turned well away from the BVH joint frames (the CC limbs point along +y
    in theirs, so there the two nearly coincide)."""
    summary = export_skeleton(rig["model"], [rig["path"]], "blender", tmp_path / "r.py", samples=SAMPLES)
    _check_blender_numbers(rig["model"], [rig["take"]], tmp_path / "r.py", summary, ["Arm", "Leg"], 300)


@needs_data
def test_the_summary_matches_the_file_and_the_table_lists_every_limited_joint(cc):
    doc, entries = _entries(cc["engine-json-path"])
    summary = cc["engine-json"]
    assert doc["summary"] == summary["summary"] and summary["same_takes_as_fit"]
    for row in summary["joints"]:
        for key in ("recall", "volume", "status", "limit", "parent"):
            assert entries[row["name"]][key] == row[key]
    assert summary["summary"]["limited"] == 5 and summary["summary"]["free"] == len(cc["model"].joint_names_) - 5
    assert summary["summary"]["min_training_recall"] == min(entries[n]["recall"]["training"] for n in CC_JOINTS)
    table = summary_table(summary).splitlines()
    assert len(table) == 1 + 5 + 1 and all(any(r.startswith(n + " ") for r in table) for n in CC_JOINTS)
    assert table[-1].startswith("5 joints limited") and "excluded" in table[-1] and "root" in table[-1]


# -- joints without limits -----------------------------------------------------------------------


def test_root_skipped_and_excluded_joints_are_listed_as_free_in_every_format(rig, tmp_path):
    model = SkeletonConstraint(exclude=["Leg"], progress=False).fit([rig["path"]])
    free = {"Hips": "root", "Finger": "skipped", "Leg": "excluded"}
    for fmt, name in (("engine-json", "a.json"), ("usd", "a.usda"), ("blender", "a.py")):
        summary = export_skeleton(model, [rig["path"]], fmt, tmp_path / name, samples=500)
        shape = "euler-box" if fmt == "blender" else "swing-twist"
        assert summary["summary"]["free_joints"] == free
        assert {j["name"]: j["limit"] for j in summary["joints"]} == {"Hips": "free", "Arm": shape, "Hand": shape,
                                                                      "Finger": "free", "Leg": "free"}
    entries = _entries(tmp_path / "a.json")[1]
    assert all(entries[n]["limit"] == "free" and entries[n]["status"] == s and "swing_y_deg" not in entries[n]
               for n, s in free.items())
    ns = _run_blender_script(tmp_path / "a.py", _StubArmature(blender_rest_rotations(rig["take"]), rig["take"]))
    assert ns["FREE"] == free and set(ns["LIMITS"]) == {"Arm", "Hand"}
    assert not any(ns["armature"].pose.bones[n].constraints for n in free)
    pytest.importorskip("pxr")
    from pxr import Usd, UsdPhysics

    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    assert not stage.GetPrimAtPath("/Skeleton/Joints/Hips").IsValid()  # the root: a free body, no joint
    for n in ("Finger", "Leg"):
        prim = stage.GetPrimAtPath(f"/Skeleton/Joints/{n}")
        assert prim.IsValid() and prim.GetAttribute("jointsom:limit").Get() == "free"
        assert not any(prim.HasAPI(UsdPhysics.LimitAPI, a) for a in ("rotX", "rotY", "rotZ"))
        assert prim.HasAPI(UsdPhysics.LimitAPI, "transX")
    for n, s in free.items():
        assert stage.GetPrimAtPath(f"/Skeleton/Bodies/{n}").GetAttribute("jointsom:status").Get() == s


# -- USD -----------------------------------------------------------------------------------------


@needs_data
def test_usd_file_loads_and_reads_back_every_limit_and_frame_as_written(cc):
    pytest.importorskip("pxr")
    from pxr import Usd, UsdPhysics

    stage = Usd.Stage.Open(str(cc["usd-path"]))
    assert stage.GetMetadata("upAxis") == "Y" and stage.GetDefaultPrim().GetPath() == "/Skeleton"
    _, entries = _entries(cc["engine-json-path"])  # the same model and seed: the same shapes and numbers
    summary = json.loads(stage.GetPrimAtPath("/Skeleton").GetCustomData()["summary"])
    assert summary == cc["usd"]["summary"]
    names = cc["model"].joint_names_
    f32 = np.float32
    for name in names:
        e = entries[name]
        body = stage.GetPrimAtPath(f"/Skeleton/Bodies/{usd_name(name)}")
        assert body.IsValid() and body.GetAttribute("jointsom:joint").Get() == name
        prim = stage.GetPrimAtPath(f"/Skeleton/Joints/{usd_name(name)}")
        if e["parent"] is None:
            assert not prim.IsValid()
            continue
        joint = UsdPhysics.Joint(prim)
        assert prim.GetTypeName() == "PhysicsJoint"
        assert joint.GetBody0Rel().GetTargets() == [f"/Skeleton/Bodies/{usd_name(e['parent'])}"]
        assert joint.GetBody1Rel().GetTargets() == [f"/Skeleton/Bodies/{usd_name(name)}"]
        assert tuple(joint.GetLocalPos0Attr().Get()) == tuple(f32(v) for v in e["offset"])
        for a in ("transX", "transY", "transZ"):
            lim = UsdPhysics.LimitAPI(prim, a)
            assert lim.GetLowAttr().Get() > lim.GetHighAttr().Get()  # locked
        if e["limit"] == "free":
            assert not prim.HasAPI(UsdPhysics.LimitAPI, "rotX")
            continue
        for attr, key in ((joint.GetLocalRot0Attr(), "frame_parent"), (joint.GetLocalRot1Attr(), "frame_child")):
            q = attr.Get()
            assert (q.GetReal(), *q.GetImaginary()) == tuple(f32(v) for v in (e[key][3], *e[key][:3]))
        expect = {"rotX": (e["twist_min_deg"], e["twist_max_deg"]), "rotY": (-e["swing_y_deg"], e["swing_y_deg"]),
                  "rotZ": (-e["swing_z_deg"], e["swing_z_deg"])}
        for a, (lo, hi) in expect.items():
            lim = UsdPhysics.LimitAPI(prim, a)
            assert prim.HasAPI(UsdPhysics.LimitAPI, a)
            assert (lim.GetLowAttr().Get(), lim.GetHighAttr().Get()) == (f32(lo), f32(hi))
        doubles = {"swingYDeg": e["swing_y_deg"], "swingZDeg": e["swing_z_deg"], "twistMinDeg": e["twist_min_deg"],
                   "twistMaxDeg": e["twist_max_deg"], "recallTraining": e["recall"]["training"],
                   "recallLearned": e["recall"]["learned"], "volumeShape": e["volume"]["shape"],
                   "volumeLearned": e["volume"]["learned"], "volumeShapeNotLearned": e["volume"]["shape_not_learned"]}
        for key, val in doubles.items():
            assert prim.GetAttribute(f"jointsom:{key}").Get() == val, (name, key)
        assert tuple(prim.GetAttribute("jointsom:frameParent").Get()) == tuple(e["frame_parent"])


def test_usd_names_are_valid_identifiers():
    assert usd_name("CC_Base_L_Hand") == "CC_Base_L_Hand"
    assert usd_name("left hand.001") == "left_hand_001"
    assert usd_name("3rd-toe") == "_3rd_toe"


# -- Blender: the script against a stub bpy, and the axis conversion by hand -------------------------


class _Constraints(list):
    def new(self, kind):
        c = types.SimpleNamespace(type=kind, name="", use_legacy_behavior=True)
        self.append(c)
        return c


class _StubArmature:
    """What the script touches of a Blender armature: bones (rest matrices,
    parents) and pose bones with a constraint stack. The bones rest as the
    importer builds them, all turned by the importer's axis conversion
    (+90 degrees about x), which the script must not mind."""

    def __init__(self, rests, take, turn=None):
        g = Rotation.from_euler("x", 90, degrees=True).as_matrix() if turn is None else turn
        self.name = "rig"
        bones = {}
        for j in take.joints:
            m = np.eye(4)
            m[:3, :3] = g @ rests[j.name]
            bones[j.name] = types.SimpleNamespace(name=j.name, matrix_local=m.tolist(),
                                                  parent=None if j.parent is None else bones[take.joints[j.parent].name])
        self.data = types.SimpleNamespace(bones=bones)
        self.pose = types.SimpleNamespace(bones={n: types.SimpleNamespace(constraints=_Constraints()) for n in bones})


def _run_blender_script(path, armature, **kw):
    """Run the script's ``apply`` against ``armature`` with a stub ``bpy``
    module; returns the script's namespace (and the armature)."""
    stub = types.ModuleType("bpy")
    saved = sys.modules.get("bpy")
    sys.modules["bpy"] = stub
    try:
        ns = runpy.run_path(str(path), run_name="jointsom_limits")
        ns["added"] = ns["apply"](armature, **kw)
    finally:
        if saved is None:
            del sys.modules["bpy"]
        else:
            sys.modules["bpy"] = saved
    ns["armature"] = armature
    return ns


@needs_data
def test_blender_script_sets_every_constraint_to_the_exported_box(cc):
    take = cc["takes"][0]
    shapes = {e.name: e for e in export_shapes(cc["model"], cc["takes"], "euler-box", samples=500)}
    arm = _StubArmature(blender_rest_rotations(take), take)
    ns = _run_blender_script(cc["blender-path"], arm)
    assert ns["added"] == len(CC_JOINTS) == len(ns["LIMITS"])
    rows = {j["name"]: j for j in cc["blender"]["joints"]}
    for name in CC_JOINTS:
        e = shapes[name]
        (c,) = arm.pose.bones[name].constraints
        assert (c.type, c.name, c.owner_space, c.euler_order) == ("LIMIT_ROTATION", "jointsom limit", "LOCAL",
                                                                  e.blender_order)
        assert c.use_legacy_behavior is False
        lim = e.shape.limits_deg()
        assert e.shape.order_ == e.blender_order[::-1]
        for k, axis in enumerate(e.shape.order_.lower()):
            lo, hi = lim["low"][k], lim["high"][k]
            assert getattr(c, f"use_limit_{axis}") is (hi - lo < 360)
            assert (getattr(c, f"min_{axis}"), getattr(c, f"max_{axis}")) == (math.radians(lo), math.radians(hi))
        for key, val in (("recall_training", rows[name]["recall"]["training"]),
                         ("volume_box", rows[name]["volume"]["shape"])):
            assert ns["LIMITS"][name][key] == val
    others = [n for n in cc["model"].joint_names_ if n not in CC_JOINTS]
    assert all(not arm.pose.bones[n].constraints for n in others) and set(ns["FREE"]) == set(others)
    # Run again: each bone still has its one constraint (replaced, not stacked).
    _run_blender_script(cc["blender-path"], arm)
    assert all(len(arm.pose.bones[n].constraints) == 1 for n in CC_JOINTS)


def test_blender_script_refuses_bones_that_do_not_rest_as_the_importer_builds_them(rig, tmp_path):
    export_skeleton(rig["model"], [rig["path"]], "blender", tmp_path / "r.py", samples=500)
    rests = dict(blender_rest_rotations(rig["take"]))
    rests["Hand"] = rests["Hand"] @ Rotation.from_euler("y", 30, degrees=True).as_matrix()  # re-rolled
    with pytest.raises(RuntimeError, match="Hand"):
        _run_blender_script(tmp_path / "r.py", _StubArmature(rests, rig["take"]))
    ns = _run_blender_script(tmp_path / "r.py", _StubArmature(rests, rig["take"]), check_rest=False)
    assert ns["added"] == 3


def test_blender_box_is_the_bvh_channels_carried_onto_the_bone_axes(rig, tmp_path):
    """Worked out by hand from Blender's importer: Arm's bone points along +x,
    so its rest turns +y onto +x (columns (0, -1, 0), (1, 0, 0), (0, 0, 1))
    and the pose R^T Rz(z) Ry(y) Rx(x) R is Rz(z) Rx(-y) Ry(x): Blender's
    order YXZ with x = -y_bvh, y = x_bvh, z = z_bvh. Leg's bone points along
    -y, its rest is the half turn about z, and the pose is Rz(z) Ry(-y)
    Rx(-x): order XYZ with x = -x_bvh, y = -y_bvh, z = z_bvh. With keep 1
    the box is each channel's full range."""
    export_skeleton(rig["model"], [rig["path"]], "blender", tmp_path / "b.py", keep=1.0, samples=500)
    ns = _run_blender_script(tmp_path / "b.py", _StubArmature(blender_rest_rotations(rig["take"]), rig["take"]))
    z, y, x = rig["arm"].T
    arm = ns["LIMITS"]["Arm"]
    assert arm["euler_order"] == "YXZ"
    np.testing.assert_allclose([arm["x"], arm["y"], arm["z"]], [(-y.max(), -y.min()), (x.min(), x.max()),
                                                               (z.min(), z.max())], atol=2e-6)
    z, y, x = rig["leg"].T
    leg = ns["LIMITS"]["Leg"]
    assert leg["euler_order"] == "XYZ"
    np.testing.assert_allclose([leg["x"], leg["y"], leg["z"]], [(-x.max(), -x.min()), (-y.max(), -y.min()),
                                                               (z.min(), z.max())], atol=2e-6)
    np.testing.assert_allclose(blender_rest_rotations(rig["take"])["Arm"], [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
                               atol=1e-15)


def test_blender_keep_trims_every_channel_alike_and_stops_at_keep(rig, tmp_path):
    """The box read back from the script, applied to the BVH channels by the
    hand-derived mapping: at least 95% of the frames inside, and trimming
    one more frame from each end of every channel leaves fewer."""
    export_skeleton(rig["model"], [rig["path"]], "blender", tmp_path / "k.py", keep=0.95, samples=500)
    ns = _run_blender_script(tmp_path / "k.py", _StubArmature(blender_rest_rotations(rig["take"]), rig["take"]))
    z, y, x = rig["arm"].T
    chan = {"x": -y, "y": x, "z": z}  # Arm's bone axes in BVH channels (see the test above)
    lim = ns["LIMITS"]["Arm"]
    inside = np.all([(chan[a] >= lim[a][0] - 2e-6) & (chan[a] <= lim[a][1] + 2e-6) for a in "xyz"], axis=0)
    assert inside.mean() >= 0.95
    n = len(z)
    k = [int(np.argmin(np.abs(np.sort(chan[a]) - lim[a][0]))) for a in "xyz"]
    assert len(set(k)) == 1 and k[0] > 0  # the same number of frames trimmed from each channel
    s = {a: np.sort(chan[a]) for a in "xyz"}
    np.testing.assert_allclose([lim[a][1] for a in "xyz"], [s[a][n - 1 - k[0]] for a in "xyz"], atol=2e-6)
    tighter = np.all([(chan[a] >= s[a][k[0] + 1]) & (chan[a] <= s[a][n - 2 - k[0]]) for a in "xyz"], axis=0)
    assert tighter.mean() < 0.95


# -- DeepMimic hinges ---------------------------------------------------------------------------------


@needs_data
def test_deepmimic_hinges_export_as_a_twist_range_about_the_hinge_axis(tmp_path):
    model = SkeletonConstraint(joints=["right_knee", "right_shoulder"], progress=False).fit(DM[:4])
    export_skeleton(model, DM[:4], "engine-json", tmp_path / "dm.json", samples=2000)
    _, entries = _entries(tmp_path / "dm.json")
    knee = entries["right_knee"]
    assert knee["kind"] == "hinge" and knee["limit"] == "swing-twist"
    np.testing.assert_allclose(knee["twist_axis"], model.limits_["right_knee"].axis_, atol=1e-12)
    assert max(knee["swing_y_deg"], knee["swing_z_deg"]) < 1.0  # on the axis, as the hinge's rotations are
    q = np.concatenate([model.rotations(read_take(p), "right_knee") for p in DM[:4]])
    angle = 2 * np.arctan2(q[:, :3] @ model.limits_["right_knee"].axis_, q[:, 3])
    span = np.degrees(np.ptp(angle))
    assert 0.9 * span <= knee["twist_max_deg"] - knee["twist_min_deg"] <= span + 1e-9
    with pytest.raises(InvalidParameterError, match="BVH rig"):
        export_skeleton(model, DM[:4], "blender", tmp_path / "dm.py")


# -- inputs refused ----------------------------------------------------------------------------------


def test_wrong_suffix_missing_takes_another_rig_and_bad_keep_are_refused(rig, tmp_path):
    model = rig["model"]
    with pytest.raises(OutputFormatError, match=r"\.usda"):
        export_skeleton(model, [rig["path"]], "usd", tmp_path / "x.json")
    with pytest.raises(InvalidParameterError, match="rig.bvh"):
        export_skeleton(model, None, "engine-json", tmp_path / "x.json")
    with pytest.raises(InvalidParameterError, match="fmt"):
        export_skeleton(model, [rig["path"]], "fbx", tmp_path / "x.fbx")
    other = tmp_path / "other.bvh"
    other.write_text(rig["path"].read_text().replace("OFFSET 10.0 0.0 0.0", "OFFSET 12.0 0.0 0.0"))
    with pytest.raises(RigMismatchError, match="offset|OFFSET|Hand"):
        export_skeleton(model, [other], "engine-json", tmp_path / "x.json")
    for keep in (0.0, 1.5):
        with pytest.raises(InvalidParameterError, match="keep"):
            export_skeleton(model, [rig["path"]], "engine-json", tmp_path / "x.json", keep=keep)
    assert not (tmp_path / "x.json").exists()


# -- the command line (once `jointsom export` is wired into jointsom.cli) -------------------------------


def _has_export_command():
    from jointsom import cli

    return "export" in cli.build_parser()._subparsers._group_actions[0].choices


@pytest.mark.skipif(not _has_export_command(), reason="`jointsom export` is not in jointsom.cli yet")
def test_export_on_the_command_line_writes_the_file_and_prints_the_table(rig, tmp_path, capsys):
    from jointsom import cli

    model_path = tmp_path / "rig.json"
    rig["model"].save(model_path)
    rc = cli.main(["export", str(model_path), "--format", "engine-json", "-o", str(tmp_path / "l.json"), "--takes",
                   str(rig["path"]), "--keep", "0.95", "--samples", "1000"])
    out, err = capsys.readouterr()
    assert rc == 0 and "Arm" in out and "wrote" in err
    doc = json.loads((tmp_path / "l.json").read_text())
    assert doc["keep"] == 0.95 and {e["name"]: e["limit"] for e in doc["joints"]}["Finger"] == "free"
    assert cli.main(["export", str(model_path), "--format", "usd", "-o", str(tmp_path / "l.json"), "--takes",
                     str(rig["path"])]) == 2
    assert "usda" in capsys.readouterr().err


def test_importance_weights_give_the_exact_shares_of_balls_of_rotations():
    """The weighted samples behind every volume: the whole of SO(3) is 1 and
    a ball of radius t holds (t - sin t) / pi of it, near the training
    rotations (where half the samples are) and away from them, within five
    standard errors of the weighted sum itself."""
    from jointsom.export import _angle_quantile, _sample

    u = np.concatenate([[0.0, 1e-300, 1e-12, 1.0], np.linspace(0, 1, 1001)])
    t = _angle_quantile(u)  # the inverse of the angle's distribution function (t - sin t) / pi
    assert np.all((t >= 0) & (t <= np.pi)) and np.abs((t - np.sin(t)) / np.pi - u).max() <= 4e-16
    rng = np.random.default_rng(11)
    base = Rotation.from_rotvec(np.radians([20.0, -35.0, 10.0]))
    q = (base * Rotation.from_rotvec(rng.normal(0, np.radians(12), (3000, 3)))).as_quat()
    x, w, info = _sample(q, 15.0, 40_000, np.random.default_rng(5))
    assert len(x) == 80_000 and info["balls"] > 10 and w.max() <= 2.0 / len(x) + 1e-18

    def check(inside, exact):
        v = w * inside
        se = math.sqrt(np.sum((v - v.mean()) ** 2))  # of a sum of (nearly) independent terms
        assert abs(v.sum() - exact) <= 5 * se + 1e-12, (v.sum(), exact, se)

    check(np.ones(len(x)), 1.0)
    for centre, t in ((base, 10.0), (base, 40.0), (base * Rotation.from_rotvec([0, 0, np.radians(25)]), 8.0),
                      (Rotation.from_rotvec([np.pi / 2, 0, 0]), 30.0)):
        angle = (centre.inv() * Rotation.from_quat(x)).magnitude()
        check(angle <= math.radians(t), (math.radians(t) - math.sin(math.radians(t))) / math.pi)
