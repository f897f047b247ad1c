#!/usr/bin/env python3
"""A mutation check of the test suite: hand-chosen bugs, each applied on
its own to an isolated copy of the tree, each expected to make the tests
named for it fail.

The mutants are listed in ``tools/mutants.toml`` (see the comment at its
top and ``docs/testing.md``). For every mutant the named tests first run
on the unmutated copy and must pass; then the mutant is applied and they
must fail. A mutant whose tests still pass *survives*: the suite does not
notice that bug. The check exits non-zero when any mutant survives, when
a mutant's ``old`` snippet no longer occurs exactly once in its file (the
code moved: update the mutant), or when the unmutated tests fail.

Nothing in the working tree is changed. The copy lives in
``target/mutants/tree/main``: Python parts (``python/jointsom`` with the
compiled ``_core`` extension the virtualenv uses, ``tests/``,
``pyproject.toml``) and, for Rust mutants, the crates. pytest runs there
with ``PYTHONPATH`` pointing at the copy, and the run checks that
``jointsom`` and ``jointsom._core`` were imported from the copy. Rust
mutants run ``cargo test -p jointsom-core --release`` in the copy with
``CARGO_TARGET_DIR=target/mutants/cargo`` (kept between runs, so only the
mutated crate is rebuilt); those that name Python tests also build the
extension there (``cargo build -p jointsom-py --release``, as maturin does)
and put it into the copy's package in place of the installed one.

Usage::

    python tools/mutants.py                 # every mutant
    python tools/mutants.py --only python   # the cheap ones
    python tools/mutants.py --ci            # those tagged ci = true
    python tools/mutants.py --id ID [--id ID ...]
    python tools/mutants.py --check         # only check that every snippet still applies
    python tools/mutants.py --list
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import glob
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as a package
    try:
        import tomli as tomllib
    except ModuleNotFoundError:
        tomllib = None

REPO = Path(__file__).resolve().parents[1]
LIST = REPO / "tools" / "mutants.toml"
WORK = REPO / "target" / "mutants"
# The copy is a folder named like the repo's with the shared data beside
# it, where tests look for it (`<repo>/../shared/data`).
TREE = WORK / "tree" / "main"
CARGO_TARGET = WORK / "cargo"
LOGS = WORK / "logs"

PYTHON_PARTS = ("python/jointsom", "tests", "pyproject.toml")
RUST_PARTS = ("crates", "Cargo.toml", "Cargo.lock", "rustfmt.toml")
SKIP_NAMES = {"__pycache__", ".hypothesis", ".pytest_cache", "target"}

PYTEST_FLAGS = ("-x", "-q", "-p", "no:cacheprovider")
CARGO_TEST = ("cargo", "test", "-p", "jointsom-core", "--release")
CARGO_BUILD_EXT = ("cargo", "build", "--release", "-p", "jointsom-py")
EXT_ARTIFACT = CARGO_TARGET / "release" / "lib_core.so"

# Runs pytest in the copy, first checking that the package and its
# extension come from it (a run of the working tree's code would measure
# nothing), and again after the run.
PYTEST_IN_COPY = r"""
import os, sys
root = os.path.realpath(sys.argv[1])
def from_copy(m):
    f = os.path.realpath(m.__file__)
    if not f.startswith(root + os.sep):
        sys.stderr.write(f"mutants: {m.__name__} was imported from {f}, not from the copy under {root}\n")
        sys.exit(99)
