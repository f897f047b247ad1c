"""Fuzzing run: ``python -m tests.fuzz.run TARGET|all --seconds N
[--seed S]`` for a long manual run bounded by time, or ``--examples N``
for a fixed number of inputs per target (what the test suite runs, so
that what it tests does not depend on the machine's speed). Prints
examples run and failures; a failing input is saved under
tests/fuzz/corpus/found/ (fix the bug, keep the file: it becomes a
regression seed)."""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
import traceback

from hypothesis import HealthCheck, Phase, given, seed, settings

from tests.fuzz.fuzzers import CORPUS, TARGETS, mutated, seeds


def fuzz(name: str, seconds: float | None = None, base_seed: int = 0, chunk: int = 200, *,
         examples: int | None = None) -> dict:
    """Run target ``name`` on mutated seeds, in chunks of ``chunk`` inputs
    (chunk ``i`` seeded by ``base_seed`` and ``i``), until ``seconds`` have
    passed or, given ``examples`` instead, until that many inputs ran (the
    same inputs on every machine)."""
    if (seconds is None) == (examples is None):
        raise ValueError("give either seconds or examples")
    fn, suffixes = TARGETS[name]
    pool = seeds(suffixes)
    deadline = None if seconds is None else time.monotonic() + seconds
    stats = {"target": name, "examples": 0, "chunks": 0, "failures": []}
    kinds = set()
    i = 0
    while (time.monotonic() < deadline) if deadline is not None else (stats["examples"] < examples):
        seen = []
        size = chunk if examples is None else min(chunk, examples - stats["examples"])

        @settings(max_examples=size, deadline=None, database=None, phases=[Phase.generate, Phase.shrink],
                  suppress_health_check=list(HealthCheck))
        @seed(base_seed * 1_000_003 + i)
        @given(mutated(pool))
        def run(data):
            seen.append(1)
            try:
                fn(data)
            except Exception as exc:
                exc.__fuzz_input__ = data
                raise

        try:
            run()
        except Exception as exc:  # a bug: keep the (shrunk) input
            data = getattr(exc, "__fuzz_input__", None)
            stats["failures"].append("".join(traceback.format_exception_only(type(exc), exc)).strip())
            print(f"[{name}] FAILURE: {stats['failures'][-1]}", file=sys.stderr)
            traceback.print_exc()
            kind = stats["failures"][-1].splitlines()[0][:80]
            if data is not None and kind not in kinds:
                kinds.add(kind)
                save(name, suffixes[0], data)
        stats["examples"] += len(seen)
        stats["chunks"] += 1
        i += 1
        if not seen:  # nothing generated: more chunks would not run either
            break
    return stats


def save(name, suffix, data):
    found = CORPUS / "found"
    found.mkdir(exist_ok=True)
    p = found / f"{name}-{hashlib.sha1(data).hexdigest()[:12]}{suffix}"
    p.write_bytes(data)
    print(f"saved {p}", file=sys.stderr)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("target", choices=[*TARGETS, "all"])
    budget = ap.add_mutually_exclusive_group()
    budget.add_argument("--seconds", type=float, help="run each target this long (default 60)")
    budget.add_argument("--examples", type=int, help="run each target on this many inputs")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.seconds is None and a.examples is None:
        a.seconds = 60.0
    names = list(TARGETS) if a.target == "all" else [a.target]
    bad = 0
    for n in names:
        t0 = time.monotonic()
        s = fuzz(n, a.seconds, a.seed, examples=a.examples)
        print(f"{n}: {s['examples']} examples in {time.monotonic() - t0:.0f} s, {len(s['failures'])} failure(s)")
        bad += len(s["failures"])
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
