"""How many threads batch calls use.

Every batch call (winners, corrections, validity, rotation helpers)
releases the GIL and runs in parallel in Rust, by default on one thread per
core. ``set_num_threads(n)`` changes that for the whole process (0 goes back
to one per core); ``num_threads(n)`` does it for a ``with`` block. The
environment variable ``JOINTSOM_NUM_THREADS`` sets it at import. Results are
identical for any thread count: each output row depends on its input row
alone.
"""

from __future__ import annotations

import contextlib
import os

from . import _core
from ._validation import check_int
from .errors import InvalidParameterError

__all__ = ["set_num_threads", "get_num_threads", "num_threads"]


def set_num_threads(n: int) -> None:
    """Use ``n`` threads for batch calls (0: one per core)."""
    n = check_int(n, "n", 0, 4096)
    _core.set_num_threads(n)
    _set_configured(n)


def get_num_threads() -> int:
    """Threads batch calls use now."""
    return _core.get_num_threads()


@contextlib.contextmanager
def num_threads(n: int):
    """``with num_threads(1): ...`` runs the block's batch calls on ``n``
    threads, then restores the previous setting."""
    before = _configured
    set_num_threads(n)
    try:
        yield
    finally:
        set_num_threads(before)


_configured = 0


def _set_configured(n):
    global _configured
    _configured = n


def _from_environment():
    text = os.environ.get("JOINTSOM_NUM_THREADS", "").strip()
    if not text:
        return
    try:
        n = int(text)
    except ValueError:
        raise InvalidParameterError(
            f"JOINTSOM_NUM_THREADS is {text!r}; expected a whole number of threads (0 for one per core)."
        ) from None
    set_num_threads(n)


_from_environment()
