"""The ``jointsom`` command line.

Every failure prints one line ``jointsom: error: ...`` on stderr and exits
non-zero (2 for bad input, usage or a missing optional dependency, 130
when interrupted); no traceback.
A reader that stops early (``jointsom check ... | head -1``) ends the
command quietly with 141, as a Unix tool killed by SIGPIPE does. NumPy's
floating-point warnings (a NaN or infinity on its way) are errors here,
never NumPy's text on stderr. Output files must carry the suffix of the
format the command writes. Numbers in every output are plain numbers.
Quaternion files are scalar-last ``qx,qy,qz,qw`` (CSV header) or ``(n, 4)``
``.npy`` arrays (``--scalar-first`` for ``(w, x, y, z)`` arrays).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from ._version import __version__
from .errors import (
    MissingDependencyError,
    NonUnitQuaternionWarning,
    NotAModelError,
    NumericalError,
    OutputFormatError,
)

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
#: 128 + SIGPIPE: what a shell reports for a tool whose reader went away.
EXIT_BROKEN_PIPE = 141

#: NumPy's floating-point and empty-reduction warnings: each means a NaN or
#: an infinity is on its way into a result, so the command stops instead.
NUMPY_NUMERICAL_WARNINGS = (r"(divide by zero|invalid value|overflow) encountered"
                            r"|Mean of empty slice|Degrees of freedom <= 0")


def _plain(obj):
    """``obj`` with NumPy scalars and arrays turned into Python numbers and
    lists, so that JSON and text show plain numbers (numpy 2's repr of a
    scalar is ``np.float64(0.5)``)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _dump_json(obj, indent=None):
    json.dump(_plain(obj), sys.stdout, indent=indent)
    sys.stdout.write("\n")


def _progress_flag(args):
    return False if args.quiet else "auto"


# -- reproduce --------------------------------------------------------------------


def _fmt(x):
    return f"{x:.3e}"


def _print_table(result, out):
    from .paper.experiments import PAPER_E3

    c, s = result["config"], result["summary"]
    print(
        f"jointsom reproduce: {c['reps']} run(s), {c['nodes']} nodes ({c['grid'][0]} x {c['grid'][1]}), "
        f"{c['patterns']} patterns, {c['range_deg']:g} degree cone, {c['n_test']} test directions, seed {c['seed']}",
        file=out,
    )
    rows = [
        ("3D error, mean", "e3_mean", PAPER_E3),
        ("3D error, RMS", "e3_rms", PAPER_E3),
        ("  valid inputs, mean", "valid_e3_mean", None),
        ("  invalid inputs, mean", "invalid_e3_mean", None),
        ("  valid inputs, RMS", "valid_e3_rms", None),
        ("  invalid inputs, RMS", "invalid_e3_rms", None),
        ("quaternion MSE", "mse", None),
        ("quaternion MSE / 4", "mse_per_component", None),
        ("  valid inputs", "valid_mse", None),
        ("  invalid inputs", "invalid_mse", None),
    ]
    print(f"{'metric':<24}{'mean':>12}{'sd':>12}{'paper':>12}", file=out)
    for label, key, paper in rows:
        p = _fmt(paper) if paper is not None else ""
        print(f"{label:<24}{_fmt(s[key]['mean']):>12}{_fmt(s[key]['sd']):>12}{p:>12}", file=out)
    print(f"{'epochs':<24}{s['epochs']['mean']:>12.1f}{s['epochs']['sd']:>12.1f}", file=out)
    print(f"{'seconds per fit':<24}{s['seconds']['mean']:>12.3f}{s['seconds']['sd']:>12.3f}", file=out)
    conv = result["paper"]["converged_fraction"]
    print(f"converged runs: {conv:.0%}. The paper quotes one 3D error (5.63e-2) without saying mean or RMS; both are shown.", file=out)


def cmd_reproduce(args):
    from .paper.experiments import reproduce

    bar = None
    if not args.json and not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=args.reps, desc="runs", unit="run", file=sys.stderr)
    try:
        result = reproduce(
            reps=args.reps,
            nodes=args.nodes,
            patterns=args.patterns,
            range_deg=args.range,
            seed=args.seed,
            progress=False,
            on_run=(lambda _run: bar.update(1)) if bar else None,
        )
    finally:
        if bar:
            bar.close()
    if args.json:
        _dump_json(result, indent=1)
    else:
        _print_table(result, sys.stdout)
    return 0


# -- fit / check / correct ------------------------------------------------------------


def _read(path, scalar_first):
    from ._validation import as_quats
    from .io import read_quaternions

    arr = read_quaternions(path)
    # CSV columns are named (qx,qy,qz,qw): --scalar-first is for NPY rows.
    npy = str(path).lower().endswith(".npy")
    q, _ = as_quats(arr, scalar_first=scalar_first and npy, name=str(path))
    return q


TOL_HELP = ("convergence tolerance: stop once at most this share of the frames change node in an epoch (default 0, "
            "the paper's rule: none). With about 20 or more frames per node the paper's rule rarely holds and training "
            "runs --max-epochs; try 0.02")
TOL_MOTION_HELP = ("convergence tolerance: stop once at most this share of the frames change node in an epoch "
                   "(default 0.02: stops in seconds on recorded motion with the answers of a 10,000-epoch fit; 0 is "
                   "the paper's rule, which rarely holds on large sets)")


def _unsettled(som) -> str:
    """Why a map ran all its epochs, and the --tol that would stop it."""
    if som.changed_last_ == 0:
        return ""
    share = som.changed_last_ / som.n_train_
    return (f": {som.changed_last_} of {som.n_train_} frames changed node in the last epoch; "
            f"--tol {min(0.5, 2 * share):.2g} stops once at most that share changes")