import jointsom, jointsom._core
from_copy(jointsom); from_copy(jointsom._core)
import pytest
rc = int(pytest.main(sys.argv[2:]))
from_copy(sys.modules["jointsom"]); from_copy(sys.modules["jointsom._core"])
sys.exit(rc)
"""
WRONG_COPY = 99


class ListError(Exception):
    """A broken mutant list, or a mutant that no longer applies."""


@dataclasses.dataclass
class Mutant:
    id: str
    file: str
    edits: list[tuple[str, str]]
    bug: str
    pytest: list[str]
    cargo: list[str]
    cpu: list[str]
    ci: bool

    @property
    def kind(self) -> str:
        return "rust" if self.file.endswith(".rs") else "python"


@dataclasses.dataclass
class Outcome:
    status: str  # killed | survived | skipped | error
    detail: str = ""
    seconds: float = 0.0

    def label(self) -> str:
        return f"{self.status} ({self.detail})" if self.detail else self.status


# -- the list -----------------------------------------------------------------------------

FIELDS = {"id", "file", "old", "new", "edits", "bug", "pytest", "cargo", "cpu", "ci"}


def load_mutants(path: Path = LIST) -> list[Mutant]:
    if tomllib is None:
        raise ListError("reading the mutant list needs Python 3.11 or later (tomllib), or the tomli package.")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ListError(f"{path}: not valid TOML ({exc}).") from None
    out, seen = [], set()
    for i, m in enumerate(doc.get("mutant", []), start=1):
        where = f"{path.name}, mutant {i} ({m.get('id', 'no id')})"
        if unknown := set(m) - FIELDS:
            raise ListError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; expected {', '.join(sorted(FIELDS))}.")
        for key in ("id", "file", "bug"):
            if not isinstance(m.get(key), str) or not m[key].strip():
                raise ListError(f"{where}: `{key}` must be a non-empty string.")
        if m["id"] in seen:
            raise ListError(f"{where}: the id {m['id']!r} is used twice.")
        seen.add(m["id"])
        if ("old" in m) == ("edits" in m) or ("old" in m) != ("new" in m):
            raise ListError(f"{where}: give either `old` and `new`, or a list of [[mutant.edits]] with `old` and `new`.")
        raw = [{"old": m["old"], "new": m["new"]}] if "old" in m else m["edits"]
        edits = []
        for e in raw:
            if not (isinstance(e, dict) and isinstance(e.get("old"), str) and isinstance(e.get("new"), str)) or set(e) != {"old", "new"}:
                raise ListError(f"{where}: each edit needs exactly the strings `old` and `new`.")
            if not e["old"] or e["old"] == e["new"]:
                raise ListError(f"{where}: an edit's `old` must be non-empty and differ from `new`.")
            edits.append((e["old"], e["new"]))
        lists = {}
        for key in ("pytest", "cargo", "cpu"):
            v = m.get(key, [])
            if not (isinstance(v, list) and all(isinstance(s, str) and s for s in v)):
                raise ListError(f"{where}: `{key}` must be a list of strings.")
            lists[key] = v
        if not isinstance(m.get("ci", False), bool):
            raise ListError(f"{where}: `ci` must be true or false.")
        mutant = Mutant(m["id"], m["file"], edits, m["bug"], lists["pytest"], lists["cargo"], lists["cpu"], m.get("ci", False))
        if mutant.kind == "python" and (mutant.cargo or not mutant.pytest):
            raise ListError(f"{where}: a Python mutant names pytest tests (and no cargo tests).")
        if mutant.kind == "rust" and not (mutant.cargo or mutant.pytest):
            raise ListError(f"{where}: a Rust mutant names cargo tests, pytest tests or both.")
        if mutant.cargo and not any(a in ("--lib", "--test", "--tests") for a in mutant.cargo):
            raise ListError(f"{where}: `cargo` must select its test targets (--lib, --test NAME); "
                            "without them cargo also builds and runs every doctest.")
        if mutant.ci and mutant.kind == "rust":
            raise ListError(f"{where}: only Python mutants are cheap enough for ci = true (a Rust rebuild takes about a minute).")
        out.append(mutant)
    if not out:
        raise ListError(f"{path}: no [[mutant]] entries.")
    return out


def apply_edits(m: Mutant, text: str) -> str:
    """``text`` with the mutant's edits; each ``old`` must occur exactly once."""
    for k, (old, new) in enumerate(m.edits, start=1):
        count = text.count(old)
        if count != 1:
            which = f"edit {k}'s `old`" if len(m.edits) > 1 else "`old`"
            raise ListError(
                f"mutant {m.id}: {which} occurs {count} times in {m.file}; expected exactly once. "
                f"The code has changed: update the snippet in the mutant list.\n  old: {old!r}"
            )
        text = text.replace(old, new)
    return text


# -- the copy ---------------------------------------------------------------------------------


