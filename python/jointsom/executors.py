"""Where independent runs execute: a local process pool or a Dask cluster.

Both take the same picklable task function and arguments and yield results
as they complete, so a sweep runs unchanged on a laptop or on a lab's
``dask.distributed`` scheduler (``dask://HOST:PORT``; ``pip install
jointsom[dask]``).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed

from ._optional import import_optional
from .errors import InvalidParameterError

__all__ = ["LocalExecutor", "DaskExecutor", "make_executor"]


def _init_worker():
    # One run per process: keep each worker's rayon pool to one thread so
    # that N workers use N cores, not N x cores.
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    # A worker whose parent is killed (SIGKILL, no shutdown) would wait on
    # the task queue forever: every worker holds both ends of its pipe, so
    # it never sees end-of-file. Exit as soon as the parent is gone.
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_with, args=(parent.sentinel,), daemon=True, name="jointsom-parent-watch").start()


def _exit_with(sentinel):
    multiprocessing.connection.wait([sentinel])
    os._exit(1)


class LocalExecutor:
    """A pool of ``workers`` processes on this machine (default: all cores).

    Workers are started with ``spawn``: forking a process that already has
    Rust threads running is not safe.
    """

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1
        self._pool = None

    def __enter__(self):
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker
        )
        return self

    def __exit__(self, *exc):
        # On an interrupt, drop the queued runs instead of finishing them.
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool = None

    def map_unordered(self, fn, items):
        """Yield ``(item, fn(item))`` as each finishes."""
        futures = {self._pool.submit(fn, it): it for it in items}
        for f in as_completed(futures):
            yield futures[f], f.result()

    def describe(self) -> str:
        return f"local process pool, {self.workers} worker(s)"


class DaskExecutor:
    """Runs on an existing ``dask.distributed`` scheduler at ``address``
    (``tcp://HOST:PORT``). Needs the ``distributed`` package here (the
    ``dask`` extra) and ``jointsom`` installed on the workers."""

    def __init__(self, address: str):
        self.address = address
        self._client = None

    def __enter__(self):
        distributed = import_optional("distributed", extra="dask", purpose="--executor dask://HOST:PORT")
        try:
            self._client = distributed.Client(self.address, timeout="10s")
        except OSError as exc:
            raise InvalidParameterError(f"Could not reach a Dask scheduler at {self.address}: {exc}") from None
        return self

    def __exit__(self, *exc):
        self._client.close()
        self._client = None

    def map_unordered(self, fn, items):
        from distributed import as_completed as dask_as_completed

        items = list(items)
        futures = {self._client.submit(fn, it, pure=False): i for i, it in enumerate(items)}
        for f in dask_as_completed(list(futures)):
            yield items[futures[f]], f.result()

    def describe(self) -> str:
        n = len(self._client.scheduler_info().get("workers", {})) if self._client else "?"
        return f"Dask scheduler {self.address}, {n} worker(s)"


def make_executor(spec: str = "local", workers: int | None = None):
    """``"local"`` or ``"dask://HOST:PORT"`` (``tcp://`` is used to connect)."""
    if spec == "local":
        if workers is not None and workers < 1:
            raise InvalidParameterError(f"Expected --workers >= 1, got {workers}.")
        return LocalExecutor(workers)
    if spec.startswith("dask://"):
        hostport = spec[len("dask://"):]
        if not hostport or ":" not in hostport:
            raise InvalidParameterError(f"Expected --executor dask://HOST:PORT, got {spec!r}.")
        return DaskExecutor("tcp://" + hostport)
    raise InvalidParameterError(f"Expected --executor local or dask://HOST:PORT, got {spec!r}.")
