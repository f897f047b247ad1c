"""Killing a real process while it writes leaves the old file or the
complete new one, never a torn one.

`fit-motion` and `fit` write models through a temporary file in the same
folder that is flushed, fsynced and renamed over the target. The test polls
for that temporary file and sends SIGKILL the moment it appears (so the
kill lands mid-write), and also at random moments. `experiment` appends
rows to results.csv (a torn last line is dropped and cut off on resume)
and writes figures and reports atomically; a killed sweep resumed with
--resume ends with the same rows as an uninterrupted one.
"""

import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import jointsom as js
from jointsom.paper.experiments import RESULT_FIELDS
from jointsom.io import CsvLog

pytestmark = pytest.mark.skipif(os.name != "posix", reason="SIGKILL")


def start(*args):
    return subprocess.Popen([sys.executable, "-m", "jointsom", *map(str, args)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def children(pid):
    """Process ids whose parent is `pid` (Linux /proc; empty elsewhere)."""
    out = []
    if not os.path.isdir("/proc"):
        return out
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    # pid (comm) state ppid ...: comm may hold spaces.
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


def alive(pid):
    """Whether `pid` runs (a zombie counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def kill_when_temp_appears(proc, folder, name, timeout=600.0, extra=0.0):
    """SIGKILL `proc` as soon as `.name.*.tmp` exists in `folder` (plus
    `extra` seconds). Returns whether the temporary file was seen."""
    end = time.monotonic() + timeout
    prefix = f".{name}."
    while time.monotonic() < end and proc.poll() is None:
        if any(f.startswith(prefix) and f.endswith(".tmp") for f in os.listdir(folder)):
            if extra:
                time.sleep(extra)
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return True
        time.sleep(0.0002)
    proc.kill()
    proc.wait()
    return False


def wait_for_rows(proc, path, n, timeout=600.0):
    """Poll until `path` holds at least `n` complete data rows (lines after
    the header that end in a newline) while `proc` runs; returns how many
    it held then. The timeout only guards against a hang."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        try:
            with open(path, "rb") as f:
                lines = f.read().count(b"\n") - 1
        except FileNotFoundError:
            lines = 0
        if lines >= n:
            return lines
        time.sleep(0.001)
    proc.kill()
    proc.wait()
    raise AssertionError(f"{path} never held {n} rows while the process ran (exit code {proc.returncode})")


@pytest.fixture(scope="module")
def big_track(tmp_path_factory):
    d = tmp_path_factory.mktemp("kill")
    rng = np.random.default_rng(0)
    swing = js.sample_cone(8_000, 80, rng=rng)
    twist = np.column_stack([np.sin(rng.uniform(-0.5, 0.5, 8_000)), np.zeros((8_000, 2))])
    twist = np.column_stack([twist, np.sqrt(1 - twist[:, 0] ** 2)])
    q = js.quat.multiply(swing, twist)
    np.save(d / "track.npy", q)
    return d


def check_old_or_complete(path, old_bytes):
    data = path.read_bytes()
    if data == old_bytes:
        return "old"
    js.load_model(path)  # complete, or this raises
    return "new"


def test_killing_fit_motion_mid_write_keeps_the_old_model(big_track, tmp_path):
    out = tmp_path / "model.json"
    js.LearnedConstraint(3, 3, random_state=0, k=4).fit(js.sample_cone(30, 60, rng=1)).save(out)
    old = out.read_bytes()
    seen = 0
    outcomes = []
    for i, extra in enumerate([0.0, 0.0, 0.002, 0.01, 0.03]):
        p = start("fit-motion", big_track / "track.npy", "--axis", "1,0,0", "--margin", "1", "--rows", "6",
                  "--cols", "6", "--layers", "1", "--seed", i, "-q", "-o", out)
        seen += kill_when_temp_appears(p, tmp_path, "model.json", extra=extra)
        outcomes.append(check_old_or_complete(out, old))
    assert seen >= 3, f"the kill landed during the write only {seen} times"
    # Let one run finish: then the new model is complete and loads.
    r = subprocess.run([sys.executable, "-m", "jointsom", "fit-motion", big_track / "track.npy", "--axis", "1,0,0",
                        "--margin", "1", "--rows", "6", "--cols", "6", "--layers", "1", "-q", "-o", out])
    assert r.returncode == 0
    assert check_old_or_complete(out, old) == "new"
    assert isinstance(js.load_model(out), js.LearnedConstraint)


def test_killing_fit_at_random_moments_never_tears_the_model(big_track, tmp_path):
    out = tmp_path / "som.json"
    js.QuaternionSOM(3, 3, random_state=0).fit(js.sample_cone(30, 60, rng=1)).save(out)
    old = out.read_bytes()
    rng = random.Random(1)
    seen = 0
    for i in range(6):
        p = start("fit", big_track / "track.npy", "--rows", 12, "--cols", 12, "--max-epochs", 3, "--seed", i,
                  "-q", "-o", out)
        if i % 2:
            # The write itself: a writer that skipped the temporary file
            # would never show one (and this count would stay short).
            seen += kill_when_temp_appears(p, tmp_path, "som.json")
        else:
            time.sleep(rng.uniform(0.3, 2.0))
            p.send_signal(signal.SIGKILL)
            p.wait()
        check_old_or_complete(out, old)
    assert seen == 3, f"the model was written through a temporary file in only {seen} of 3 runs"


def test_killed_experiment_resumes_to_the_uninterrupted_rows(tmp_path):
    ref = tmp_path / "ref"
    r = subprocess.run([sys.executable, "-m", "jointsom", "experiment", "fig2c", "--quick", "--out", ref, "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    want_rows = len(CsvLog(ref / "results.csv", RESULT_FIELDS).read_rows())
    run = tmp_path / "run"
    p = start("experiment", "fig2c", "--quick", "--out", run, "-q")
    # Kill the moment the first row is on disk: the sweep has started its
    # workers and demonstrably not finished (however fast the machine).
    first = wait_for_rows(p, run / "results.csv", 1)
    workers = children(p.pid)
    assert p.poll() is None, "the sweep ended before it could be killed"
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert first < want_rows, f"the sweep had written {first} of {want_rows} rows when it was killed"
    # The pool's workers do not outlive the killed sweep (they used to wait
    # on the task queue forever).
    if os.path.isdir("/proc"):
        assert workers, "the sweep should have started pool workers by now"
        end = time.monotonic() + 60.0
        while time.monotonic() < end and any(alive(w) for w in workers):
            time.sleep(0.2)
        assert not any(alive(w) for w in workers), [w for w in workers if alive(w)]
    rows = CsvLog(run / "results.csv", RESULT_FIELDS).read_rows()  # a torn last line is dropped, not an error
    assert first <= len(rows) < want_rows
    for f in ("report.md", "report.html"):
        assert not (run / f).exists() or (run / f).read_text().endswith("\n")
    r = subprocess.run([sys.executable, "-m", "jointsom", "experiment", "fig2c", "--quick", "--out", run, "--resume", "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    key = lambda row: tuple(row[k] for k in RESULT_FIELDS if k not in ("seconds", "started"))  # noqa: E731
    got = sorted(key(x) for x in CsvLog(run / "results.csv", RESULT_FIELDS).read_rows())
    want = sorted(key(x) for x in CsvLog(ref / "results.csv", RESULT_FIELDS).read_rows())
    assert got == want