def _skipped(name: str) -> bool:
    return name in SKIP_NAMES or name.endswith(".pyc")


def _sync_file(src: Path, dst: Path) -> None:
    # Rewritten only when the bytes differ: the fresh mtime then tells cargo
    # (and Python) exactly which files changed since the last run.
    data = src.read_bytes()
    if dst.is_file() and not dst.is_symlink() and dst.read_bytes() == data:
        return
    if dst.is_dir() and not dst.is_symlink():
        shutil.rmtree(dst)
    elif dst.exists() or dst.is_symlink():
        dst.unlink()
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(data)
    shutil.copymode(src, dst)


def sync(src: Path, dst: Path) -> None:
    """Make ``dst`` a copy of ``src`` (a file or a folder, caches left out)."""
    if src.is_file():
        _sync_file(src, dst)
        return
    wanted = set()
    for dirpath, dirnames, filenames in os.walk(src):
        dirnames[:] = [d for d in dirnames if not _skipped(d)]
        rel = Path(dirpath).relative_to(src)
        wanted.add(rel)
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for f in filenames:
            if not _skipped(f):
                _sync_file(Path(dirpath) / f, dst / rel / f)
                wanted.add(rel / f)
    for dirpath, dirnames, filenames in os.walk(dst, topdown=False):
        rel = Path(dirpath).relative_to(dst)
        if any(_skipped(part) for part in rel.parts):
            continue
        for f in filenames:
            if not _skipped(f) and rel / f not in wanted:
                (dst / rel / f).unlink()
        for d in dirnames:
            p = dst / rel / d
            if not _skipped(d) and rel / d not in wanted:
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()


def installed_extension() -> Path:
    """The compiled ``jointsom._core`` the virtualenv imports."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-c", "import jointsom._core as c; print(c.__file__)"], cwd="/", env=env,
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise ListError(f"cannot import jointsom._core with {sys.executable} (build it first: make build):\n{r.stderr}")
    return Path(r.stdout.strip()).resolve()


def make_copy(rust: bool) -> Path:
    """Sync the copy with the working tree; returns the copy's extension path."""
    for part in PYTHON_PARTS + (RUST_PARTS if rust else ()):
        sync(REPO / part, TREE / part)
    # Stale bytecode of a mutant (same size, same second) must never be
    # reused: the runs write none, and none is kept.
    for cache in [*(TREE / "python").rglob("__pycache__"), *(TREE / "tests").rglob("__pycache__")]:
        shutil.rmtree(cache)
    shutil.rmtree(TREE / ".hypothesis", ignore_errors=True)
    shared = REPO.parent / "shared"
    link = TREE.parent / "shared"
    if link.is_symlink() and not link.exists():
        link.unlink()
    if shared.is_dir() and not link.exists():
        link.symlink_to(shared)
    so = installed_extension()
    package = REPO / "python" / "jointsom"
    if so.parent == package.resolve():
        return TREE / "python" / "jointsom" / so.name
    # Installed elsewhere (a non-editable install): bring it into the copy.
    target = TREE / "python" / "jointsom" / so.name
    _sync_file(so, target)
    return target


# -- running ------------------------------------------------------------------------------


def cpu_flags() -> set[str] | None:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    m = re.search(r"^flags\s*:\s*(.*)$", text, re.M)
    return set(m.group(1).split()) if m else None


def run_logged(cmd, log: Path, *, env, timeout=None) -> tuple[int | None, float]:
    """Run ``cmd`` in the copy, output appended to ``log``; ``None`` on timeout
    (the whole process group it started is killed)."""
    t0 = time.monotonic()
    with open(log, "ab") as f:
        shown = ["<check that jointsom comes from the copy, then pytest>" if a == PYTEST_IN_COPY else str(a) for a in cmd]
        f.write(f"\n$ {' '.join(shown)}\n".encode())
        f.flush()
        p = subprocess.Popen(list(map(str, cmd)), cwd=TREE, env=env, stdout=f, stderr=subprocess.STDOUT,
                             start_new_session=True)
        try:
            rc = p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            rc = None
        except BaseException:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            raise
        if rc is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            f.write(f"\n[mutants: killed after {timeout:.0f} s]\n".encode())
    return rc, time.monotonic() - t0


