"""Foundation benchmark: jointsom against MiniSom and plain NumPy, on the same data.

Run by ``make bench`` as ``python benchmarks/bench_foundation.py`` (``--quick``
shrinks everything to a smoke test of a few seconds).

What is measured
----------------
Training data: ``js.sample_cone(5000, 90, rng=0)`` (scalar-last float64) on a
30 x 30 map, the paper's largest.

1. Seconds per training epoch (one epoch = every pattern presented once):

   * ours, radius-4 phase: ``QuaternionSOM(max_epochs=10).fit(q)``. Epochs 0-9
     of the paper's schedule all use neighbourhood radius 4 and lr 1.0, so
     this isolates the most expensive epochs. Per epoch = wall time of the
     whole ``fit`` call (validation included) / ``n_epochs_``.
   * ours, full run to convergence (default ``max_epochs``, ~50-60 epochs):
     the same average over every phase. Later phases move fewer nodes
     (radius 2, 1, 0), but the average is only a little lower: the scan of
     all 900 nodes for the winner, not the update, dominates a presentation.
   * MiniSom, online training with the bubble neighbourhood. Its bubble is
     ``neigx > c - sigma and neigx < c + sigma`` (strict), i.e. grid offsets
     ``|d| < sigma``: sigma = 5 (any sigma in (4, 5]) is exactly our square
     Chebyshev radius-4 box, and 5 is the integer MiniSom asks for (it warns
     on a fractional bubble sigma). This is checked at start-up. Both lr and
     sigma decay as ``p / (1 + t / (T / 2))``; ``train(q, 1,
     random_order=True, use_epochs=True)`` sets ``t`` to the epoch number, 0,
     for all 5000 single-pattern updates, so lr stays 1.0 and the radius
     stays 4 throughout, like our radius-4 phase. (MiniSom's cost does not
     depend on sigma anyway: every update touches all 900 nodes.)
   * plain NumPy, one pattern at a time: winner = argmin of the squared
     Euclidean distance over the (900, 4) weights, then
     ``W[box] += lr * (x - W[box])`` on the radius-4 box. Two variants: the
     "exact" one sums ``(D * D)`` in the same order as our Rust kernel and,
     replaying our own initial weights and shuffle, is checked to reproduce
     our first epoch bit for bit; the "einsum" one is faster but rounds
     differently, and with lr = 1.0 whole boxes become near-identical, so
     its tie-breaking diverges from ours within a few patterns. The faster
     of the two is the table's competitor.

   Also per pattern presentation in microseconds (= epoch seconds / n * 1e6).

2. Winner queries per second on 1,000,000 uniform-sphere test quaternions
   (``js.sample_sphere(1_000_000, rng=1)``) against the converged map, one
   batch call ``model.winner(test)``, versus vectorised NumPy. The NumPy form
   and chunk size are chosen by a small sweep (the fastest is used and
   named). Two sign modes are compared, each like for like:

   * ``sign="strict"`` (raw 4-vector, as in training) versus a plain argmin;
   * the default ``sign="nearest"`` (the better of q and -q) versus
     ``argmin(|w|^2 - 2 |q.w|)``, which covers both signs in one pass.

   Winners must agree on more than 99.99% of queries, and every disagreement
   must be an exact tie up to rounding. Also the per-call time of a single
   quaternion query ``model.winner(q[0])`` (median microseconds per call),
   which is mostly Python-side input validation.

Every number is the median of repeated measurements, taken round-robin
across the contenders after a warm-up round (the machine is shared and
noisy); the repeat count and min/max are printed next to it. The final
Markdown table goes to stdout and, atomically, to
``benchmarks/results/foundation.md`` (a ``--quick`` run writes no file unless
``--out`` is given, so a smoke test never overwrites real results).
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import os
import platform
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import jointsom as js

ROWS = COLS = 30
N_NODES = ROWS * COLS
RADIUS = 4  # the paper's first phase
LR = 1.0
PHASE_EPOCHS = 10  # epochs 0-9 use RADIUS and LR
MINISOM_SIGMA = 5  # bubble |d| < 5  <=>  Chebyshev radius 4
TIE_TOL = 1e-12  # squared-distance gap still counted as a tie (rounding only)
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "foundation.md"


@dataclass(frozen=True)
class Config:
    n_train: int
    n_queries: int
    sweep_queries: int  # subset for choosing the NumPy query form
    direct_queries: int  # the slow broadcast form runs on fewer still
    single_calls: int  # single-quaternion winner calls per repeat
    repeats: int  # timed rounds of every measurement (after one warm-up round)


FULL = Config(n_train=5000, n_queries=1_000_000, sweep_queries=100_000, direct_queries=20_000,
              single_calls=5000, repeats=5)
QUICK = Config(n_train=1000, n_queries=100_000, sweep_queries=20_000, direct_queries=5_000,
               single_calls=500, repeats=2)


# -- timing helpers ----------------------------------------------------------------


def interleaved(fns: dict, repeats: int) -> dict[str, list[float]]:
    """Time every function in ``fns`` once per round, round-robin, for
    ``repeats`` rounds after one untimed warm-up round (first-call costs:
    page faults, thread-pool start-up).

    Round-robin rather than one contender after another because the
    machine is shared: a burst of someone else's load then lands on all
    contenders alike instead of on whichever was running. Garbage
    collection is off while timing, as in ``timeit``. A function may return
    an int, how many units (e.g. epochs) its call covered; its times are
    then per unit. Any other return value is ignored.
    """
    for fn in fns.values():
        fn()
    out = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            gc_was_on = gc.isenabled()
            gc.disable()
            try:
                t0 = time.perf_counter()
                units = fn()
                dt = time.perf_counter() - t0
            finally:
                if gc_was_on:
                    gc.enable()
            out[k].append(dt / (units if isinstance(units, int) and units > 0 else 1))
    return out


def spread(values, scale=1.0, unit="s", fmt=".4g") -> str:
    v = [x * scale for x in values]
    return f"median {statistics.median(v):{fmt}} {unit} (min {min(v):{fmt}}, max {max(v):{fmt}}, {len(v)} repeats)"


def section(title: str) -> None:
    print(f"\n== {title} ==", flush=True)


# -- machine -----------------------------------------------------------------------


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def minisom_version() -> str:
    try:
        return importlib.metadata.version("minisom")
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def machine_line() -> str:
    env = ", ".join(
        f"{k}={os.environ.get(k, 'unset')}"
        for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS", "RAYON_NUM_THREADS")
    )
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (
        f"machine: {cpu_model()}; {os.cpu_count()} cores; "
        f"vector level {js._core.simd_info()['level']}; "
        f"Python {platform.python_version()}; numpy {np.__version__}; "
        f"minisom {minisom_version()}; jointsom {js.__version__}; "
        f"{env}; load average {load}"
    )


# -- training: NumPy reference loop -------------------------------------------------


def dist2_exact(D):
    # Same summation order as the Rust kernel ((dx^2 + dy^2) + dz^2) + dw^2,
    # so the replay check below can demand bit-identical weights.
    return (D * D).sum(axis=1)


def dist2_einsum(D):
    return np.einsum("ij,ij->i", D, D)


def numpy_epoch(W, data, order, dist2):
    """One online epoch of the paper's SOM, one pattern at a time, in place
    on ``W`` (N_NODES, 4); returns each pattern's winner."""
    W3 = W.reshape(ROWS, COLS, 4)  # a view: box updates write through to W
    winners = np.empty(len(data), dtype=np.intp)
    for p in order:
        x = data[p]
        i = int(dist2(W - x).argmin())
        r, c = divmod(i, COLS)
        box = W3[max(r - RADIUS, 0) : r + RADIUS + 1, max(c - RADIUS, 0) : c + RADIUS + 1]
        if LR == 1.0:
            box[...] = x  # the documented exact copy at lr = 1 (as ours)
        else:
            box += LR * (x - box)
        winners[p] = i
    return winners


