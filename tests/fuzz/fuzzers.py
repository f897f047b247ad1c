"""Mutation fuzzers (Hypothesis) for every file reader: BVH, DeepMimic,
CSV and NPY quaternion tracks, and model files.

Each target takes bytes, writes them to a file with the right suffix and
reads it the way a user would (then uses what came out). The only
acceptable failures are the documented ones: ``MotionFileError`` for motion
files, ``DataFileError`` for quaternion tracks, ``ModelFileError`` for
model files, ``InvalidQuaternionError`` when the values read are not
rotations (NaN, zero rows), and ``NonUnitQuaternionWarning``. Anything
else (an ``IndexError``, a ``UnicodeDecodeError``, a hang, a crash) is a
bug.

Inputs are seeds from ``corpus/`` (and ``corpus/found/``, the reproducers
of bugs found and fixed) mutated by byte flips, deletions, insertions,
duplications, truncations and token swaps (numbers for ``nan``, ``1e309``,
keywords for other keywords, and so on).

Run ``python -m tests.fuzz.run TARGET --seconds N`` for a long run;
``tests/fuzz/test_fuzz_smoke.py`` runs each target briefly in CI.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

import jointsom as js
from jointsom.errors import DataFileError, InvalidQuaternionError, ModelFileError, NonUnitQuaternionWarning
from jointsom.motion import DEEPMIMIC_JOINTS, MotionFileError, load_joint

CORPUS = Path(__file__).resolve().parent / "corpus"

TOKENS = [
    b"nan", b"NaN", b"inf", b"-inf", b"1e309", b"-1e309", b"1e-320", b"0", b"-0", b"", b" ", b"\n", b"\t",
    b"{", b"}", b"[", b"]", b",", b":", b'"', b"null", b"true", b"[]", b"{}", b"1e308", b"9" * 40,
    b"ROOT", b"JOINT", b"End Site", b"OFFSET", b"CHANNELS", b"CHANNELS 9", b"CHANNELS 0", b"CHANNELS -1",
    b"Xrotation", b"Yposition", b"MOTION", b"Frames:", b"Frames: 99999", b"Frame Time:", b"HIERARCHY",
    b'"schema_version": 3', b'"schema_version": 0', b'"format"', b'"samples"', b'"owners"', b'"lattice"',
    b'"Frames"', b"qx", b"qw", b"qx,qy,qz,qw", b"\xff\xfe", b"\x00", b"\xc3\x28", b"1.0", b"-1", b"2",
]


def seeds(suffixes):
    found = []
    for folder in (CORPUS, CORPUS / "found"):
        if folder.is_dir():
            found += sorted(p for p in folder.iterdir() if p.suffix in suffixes)
    return [p.read_bytes() for p in found]


@st.composite
def mutated(draw, pool):
    """A seed from ``pool`` (read once by the caller: a pool that changes
    between examples would make Hypothesis' generation inconsistent),
    mutated a few times."""
    data = bytearray(draw(st.sampled_from(pool)))
    for _ in range(draw(st.integers(0, 6))):
        op = draw(st.integers(0, 6))
        n = len(data)
        at = draw(st.integers(0, max(n, 1) - 1)) if n else 0
        if op == 0 and n:  # flip a byte
            data[at] = draw(st.integers(0, 255))
        elif op == 1 and n:  # delete a range
            del data[at:at + draw(st.integers(1, 16))]
        elif op == 2:  # insert random bytes
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif op == 3 and n:  # duplicate a range
            span = bytes(data[at:at + draw(st.integers(1, 64))])
            data[at:at] = span
        elif op == 4 and n:  # truncate
            del data[at:]
        else:  # swap a token in (replacing the token-sized run there)
            tok = draw(st.sampled_from(TOKENS))
            end = at
            while end < n and data[end:end + 1] not in (b" ", b"\n", b",", b"\t", b":", b"]", b"}"):
                end += 1
            data[at:end] = tok
    return bytes(data)


def _write(data: bytes, suffix: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="jointsom-fuzz-"))
    p = d / f"input{suffix}"
    p.write_bytes(data)
    return p


def _use_quats(q):
    """What a caller does next: validate (and normalise) the rotations."""
    from jointsom._validation import as_quats

    try:
        arr, _ = as_quats(q)
    except InvalidQuaternionError:
        return None
    assert np.isfinite(arr).all()
    assert np.allclose(np.linalg.norm(arr, axis=1), 1.0, atol=1e-6)
    return arr


def _cleanup(p: Path):
    for f in p.parent.iterdir():
        f.unlink()
    p.parent.rmdir()


def target_bvh(data: bytes):
    p = _write(data, ".bvh")
    try:
        with warnings.catch_warnings(), np.errstate(over="raise", invalid="raise", divide="raise"):
            warnings.simplefilter("ignore", NonUnitQuaternionWarning)
            try:
                m = js.read_bvh(p)
            except MotionFileError:
                return
            for name in m.joint_names:
                q = m.local_quaternions(name)
                assert q.shape == (len(m.frames), 4)
                try:
                    axis = m.rest_axis(name)
                    assert np.isfinite(axis).all() and abs(np.linalg.norm(axis) - 1) < 1e-12, axis
                except MotionFileError:
                    pass
                if len(q):
                    _use_quats(q)
            try:
                load_joint(p, m.joint_names[0])
            except MotionFileError:
                pass
    finally:
        _cleanup(p)


def target_deepmimic(data: bytes):
    p = _write(data, ".txt")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NonUnitQuaternionWarning)
            for joint in ("left_shoulder", "root"):
                try:
                    q = js.read_deepmimic(p, joint)
                except MotionFileError:
                    return
                assert q.shape[1] == 4 and joint in DEEPMIMIC_JOINTS
                _use_quats(q)
    finally:
        _cleanup(p)


def target_csv(data: bytes):
    p = _write(data, ".csv")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NonUnitQuaternionWarning)
            try:
                q = js.read_quaternions(p)
            except DataFileError:
                return
            assert q.ndim == 2 and q.shape[1] == 4 and q.dtype == np.float64
            _use_quats(q)
    finally:
        _cleanup(p)


def target_npy(data: bytes):
    p = _write(data, ".npy")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NonUnitQuaternionWarning)
            try:
                q = js.read_quaternions(p)
            except DataFileError:
                return
            assert q.ndim == 2 and q.shape[1] == 4
            _use_quats(q)
    finally:
        _cleanup(p)


_PROBE = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.7071067811865476, 0.7071067811865476], [1.0, 0.0, 0.0, 0.0]])


def target_model(data: bytes):
    p = _write(data, ".json")
    try:
        try:
            m = js.load_model(p)
        except ModelFileError:
            return
        if isinstance(m, js.LearnedConstraint):
            v = m.is_valid(_PROBE)
            c = m.correct(_PROBE)
            assert v.shape == (3,) and np.isfinite(c).all()
        else:
            w = m.winner(_PROBE)
            assert w.shape == (3,)
            m.correct(_PROBE)
    finally:
        _cleanup(p)


TARGETS = {
    "bvh": (target_bvh, (".bvh",)),
    "deepmimic": (target_deepmimic, (".txt",)),
    "csv": (target_csv, (".csv",)),
    "npy": (target_npy, (".npy",)),
    "model": (target_model, (".json",)),
}