def python_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSTARTUP")}
    env["PYTHONPATH"] = str(TREE / "python")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


# The mutants' builds: the release profile with incremental compilation, 16
# codegen units and no LTO (about half the rebuild time of `make
# test-rust`'s; the same results, since Rust neither fuses nor reorders
# floating-point operations at any optimisation setting). Settings in the
# environment take precedence.
FAST_RELEASE = {
    "CARGO_PROFILE_RELEASE_INCREMENTAL": "true",
    "CARGO_PROFILE_RELEASE_CODEGEN_UNITS": "16",
    "CARGO_PROFILE_RELEASE_LTO": "false",
}


def cargo_env() -> dict:
    env = {**FAST_RELEASE, **os.environ}
    env["CARGO_TARGET_DIR"] = str(CARGO_TARGET)
    env["PYO3_PYTHON"] = sys.executable
    env["CARGO_TERM_COLOR"] = "never"
    return env


def pytest_cmd(selection) -> list:
    return [sys.executable, "-c", PYTEST_IN_COPY, TREE / "python", *PYTEST_FLAGS, *selection]


def resolve_tests(entries) -> tuple[list[str], list[str]]:
    """(pytest arguments that exist in the copy, entries that do not)."""
    found, missing = [], []
    for e in entries:
        path, sep, node = e.partition("::")
        matches = sorted(glob.glob(path, root_dir=TREE))
        if not matches:
            missing.append(e)
        elif sep:
            found += [f"{p}::{node}" for p in matches]
        else:
            found += matches
    return found, missing


def cargo_passed(log_text: str) -> int:
    return sum(int(n) for n in re.findall(r"test result: \w+\. (\d+) passed", log_text))


class Runner:
    def __init__(self, timeout_factor: float, min_timeout: float):
        self.timeout_factor = timeout_factor
        self.min_timeout = min_timeout
        self.baselines: dict[tuple, tuple[bool, float, Path]] = {}
        LOGS.mkdir(parents=True, exist_ok=True)

    def log(self, name: str) -> Path:
        p = LOGS / f"{name}.log"
        p.unlink(missing_ok=True)
        return p

    def timeout(self, key) -> float:
        return max(self.min_timeout, self.timeout_factor * self.baselines[key][1])

    def baseline(self, key: tuple, cmd, label: str, *, env, cargo: bool = False) -> bool:
        if key in self.baselines:
            return self.baselines[key][0]
        log = self.log("baseline-" + re.sub(r"[^A-Za-z0-9_.-]+", "_", label)[:120])
        rc, secs = run_logged(cmd, log, env=env)
        if rc == WRONG_COPY:
            raise ListError(f"the tests did not import jointsom from the copy; see {log}")
        ok = rc == 0 and (not cargo or cargo_passed(log.read_text(errors="replace")) > 0)
        status = "passed" if ok else ("ran no tests" if rc == 0 else f"FAILED (exit {rc}), see {log.relative_to(REPO)}")
        print(f"  baseline  {label:<78} {status}  {secs:6.1f} s", flush=True)
        self.baselines[key] = (ok, secs, log)
        return ok


def only_skipped(log: str) -> bool:
    """Whether pytest's summary line in ``log`` reports skipped tests and
    none that ran."""
    lines = [ln for ln in log.splitlines() if re.search(r"\b\d+ (passed|skipped|failed|xfailed|xpassed|errors?)\b.* in ", ln)]
    return bool(lines) and "skipped" in lines[-1] and not re.search(r"\b\d+ (passed|failed|xfailed|xpassed)\b", lines[-1])


def kill_status(rc: int | None, tool: str) -> str | None:
    """'killed', 'killed (timeout)', None (survived) or 'error: ...'."""
    if rc is None:
        return "killed (timeout)"
    if rc == 0:
        return None
    if rc == WRONG_COPY:
        raise ListError("the tests did not import jointsom from the copy")
    if tool == "pytest" and rc in (3, 4, 5):
        return f"error: pytest exit {rc}"
    return "killed"


# -- the check --------------------------------------------------------------------------