def training_stream(n_train, seed):
    """Our own initial weights and first-epoch order for ``seed`` (through
    the private ``_core.training_plan``), so the NumPy loop replays exactly
    the run it is compared with; None if this build does not expose it."""
    plan = getattr(js._core, "training_plan", None)
    if plan is None:
        return None
    init, orders = plan(N_NODES, js.QuaternionSOM().init_range, n_train, 1, seed)
    return np.array(init), orders[0].tolist()


# -- training benchmark ----------------------------------------------------------


def check_schedule() -> None:
    """The radius-4 phase is only epochs 0-9 with the default schedule."""
    p = js.QuaternionSOM().get_params()
    assert p["radius_initial"] == RADIUS and p["radius_period"] == PHASE_EPOCHS, p
    assert p["lr_initial"] == LR and p["lr_period"] == PHASE_EPOCHS, p


def check_minisom_matches(som) -> None:
    """MiniSom's bubble at MINISOM_SIGMA is our radius-4 box, and its lr and
    sigma stay put at t = 0."""
    rr, cc = np.meshgrid(np.arange(ROWS), np.arange(COLS), indexing="ij")
    for centre in [(0, 0), (3, 27), (15, 15), (29, 29), (4, 25)]:
        ours = (np.abs(rr - centre[0]) <= RADIUS) & (np.abs(cc - centre[1]) <= RADIUS)
        theirs = som._bubble(centre, MINISOM_SIGMA)
        assert np.array_equal(theirs, ours.astype(float)), centre
    assert som._sigma_decay_function(MINISOM_SIGMA, 0, 1) == MINISOM_SIGMA
    assert som._learning_rate_decay_function(LR, 0, 1) == LR


