"""The C API (libjointsom, include/jointsom.h) against Python: a skeleton
model loaded in C answers is_valid, signed_distance and correct with
Python's SkeletonConstraint's answers, byte for byte, and the C example
counts what Python counts.

These tests build nothing: they run the programs `make` builds
(`cargo build --release -p jointsom-ffi`, then `make -C examples/c`) from
``$CARGO_TARGET_DIR`` (default ``target``): ``c/answer_queries``
(crates/jointsom-ffi/tests/c/answer_queries.c), ``c/check_take`` and
``c/check_take_static`` (examples/c/check_take.c). Without them the tests
are skipped, except under CI or ``JOINTSOM_REQUIRE_FFI=1``, where they fail.
"""

import glob
import importlib.util
import json
import os
import re
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from jointsom.errors import InvalidQuaternionError
from jointsom.skeleton import SkeletonConstraint, read_take

ROOT = Path(__file__).resolve().parents[2]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR") or ROOT / "target")
FIXTURES = ROOT / "crates" / "jointsom-core" / "tests" / "data"
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
CC = sorted(glob.glob(str(MOCAP / "iclone-cmu" / "*.bvh")))
DEEPMIMIC = [MOCAP / "deepmimic" / f"humanoid3d_{n}.txt" for n in ("walk", "run", "jog", "kick")]
needs_data = pytest.mark.skipif(not CC or not all(p.exists() for p in DEEPMIMIC),
                                reason="the shared motion data is not here")

# The CC joints fitted for the comparison: learned ones (shoulders, hand,
# leg, spine) and static ones (pelvis, toes); the root stays a root and
# every other joint is excluded.
CC_JOINTS = ["CC_Base_L_Upperarm", "CC_Base_R_Hand", "CC_Base_L_Calf", "CC_Base_Spine01", "CC_Base_Pelvis",
             "CC_Base_L_ToeBaseShareBone", "CC_Base_R_Forearm"]