class Check:
    def __init__(self, mutants: list[Mutant], args):
        self.mutants = mutants
        self.runner = Runner(args.timeout_factor, args.min_timeout)
        self.results: dict[str, Outcome] = {}
        self.pristine: dict[str, str] = {}
        self.flags = cpu_flags()

    def report(self, m: Mutant, outcome: Outcome) -> None:
        self.results[m.id] = outcome
        print(f"{m.id:<46} {outcome.label():<44} {outcome.seconds:6.1f} s", flush=True)

    def write(self, m: Mutant, text: str) -> None:
        (TREE / m.file).write_text(text, encoding="utf-8")

    @contextlib.contextmanager
    def mutated(self, m: Mutant):
        self.write(m, apply_edits(m, self.pristine[m.file]))
        try:
            yield
        finally:
            self.write(m, self.pristine[m.file])

    def missing_cpu(self, m: Mutant) -> list[str]:
        if not m.cpu:
            return []
        return list(m.cpu) if self.flags is None else [f for f in m.cpu if f not in self.flags]

    def run(self) -> int:
        rust = any(m.kind == "rust" for m in self.mutants)
        self.so = make_copy(rust)
        for m in self.mutants:
            self.pristine.setdefault(m.file, (TREE / m.file).read_text(encoding="utf-8"))
            apply_edits(m, self.pristine[m.file])  # a stale snippet stops the run before anything runs
        todo = []
        for m in self.mutants:
            if lacking := self.missing_cpu(m):
                note = "CPU feature unknown" if self.flags is None else "this CPU lacks"
                self.report(m, Outcome("skipped", f"{note} {', '.join(lacking)}"))
            else:
                todo.append(m)
        py = [m for m in todo if m.kind == "python"]
        rs = [m for m in todo if m.kind == "rust"]
        if py:
            print(f"Python mutants ({len(py)}), in {TREE.relative_to(REPO)} with the installed extension", flush=True)
            for m in py:
                self.report(m, self.python_mutant(m))
        if rs:
            print(f"Rust mutants ({len(rs)}), in {TREE.relative_to(REPO)} with CARGO_TARGET_DIR={CARGO_TARGET.relative_to(REPO)}",
                  flush=True)
            try:
                self.rust_mutants(rs)
            finally:
                if self.so_installed is not None:
                    self.so.write_bytes(self.so_installed)
        return self.summary()

    # Python mutants ---------------------------------------------------------------------

    def pytest_outcome(self, m: Mutant, t0: float, built: bool = False) -> Outcome:
        """Run ``m``'s pytest selection unmutated (once per selection), then
        with the mutant in place (a Python mutant is applied here; a Rust
        one is already in the copy's extension when ``built``)."""
        found, missing = resolve_tests(m.pytest)
        note = f"no tests yet: {', '.join(missing)}" if missing else ""
        if not found:
            return Outcome("survived", note, time.monotonic() - t0)
        key = ("pytest", built, tuple(found))
        label = " ".join(found) + (" [built extension]" if built else "")
        env = python_env()
        if built:
            self.so.write_bytes(self.so_built)
        if not self.runner.baseline(key, pytest_cmd(found), label, env=env):
            return Outcome("error", "its tests fail unmutated", time.monotonic() - t0)
        if only_skipped(self.runner.baselines[key][2].read_text(errors="replace")):
            # (Tests of the shared motion data, in a clone without it.)
            return Outcome("skipped", "its tests skip without the shared data", time.monotonic() - t0)
        log = self.runner.log(m.id + ("-pytest" if built else ""))
        if built:
            self.so.write_bytes(self.so_mutated)
        with contextlib.nullcontext() if built else self.mutated(m):
            rc, _ = run_logged(pytest_cmd(found), log, env=env, timeout=self.runner.timeout(key))
        return self.outcome(kill_status(rc, "pytest"), log, note, t0)

    @staticmethod
    def outcome(status: str | None, log: Path, note: str, t0: float) -> Outcome:
        secs = time.monotonic() - t0
        if status is None:
            return Outcome("survived", note, secs)
        if status.startswith("error"):
            return Outcome("error", f"{status[len('error: '):]}, see {log.relative_to(REPO)}", secs)
        return Outcome("killed", "timeout" if "timeout" in status else "", secs)

    def python_mutant(self, m: Mutant) -> Outcome:
        return self.pytest_outcome(m, time.monotonic())

    # Rust mutants -----------------------------------------------------------------------

    so_installed: bytes | None = None
    so_built: bytes = b""
    so_mutated: bytes = b""

    def build_extension(self, log: Path) -> bytes | None:
        """The extension built from the copy's crates as they are now."""
        rc, _ = run_logged(CARGO_BUILD_EXT, log, env=cargo_env())
        return EXT_ARTIFACT.read_bytes() if rc == 0 else None

    def step(self, what: str, ok: bool, log: Path, t0: float) -> None:
        status = "done" if ok else f"FAILED, see {log.relative_to(REPO)}"
        print(f"  build     {what:<78} {status}  {time.monotonic() - t0:6.1f} s", flush=True)

    def rust_mutants(self, rs: list[Mutant]) -> None:
        env = cargo_env()
        targets = [a for t in sorted({t for m in rs for t in cargo_targets(m.cargo)}) for a in t]
        if targets:
            log, t0 = self.runner.log("build-unmutated"), time.monotonic()
            rc, _ = run_logged([*CARGO_TEST, "--no-run", *targets], log, env=env)
            self.step("cargo test --no-run " + " ".join(targets), rc == 0, log, t0)
            if rc != 0:
                for m in rs:
                    self.report(m, Outcome("error", "the unmutated crates do not build"))
                return
        if any(resolve_tests(m.pytest)[0] for m in rs):
            self.so_installed = self.so.read_bytes()
            log, t0 = self.runner.log("build-extension-unmutated"), time.monotonic()
            built = self.build_extension(log)
            self.step("cargo build -p jointsom-py --release (unmutated)", built is not None, log, t0)
            if built is None:
                for m in rs:
                    self.report(m, Outcome("error", "the unmutated extension does not build"))
                return
            self.so_built = built
        # Every baseline before the first mutant: restoring a mutated file
        # gives it a new mtime, and cargo would rebuild for each.
        cargo_ok = {}
        for m in rs:
            if m.cargo:
                key = ("cargo", tuple(m.cargo))
                cargo_ok[m.id] = self.runner.baseline(key, [*CARGO_TEST, *m.cargo], "cargo test " + " ".join(m.cargo),
                                                      env=env, cargo=True)
        for m in rs:
            if not cargo_ok.get(m.id, True):
                self.report(m, Outcome("error", "its cargo tests fail unmutated"))
            else:
                self.report(m, self.rust_mutant(m))

    def rust_mutant(self, m: Mutant) -> Outcome:
        """Killed by the cargo tests, or else by the Python tests on an
        extension built with the mutant."""
        t0 = time.monotonic()
        env = cargo_env()
        with self.mutated(m):
            if m.cargo:
                log = self.runner.log(m.id)
                rc, _ = run_logged([*CARGO_TEST, "--no-run", *m.cargo], log, env=env)
                if rc != 0:
                    return Outcome("error", f"does not compile, see {log.relative_to(REPO)}", time.monotonic() - t0)
                rc, _ = run_logged([*CARGO_TEST, *m.cargo], log, env=env, timeout=self.runner.timeout(("cargo", tuple(m.cargo))))
                status = kill_status(rc, "cargo")
                if status is not None or not m.pytest:
                    return self.outcome(status, log, "", t0)
            found, missing = resolve_tests(m.pytest)
            if not found:
                return Outcome("survived", f"no tests yet: {', '.join(missing)}", time.monotonic() - t0)
            log = self.runner.log(m.id + "-extension")
            mutated = self.build_extension(log)
            if mutated is None:
                return Outcome("error", f"the extension does not build, see {log.relative_to(REPO)}", time.monotonic() - t0)
            self.so_mutated = mutated
        # The crates are restored; the copy's extension is the mutant's for
        # this run (and the unmutated one for the baseline before it).
        try:
            return self.pytest_outcome(m, t0, built=True)
        finally:
            self.so.write_bytes(self.so_built)

    # summary ---------------------------------------------------------------------------

    def summary(self) -> int:
        ran = {i: o for i, o in self.results.items() if o.status != "skipped"}
        killed = [i for i, o in ran.items() if o.status == "killed"]
        survived = [i for i, o in ran.items() if o.status == "survived"]
        errors = [i for i, o in ran.items() if o.status == "error"]
        skipped = [i for i, o in self.results.items() if o.status == "skipped"]
        line = f"mutants: {len(killed)} of {len(ran)} killed"
        if survived:
            line += f"; survived: {', '.join(survived)}"
        if errors:
            line += f"; errors: {', '.join(errors)}"
        if skipped:
            line += "; skipped: " + ", ".join(f"{i} ({self.results[i].detail})" for i in skipped)
        print(line, flush=True)
        return 0 if len(killed) == len(ran) else 1