def bench_training(cfg: Config, q: np.ndarray) -> dict:
    try:
        from minisom import MiniSom
    except ImportError:
        sys.exit("minisom is missing: pip install -r requirements-bench.txt (make bench does this)")

    n = len(q)
    section(f"training, {ROWS} x {COLS} map, {n} cone patterns")

    # Ours: a fresh seed for every call, so each repeat is a different
    # (equally expensive) run; the whole fit() call is timed, per epoch run.
    seeds = iter(range(1_000_000))
    runs = {"phase": [], "full": []}  # (seed, epochs, seconds) per call

    def ours(max_epochs, key):  # max_epochs None: the default, run to convergence
        def fit():
            s = next(seeds)
            m = js.QuaternionSOM(ROWS, COLS, random_state=s)
            if max_epochs is not None:
                m.set_params(max_epochs=max_epochs)
            t0 = time.perf_counter()
            m.fit(q)
            runs[key].append((s, m.n_epochs_, time.perf_counter() - t0))
            assert max_epochs is not None or m.converged_, f"seed {s} did not converge in {m.n_epochs_} epochs"
            return m.n_epochs_

        return fit

    # MiniSom, bubble, constant lr 1.0 and radius 4 (see the module docstring).
    som = MiniSom(ROWS, COLS, 4, sigma=MINISOM_SIGMA, learning_rate=LR,
                  neighborhood_function="bubble", random_seed=0)
    check_minisom_matches(som)

    def minisom_epoch():
        som.train(q, 1, random_order=True, use_epochs=True)

    # NumPy: replay our seed-0 initial weights and first-epoch order, so the
    # exact variant can be checked against our own epoch 0 below.
    stream = training_stream(n, seed=0)
    replay = stream is not None
    if not replay:
        rng = np.random.default_rng(0)
        stream = (rng.uniform(-0.1, 0.1, (N_NODES, 4)), rng.permutation(n).tolist())
        print("(this build has no _core.training_plan: NumPy loop uses its own init/order, replay check skipped)")
    init, order = stream
    last = {}

    def numpy_loop(name, dist2):
        def epoch():
            W = init.copy()  # 30 us, against ~100 ms for the epoch
            last[name] = (W, numpy_epoch(W, q, order, dist2))

        return epoch

    t = interleaved({
        "ours_r4": ours(PHASE_EPOCHS, "phase"),
        "ours_full": ours(None, "full"),
        "minisom": minisom_epoch,
        "numpy_exact": numpy_loop("exact", dist2_exact),
        "numpy_einsum": numpy_loop("einsum", dist2_einsum),
    }, cfg.repeats)
    res = {k: statistics.median(v) for k, v in t.items()}
    us = lambda k: f"{res[k] / n * 1e6:.3f} us/presentation"  # noqa: E731

    phase, full = runs["phase"][1:], runs["full"][1:]  # [0] was the warm-up
    print(f"ours, radius-4 phase (max_epochs={PHASE_EPOCHS}; seeds {[r[0] for r in phase]}, "
          f"ran {sorted({r[1] for r in phase})} epochs): {spread(t['ours_r4'], unit='s/epoch')}; {us('ours_r4')}")
    print(f"ours, full run to convergence (seeds {[r[0] for r in full]}): epochs {[r[1] for r in full]}, "
          f"fit seconds {[round(r[2], 3) for r in full]}; {spread(t['ours_full'], unit='s/epoch')}; {us('ours_full')}")
    print(f"MiniSom bubble sigma={MINISOM_SIGMA} (= radius 4), lr {LR}, one epoch = {n} single-pattern updates "
          f"(train(q, 1, random_order=True, use_epochs=True)): {spread(t['minisom'], unit='s/epoch')}; {us('minisom')}")
    for name in ("exact", "einsum"):
        print(f"NumPy per-pattern loop ({name} distance): {spread(t[f'numpy_{name}'], unit='s/epoch')}; "
              f"{us(f'numpy_{name}')}")
    if replay:
        W, winners = last["exact"]
        ref = js.QuaternionSOM(ROWS, COLS, random_state=0, max_epochs=1).fit(q)
        same_w = np.array_equal(W, ref.prototypes_)
        agree = float(np.mean(winners == ref.training_winners_))
        print(f"  exact-variant replay of our seed-0 epoch 0: weights bit-identical: {same_w}; "
              f"winners agree on {agree:.2%} of patterns")
        # A mismatch would mean the Rust kernel changed its rounding: the loop
        # is still the same algorithm, but say so loudly.
        if not same_w:
            print("  NOTE: the NumPy replay no longer matches our first epoch bit for bit.")

    best = min(("exact", "einsum"), key=lambda k: res[f"numpy_{k}"])
    res["numpy"], res["numpy_name"] = res[f"numpy_{best}"], best
    res["model"] = js.QuaternionSOM(ROWS, COLS, random_state=0).fit(q)  # the map the queries use

    section("training ratios (competitor seconds per epoch / ours)")
    for label, key in [("MiniSom", "minisom"), (f"NumPy ({best})", "numpy")]:
        print(f"{label} / ours: {res[key] / res['ours_r4']:.1f}x vs our radius-4 phase, "
              f"{res[key] / res['ours_full']:.1f}x vs our converged-run average")
    return res