def cmd_fit(args):
    from .som import QuaternionSOM

    q = _read(args.data, args.scalar_first)
    model = QuaternionSOM(
        args.rows, args.cols, args.layers, max_epochs=args.max_epochs, tol=args.tol, random_state=args.seed,
        progress=_progress_flag(args),
    )
    model.fit(q)
    model.save(args.output)
    print(
        f"trained {args.rows} x {args.cols}" + (f" x {args.layers}" if args.layers > 1 else "")
        + f" map on {len(q)} orientations: {model.n_epochs_} epochs, "
        f"{'converged' if model.converged_ else 'not converged' + _unsettled(model)}, "
        f"quantization error {model.quantization_error(q):.4g}; wrote {args.output}",
        file=sys.stderr,
    )
    return 0


def _track(args):
    """One joint's rotations from the FILE arguments (any motion format)."""
    from .motion import load_joint

    return load_joint(args.data, args.joint, format=args.format, scalar_first=args.scalar_first)


def _axis_arg(text):
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers such as 1,0,0; got {text!r}")
    return v


def cmd_fit_motion(args):
    from ._validation import as_quats
    from .errors import RestAxisWarning
    from .learned import LearnedConstraint

    with warnings.catch_warnings():
        if args.axis is not None:  # the user chose it: no warning about how the file's was chosen
            warnings.simplefilter("ignore", RestAxisWarning)
        track = _track(args)
    if args.axis is not None:
        axis, axis_note = args.axis, "given by --axis"
    else:
        axis, axis_note = track.rest_axis, track.rest_axis_note or "from the file"
    q, _ = as_quats(track.quaternions, name=f"the {len(track.quaternions)} frames")
    model = LearnedConstraint(args.rows, args.cols, args.layers, k=args.k,
                              margin=args.margin if args.margin is not None else 0.5, axis=axis, tol=args.tol,
                              static_tol=args.static_tol, random_state=args.seed, progress=_progress_flag(args))
    model.fit(q)
    where = f"fit {args.joint or 'track'}: {len(q)} frames from {len(track.files)} file(s)"
    if axis is None:
        axis_text = f"no rest axis ({axis_note}; the rotations need none, plots need --axis)"
    else:
        axis_text = f"rest axis {np.round(model.axis_, 4).tolist()} ({axis_note})"
    if model.status_ == "static":  # the joint does not move: no map, no margin to calibrate
        model.save_with_source(args.output, {**track.metadata(), "command": "fit-motion"})
        print(f"{where}; static: the joint does not move in them (every rotation within "
              f"{np.degrees(model.spread_):.2g} deg of their mean), so it is valid within {model.static_tol:g} deg "
              f"(--static-tol) of its recorded rotations; wrote {args.output}", file=sys.stderr)
        return 0
    how = "margin given by --margin"
    if args.margin is None:
        groups = track.file_index if len(track.files) > 1 else None
        model.calibrate(args.recall, groups=groups, folds=args.folds)
        c = model.calibration_
        how = (f"calibrated to accept {args.recall:.0%} of held-out frames "
               f"({c['parts']} parts: {'one per file' if groups is not None else c['split']})")
    model.save_with_source(args.output, {**track.metadata(), "command": "fit-motion"})
    som = model.som_
    thinned = "" if len(model.samples_) == len(q) else f" ({len(model.samples_)} after dropping repeats)"
    print(
        f"{where}{thinned}, {axis_text}; {args.rows} x {args.cols} x {args.layers} map, {som.n_epochs_} epochs"
        f"{'' if som.converged_ else ' (not converged' + _unsettled(som) + ')'}; sample spacing h = "
        f"{np.degrees(model.h_):.3g} deg; margin {np.degrees(model.margin * model.h_):.3g} deg "
        f"({model.margin:.3g} h), {how}; wrote {args.output}",
        file=sys.stderr,
    )
    return 0


def _usage(args) -> str:
    out = " -o OUTPUT" if args.command == "correct" else ""
    return f"usage: jointsom {args.command} MODEL FILE [FILE ...]{out} [--joint NAME]"


def _load_for(args):
    from .io import load_model
    from .learned import LearnedConstraint

    try:
        model = load_model(args.model)
    except NotAModelError as exc:
        raise NotAModelError(f"{exc} Were the arguments swapped? The model comes first: {_usage(args)}",
                             kind=exc.kind) from None
    joint = (getattr(model, "source_", None) or {}).get("joint")
    if args.joint is None and joint is not None:
        args.joint = joint
    return model, isinstance(model, LearnedConstraint)


def _model_track(args):
    """The model and the FILEs' track of its joint (or of --joint: another
    joint than the model's is refused unless --any-joint; an unknown
    --joint is reported first, with the names it may have meant)."""
    from .errors import JointMismatchError

    model, learned = _load_for(args)
    track = _track(args)
    joint = (getattr(model, "source_", None) or {}).get("joint")
    if joint is not None and args.joint != joint and not args.any_joint:
        raise JointMismatchError(f"{args.model} was fitted on joint {joint!r}, not {args.joint!r}: a joint's limits "
                                 f"do not fit another joint. Leave out --joint to use {joint!r}, or pass --any-joint "
                                 "to apply the model to another joint anyway (a left arm's limits to a right arm, "
                                 "say).", model_joint=joint, joint=args.joint)
    return model, learned, track