def _tool(name):
    path = TARGET / "c" / name
    if not path.exists():
        msg = (f"{path} is not built; run `cargo build --release -p jointsom-ffi && make -C examples/c` "
               "(make test does)")
        if os.environ.get("CI") or os.environ.get("JOINTSOM_REQUIRE_FFI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


def _fixtures_module():
    spec = importlib.util.spec_from_file_location("make_skeleton_fixtures", FIXTURES / "make_skeleton_fixtures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


fixtures = _fixtures_module()


def _answer_in_c(model_path, records, tmp_path):
    """The C API's answers to ``records`` (answer_queries' layout)."""
    req, ans = tmp_path / "requests.bin", tmp_path / "answers.bin"
    req.write_bytes(fixtures.requests(records))
    subprocess.run([_tool("answer_queries"), model_path, req, ans], check=True, timeout=600)
    return ans.read_bytes()


def _parse_answers(raw, records):
    """The answers of each record: per call, (code, output or message)."""
    out, at = [], 0
    for _, q in records:
        n = len(q)
        rec = []
        for size in (n, 8 * n, 32 * n):
            (code,) = struct.unpack_from("<i", raw, at)
            at += 4
            if code == 0:
                rec.append((0, raw[at:at + size]))
                at += size
            else:
                (length,) = struct.unpack_from("<I", raw, at)
                rec.append((code, raw[at + 4:at + 4 + length].decode()))
                at += 4 + length
        out.append(rec)
    assert at == len(raw)
    return out


def _first_difference(got, want, records, model):
    """Where two answer files differ, in words (record, joint, call, row)."""
    for i, (g, w) in enumerate(zip(_parse_answers(got, records), _parse_answers(want, records))):
        for call, a, b in zip(("is_valid", "signed_distance", "correct"), g, w):
            if a != b:
                return f"record {i}, joint {model.joint_names_[records[i][0]]!r}, {call}: {a!r:.200} != {b!r:.200}"
    return "the files differ in length"


def _records(model, q_by_joint):
    """A record of many rows per joint, and single rows (Python's single path)."""
    records = []
    for j, name in enumerate(model.joint_names_):
        q = q_by_joint[name]
        records += [(j, q), (j, q[:1]), (j, q[len(q) // 2:len(q) // 2 + 1])]
    return records


def _queries(model, name, take_q, rng):
    """The joint's rotations in a held-out take, turned a little, random
    ones and rows that are not unit length; plus its own samples."""
    limit = model.limits_[name]
    own = fixtures.queries(model, name, rng)
    parts = [own]
    if take_q is not None:
        parts.append(take_q[rng.choice(len(take_q), min(400, len(take_q)), replace=False)])
    if limit is not None and hasattr(limit, "samples_"):
        parts.append(limit.samples_[:50])
    return np.ascontiguousarray(np.vstack(parts))


def _compare(model, path, q_by_joint, tmp_path):
    records = _records(model, q_by_joint)
    want = fixtures.answers(model, records)
    got = _answer_in_c(path, records, tmp_path)
    assert got == want, _first_difference(got, want, records, model)
    return records, want


@pytest.mark.parametrize("stem", ["skeleton_bvh", "skeleton_deepmimic"])
def test_the_checked_in_fixtures_hold_pythons_answers_today(stem):
    # The Rust core's test compares itself with these stored answers; they
    # must still be what Python answers (else regenerate them with
    # make_skeleton_fixtures.py and say why in the commit).
    model = SkeletonConstraint.load(FIXTURES / f"{stem}.json")
    raw = (FIXTURES / f"{stem}.requests.bin").read_bytes()
    records, at = [], 0
    while at < len(raw):
        joint, n = struct.unpack_from("<iI", raw, at)
        q = np.frombuffer(raw, dtype="<f8", count=4 * n, offset=at + 8).reshape(n, 4)
        records.append((joint, np.ascontiguousarray(q)))
        at += 8 + 32 * n
    assert fixtures.answers(model, records) == (FIXTURES / f"{stem}.answers.bin").read_bytes()


@pytest.mark.parametrize("stem", ["skeleton_bvh", "skeleton_deepmimic"])
def test_the_c_api_answers_the_fixtures_as_python(stem, tmp_path):
    req = FIXTURES / f"{stem}.requests.bin"
    ans = tmp_path / "answers.bin"
    subprocess.run([_tool("answer_queries"), FIXTURES / f"{stem}.json", req, ans], check=True, timeout=600)
    assert ans.read_bytes() == (FIXTURES / f"{stem}.answers.bin").read_bytes()


@pytest.fixture(scope="module")
def cc_fitted(tmp_path_factory):
    """The CC rig fitted on four takes (CC_JOINTS limited, the root a root,
    every other joint excluded); the fifth take held out."""
    path = tmp_path_factory.mktemp("ffi") / "cc.json"
    model = SkeletonConstraint(joints=CC_JOINTS, progress=False).fit(CC[:4])
    model.save(path)
    return SkeletonConstraint.load(path), path, read_take(CC[4])


@pytest.fixture(scope="module")
def deepmimic_fitted(tmp_path_factory):
    """DeepMimic's humanoid3d fitted on three clips (hinge knees and
    elbows, ball joints), the fourth held out."""
    path = tmp_path_factory.mktemp("ffi") / "dm.json"
    model = SkeletonConstraint(progress=False).fit(DEEPMIMIC[:3])
    model.save(path)
    return SkeletonConstraint.load(path), path, read_take(DEEPMIMIC[3])


@needs_data
def test_the_c_api_answers_a_fitted_character_creator_rig_as_python(cc_fitted, tmp_path):
    model, path, held_out = cc_fitted
    statuses = {model.status_[n] for n in model.joint_names_}
    assert statuses == {"learned", "static", "root", "excluded"}
    rng = np.random.default_rng(31)
    q = {n: _queries(model, n, model.rotations(held_out, n), rng) for n in model.joint_names_}
    records, want = _compare(model, path, q, tmp_path)
    # The held-out take has invalid frames for some limited joints: both
    # branches of the limits were compared.
    parsed = _parse_answers(want, records)
    invalid = {model.joint_names_[j]: int((np.frombuffer(p[0][1], np.uint8) == 0).sum())
               for (j, q), p in zip(records, parsed) if len(q) > 1}
    assert all(invalid[n] > 0 for n in CC_JOINTS), invalid


@needs_data
def test_the_c_api_answers_a_fitted_deepmimic_rig_with_hinges_as_python(deepmimic_fitted, tmp_path):
    model, path, held_out = deepmimic_fitted
    assert type(model.limits_["right_knee"]).__name__ == "HingeConstraint"
    rng = np.random.default_rng(32)
    q = {n: _queries(model, n, model.rotations(held_out, n), rng) for n in model.joint_names_}
    _compare(model, path, q, tmp_path)


@needs_data
def test_paper_mode_models_answer_as_python(deepmimic_fitted, tmp_path):
    # `mode: "paper"` corrects onto the winning prototype (the map's own
    # sign mode; one map made strict): a file only a hand edit makes, which
    # both readers accept.
    model, path, held_out = deepmimic_fitted
    doc = json.loads(Path(path).read_text())
    changed = []
    for e in doc["joints"]:
        if e["model"] == "LearnedConstraint" and e["limit"]["status"] == "learned":
            e["limit"]["params"]["mode"] = "paper"
            changed.append(e["name"])
    doc["joints"][1]["limit"]["som"]["params"]["sign"] = "strict"
    paper = tmp_path / "paper.json"
    paper.write_text(json.dumps(doc))
    model = SkeletonConstraint.load(paper)
    assert changed and all(model.limits_[n].mode == "paper" for n in changed)
    rng = np.random.default_rng(33)
    q = {n: _queries(model, n, model.rotations(held_out, n), rng) for n in model.joint_names_}
    _compare(model, paper, q, tmp_path)


def test_bad_rows_fail_in_c_where_python_raises_naming_the_same_row(tmp_path):
    model = SkeletonConstraint.load(FIXTURES / "skeleton_bvh.json")
    good = [0.0, 0.0, 0.0, 1.0]
    cases = [([good, good, [np.nan, 0, 0, 1], [0, 0, 0, 0]], 2),
             ([good, [0, 0, 0, 0], good, [0, np.inf, 0, 1]], 3),
             ([good, [0, 0, 0, 0], good], 1)]
    records = [(j, np.array(q, dtype=float)) for j in range(len(model.joint_names_)) for q, _ in cases]
    rows = [row for _ in model.joint_names_ for _, row in cases]
    got = _parse_answers(_answer_in_c(FIXTURES / "skeleton_bvh.json", records, tmp_path), records)
    for (j, q), row, answers in zip(records, rows, got):
        name = model.joint_names_[j]
        for call, (code, message) in zip(("is_valid", "signed_distance", "correct"), answers):
            with pytest.raises(InvalidQuaternionError, match=rf"q row {row} "):
                getattr(model, call)(name, q)
            assert code == 3 and f"q row {row} " in message, (name, call, code, message)


def _check_take(tool, model_path, joint, q, tmp_path):
    src, out = tmp_path / "rotations.txt", tmp_path / "corrected.txt"
    np.savetxt(src, q, fmt="%.17g", header="qx,qy,qz,qw", comments="")
    run = subprocess.run([_tool(tool), model_path, joint, src, out], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    fixed = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    return run.stdout, fixed


@needs_data
@pytest.mark.parametrize("tool", ["check_take", "check_take_static"])
def test_check_take_counts_and_corrects_a_held_out_take_as_python(cc_fitted, tool, tmp_path):
    model, path, held_out = cc_fitted
    name = "CC_Base_L_Upperarm"
    q = model.rotations(held_out, name)
    valid = np.asarray(model.is_valid(name, q))
    assert 0 < (~valid).sum() < len(q)
    stdout, fixed = _check_take(tool, path, name, q, tmp_path)
    m = re.fullmatch(r"joint (\S+) \((\w+)\): (\d+) rotations, (\d+) invalid, the worst (\S+) degrees outside "
                     r"\(row (\d+)\); after correction (\d+) invalid\n", stdout)
    assert m, stdout
    d = np.asarray(model.signed_distance(name, q))
    worst = int(np.flatnonzero(~valid)[np.argmax(d[~valid])])
    assert m.groups()[:4] == (name, "learned", str(len(q)), str(int((~valid).sum())))
    assert float(m[5]) == pytest.approx(d[worst], rel=1e-5) and int(m[6]) == worst
    assert m[7] == "0"
    # The corrected rows, printed with 17 digits, are Python's exactly.
    np.testing.assert_array_equal(fixed, model.correct(name, q))


def test_check_take_reports_an_unknown_joint_and_a_bad_row(tmp_path):
    path = FIXTURES / "skeleton_bvh.json"
    src = tmp_path / "q.txt"
    src.write_text("0 0 0 1\n")
    run = subprocess.run([_tool("check_take"), path, "Spin", src], capture_output=True, text=True, timeout=600)
    assert run.returncode == 2 and 'no joint named "Spin"' in run.stderr
    src.write_text("# a comment\n0 0 0 1\n0, 0, 0, 0\n")
    run = subprocess.run([_tool("check_take"), path, "Spine", src], capture_output=True, text=True, timeout=600)
    assert run.returncode == 2 and "q row 1 is all zeros" in run.stderr


def test_check_take_on_joints_without_a_limit_counts_nothing_invalid(tmp_path):
    rng = np.random.default_rng(5)
    q = rng.standard_normal((50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for name, status in (("Hips", "root"), ("Prop", "skipped"), ("LeftFoot", "excluded")):
        stdout, fixed = _check_take("check_take", FIXTURES / "skeleton_bvh.json", name, q, tmp_path)
        assert stdout == f"joint {name} ({status}): 50 rotations, 0 invalid; after correction 0 invalid\n"
        np.testing.assert_array_equal(fixed, q)