# -- winner queries --------------------------------------------------------------


def numpy_winners_expanded(queries, W, chunk, nearest):
    """argmin over nodes of |w|^2 - 2 q.w (|q|^2 is the same for every node);
    with ``nearest``, |w|^2 - 2|q.w|: the better of q and -q in one pass."""
    wn = np.einsum("ij,ij->i", W, W)
    out = np.empty(len(queries), dtype=np.intp)
    for s in range(0, len(queries), chunk):
        G = queries[s : s + chunk] @ W.T
        if nearest:
            np.abs(G, out=G)
        G *= -2.0
        G += wn
        G.argmin(axis=1, out=out[s : s + chunk])
    return out


def numpy_winners_direct(queries, W, chunk):
    """The textbook broadcast form: full (chunk, nodes, 4) differences."""
    out = np.empty(len(queries), dtype=np.intp)
    for s in range(0, len(queries), chunk):
        c = queries[s : s + chunk]
        out[s : s + chunk] = ((c[:, None, :] - W[None]) ** 2).sum(-1).argmin(1)
    return out


def true_dist2(queries, W, idx, nearest):
    """Squared distance from each query to node ``idx`` in the direct form
    (nearest: the better sign)."""
    w = W[idx]
    d = ((queries - w) ** 2).sum(1)
    if nearest:
        d = np.minimum(d, ((queries + w) ** 2).sum(1))
    return d


def check_agreement(label, queries, W, ours, theirs, nearest):
    bad = np.flatnonzero(ours != theirs)
    agree = 1.0 - len(bad) / len(queries)
    gap = 0.0
    if len(bad):
        qb = queries[bad]
        gap = float(np.max(np.abs(true_dist2(qb, W, ours[bad], nearest) - true_dist2(qb, W, theirs[bad], nearest))))
    print(f"  {label}: winners agree on {agree:.6%} ({len(bad)} differ; largest distance gap among them {gap:.2g})")
    assert agree > 0.9999, f"{label}: agreement {agree:.6%} <= 99.99%"
    assert gap <= TIE_TOL, f"{label}: a disagreement is not a tie (gap {gap:.3g})"