def cmd_check(args):
    from ._validation import as_quats

    model, learned, track = _model_track(args)
    q, _ = as_quats(track.quaternions, name=f"the {len(track.quaternions)} frames")
    if not learned:
        win = np.atleast_1d(model.winner(q))
        dist = np.atleast_1d(model.distance(q))
        summary = {
            "rows": int(len(q)),
            "distance_mean": float(dist.mean()),
            "distance_max": float(dist.max()),
            "distance_median": float(np.median(dist)),
            "nodes_used": int(len(np.unique(win))),
        }
        if args.json:
            _dump_json({"frames": int(len(q)), "summary": summary, "winner": win, "distance": dist})
            return 0
        out = sys.stdout
        print("row,winner,distance", file=out)
        for i, (w, d) in enumerate(zip(win.tolist(), dist.tolist())):
            print(f"{i},{w},{d!r}", file=out)
        print(
            f"# {summary['rows']} rows; distance to winner mean {summary['distance_mean']:.4g}, "
            f"median {summary['distance_median']:.4g}, max {summary['distance_max']:.4g}; "
            f"{summary['nodes_used']} of {model.prototypes_.shape[0]} nodes used",
            file=sys.stderr,
        )
        return 0
    valid = np.atleast_1d(model.is_valid(q))
    dist = np.atleast_1d(model.signed_distance(q, degrees=True))
    per_file = []
    for i, f in enumerate(track.files):
        sel = track.file_index == i
        per_file.append({"file": f, "frames": int(sel.sum()), "valid_fraction": float(valid[sel].mean())})
    # Both depths are positive degrees; signed_distance_deg per frame is
    # negative inside the region and positive outside it.
    summary = {
        "frames": int(len(q)),
        "valid_fraction": float(valid.mean()),
        "invalid_frames": int((~valid).sum()),
        "worst_outside_deg": float(dist[~valid].max()) if (~valid).any() else None,
        "nearest_inside_deg": float(-dist[valid].max()) if valid.any() else None,
        "joint": args.joint,
        "files": per_file,
    }
    if args.json:
        _dump_json({**summary, "valid": valid, "signed_distance_deg": dist})
        return 0
    w = csv.writer(sys.stdout, lineterminator="\n")  # quotes a file name with a comma in it
    w.writerow(["file", "frame", "valid", "signed_distance_deg"])
    for fi, fr, v, d in zip(track.file_index.tolist(), track.frame.tolist(), valid.tolist(), dist.tolist()):
        w.writerow([track.files[fi], fr, "true" if v else "false", repr(d)])
    depths = []
    if summary["worst_outside_deg"] is not None:
        depths.append(f"the worst frame lies {summary['worst_outside_deg']:.3g} deg outside the region")
    if summary["nearest_inside_deg"] is not None:
        depths.append(f"the valid frame nearest the boundary {summary['nearest_inside_deg']:.3g} deg inside")
    print(f"# {summary['frames']} frames, {summary['valid_fraction']:.2%} valid ({summary['invalid_frames']} invalid); "
          + "; ".join(depths), file=sys.stderr)
    return 0


def cmd_correct(args):
    from ._validation import as_quats
    from .io import write_quaternions_csv

    model, learned, track = _model_track(args)
    q, _ = as_quats(track.quaternions, name=f"the {len(track.quaternions)} frames")
    corrected = np.atleast_2d(model.correct(q))
    extra = {"file": np.asarray(track.files, dtype=object)[track.file_index], "frame": track.frame}
    if learned:
        valid = np.atleast_1d(model.is_valid(q))
        extra["changed"] = ~valid
        what = (f"{int((~valid).sum())} invalid moved onto the learned boundary ({model.mode} mode), "
                f"{int(valid.sum())} valid unchanged")
    else:
        extra["winner"] = np.atleast_1d(model.winner(q))
        what = "paper mode: winning prototype"
    write_quaternions_csv(args.output, corrected, extra)
    print(f"corrected {len(q)} orientations ({what}); wrote {args.output}", file=sys.stderr)
    return 0


def cmd_plot(args):
    from .io import load_model
    from .learned import LearnedConstraint
    from .plots import model_plot

    model = load_model(args.model)
    if not isinstance(model, LearnedConstraint):
        raise ValueError(f"{args.model} holds a {type(model).__name__}; `plot` draws learned constraints "
                         "(from `jointsom fit-motion`).")
    title = args.title
    if title is None:
        src = model.source_ or {}
        title = f"{src.get('joint') or 'learned region'}: {len(model.samples_)} frames"
    model_plot(args.output, model, title=title, twists=args.twists)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def cmd_evaluate_motion(args):
    from .paper.motion_eval import evaluate_motion, format_motion_table

    result = evaluate_motion(args.data, args.out, quick=args.quick, seed=args.seed, n_random=args.random)
    print(format_motion_table(result))
    return 0


# -- experiment ---------------------------------------------------------------------


def cmd_experiment(args):
    import time

    from .paper.experiments import EXPERIMENTS, sweep
    from .paper.report import build_report

    exps = list(EXPERIMENTS) if args.which == "all" else [args.which]
    t0 = time.perf_counter()
    rows = sweep(
        exps, reps=args.reps, out=args.out, executor=args.executor, workers=args.workers,
        resume=args.resume, quick=args.quick, base_seed=args.seed, progress=_progress_flag(args) and sys.stderr.isatty(),
    )
    seconds = time.perf_counter() - t0
    meta = {
        "Command": (f"jointsom experiment {args.which} --reps {args.reps} --out {args.out} --executor {args.executor}"
                    + (" --resume" if args.resume else "") + (" --quick" if args.quick else "")),
        "Repetitions": 2 if args.quick else args.reps,
        "Quick": args.quick,
        "Executor": args.executor + (f" ({args.workers} workers)" if args.workers else ""),
        "Wall time of this invocation": f"{seconds:.1f} s",
    }
    rep = build_report(args.out, rows, meta=meta)
    print(f"{len(rows)} rows in {args.out}/results.csv; {seconds:.1f} s; wrote report.md, report.html and "
          f"{', '.join(p + '.png' for p in rep['panels'])}", file=sys.stderr)
    for c in rep["claims"]:
        print(f"{c['verdict']:>16}: {c['claim']}", file=sys.stdout)
    return 0


# -- compare --------------------------------------------------------------------------


def cmd_compare(args):
    from .paper.compare import compare, format_table

    plot = None
    if args.out:
        from pathlib import Path

        from .io import atomic_write

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        plot = out / f"compare-{args.region}.png"
    result = compare(args.region, args.reps, seed=args.seed, plot=plot)
    if args.out:
        with atomic_write(out / f"compare-{args.region}.json", "w", encoding="utf-8") as f:
            json.dump(_plain(result), f, indent=1)
    if args.json:
        _dump_json(result, indent=1)
    else:
        print(format_table(result))
    return 0


# -- parser ---------------------------------------------------------------------------


# -- whole rigs ------------------------------------------------------------------------------


