"""Performance benchmark: training and queries against the named
competitors, in one run on this machine, as medians and ratios.

Everything uses the paper's headline set-up (5000 cone quaternions, 30 x 30
map) unless a row says otherwise:

* training per pattern presentation, radius-4 phase (epochs 0-9) and
  winner-only phase (epochs 30 to convergence, timed as a full fit minus a
  30-epoch fit with the same seed, whose first 30 epochs are identical:
  the median difference of interleaved pairs);
* a full headline fit to convergence against MiniSom running the same
  epochs and against a numba implementation of the same algorithm (the
  paper's schedule, box neighbourhood, per-pattern updates, strict winner),
  which replays our random stream (initial weights, orders) so both do the
  identical computation; the prototypes are compared bit for bit;
* winner queries and paper-mode corrections of 1,000,000 orientations on
  both cores, against scipy's cKDTree over the prototypes (nearest sign:
  the tree queried with q and -q) and a vectorised NumPy argmin; and on one
  thread, to show the scaling;
* the learned constraint's ``is_valid`` and ``correct`` (cone model:
  directions uniform over the sphere, half of them far outside, the
  target's worst case; and, for context, directions within 110 degrees of
  the 90-degree cone's axis, the near-boundary queries IK and mocap
  clean-up send; and a model fitted on CMU LeftArm and queried with
  RightArm frames);
* one query from Rust (criterion's medians, read from target/criterion)
  and the per-call overhead from Python;
* growth: training time per presentation against patterns (500 to
  1,000,000) and nodes (100 to 10,000), and query time against nodes,
  plotted to benchmarks/results/growth.png.

Run by ``make bench`` (after ``cargo bench``); writes
benchmarks/results/performance.md, which ``benchmarks/combine.py`` merges
into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import jointsom as js
from jointsom import _core

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
ROWS = COLS = 30
N = 5000


def med(fn, repeats):
    """Median seconds of ``repeats`` calls after one warm-up."""
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def section(title):
    print(f"\n== {title}", flush=True)


# -- numba: the same algorithm --------------------------------------------------------


def numba_trainer():
    import numba

    @numba.njit(cache=False)
    def train(data, init, orders, rows, cols, max_epochs):
        W = init.copy()
        n = data.shape[0]
        winners = np.full(n, -1, dtype=np.int64)
        epochs = 0
        for t in range(max_epochs):
            lr = max(0.02, 1.0 * 0.5 ** (t // 10))
            radius = int(np.floor(max(0.0, 4.0 * 0.5 ** (t // 10))))
            changed = 0
            for k in range(n):
                p = orders[t, k]
                x0, x1, x2, x3 = data[p, 0], data[p, 1], data[p, 2], data[p, 3]
                best, bi = np.inf, 0
                for i in range(W.shape[0]):
                    d0 = W[i, 0] - x0
                    d1 = W[i, 1] - x1
                    d2 = W[i, 2] - x2
                    d3 = W[i, 3] - x3
                    d = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3
                    if d < best:
                        best, bi = d, i
                r0, c0 = bi // cols, bi % cols
                for r in range(max(r0 - radius, 0), min(r0 + radius, rows - 1) + 1):
                    for c in range(max(c0 - radius, 0), min(c0 + radius, cols - 1) + 1):
                        j = r * cols + c
                        if lr == 1.0:
                            # The documented exact copy at lr = 1 (as ours).
                            W[j, 0], W[j, 1], W[j, 2], W[j, 3] = x0, x1, x2, x3
                        else:
                            W[j, 0] += lr * (x0 - W[j, 0])
                            W[j, 1] += lr * (x1 - W[j, 1])
                            W[j, 2] += lr * (x2 - W[j, 2])
                            W[j, 3] += lr * (x3 - W[j, 3])
                if winners[p] != bi:
                    changed += 1
                winners[p] = bi
            epochs = t + 1
            if t >= 1 and changed == 0:
                break
        return W, epochs

    return train


# -- training -------------------------------------------------------------------------


def bench_training(q, repeats):
    section("training (single-threaded, 30 x 30, 5000 cone quaternions)")
    res = {}
    fit = lambda seed, **kw: js.QuaternionSOM(ROWS, COLS, random_state=seed, **kw).fit(q)  # noqa: E731
    # Fits take tens of milliseconds, so many repeats are cheap; the
    # winner-only phase is the difference of two fits, timed in
    # interleaved pairs (so that a slow spell of the shared machine hits
    # both) and taken as the median difference.
    many = 5 * repeats
    full_model = fit(0)
    epochs = full_model.n_epochs_
    fit(0, max_epochs=10)  # warm-up
    train_nb = numba_trainer()
    init, orders = _core.training_plan(ROWS * COLS, 0.1, N, 10_000, 0)
    init = np.ascontiguousarray(init)
    train_nb(q, init, orders[:2], ROWS, COLS, 2)  # compile
    # Rounds of every timed fit (ours radius-4, ours full, ours 30
    # epochs, numba radius-4), so that a slow spell of the shared machine
    # falls on all of them alike; medians over the rounds.
    r4s, fulls, diffs, nb4s = [], [], [], []
    for _ in range(many):
        t = time.perf_counter()
        fit(0, max_epochs=10)
        r4s.append(time.perf_counter() - t)
        t = time.perf_counter()
        fit(0)
        mid = time.perf_counter()
        fit(0, max_epochs=30)
        fulls.append(mid - t)
        diffs.append((mid - t) - (time.perf_counter() - mid))
        t = time.perf_counter()
        train_nb(q, init, orders, ROWS, COLS, 10)
        nb4s.append(time.perf_counter() - t)
    per = lambda s: s / (10 * N) * 1e6  # noqa: E731
    res["r4_us"] = per(statistics.median(r4s))
    res["r4_quartiles"] = [per(v) for v in statistics.quantiles(r4s, n=4)]
    res["numba_r4_us"] = per(statistics.median(nb4s))
    res["r4_ratio"] = statistics.median([b / a for a, b in zip(r4s, nb4s)])
    t_full = statistics.median(fulls)
    res["winner_only_us"] = statistics.median(diffs) / ((epochs - 30) * N) * 1e6
    res["full_s"], res["epochs"] = t_full, epochs
    print(f"ours: radius-4 phase {res['r4_us']:.3f} us/presentation (quartiles "
          f"{', '.join(f'{v:.3f}' for v in res['r4_quartiles'])}; {many} rounds); winner-only phase "
          f"{res['winner_only_us']:.3f} us/presentation; full fit {t_full:.4f} s ({epochs} epochs)")
    print(f"numba radius-4 phase in the same rounds: {res['numba_r4_us']:.3f} us/presentation; "
          f"median ratio per round {res['r4_ratio']:.2f}x")

    from minisom import MiniSom

    som = MiniSom(ROWS, COLS, 4, sigma=5, learning_rate=1.0, neighborhood_function="bubble", random_seed=0)
    t_mini = med(lambda: som.train(q, 1, random_order=True, use_epochs=True), max(1, repeats // 2))
    res["minisom_epoch_s"] = t_mini
    res["minisom_same_epochs_s"] = t_mini * epochs
    print(f"MiniSom: {t_mini:.4f} s/epoch ({t_mini / N * 1e6:.1f} us/presentation); the same {epochs} epochs: "
          f"{t_mini * epochs:.2f} s -> ours is {t_mini * epochs / t_full:.0f}x faster")

    out = {}
    t_nb = med(lambda: out.__setitem__("r", train_nb(q, init, orders, ROWS, COLS, 10_000)), repeats)
    W, nb_epochs = out["r"]
    same = nb_epochs == epochs and np.array_equal(W, full_model.prototypes_)
    res["numba_s"], res["numba_same"] = t_nb, same
    res["numba_us"] = t_nb / (nb_epochs * N) * 1e6
    print(f"numba (same algorithm, our random stream): full fit {t_nb:.4f} s ({nb_epochs} epochs; prototypes "
          f"bit-identical to ours: {same}); radius-4 phase {res['numba_r4_us']:.3f} us/presentation; "
          f"ours is {t_nb / t_full:.2f}x faster")
    res["model"] = full_model
    return res


# -- queries --------------------------------------------------------------------------


def bench_queries(model, n_queries, repeats):
    from scipy.spatial import cKDTree

    section(f"winner queries and corrections, {n_queries:,} uniform-sphere quaternions")
    res = {"n_label": "1M" if n_queries == 1_000_000 else f"{n_queries:,}"}
    qs = js.sample_sphere(n_queries, rng=1)
    W = np.ascontiguousarray(model.prototypes_)
    tree = cKDTree(W)
    wn = np.einsum("ij,ij->i", W, W)

    def numpy_winners(nearest):
        out = np.empty(len(qs), dtype=np.intp)
        for a in range(0, len(qs), 2000):
            dots = qs[a:a + 2000] @ W.T
            out[a:a + 2000] = (wn - 2 * (np.abs(dots) if nearest else dots)).argmin(axis=1)
        return out

    def tree_winners(nearest):
        d, i = tree.query(qs, workers=-1)
        if nearest:
            d2, i2 = tree.query(-qs, workers=-1)
            i = np.where(d2 < d, i2, i)
        return i

    for mode in ("strict", "nearest"):
        model.set_params(sign=mode)
        nearest = mode == "nearest"
        got = model.winner(qs)
        assert np.array_equal(got, tree_winners(nearest)) or np.mean(got == tree_winners(nearest)) > 0.9999
        t = {
            "ours": med(lambda: model.winner(qs), repeats),
            "ours_correct": med(lambda: model.correct(qs), repeats),
            "ckdtree": med(lambda: tree_winners(nearest), repeats),
            "numpy": med(lambda: numpy_winners(nearest), max(1, repeats // 2)),
        }
        with js.num_threads(1):
            t["ours_1thread"] = med(lambda: model.winner(qs), repeats)
        for k, v in t.items():
            res[f"{mode}_{k}"] = n_queries / v
        print(f"sign={mode}: ours winner {res[f'{mode}_ours'] / 1e6:.2f} M/s (1 thread {res[f'{mode}_ours_1thread'] / 1e6:.2f}), "
              f"correct {res[f'{mode}_ours_correct'] / 1e6:.2f} M/s; cKDTree {res[f'{mode}_ckdtree'] / 1e6:.2f} M/s; "
              f"NumPy {res[f'{mode}_numpy'] / 1e6:.2f} M/s")
    model.set_params(sign="nearest")
    return res


def bench_learned(n_queries, repeats):
    section("learned constraint queries (both cores)")
    res = {}
    train = js.sample_cone(N, 90, rng=0)
    lc = js.LearnedConstraint(ROWS, COLS, random_state=0).fit(train)
    qs = js.sample_sphere(n_queries, rng=1)
    res["cone_is_valid"] = n_queries / med(lambda: lc.is_valid(qs), repeats)
    res["cone_correct"] = n_queries / med(lambda: lc.correct(qs), repeats)
    # Near the boundary (what IK and mocap clean-up send): limb directions
    # within 110 degrees of the axis, the model's cone being 90; the
    # invalid ones are at most 20 degrees out.
    near = js.sample_cone(n_queries, 110, rng=1)
    res["near_invalid_pct"] = 100.0 * (1.0 - float(np.mean(lc.is_valid(near))))
    res["near_is_valid"] = n_queries / med(lambda: lc.is_valid(near), repeats)
    res["near_correct"] = n_queries / med(lambda: lc.correct(near), repeats)
    bvh = ROOT / ".." / "shared" / "data" / "mocap" / "cmu" / "01_01.bvh"
    if bvh.exists():
        m = js.read_bvh(bvh)
        mlc = js.LearnedConstraint(10, 10, 9, axis=m.rest_axis("LeftArm"), random_state=0).fit(
            m.local_quaternions("LeftArm")).calibrate(0.99)
        other = np.tile(m.local_quaternions("RightArm"), (max(1, n_queries // 2752), 1))
        res["motion_is_valid"] = len(other) / med(lambda: mlc.is_valid(other), repeats)
        res["motion_correct"] = len(other) / med(lambda: mlc.correct(other), repeats)
    one = qs[0]
    k = 20_000
    res["lc_single_us"] = med(lambda: [lc.is_valid(one) for _ in range(k)], 3) / k * 1e6
    print("; ".join(f"{key} {v:.2f} us" if key.endswith("_us") else f"{key} {v:.1f}%" if key.endswith("_pct")
                    else f"{key} {v / 1e6:.3f} M/s" for key, v in res.items()))
    return res


def bench_single(model):
    section("one query: Rust (criterion) and Python call overhead")
    res = {}
    for name in ("winner_strict_900", "winner_nearest_900"):
        p = ROOT / "target" / "criterion" / name / "new" / "estimates.json"
        if p.exists():
            res[name] = json.loads(p.read_text())["median"]["point_estimate"]
    one = js.sample_sphere(1, rng=3)[0]
    k = 50_000
    res["py_winner_us"] = med(lambda: [model.winner(one) for _ in range(k)], 3) / k * 1e6
    res["py_correct_us"] = med(lambda: [model.correct(one) for _ in range(k)], 3) / k * 1e6
    arr = np.ascontiguousarray(one[None])
    # The binding `model.winner` calls (indices only), so that the gap to
    # `model.winner(q)` is the Python wrapper's own cost.
    res["py_core_us"] = med(lambda: [model._som.winner_indices(arr, False) for _ in range(k)], 3) / k * 1e6
    print(f"Rust (criterion median): {', '.join(f'{k} {v:.0f} ns' for k, v in res.items() if k.startswith('winner'))}; "
          f"Python model.winner(q) {res['py_winner_us']:.2f} us/call, model.correct(q) {res['py_correct_us']:.2f} us, "
          f"the bare binding call {res['py_core_us']:.2f} us")
    return res


# -- growth ---------------------------------------------------------------------------


def bench_growth(quick):
    section("growth: training time per presentation against patterns and nodes; query time against nodes")
    pats = [500, 5000, 50_000] if quick else [500, 5000, 50_000, 200_000, 1_000_000]
    sides = [10, 20, 30] if quick else [10, 20, 30, 50, 70, 100]
    epochs = 40  # radius 4, 2, 1 and winner-only epochs of the schedule
    out = {"patterns": [], "nodes": []}
    # Fits of up to a few seconds are repeated (median of 3), so that one
    # slow spell does not set a row; the two largest run once (15-20 s).
    def fit_seconds(rows, cols, q):
        reps = 3 if len(q) * rows * cols <= 50_000_000 else 1
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            m = js.QuaternionSOM(rows, cols, random_state=0, max_epochs=epochs).fit(q)
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts), m

    for n in pats:
        q = js.sample_cone(n, 90, rng=0)
        dt, _ = fit_seconds(ROWS, COLS, q)
        out["patterns"].append((n, dt / (epochs * n) * 1e6, dt))
        print(f"patterns {n:>9,}: {dt:7.2f} s for {epochs} epochs, {dt / (epochs * n) * 1e6:.3f} us/presentation")
    q = js.sample_cone(N, 90, rng=0)
    test = js.sample_sphere(200_000, rng=1)
    for s in sides:
        dt, m = fit_seconds(s, s, q)
        tq = med(lambda: m.winner(test), 3)
        som = m._som
        out["nodes"].append((s * s, dt / (epochs * N) * 1e6, len(test) / tq))
        print(f"nodes {s * s:>6,}: {dt / (epochs * N) * 1e6:.3f} us/presentation; queries {len(test) / tq / 1e6:.2f} M/s")
    return out


def growth_plot(g, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    n, us, _ = zip(*g["patterns"])
    ax[0].loglog(n, [u * x * 40 / 1e6 for u, x in zip(us, n)], "o-")
    ax[0].set_xlabel("training patterns")
    ax[0].set_ylabel("seconds for 40 epochs (30 x 30)")
    ax[0].set_title("training time against patterns: linear")
    nodes, us_n, qps = zip(*g["nodes"])
    ax[1].loglog(nodes, us_n, "o-")
    ax[1].set_xlabel("nodes")
    ax[1].set_ylabel("us per presentation (5000 patterns)")
    ax[1].set_title("training cost against nodes")
    ax[2].loglog(nodes, [1e6 / x for x in qps], "o-")
    ax[2].set_xlabel("nodes")
    ax[2].set_ylabel("us per query (both cores)")
    ax[2].set_title("winner query cost against nodes (tile index)")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# -- report ---------------------------------------------------------------------------


def machine_line():
    import platform

    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import scipy

    return (f"machine: {model}; {os.cpu_count()} cores; vector level {js._core.simd_info()['level']}; "
            f"Python {platform.python_version()}; numpy {np.__version__}; scipy {scipy.__version__}; "
            f"jointsom {js.__version__}; load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


def table(tr, qr, lr, sr, g):
    rows = []
    add = lambda *r: rows.append(r)  # noqa: E731
    lo, _, hi = tr["r4_quartiles"]
    add(f"training, radius-4 phase (us/presentation; quartiles {lo:.3f}-{hi:.3f})", f"{tr['r4_us']:.3f}",
        f"numba {tr['numba_r4_us']:.3f}", tr["r4_ratio"], "<= 0.3")
    add("training, winner-only phase (us/presentation)", f"{tr['winner_only_us']:.3f}", "", None, "<= 0.3")
    add(f"full headline fit ({tr['epochs']} epochs, s) vs MiniSom same epochs", f"{tr['full_s']:.4f}",
        f"{tr['minisom_same_epochs_s']:.2f}", tr["minisom_same_epochs_s"] / tr["full_s"], ">= 100x")
    add("full headline fit (s) vs numba, same algorithm and random stream", f"{tr['full_s']:.4f}",
        f"{tr['numba_s']:.4f}", tr["numba_s"] / tr["full_s"], "> 1x")
    for mode in ("strict", "nearest"):
        add(f"winner queries/s, {qr['n_label']}, sign={mode}, 2 cores vs cKDTree", f"{qr[f'{mode}_ours']:,.0f}",
            f"{qr[f'{mode}_ckdtree']:,.0f}", qr[f"{mode}_ours"] / qr[f"{mode}_ckdtree"], ">= 10M/s")
        add(f"paper-mode corrections/s, {qr['n_label']}, sign={mode}, 2 cores vs NumPy argmin", f"{qr[f'{mode}_ours_correct']:,.0f}",
            f"{qr[f'{mode}_numpy']:,.0f}", qr[f"{mode}_ours_correct"] / qr[f"{mode}_numpy"], ">= 10M/s")
        add(f"winner queries/s, sign={mode}, 1 thread vs 2", f"{qr[f'{mode}_ours_1thread']:,.0f}",
            f"{qr[f'{mode}_ours']:,.0f}", qr[f"{mode}_ours_1thread"] / qr[f"{mode}_ours"], "")
    add("learned is_valid/s, cone model (30 x 30)", f"{lr['cone_is_valid']:,.0f}", "", None, ">= 2M/s")
    add("learned correct/s, cone model (half the queries invalid)", f"{lr['cone_correct']:,.0f}", "", None, ">= 2M/s")
    add(f"learned is_valid/s, cone model, directions within 110 deg ({lr['near_invalid_pct']:.0f}% invalid, "
        "at most 20 deg out)", f"{lr['near_is_valid']:,.0f}", "", None, "context (near the boundary)")
    add("learned correct/s, same", f"{lr['near_correct']:,.0f}", "", None, "context (near the boundary)")
    if "motion_is_valid" in lr:
        add("learned is_valid/s, CMU LeftArm model (10 x 10 x 9), RightArm frames", f"{lr['motion_is_valid']:,.0f}", "", None, ">= 2M/s")
        add("learned correct/s, same (nearly all frames invalid)", f"{lr['motion_correct']:,.0f}", "", None, ">= 2M/s")
    for name in ("winner_strict_900", "winner_nearest_900"):
        if name in sr:
            add(f"one query from Rust, {name} (ns, criterion median)", f"{sr[name]:.0f}", "", None, "<= 1000")
    add("one call from Python: model.winner(q) / model.correct(q) / bare binding (us)",
        f"{sr['py_winner_us']:.2f} / {sr['py_correct_us']:.2f} / {sr['py_core_us']:.2f}", "", None, "documented")
    add("one call from Python: LearnedConstraint.is_valid(q) (us)", f"{lr['lc_single_us']:.2f}", "", None, "documented")
    lines = ["| benchmark | ours | competitor | ratio | target |", "| --- | ---: | ---: | ---: | --- |"]
    for b, o, c, r, tgt in rows:
        lines.append(f"| {b} | {o} | {c} | {'' if r is None else f'{r:.2f}x'} | {tgt} |")
    gl = ["", "Growth (40 epochs of the schedule; see growth.png):", "",
          "| patterns | us/presentation |", "| ---: | ---: |"]
    gl += [f"| {n:,} | {us:.3f} |" for n, us, _ in g["patterns"]]
    gl += ["", "| nodes | training us/presentation | winner queries/s (2 cores) |", "| ---: | ---: | ---: |"]
    gl += [f"| {n:,} | {us:.3f} | {q:,.0f} |" for n, us, q in g["nodes"]]
    return "\n".join(lines + gl)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes, fewer repeats")
    ap.add_argument("--out", type=Path, default=RESULTS / "performance.md")
    args = ap.parse_args(argv)
    repeats = 3 if args.quick else 5
    n_queries = 200_000 if args.quick else 1_000_000
    machine = machine_line()
    print(machine)
    q = js.sample_cone(N, 90, rng=0)
    tr = bench_training(q, repeats)
    # Queries take 0.1 s a run: twice the repeats, so that the medians
    # ride out the shared machine's slow spells.
    qr = bench_queries(tr["model"], n_queries, 2 * repeats)
    lr = bench_learned(200_000 if not args.quick else 50_000, 2 * repeats)
    sr = bench_single(tr["model"])
    g = bench_growth(args.quick)
    growth_plot(g, args.out.parent / "growth.png")
    text = table(tr, qr, lr, sr, g)
    print("\n" + text)
    from jointsom.io import atomic_write

    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(args.out, "w", encoding="utf-8") as f:
        f.write(f"## Performance\n\n{machine}\n\n{text}\n")
    print(f"\nwrote {args.out} and {args.out.parent / 'growth.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