def bench_queries(cfg: Config, model) -> dict:
    res = {}
    test = js.sample_sphere(cfg.n_queries, rng=1)
    W = np.ascontiguousarray(model.prototypes_)
    nq = len(test)
    section(f"winner queries: {nq:,} uniform-sphere quaternions, converged map (seed 0, {model.n_epochs_} epochs)")

    # Choose the NumPy chunk size on a subset (strict, plain argmin); the
    # textbook broadcast form is timed on fewer queries, for reference.
    sub, small = test[: cfg.sweep_queries], test[: cfg.direct_queries]
    chunks = (1000, 2000, 10_000)
    fns = {("expanded", c): (lambda c=c: numpy_winners_expanded(sub, W, c, False)) for c in chunks}
    fns[("direct", 1000)] = lambda: numpy_winners_direct(small, W, 1000)
    t = interleaved(fns, 3)
    qps = {k: (len(small) if k[0] == "direct" else len(sub)) / statistics.median(v) for k, v in t.items()}
    print("NumPy form sweep (queries/s, median of 3): " + "; ".join(
        f"{form} chunk {c:,}: {v:,.0f}" for (form, c), v in qps.items()))
    chunk = max(chunks, key=lambda c: qps[("expanded", c)])
    if qps[("direct", 1000)] > qps[("expanded", chunk)]:
        print("NOTE: the broadcast form beat the expanded one; the expanded one is still used (it has a nearest-sign form)")
    res["numpy_form"] = f"|w|^2 - 2 q.w (nearest: |w|^2 - 2|q.w|), BLAS matmul, chunks of {chunk:,}"
    print(f"chosen NumPy form: {res['numpy_form']}")

    # Both modes query the same fitted map; only the sign rule differs.
    try:
        for mode in ("strict", "nearest"):
            model.set_params(sign=mode)
            nearest = mode == "nearest"
            got = {}
            t = interleaved({
                "ours": lambda: got.__setitem__("ours", model.winner(test)),
                "np": lambda: got.__setitem__("np", numpy_winners_expanded(test, W, chunk, nearest)),
            }, cfg.repeats)
            res[f"ours_{mode}"] = nq / statistics.median(t["ours"])
            res[f"np_{mode}"] = nq / statistics.median(t["np"])
            print(f"sign={mode!r}: ours {res[f'ours_{mode}']:,.0f} q/s ({spread(t['ours'])}), "
                  f"NumPy {res[f'np_{mode}']:,.0f} q/s ({spread(t['np'])}); "
                  f"ours / NumPy = {res[f'ours_{mode}'] / res[f'np_{mode}']:.2f}x")
            check_agreement(f"sign={mode!r}", test, W, got["ours"], got["np"], nearest)
    finally:
        model.set_params(sign="nearest")

    # Single-quaternion call overhead (default sign), vs the same NumPy form on one row.
    x = test[0]
    wn = np.einsum("ij,ij->i", W, W)
    k = cfg.single_calls

    def ours_single():
        for _ in range(k):
            model.winner(x)
        return k

    def numpy_single():
        for _ in range(k):
            int((wn - 2.0 * np.abs(W @ x)).argmin())
        return k

    assert model.winner(x) == int((wn - 2.0 * np.abs(W @ x)).argmin())
    t = interleaved({"ours": ours_single, "np": numpy_single}, cfg.repeats)
    res["ours_single_us"] = statistics.median(t["ours"]) * 1e6
    res["np_single_us"] = statistics.median(t["np"]) * 1e6
    print(f"single quaternion, {k} calls per repeat: ours model.winner(q) "
          f"{spread(t['ours'], 1e6, 'us/call', '.2f')}; NumPy one-row form "
          f"{spread(t['np'], 1e6, 'us/call', '.2f')}")
    return res


# -- report -------------------------------------------------------------------------