def cargo_targets(args: list[str]) -> list[tuple[str, ...]]:
    """The test-target selectors (``--lib``, ``--tests``, ``--test NAME``) in cargo arguments."""
    out, i = [], 0
    while i < len(args):
        if args[i] in ("--lib", "--tests"):
            out.append((args[i],))
        elif args[i] == "--test" and i + 1 < len(args):
            out.append((args[i], args[i + 1]))
            i += 1
        i += 1
    return out


# -- command line ---------------------------------------------------------------------------


def select(mutants: list[Mutant], args) -> list[Mutant]:
    if args.id:
        known = {m.id for m in mutants}
        if unknown := [i for i in args.id if i not in known]:
            raise ListError(f"no mutant with id {', '.join(unknown)}; see --list.")
        mutants = [m for m in mutants if m.id in args.id]
    if args.only:
        mutants = [m for m in mutants if m.kind == args.only]
    if args.ci:
        mutants = [m for m in mutants if m.ci]
    return mutants


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Apply each listed mutant to a copy of the tree and expect its tests to fail.")
    p.add_argument("--only", choices=("python", "rust"), help="only the mutants of Python or of Rust files")
    p.add_argument("--id", action="append", metavar="ID", help="only this mutant (repeatable)")
    p.add_argument("--ci", action="store_true", help="only the mutants tagged ci = true (cheap: Python, no rebuild)")
    p.add_argument("--file", type=Path, default=LIST, help=f"the mutant list (default {LIST.relative_to(REPO)})")
    p.add_argument("--check", action="store_true", help="check the list and that every snippet applies; run nothing")
    p.add_argument("--list", action="store_true", help="print the selected mutants and their tests")
    p.add_argument("--timeout-factor", type=float, default=10.0,
                   help="a mutant's tests are stopped (counted killed, by timeout) after this many times the "
                        "unmutated run's duration (default 10) ...")
    p.add_argument("--min-timeout", type=float, default=120.0, help="... and at least this many seconds (default 120)")
    args = p.parse_args(argv)
    try:
        mutants = select(load_mutants(args.file), args)
        if not mutants:
            print("mutants: none selected", file=sys.stderr)
            return 2
        if args.list:
            for m in mutants:
                tests = [*(["cargo test " + " ".join(m.cargo)] if m.cargo else []), *m.pytest]
                print(f"{m.id} [{m.kind}{', ci' if m.ci else ''}{', needs ' + ','.join(m.cpu) if m.cpu else ''}]\n"
                      f"    {m.file}: {m.bug}\n    tests: {'; '.join(tests)}")
            return 0
        if args.check:
            for m in mutants:
                apply_edits(m, (REPO / m.file).read_text(encoding="utf-8"))
            print(f"mutants: all {len(mutants)} snippets apply")
            return 0
        WORK.mkdir(parents=True, exist_ok=True)
        with open(WORK / ".lock", "w") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                print("mutants: another run holds target/mutants/.lock; waiting for it", flush=True)
                fcntl.flock(lock, fcntl.LOCK_EX)
            n_py = sum(m.kind == "python" for m in mutants)
            print(f"mutants: {len(mutants)} selected ({n_py} Python, {len(mutants) - n_py} Rust)", flush=True)
            return Check(mutants, args).run()
    except ListError as exc:
        print(f"mutants: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
