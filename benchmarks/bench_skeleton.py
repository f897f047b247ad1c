"""Whole rigs: how long ``fit-skeleton``, ``report`` and ``clean`` take on
the shared Character Creator takes, how large the model file is, what
thinning costs, and whether cleaning makes the motion jump.

- fit: the five takes (about 4,250 frames, 100 joints; target at most
  30 s on 2 cores) and the same takes four times over (about 17,000
  frames; target at most 2 minutes), with the model file's size;
- long takes: ``report`` and ``clean`` (read, check, correct, write) of
  one take of about 72,000 frames (the five takes' frames repeated), as
  whole commands;
- thinning: the default ``min_spacing`` (0.5 degrees) against 0.01 degrees:
  model size, fit time, and how often the two models agree on held-out
  frames and on uniform random rotations;
- pops: each take cleaned by a model fitted on the other four; per joint
  that changed, the largest and 99th-percentile rotation speed (degrees per
  second) before and after cleaning, without blending and with the default
  blend.

Run by ``make bench`` (needs ``--data``); writes
benchmarks/results/skeleton.md for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from jointsom.skeleton import DEFAULT_BLEND, SkeletonConstraint, read_take, rotation_speed

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def cli(*args) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "jointsom", *map(str, args)], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def long_take(takes, frames, path):
    """One BVH of about ``frames`` frames: the takes' rows repeated."""
    text = Path(takes[0]).read_text()
    head = text[: text.index("MOTION")]
    rows = []
    for t in takes:
        lines = Path(t).read_text().splitlines()
        i = next(k for k, line in enumerate(lines) if line.startswith("Frame Time:"))
        rows.extend(line for line in lines[i + 1:] if line.strip())
    reps = -(-frames // len(rows))
    body = rows * reps
    ft = next(line for line in text.splitlines() if line.startswith("Frame Time:"))
    path.write_text(head + f"MOTION\nFrames: {len(body)}\n{ft}\n" + "\n".join(body) + "\n")
    return len(body)


def machine() -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "?")
    avx512 = "avx512f" in open("/proc/cpuinfo").read()
    return f"{cpu}, {os.cpu_count()} cores, AVX-512 {'yes' if avx512 else 'no'}, Python {platform.python_version()}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="the shared data folder (holds mocap/iclone-cmu)")
    ap.add_argument("--out", type=Path, default=RESULTS / "skeleton.md")
    ap.add_argument("--long-frames", type=int, default=72_000)
    args = ap.parse_args(argv)
    takes = sorted((args.data / "mocap" / "iclone-cmu").glob("*.bvh"))
    if not takes:
        sys.exit(f"no takes in {args.data / 'mocap' / 'iclone-cmu'}")
    out = [f"# Whole rigs: fit-skeleton, report, clean\n\nMachine: {machine()}. Shared Character Creator takes "
           f"({len(takes)} files).\n"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        frames = sum(read_take(t).n_frames for t in takes)
        # -- fit ---------------------------------------------------------------------------
        t1 = cli("fit-skeleton", *takes, "-o", tmp / "sk.json", "-q")
        t4 = cli("fit-skeleton", *(takes * 4), "-o", tmp / "sk4.json", "-q")
        s1, s4 = (tmp / "sk.json").stat().st_size, (tmp / "sk4.json").stat().st_size
        out.append("### fit-skeleton (local pool, all cores)\n\n| takes | frames | seconds | target | model file |\n"
                   "| --- | ---: | ---: | ---: | ---: |\n"
                   f"| the {len(takes)} takes | {frames:,} | {t1:.1f} | 30 | {s1 / 1e6:.2f} MB |\n"
                   f"| the takes four times | {4 * frames:,} | {t4:.1f} | 120 | {s4 / 1e6:.2f} MB |\n")
        # -- long takes ----------------------------------------------------------------------
        n_long = long_take(takes, args.long_frames, tmp / "long.bvh")
        size = (tmp / "long.bvh").stat().st_size
        tr = cli("report", tmp / "sk.json", tmp / "long.bvh", "--json")
        tc = cli("clean", tmp / "sk.json", tmp / "long.bvh", "-o", tmp / "long-clean.bvh")
        out.append(f"### Long takes\n\nOne take of {n_long:,} frames ({size / 1e6:.0f} MB of BVH text), 100 joints; "
                   "whole commands, parse included.\n\n| command | seconds |\n| --- | ---: |\n"
                   f"| `jointsom report sk.json long.bvh --json` | {tr:.1f} |\n"
                   f"| `jointsom clean sk.json long.bvh -o out.bvh` | {tc:.1f} |\n")
        # -- thinning ---------------------------------------------------------------------------
        rows = []
        fits = {}
        for spacing in (0.5, 0.01):
            t = time.perf_counter()
            fits[spacing] = SkeletonConstraint(min_spacing=spacing, progress=False).fit(takes[:3])
            secs = time.perf_counter() - t
            fits[spacing].save(tmp / f"thin{spacing}.json")
            rows.append((spacing, secs, (tmp / f"thin{spacing}.json").stat().st_size,
                         sum(len(m.samples_) for m in fits[spacing].limits_.values() if m is not None)))
        held = [read_take(t) for t in takes[3:]]
        rng = np.random.default_rng(5)
        rand = rng.standard_normal((20_000, 4))
        rand /= np.linalg.norm(rand, axis=1, keepdims=True)
        agree_held, agree_rand, n_joints, names = [], [], 0, []
        a, b = fits[0.5], fits[0.01]
        for name in a.joint_names_:
            if a.limits_[name] is None or a.status_[name] != "learned":
                continue
            n_joints += 1
            names.append(name)
            q = np.concatenate([a.rotations(t, name) for t in held])
            agree_held.append(np.mean(a.is_valid(name, q) == b.is_valid(name, q)))
            agree_rand.append(np.mean(a.is_valid(name, rand) == b.is_valid(name, rand)))
        out.append("### Thinning (fit on 3 takes, checked on the other 2)\n\n| min_spacing | fit s (one process) | "
                   "file | samples |\n| ---: | ---: | ---: | ---: |\n"
                   + "".join(f"| {s} deg | {secs:.1f} | {sz / 1e6:.2f} MB | {n:,} |\n" for s, secs, sz, n in rows)
                   + f"\nAgreement of `is_valid` between the two, over the {n_joints} learned joints: held-out frames "
                   f"median {100 * np.median(agree_held):.2f}% (lowest {100 * np.min(agree_held):.2f}%, "
                   f"{names[int(np.argmin(agree_held))]}), uniform random rotations median "
                   f"{100 * np.median(agree_rand):.2f}% (lowest {100 * np.min(agree_rand):.2f}%, "
                   f"{names[int(np.argmin(agree_rand))]}). Both models calibrate their own margins, so the "
                   "agreement includes the margins' difference.\n")
        # -- pops --------------------------------------------------------------------------------
        lines = []
        blends = (0.0, 0.05, DEFAULT_BLEND, 0.2)
        worst = {b: [] for b in blends}
        p99 = {b: [] for b in blends}
        for i, held_out in enumerate(takes):
            model = SkeletonConstraint(progress=False).fit([t for t in takes if t != held_out])
            take = read_take(held_out)
            for blend in blends:
                cleaned, rep = model.clean(take, blend=blend)
                for name, j in rep["joints"].items():
                    if not j["changed_runs"]:
                        continue
                    before = rotation_speed(model.rotations(take, name), take.frame_time)
                    after = rotation_speed(model.rotations(cleaned, name), take.frame_time)
                    row = (held_out.name, name, blend, before.max(), np.percentile(before, 99), after.max(),
                           np.percentile(after, 99))
                    worst[blend].append(after.max() / max(before.max(), 1e-9))
                    p99[blend].append(np.percentile(after, 99) / max(np.percentile(before, 99), 1e-9))
                    if blend == DEFAULT_BLEND:
                        lines.append(row)
        lines.sort(key=lambda r: -(r[5] / max(r[3], 1e-9)))
        out.append("### Pops: rotation speed before and after cleaning\n\nEach take cleaned by a model fitted on the "
                   "other four. Per corrected joint, the largest and the 99th-percentile rotation speed after "
                   "cleaning over the same before; over the corrected joints:\n\n| blend | joints | max ratio, median "
                   "| max ratio, worst | p99 ratio, median | p99 ratio, worst |\n| ---: | ---: | ---: | ---: | ---: | ---: |\n"
                   + "".join(f"| {b} s{' (default)' if b == DEFAULT_BLEND else ''} | {len(worst[b])} | "
                             f"{np.median(worst[b]):.2f} | {np.max(worst[b]):.2f} | {np.median(p99[b]):.2f} | "
                             f"{np.max(p99[b]):.2f} |\n" for b in blends)
                   + "\nThe ten largest ratios with the default blend, degrees per second:\n\n"
                   "| take | joint | max before | p99 before | max after | p99 after |\n| --- | --- | ---: | ---: | ---: | ---: |\n"
                   + "".join(f"| {r[0]} | {r[1]} | {r[3]:.0f} | {r[4]:.0f} | {r[5]:.0f} | {r[6]:.0f} |\n" for r in lines[:10]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(out))
    print("\n".join(out))


if __name__ == "__main__":
    main()