def table_rows(tr: dict, qr: dict, cfg: Config) -> list[tuple[str, str, str, float]]:
    """(benchmark, ours, competitor, ratio); ratio > 1 means ours is faster."""
    n, nq, npn = cfg.n_train, f"{cfg.n_queries:,}", tr["numpy_name"]
    us = lambda s: f"{s / n * 1e6:.3g}"  # noqa: E731  seconds per epoch -> us per presentation
    return [
        ("training epoch, radius-4 phase (s/epoch) vs MiniSom bubble",
         f"{tr['ours_r4']:.4g}", f"{tr['minisom']:.4g}", tr["minisom"] / tr["ours_r4"]),
        (f"training epoch, radius-4 phase (s/epoch) vs NumPy loop ({npn})",
         f"{tr['ours_r4']:.4g}", f"{tr['numpy']:.4g}", tr["numpy"] / tr["ours_r4"]),
        ("per presentation, radius-4 phase (us) vs MiniSom",
         us(tr["ours_r4"]), us(tr["minisom"]), tr["minisom"] / tr["ours_r4"]),
        (f"per presentation, radius-4 phase (us) vs NumPy loop ({npn})",
         us(tr["ours_r4"]), us(tr["numpy"]), tr["numpy"] / tr["ours_r4"]),
        ("training epoch, our converged-run average (s/epoch) vs MiniSom radius 4",
         f"{tr['ours_full']:.4g}", f"{tr['minisom']:.4g}", tr["minisom"] / tr["ours_full"]),
        (f"training epoch, our converged-run average (s/epoch) vs NumPy loop radius 4 ({npn})",
         f"{tr['ours_full']:.4g}", f"{tr['numpy']:.4g}", tr["numpy"] / tr["ours_full"]),
        (f"winner queries/s, {nq} batch, sign='strict' vs NumPy argmin",
         f"{qr['ours_strict']:,.0f}", f"{qr['np_strict']:,.0f}", qr["ours_strict"] / qr["np_strict"]),
        (f"winner queries/s, {nq} batch, sign='nearest' (default) vs NumPy",
         f"{qr['ours_nearest']:,.0f}", f"{qr['np_nearest']:,.0f}", qr["ours_nearest"] / qr["np_nearest"]),
        ("single-quaternion winner call (us/call) vs NumPy one row",
         f"{qr['ours_single_us']:.2f}", f"{qr['np_single_us']:.2f}", qr["np_single_us"] / qr["ours_single_us"]),
    ]


def markdown(rows) -> str:
    return "\n".join([
        "| benchmark | ours | competitor | ratio |",
        "| --- | ---: | ---: | ---: |",
        *[f"| {b} | {o} | {c} | {r:.2f}x |" for b, o, c, r in rows],
    ])


def write_atomically(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp's 0600 would outlive the rename
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke test: small sizes, few repeats, no file written")
    ap.add_argument("--out", type=Path, default=None,
                    help="where to write the Markdown table (default: benchmarks/results/foundation.md; "
                         "with --quick, nowhere)")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)

    t_start = time.perf_counter()
    machine = machine_line()
    print(machine)
    print(f"mode: {'quick' if args.quick else 'full'}; {cfg}")
    check_schedule()

    q = js.sample_cone(cfg.n_train, 90, rng=0)
    tr = bench_training(cfg, q)
    qr = bench_queries(cfg, tr["model"])

    rows = table_rows(tr, qr, cfg)
    table = markdown(rows)
    notes = (
        "ratio: how many times faster ours is (competitor time / ours; ours / competitor for queries/s). "
        f"Medians of {cfg.repeats} interleaved repeats after a warm-up. "
        f"Training: {cfg.n_train} cone quaternions, {ROWS} x {COLS} map, single-threaded in all three. "
        f"Queries: ours on all cores (rayon), including input validation; "
        f"NumPy {qr['numpy_form']} (OpenBLAS threads as configured; argmin single-threaded)."
    )
    section("summary")
    print(table)
    print()
    print(notes)
    for b, o, c, r in rows:
        if r < 1.0:
            print(f"NOTE: ours is slower: {b}: ours {o}, competitor {c} ({r:.2f}x)")
    if out is not None:
        write_atomically(out, f"# Foundation benchmark\n\n{machine}\n\n{table}\n\n{notes}\n")
        print(f"\nwrote {out}")
    print(f"load average at end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}; total {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
