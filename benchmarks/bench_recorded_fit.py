"""Fitting recorded motion: how long the default ``LearnedConstraint`` fit
takes and how many epochs it trains, on sets large enough that the paper's
stopping rule (``tol=0``) rarely holds, against the paper's 10,000-epoch fit
of the same data: time, epochs and ``is_valid`` agreement on 100,000
random orientations (the default's contract: at least 99.9%).

Sets: 60,000 cone samples (90 degrees, twist-free, as in the paper) and,
where ``--data`` holds the shared Character Creator takes, the right upper
arm over all of them repeated four times (about 17,000 frames; thinning
drops the repeats, see ``min_spacing``).

Run by ``make bench``; writes benchmarks/results/recorded-fit.md, which
``benchmarks/combine.py`` merges into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import jointsom as js

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def fit(q, **kw):
    t = time.perf_counter()
    m = js.LearnedConstraint(random_state=0, **kw).fit(q)
    return m, time.perf_counter() - t


def compare(name, q, test, full):
    default, t_default = fit(q)
    row = {"set": name, "frames": len(q), "kept": len(default.samples_), "default_s": t_default,
           "default_epochs": default.som_.n_epochs_, "tol": default.tol}
    if full:
        paper, t_paper = fit(q, tol=0.0)
        valid = paper.is_valid(test)
        # For scale: two fits by the paper's rule that differ only in seed.
        other = js.LearnedConstraint(random_state=1, tol=0.0).fit(q)
        row.update(paper_s=t_paper, paper_epochs=paper.som_.n_epochs_,
                   agree=float(np.mean(default.is_valid(test) == valid)),
                   seeds=float(np.mean(other.is_valid(test) == valid)))
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None, help="the shared data folder (holds mocap/iclone-cmu)")
    ap.add_argument("--out", type=Path, default=RESULTS / "recorded-fit.md")
    ap.add_argument("--no-full", action="store_true", help="skip the 10,000-epoch reference fits (minutes each)")
    args = ap.parse_args(argv)
    test = js.sample_sphere(100_000, rng=7)
    rows = [compare("60,000 cone samples (90 deg)", js.sample_cone(60_000, 90, rng=3), test, not args.no_full)]
    takes = sorted((args.data / "mocap" / "iclone-cmu").glob("*.bvh")) if args.data else []
    if takes:
        from jointsom.motion import read_bvh

        q = np.concatenate([read_bvh(f).local_quaternions("CC_Base_R_Upperarm") for f in takes])
        rows.append(compare(f"CC_Base_R_Upperarm, {len(takes)} takes x 4", np.tile(q, (4, 1)), test, not args.no_full))
    lines = ["# Fitting recorded motion", "",
             "Default `LearnedConstraint` fit (30 x 30 map) against the paper's rule (`tol=0`, up to 10,000 "
             "epochs) on the same data; agreement of `is_valid` on 100,000 random orientations.", "",
             "| set | frames | kept | default: time, epochs | tol = 0: time, epochs | is_valid agreement "
             "| tol = 0, another seed: agreement |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        paper = f"{r['paper_s']:.1f} s, {r['paper_epochs']}" if "paper_s" in r else "not run"
        agree = f"{100 * r['agree']:.3f}%" if "agree" in r else ""
        seeds = f"{100 * r['seeds']:.3f}%" if "seeds" in r else ""
        lines.append(f"| {r['set']} | {r['frames']} | {r['kept']} | {r['default_s']:.1f} s, {r['default_epochs']} "
                     f"(tol {r['tol']:g}) | {paper} | {agree} | {seeds} |")
    within = all(r["agree"] >= r["seeds"] for r in rows if "seeds" in r)
    lines += ["", "The last column is the agreement of two fits by the paper's rule that differ only in their seed, "
              "for scale: the default's disagreement with the paper's rule is "
              + ("within it on every set." if within else "NOT within it on every set.")]
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
