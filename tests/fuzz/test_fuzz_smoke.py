"""A short fuzzing session of every reader (JOINTSOM_FUZZ_SECONDS each,
default 3; CI runs 30). Longer sessions: ``python -m tests.fuzz.run all
--seconds 600``."""

import os

import pytest

from tests.fuzz.fuzzers import TARGETS
from tests.fuzz.run import fuzz

SECONDS = float(os.environ.get("JOINTSOM_FUZZ_SECONDS", "3"))


# NumPy's own notice for .npy headers in the Python 2 style, which random
# headers sometimes are: the file still loads (or fails with our error).
@pytest.mark.filterwarnings("ignore:Reading `.npy` or `.npz` file required additional header parsing:UserWarning")
@pytest.mark.parametrize("name", list(TARGETS))
def test_fuzz_smoke(name):
    stats = fuzz(name, SECONDS, base_seed=int(os.environ.get("JOINTSOM_FUZZ_SEED", "0")))
    assert stats["examples"] > 0
    assert not stats["failures"], stats["failures"][:3]


def test_every_found_reproducer_is_handled():
    """The saved reproducers of fixed bugs stay fixed."""
    found = os.path.join(os.path.dirname(__file__), "corpus", "found")
    if not os.path.isdir(found):
        pytest.skip("no saved reproducers")
    for f in sorted(os.listdir(found)):
        name = f.split("-")[0]
        fn, _ = TARGETS[name]
        with open(os.path.join(found, f), "rb") as fh:
            fn(fh.read())