def _pct(x) -> str:
    return "" if x is None else f"{100 * x:.2f}%"


def cmd_fit_skeleton(args):
    from .executors import make_executor
    from .skeleton import SkeletonConstraint, read_take

    takes = [read_take(p, format=args.format) for p in args.takes]
    model = SkeletonConstraint(joints=args.joints, exclude=args.exclude, recall=args.recall,
                               max_margin=None if args.max_margin <= 0 else args.max_margin, folds=args.folds,
                               min_spacing=args.min_spacing, static_tol=args.static_tol, limit_root=args.limit_root,
                               random_state=args.seed, progress=_progress_flag(args))
    if args.executor == "local" and args.workers == 1:
        model.fit(takes)
        how = "in this process"
    else:
        with make_executor(args.executor, args.workers) as ex:
            how = ex.describe()
            model.fit(takes, executor=ex)
    model.save(args.output)
    rows = model.summary()
    out = sys.stdout
    if not args.quiet:
        width = max(len(r["joint"]) for r in rows)
        print(f"{'joint':<{width}}  {'status':<8} {'frames':>7} {'margin_deg':>10} {'accepts':>8}", file=out)
        for r in rows:
            m = "" if r["margin_deg"] is None else f"{r['margin_deg']:.3g}"
            print(f"{r['joint']:<{width}}  {r['status']:<8} {r['frames']:>7} {m:>10} {_pct(r['accepts']):>8}", file=out)
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    frames = sum(t["frames"] for t in model.takes_)
    wide = [r["joint"] for r in rows if (r["accepts"] or 0) > 0.25]
    capped = [n for n, lim in model.limits_.items() if lim is not None and "capped_from_deg" in (lim.calibration_ or {})]
    print(f"fit-skeleton: {len(rows)} joints ({', '.join(f'{n} {k}' for k, n in counts.items())}) from {frames} frames "
          f"of {len(takes)} take(s), {how}; margins calibrated to accept {args.recall:.0%} of held-out frames"
          + (f", {len(capped)} capped at {args.max_margin:g} deg (--max-margin)" if capped else "")
          + f"; wrote {args.output} ({Path(args.output).stat().st_size / 1e6:.2f} MB)"
          + (f". Over-permissive (accept over 25% of all rotations): {', '.join(wide)}" if wide else ""),
          file=sys.stderr)
    return 0


def _load_skeleton(args):
    from .skeleton import SkeletonConstraint

    return SkeletonConstraint.load(args.model)


def cmd_report(args):
    from .skeleton import read_take

    model = _load_skeleton(args)
    takes = [read_take(p, format=args.format) for p in args.takes]
    chk = model.check(takes)
    report = chk.report()
    if args.html:
        _write_html(args.html, model, chk, report)
    if args.json:
        _dump_json(report)
    else:
        flagged = [n for n in report["ranking"] if report["joints"][n]["invalid_frames"]]
        print(f"{report['frames']} frames in {len(takes)} file(s); {len(flagged)} of {len(report['ranking'])} joints "
              "have frames outside their limits" + (":" if flagged else "."))
        if flagged:
            width = max(len(n) for n in flagged)
            print(f"{'joint':<{width}}  {'status':<8} {'invalid':>8} {'share':>8} {'worst_deg':>9}  worst frame")
            for n in flagged[: args.top]:
                j = report["joints"][n]
                w = j["worst"]
                print(f"{n:<{width}}  {j['status']:<8} {j['invalid_frames']:>8} {_pct(j['invalid_fraction']):>8} "
                      f"{w['outside_deg']:>9.3g}  {Path(w['file']).name} frame {w['frame']}")
            if len(flagged) > args.top:
                print(f"... and {len(flagged) - args.top} more (--top N, or --json for all)")
    if args.fail_above is not None:
        over = [n for n in report["ranking"] if report["joints"][n]["invalid_fraction"] > args.fail_above]
        if over:
            print(f"jointsom report: {len(over)} joint(s) exceed --fail-above {args.fail_above:g}: "
                  f"{', '.join(over[:8])}{' ...' if len(over) > 8 else ''}", file=sys.stderr)
            return 1
    return 0


def _write_html(path, model, chk, report):
    from .report_html import write_report_html

    timelines = {n: chk.per_file(n) for n in report["ranking"] if report["joints"][n]["invalid_frames"]}
    spheres = {}
    for n in [n for n in report["ranking"] if n in timelines][:6]:
        limit = model.limits_[n]
        axis = getattr(limit, "axis_", None)
        if axis is None or getattr(limit, "samples_", None) is None:
            continue
        q = np.concatenate([model.rotations(t, n) for t in chk.takes])
        o = chk.outside[n]
        spheres[n] = {"train": limit.limbs(), "flagged": limit.limbs(q[o > 0]), "worst": limit.limbs(q[int(np.argmax(o))])}
    write_report_html(path, report, timelines, [t.frame_time for t in chk.takes], spheres,
                      title=f"jointsom report: {', '.join(Path(f).name for f in report['files'][:3])}"
                      + (" ..." if len(report["files"]) > 3 else ""))


def cmd_clean(args):
    from .io import atomic_write
    from .skeleton import read_take

    if Path(args.output).suffix.lower() != Path(args.input).suffix.lower():
        raise OutputFormatError(f"{args.output}: `jointsom clean` writes the input's format ({args.input}), but the "
                                f"output name has the suffix {Path(args.output).suffix!r}; name it with "
                                f"{Path(args.input).suffix}, for example -o {Path(args.output).with_suffix(Path(args.input).suffix)}.")
    if args.report and Path(args.report).suffix.lower() != ".json":
        raise OutputFormatError(f"{args.report}: --report writes JSON; name it with .json.")
    model = _load_skeleton(args)
    take = read_take(args.input, format=args.format)
    cleaned, report = model.clean(take, joints=args.joints, blend=args.blend)
    cleaned.write(args.output)
    if args.report:
        with atomic_write(args.report, "w", encoding="utf-8") as f:
            json.dump(_plain(report), f, indent=1)
            f.write("\n")
    changed = {n: j for n, j in report["joints"].items() if j["changed_runs"]}
    frames = sum(b - a + 1 for j in changed.values() for _, a, b in j["changed_runs"])
    invalid = sum(j["invalid_frames"] for j in changed.values())
    print(f"clean: {invalid} invalid joint rotations in {len(changed)} joint(s) corrected onto their limits; "
          f"{frames} joint-frames changed (with {args.blend:g} s of blending around each run); wrote {args.output}"
          + (f" and {args.report}" if args.report else ""), file=sys.stderr)
    return 0


