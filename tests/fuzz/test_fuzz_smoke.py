"""A short fuzzing run of every reader, and the saved reproducers.

Each target runs on a fixed number of mutated inputs,
``JOINTSOM_FUZZ_EXAMPLES`` (default 800, a few seconds per target; CI runs
more), from ``JOINTSOM_FUZZ_SEED`` (default 0): the same inputs on every
machine, however fast. Long runs bounded by time: ``python -m
tests.fuzz.run all --seconds 600``."""

import os
import re
import warnings

import numpy as np
import pytest

import jointsom as js
from jointsom.errors import DataFileError
from jointsom.motion import MotionFileError
from tests.fuzz.fuzzers import CORPUS, TARGETS
from tests.fuzz.run import fuzz

EXAMPLES = int(os.environ.get("JOINTSOM_FUZZ_EXAMPLES", "800"))
FOUND = CORPUS / "found"


# NumPy's own notice for .npy headers in the Python 2 style, which random
# headers sometimes are: the file still loads (or fails with our error).
@pytest.mark.filterwarnings("ignore:Reading `.npy` or `.npz` file required additional header parsing:UserWarning")
@pytest.mark.parametrize("name", list(TARGETS))
def test_fuzz_smoke(name):
    stats = fuzz(name, examples=EXAMPLES, base_seed=int(os.environ.get("JOINTSOM_FUZZ_SEED", "0")))
    assert stats["examples"] == EXAMPLES
    assert not stats["failures"], stats["failures"][:3]


def _bvh(p):
    return js.read_bvh(p)


def _deepmimic(p):
    return js.read_deepmimic(p, "left_shoulder")


def _huge_offset_normalises(p):
    # The end site's offset (1e200, 1e300, -1e308) overflowed when squared;
    # its direction is the rest axis of LeftArm, found without overflow.
    m = js.read_bvh(p)
    v = np.array([1e200, 1e300, -1e308])
    want = (v / 1e308) / np.linalg.norm(v / 1e308)
    np.testing.assert_allclose(m.rest_axis("LeftArm"), want, rtol=1e-15, atol=1e-300)
    q = m.local_quaternions("LeftArm")
    assert q.shape == (3, 4) and np.isfinite(q).all()


#: Per saved reproducer: the reader a user would call, and the documented
#: error with a phrase naming the problem (or, for a file that must now
#: read, a check of what it reads).
REPRODUCERS = {
    "bvh-not-utf8.bvh": (_bvh, MotionFileError, r"line 1: byte 0x80 is not UTF-8 text"),
    "bvh-offset-nan.bvh": (_bvh, MotionFileError, r"line 12: OFFSET holds a non-finite value \(0\.0 nan 0\.0\)"),
    "bvh-offset-huge.bvh": (_huge_offset_normalises, None, None),
    "csv-not-utf8.csv": (js.read_quaternions, DataFileError,
                         r"line 1: byte 0x80 is not UTF-8 text.*qx,qy,qz,qw header"),
    "deepmimic-not-utf8.txt": (_deepmimic, MotionFileError, r"line 1: byte 0x80 is not UTF-8 text"),
    "npy-garbled-header.npy": (js.read_quaternions, DataFileError, r"not a readable \.npy array"),
}


def test_every_found_reproducer_has_an_expectation():
    assert sorted(p.name for p in FOUND.iterdir()) == sorted(REPRODUCERS)


@pytest.mark.parametrize("name", sorted(REPRODUCERS))
def test_every_found_reproducer_is_handled(name):
    """The saved reproducers of fixed bugs stay fixed: each gives its
    documented error, naming the file and the problem, and passes its
    fuzz target."""
    path = FOUND / name
    read, error, phrase = REPRODUCERS[name]
    if error is None:
        read(path)
    else:
        with pytest.raises(error) as info:
            read(path)
        assert type(info.value) is error
        assert str(path) in str(info.value)
        assert re.search(phrase, str(info.value)), str(info.value)
    target, _ = TARGETS[name.split("-")[0]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing beyond what the target handles
        target(path.read_bytes())