def cmd_export(args):
    from .export import SHAPE_OF_FORMAT, export_skeleton, summary_table

    summary = export_skeleton(args.model, args.takes, args.format, args.output, keep=args.keep, samples=args.samples,
                              random_state=args.seed)
    if not args.quiet:
        print(summary_table(summary, top=args.top))
    s = summary["summary"]
    note = ("" if summary["same_takes_as_fit"]
            else "; the takes given are not the ones the model names, so recall is of these takes")
    print(f"export: {s['limited']} joint(s) as {SHAPE_OF_FORMAT[args.format]} limits kept to {args.keep:g} of their "
          f"training rotations (lowest {_pct(s['min_training_recall'])}), {s['free']} free; wrote {args.output}{note}",
          file=sys.stderr)
    return 0


def cmd_evaluate_skeleton(args):
    from .paper.skeleton_eval import evaluate_skeleton

    from .paper.skeleton_eval import format_skeleton_summary

    result = evaluate_skeleton(args.data, args.out, quick=args.quick, seed=args.seed, progress=_progress_flag(args))
    print(format_skeleton_summary(result))
    print(f"evaluate-skeleton: wrote {Path(args.out) / 'skeleton-eval.md'} (and .json, figures)", file=sys.stderr)
    return 0


def cmd_demo(args):
    """The whole-take workflow on the bundled take: fit its rig's limits,
    put a capture glitch into a copy (the left upper arm turned 100 degrees
    for ten frames), report it and clean it."""
    from .datasets import example_take
    from .skeleton import read_take

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    take_path = example_take()
    take = read_take(take_path)
    joint, first, last = "CC_Base_L_Upperarm", 120, 129
    frames = np.arange(first, last + 1)
    q = take.local_quaternions(joint)[frames]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    turn = np.array([0.0, 0.0, np.sin(np.radians(50)), np.cos(np.radians(50))])  # 100 degrees about z
    from .quat import multiply

    glitched = take.copy()
    glitched.set_local_quaternions(joint, multiply(np.tile(turn, (len(q), 1)), q), frames)
    glitched.write(out / "take-with-glitch.bvh")
    print(f"# The bundled take: {take_path.name}, {take.n_frames} frames, {len(take.joints)} joints. A copy with "
          f"{joint} turned 100 degrees on frames {first}-{last} is {out / 'take-with-glitch.bvh'}.")
    steps = [
        ["fit-skeleton", str(take_path), "-o", str(out / "skeleton.json"), "-q"],
        ["report", str(out / "skeleton.json"), str(out / "take-with-glitch.bvh"), "--top", "5",
         "--html", str(out / "report.html")],
        ["clean", str(out / "skeleton.json"), str(out / "take-with-glitch.bvh"), "-o", str(out / "take-cleaned.bvh"),
         "--report", str(out / "clean-report.json")],
        ["report", str(out / "skeleton.json"), str(out / "take-cleaned.bvh"), "--top", "5"],
    ]
    for step in steps:
        print(f"\n$ jointsom {' '.join(step)}", flush=True)
        sys.stderr.flush()
        rc = main(step)
        sys.stdout.flush()
        if rc not in (0, 1):
            return rc
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .skeleton import DEFAULT_BLEND, MAX_MARGIN

    p = argparse.ArgumentParser(
        prog="jointsom",
        description="Learn joint constraints from orientations with quaternion self-organizing maps. "
        "Quaternions are scalar-last (x, y, z, w); CSV files name columns qx,qy,qz,qw.",
    )
    p.add_argument("--version", action="version", version=f"jointsom {__version__}")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="threads for batch work (default: one per core, or JOINTSOM_NUM_THREADS); results do not depend on it")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(sp):
        sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    r = sub.add_parser("reproduce", help="the paper's headline experiment over several seeds")
    r.add_argument("--reps", type=int, default=10, help="runs, one seed each (default 10)")
    r.add_argument("--nodes", type=int, default=900, help="output nodes, a perfect square (default 900 = 30 x 30)")
    r.add_argument("--patterns", type=int, default=5000, help="training patterns (default 5000)")
    r.add_argument("--range", type=float, default=90.0, help="constraint range in degrees (default 90)")
    r.add_argument("--seed", type=int, default=0, help="seed of the first run (default 0)")
    r.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    common(r)
    r.set_defaults(func=cmd_reproduce)

    f = sub.add_parser("fit", help="train a map on quaternions from a .npy or .csv file")
    f.add_argument("data", help=".npy (n, 4) or .csv with columns qx,qy,qz,qw")
    f.add_argument("-o", "--output", required=True, help="model file to write (JSON, .json)")
    f.add_argument("--rows", type=int, default=30)
    f.add_argument("--cols", type=int, default=30)
    f.add_argument("--layers", type=int, default=1)
    f.add_argument("--max-epochs", type=int, default=10_000)
    f.add_argument("--tol", type=float, default=0.0, help=TOL_HELP)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--scalar-first", action="store_true", help=".npy rows are (w, x, y, z)")
    common(f)
    f.set_defaults(func=cmd_fit)

    def motion_files(sp):
        sp.add_argument("data", nargs="+", metavar="FILE",
                        help="motion files: .bvh, DeepMimic .txt/.json, .csv (qx,qy,qz,qw) or .npy (n, 4)")
        sp.add_argument("--joint", default=None, help="joint name in BVH/DeepMimic files (default: the model's); "
                        "case-sensitive, see --list-joints")
        sp.add_argument("--list-joints", action="store_true",
                        help="print the joint names the FILEs hold, one a line, and exit (nothing else is read or "
                        "written)")
        sp.add_argument("--format", choices=["bvh", "deepmimic", "csv", "npy"], default=None,
                        help="file format (default: from each suffix)")
        sp.add_argument("--scalar-first", action="store_true", help=".npy rows are (w, x, y, z)")

    fm = sub.add_parser("fit-motion", help="learn one joint's range of motion from recorded motion")
    motion_files(fm)
    fm.add_argument("-o", "--output", default=None, help="model file to write (JSON, .json); required unless "
                    "--list-joints")
    fm.add_argument("--rows", type=int, default=10)
    fm.add_argument("--cols", type=int, default=10)
    fm.add_argument("--layers", type=int, default=9, help="lattice layers (default 9: joint rotations carry twist)")
    fm.add_argument("--k", type=int, default=16, help="samples per local hull (default 16)")
    fm.add_argument("--margin", type=float, default=None,
                    help="margin in units of h; default: calibrated by --recall on held-out files or blocks")
    fm.add_argument("--recall", type=float, default=0.99,
                    help="fraction of held-out frames the calibrated margin accepts (default 0.99)")
    fm.add_argument("--folds", type=int, default=5, help="contiguous blocks held out when there is one file (default 5)")
    fm.add_argument("--axis", type=_axis_arg, default=None,
                    help="rest axis X,Y,Z, overriding the file's (default: towards the child bone the joint points "
                    "at: the longest child, looking through helper bones of zero length; the mean direction when "
                    "several children as long point different ways; none for a leaf joint, which needs none)")
    fm.add_argument("--tol", type=float, default=0.02, help=TOL_MOTION_HELP)
    fm.add_argument("--static-tol", type=float, default=1.0,
                    help="degrees (default 1): a joint whose rotations all lie within this of their mean does not "
                    "move; its model is static, valid within this angle of a recorded rotation")
    fm.add_argument("--seed", type=int, default=0)
    common(fm)
    fm.set_defaults(func=cmd_fit_motion, subparser=fm)

    c = sub.add_parser("check", help="per-frame validity (learned models) or winner and distance (maps)")
    c.add_argument("model", metavar="MODEL")
    motion_files(c)
    c.add_argument("--any-joint", action="store_true",
                   help="apply the model to a --joint other than the one it was fitted on (otherwise an error)")
    c.add_argument("--json", action="store_true",
                   help='print one JSON object. Learned models: {"frames", "valid_fraction", "invalid_frames", '
                   '"worst_outside_deg" (how far the worst frame lies outside the region, positive degrees; null '
                   'when every frame is valid), "nearest_inside_deg" (how far inside the valid frame nearest the '
                   'boundary lies, positive degrees; null when no frame is valid), "joint", "files", "valid" and '
                   '"signed_distance_deg" per frame (negative inside, positive outside)}. Maps: {"frames", '
                   '"summary", "winner", "distance"}')
    common(c)
    c.set_defaults(func=cmd_check)

    pl = sub.add_parser("plot", help="draw a learned region: limb directions on the sphere")
    pl.add_argument("model", metavar="MODEL")
    pl.add_argument("-o", "--output", required=True, help="PNG to write (.png)")
    pl.add_argument("--title", default=None)
    pl.add_argument("--twists", type=int, default=24, help="twist angles tried per limb direction (default 24)")
    common(pl)
    pl.set_defaults(func=cmd_plot)

    em = sub.add_parser("evaluate-motion", help="held-out recall against random-orientation volume on the shared "
                        "shoulder recordings, against the baselines")
    em.add_argument("--data", required=True, metavar="FOLDER",
                    help="folder with the recordings: mocap/cmu/01_01.bvh and mocap/deepmimic/humanoid3d_*.txt")
    em.add_argument("--out", default="motion-results", help="output folder (motion.json, motion.md, PNGs)")
    em.add_argument("--quick", action="store_true", help="fewer parts and random orientations (smoke test)")
    em.add_argument("--random", type=int, default=100_000, help="uniform random orientations for the volume")
    em.add_argument("--seed", type=int, default=0)
    common(em)
    em.set_defaults(func=cmd_evaluate_motion)

    e = sub.add_parser("experiment", help="the paper's Figure 2 sweeps, figures and a report of its claims")
    e.add_argument("which", choices=["fig2a", "fig2b", "fig2c", "fig2d", "all"])
    e.add_argument("--reps", type=int, default=10, help="runs per grid point (default 10)")
    e.add_argument("--out", default="fig2-results", help="output folder (default fig2-results)")
    e.add_argument("--executor", default="local", help="local (process pool) or dask://HOST:PORT")
    e.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    e.add_argument("--resume", action="store_true", help="keep rows in OUT/results.csv, run only the missing ones")
    e.add_argument("--quick", action="store_true", help="every other grid point, 2 reps (smoke test)")
    e.add_argument("--seed", type=int, default=0, help="base seed of the sweep (default 0)")
    common(e)
    e.set_defaults(func=cmd_experiment)

    cp = sub.add_parser("compare", help="learned constraint against the baselines on a region with an exact ideal")
    cp.add_argument("--region", choices=["cone", "ellipse", "kidney", "swingtwist"], default="cone")
    cp.add_argument("--reps", type=int, default=10, help="seeds (default 10)")
    cp.add_argument("--seed", type=int, default=0)
    cp.add_argument("--json", action="store_true")
    cp.add_argument("--out", default=None, help="folder for compare-REGION.json and its region plot (the "
                    "Figure 2 report in the same folder includes them)")
    common(cp)
    cp.set_defaults(func=cmd_compare)

    k = sub.add_parser("correct", help="write corrected quaternions (CSV qx,qy,qz,qw,file,frame,...)")
    k.add_argument("model", metavar="MODEL")
    motion_files(k)
    k.add_argument("--any-joint", action="store_true",
                   help="apply the model to a --joint other than the one it was fitted on (otherwise an error)")
    k.add_argument("-o", "--output", default=None, help="CSV to write (.csv); required unless --list-joints")
    common(k)
    k.set_defaults(func=cmd_correct, subparser=k)

    def take_format(sp):
        sp.add_argument("--format", choices=["bvh", "deepmimic"], default=None,
                        help="take format (default: from each suffix: .bvh, DeepMimic .txt/.json)")

    fs = sub.add_parser("fit-skeleton", help="learn every joint's limits from takes of one rig (BVH, DeepMimic)")
    fs.add_argument("takes", nargs="+", metavar="TAKE", help="takes of one rig: .bvh files or DeepMimic clips")
    fs.add_argument("-o", "--output", required=True, help="skeleton model to write (JSON, .json)")
    fs.add_argument("--joints", action="append", default=None, metavar="GLOB",
                    help="limit only the joints matching GLOB (fnmatch, case-sensitive; repeatable; default all)")
    fs.add_argument("--exclude", action="append", default=None, metavar="GLOB",
                    help="leave out the joints matching GLOB (repeatable)")
    fs.add_argument("--recall", type=float, default=0.99,
                    help="share of held-out frames each joint's calibrated margin accepts (default 0.99)")
    fs.add_argument("--max-margin", type=float, default=MAX_MARGIN, metavar="DEG",
                    help=f"no joint's margin exceeds this many degrees (default {MAX_MARGIN:g}: a take unlike the "
                    "others can ask for a margin that accepts most rotations; 0: no cap)")
    fs.add_argument("--folds", type=int, default=5,
                    help="at most this many held-out parts: whole takes, dealt into parts when there are more; "
                    "contiguous blocks for one take (default 5)")
    fs.add_argument("--min-spacing", type=float, default=0.5,
                    help="degrees: rotations closer than this to a kept one are dropped before learning (default 0.5)")
    fs.add_argument("--static-tol", type=float, default=1.0,
                    help="degrees: a joint whose rotations all lie within this of their mean is static (default 1)")
    fs.add_argument("--limit-root", action="store_true", help="limit the root joint's rotation too (default: free)")
    fs.add_argument("--executor", default="local", help="local (process pool) or dask://HOST:PORT")
    fs.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 1: no pool)")
    fs.add_argument("--seed", type=int, default=0)
    take_format(fs)
    common(fs)
    fs.set_defaults(func=cmd_fit_skeleton)

    rp = sub.add_parser("report", help="which joints of takes leave their learned limits, where and by how much")
    rp.add_argument("model", metavar="SKELETON", help="a model from fit-skeleton")
    rp.add_argument("takes", nargs="+", metavar="TAKE")
    rp.add_argument("--json", action="store_true",
                    help='print one JSON object: {"frames": int, "files": [str], "ranking": [NAME, ...] (by invalid '
                    'share, highest first), "joints": {NAME: {"status", "frames", "invalid_frames", '
                    '"invalid_fraction", "worst": {"file", "frame", "outside_deg"} or null, "runs": [[file_index, '
                    'first_frame, last_frame], ...]}}}; frames count from 0 in each file, last_frame inclusive')
    rp.add_argument("--html", default=None, metavar="OUT.html", help="also write a page with the ranking, timelines "
                    "and sphere plots")
    rp.add_argument("--fail-above", type=float, default=None, metavar="FRACTION",
                    help="exit 1 when a joint's invalid share exceeds FRACTION (for pipelines)")
    rp.add_argument("--top", type=int, default=20, help="joints listed in the text output (default 20)")
    take_format(rp)
    common(rp)
    rp.set_defaults(func=cmd_report)

    cl = sub.add_parser("clean", help="write a take with every invalid rotation corrected onto the learned limits")
    cl.add_argument("model", metavar="SKELETON", help="a model from fit-skeleton")
    cl.add_argument("input", metavar="IN", help="the take (.bvh or DeepMimic clip)")
    cl.add_argument("-o", "--output", required=True, help="the cleaned take, in the input's format")
    cl.add_argument("--joints", action="append", default=None, metavar="GLOB",
                    help="clean only these joints (repeatable; default every limited joint)")
    cl.add_argument("--blend", type=float, default=DEFAULT_BLEND, metavar="SECONDS",
                    help="fade each correction in and out over this many seconds around each invalid run "
                    f"(default {DEFAULT_BLEND:g}: without it a corrected joint can turn several times faster than it ever does "
                    "in the take; 0 changes only the invalid frames)")
    cl.add_argument("--report", default=None, metavar="R.json",
                    help="write the report of the input, with each joint's changed_runs")
    take_format(cl)
    common(cl)
    cl.set_defaults(func=cmd_clean)

    ex = sub.add_parser("export", help="write the learned limits as engine and DCC limit shapes (engine JSON, USD, "
                        "a Blender script), with how much of each learned region they keep")
    ex.add_argument("model", metavar="SKELETON", help="a model from fit-skeleton")
    ex.add_argument("--format", required=True, choices=["engine-json", "usd", "blender"],
                    help="engine-json: swing ellipse + twist range per joint (PhysX D6 / Jolt SwingTwist style, twist "
                    "about +x); usd: a .usda with a UsdPhysics joint per bone; blender: a script adding Limit "
                    "Rotation constraints to the armature Blender's BVH importer builds")
    ex.add_argument("-o", "--output", required=True, help="file to write: .json (engine-json), .usda (usd) or .py "
                    "(blender)")
    ex.add_argument("--takes", nargs="+", default=None, metavar="TAKE",
                    help="the takes the model was fitted on: the shapes are fitted to their rotations (the model "
                    "keeps the limits, not the rotations)")
    ex.add_argument("--keep", type=float, default=0.99,
                    help="share of each joint's training rotations its shape must accept (default 0.99)")
    ex.add_argument("--samples", type=int, default=20_000,
                    help="uniform random rotations behind each joint's volume and recall numbers, and as many again "
                    "near its training rotations (default 20000)")
    ex.add_argument("--top", type=int, default=None, help="joints listed in the text output (default all)")
    ex.add_argument("--seed", type=int, default=0)
    common(ex)
    ex.set_defaults(func=cmd_export)

    es = sub.add_parser("evaluate-skeleton", help="false flags and detection of impossible poses on the shared takes, "
                        "against engine-style limits")
    es.add_argument("--data", required=True, metavar="FOLDER", help="folder holding mocap/iclone-cmu, mocap/cmu, "
                    "mocap/deepmimic, mocap/bvh-python")
    es.add_argument("--out", default="skeleton-results", help="output folder (skeleton-eval.json, .md, figures)")
    es.add_argument("--quick", action="store_true", help="a small run with the same code paths (CI)")
    es.add_argument("--seed", type=int, default=0)
    common(es)
    es.set_defaults(func=cmd_evaluate_skeleton)

    dm = sub.add_parser("demo", help="the whole-take workflow (fit-skeleton, report, clean) on the bundled take")
    dm.add_argument("--out", default="demo-output", help="folder for the model, takes and report (default demo-output)")
    dm.set_defaults(func=cmd_demo)
    return p


#: What each command writes with -o, and the suffix the name must carry.
OUTPUT_FORMATS = {
    "fit": (".json", "a model file (JSON)"),
    "fit-motion": (".json", "a model file (JSON)"),
    "correct": (".csv", "CSV (columns qx,qy,qz,qw,file,frame,...)"),
    "plot": (".png", "a PNG image"),
    "fit-skeleton": (".json", "a skeleton model (JSON)"),
}


def _check_output(args):
    """Refuse, before any work, an -o name the command cannot write."""
    if args.command not in OUTPUT_FORMATS or getattr(args, "list_joints", False):
        return
    if args.output is None:  # (-o is optional at parse time only for --list-joints)
        args.subparser.error("the following arguments are required: -o/--output")
    suffix, what = OUTPUT_FORMATS[args.command]
    got = Path(args.output).suffix
    if got.lower() != suffix:
        has = f"the suffix {got!r}" if got else "no suffix"
        raise OutputFormatError(
            f"{args.output}: `jointsom {args.command}` writes {what}, but the output name has {has}; "
            f"name it with {suffix}, for example -o {Path(args.output).with_suffix(suffix)}."
        )


def cmd_list_joints(args):
    from .motion import joint_names

    counts, tracks, n_files = {}, [], 0
    for p in args.data:
        names = joint_names(p, format=args.format)
        if not names:
            tracks.append(p)
            continue
        n_files += 1
        for n in names:
            counts[n] = counts.get(n, 0) + 1
    for n in counts:
        print(n)
    if counts:
        partial = [n for n, c in counts.items() if c < n_files]
        print(f"# {len(counts)} joints in {n_files} file(s)"
              + (f"; {len(partial)} not in every file: {', '.join(partial)}" if partial else ""), file=sys.stderr)
    for p in tracks:
        print(f"# {p} holds one quaternion track and no joint names (--joint is not needed)", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.threads is not None:
            from .threads import set_num_threads

            set_num_threads(args.threads)
        _check_output(args)
        func = cmd_list_joints if getattr(args, "list_joints", False) else args.func
        with warnings.catch_warnings():
            warnings.simplefilter("always", NonUnitQuaternionWarning)
            warnings.filterwarnings("error", NUMPY_NUMERICAL_WARNINGS, RuntimeWarning)
            warnings.showwarning = _show_warning
            rc = func(args)
        sys.stdout.flush()  # a reader that went away shows here, not in the interpreter's exit
        return rc
    except BrokenPipeError:
        # Python's documented recipe: point stdout at devnull so that the
        # flush at exit has nowhere to fail, and stop without a word.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print("jointsom: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except RuntimeWarning as exc:  # one of NUMPY_NUMERICAL_WARNINGS, raised by the filter above
        print(f"jointsom: error: {_numerical_error(exc, args)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MissingDependencyError as exc:  # an optional package a command needs: the message names its extra
        print(f"jointsom: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ValueError, TypeError, OSError) as exc:
        msg = str(exc) if not isinstance(exc, OSError) or not exc.filename else f"{exc.filename}: {exc.strerror}"
        print(f"jointsom: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT


#: NumPy's warning phrases in plain words.
_NUMERICAL_WORDS = {"divide by zero": "a division by zero", "invalid value": "an invalid operation (such as 0/0 or "
                    "inf - inf)", "overflow": "an overflow", "Mean of empty slice": "the mean of no values",
                    "Degrees of freedom <= 0": "a spread of fewer than two values"}


def _numerical_error(exc, args) -> NumericalError:
    """NumPy's warning turned into an error that says what happened and where."""
    text = str(exc)
    what = next((words for phrase, words in _NUMERICAL_WORDS.items() if text.startswith(phrase)), "a NaN")
    where, tb = "", exc.__traceback__
    while tb is not None:  # the innermost jointsom frame: where the NaN or infinity arose
        code = tb.tb_frame.f_code
        if f"{os.sep}jointsom{os.sep}" in code.co_filename:
            where = f" in jointsom/{Path(code.co_filename).name}:{tb.tb_lineno} ({code.co_name})"
        tb = tb.tb_next
    return NumericalError(
        f"`jointsom {args.command}` stopped at {what}{where}: a computation on this input would give NaN or "
        "infinity, and every result must be a finite number. The input is degenerate for this step (a joint that "
        "never moves, or identical frames, are such inputs): check the joint and the files, and report it with the "
        "command line if the input looks ordinary."
    )


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if category.__module__.split(".")[0] == "jointsom" or f"{os.sep}jointsom{os.sep}" in str(filename):
        print(f"jointsom: warning: {message}", file=sys.stderr)
        return
    # Another library's warning: say whose it is, on one line.
    parts = Path(str(filename)).parts
    lib = next((parts[i + 1] for i, d in enumerate(parts[:-1]) if d == "site-packages"), Path(str(filename)).name)
    text = " ".join(str(message).split())
    print(f"jointsom: warning: {text} ({category.__name__} from {lib}, not from jointsom's checks)", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
