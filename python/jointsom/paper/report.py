"""The Figure 2 report: figures, the headline table and a table of the
paper's claims, each with a verdict computed from the results (never typed
by hand). Written as ``report.md`` and ``report.html`` (figures embedded)."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import os
import platform
from pathlib import Path

import numpy as np
from scipy import stats

from .._optional import import_optional
from .._version import __version__
from ..io import CsvLog, atomic_write
from .experiments import EXPERIMENTS, PAPER_E3, RESULT_FIELDS, parse_row
from .figures import PANELS, aggregate, figure2_panel
from .motion_eval import motion_markdown

__all__ = ["build_report", "claims"]

ALPHA = 0.01
#: Relative band around the paper's 5.63e-2 for the headline claim.
HEADLINE_BAND = 0.15


def _spearman(rows, x, metric="e3_mean"):
    xs = np.array([r[x] for r in rows], dtype=float)
    ys = np.array([r[metric] for r in rows], dtype=float)
    if len(set(xs)) < 3:
        return None
    res = stats.spearmanr(xs, ys)
    return float(res.statistic), float(res.pvalue), len(xs)


def _fmt_rho(sp):
    rho, p, n = sp
    return f"Spearman rho = {rho:+.2f} (p = {p:.1e}, n = {n})"


def _attenuation(rows, x, metric="e3_mean"):
    """(first improvement, last improvement, ratio) of the mean error
    between consecutive grid points; improvement = error drop."""
    agg = aggregate(rows, x, None, metric).get(None)
    if agg is None or len(agg[0]) < 3:
        return None
    xs, mean = agg[0], agg[1]
    first, last = mean[0] - mean[1], mean[-2] - mean[-1]
    ratio = first / last if last != 0 else float("inf")
    return float(first), float(last), float(ratio)


def _att_text(att, x):
    first, last, ratio = att
    text = f"mean error drop over the first step of {x} {first:.2e}, over the last {last:.2e}"
    if last <= 0:
        return text + " (the last step no longer improves)"
    return text + f"; first/last = {ratio:.2g}"


def _verdict_monotone(sps, sign):
    ok = [sp is not None and np.sign(sp[0]) == sign and sp[1] < ALPHA for sp in sps]
    if not sps or any(sp is None for sp in sps):
        return "insufficient data"
    if all(ok):
        return "holds"
    if any(ok):
        return "partly holds"
    return "does not hold"


def _attenuates(att):
    first, last, ratio = att
    # The gain shrinks: the last step improves less than the first (or not at all).
    return first > 0 and (last <= 0 or ratio > 1)


def claims(rows) -> list[dict]:
    """The paper's five claims with evidence and a computed verdict."""
    by = {e: [r for r in rows if r["experiment"] == e] for e in EXPERIMENTS}
    out = []

    # 1. error grows with the range (Fig. 2a), for each node count.
    a = by["fig2a"]
    nodes = sorted({r["nodes"] for r in a})
    sps = [_spearman([r for r in a if r["nodes"] == n], "range_deg") for n in nodes]
    ev = "; ".join(f"{n} nodes: {_fmt_rho(sp)}" for n, sp in zip(nodes, sps) if sp) or "no fig2a data"
    out.append({"claim": "Error grows with the constraint range (Fig. 2a).", "evidence": ev,
                "verdict": _verdict_monotone(sps, +1)})

    # 2. error falls as nodes grow (Fig. 2c).
    c = by["fig2c"]
    sp = _spearman(c, "nodes")
    out.append({"claim": "Error falls as the number of output nodes grows (Fig. 2c).",
                "evidence": _fmt_rho(sp) if sp else "no fig2c data", "verdict": _verdict_monotone([sp], -1)})

    # 3. error falls as patterns grow, with diminishing returns (Fig. 2b).
    b = by["fig2b"]
    nodes_b = sorted({r["nodes"] for r in b})
    parts, sps_b, atts = [], [], []
    for n in nodes_b:
        sub = [r for r in b if r["nodes"] == n]
        sp_n, att = _spearman(sub, "patterns"), _attenuation(sub, "patterns")
        sps_b.append(sp_n)
        atts.append(att)
        if sp_n and att:
            parts.append(f"{n} nodes: {_fmt_rho(sp_n)}, {_att_text(att, 'patterns')}")
    v = _verdict_monotone(sps_b, -1)
    if v != "insufficient data":
        dim = [bool(att and _attenuates(att)) for att in atts]
        if v == "holds" and not all(dim):
            v = "partly holds" if any(dim) else "falls, but without diminishing returns"
    out.append({"claim": "Error falls as the number of training patterns grows, with diminishing returns (Fig. 2b).",
                "evidence": "; ".join(parts) or "no fig2b data", "verdict": v})

    # 4. error falls as boundary density grows, attenuating (Fig. 2d).
    d = by["fig2d"]
    sp, att = _spearman(d, "boundary_ratio"), _attenuation(d, "boundary_ratio")
    v = _verdict_monotone([sp], -1)
    if v == "holds" and att and not _attenuates(att):
        v = "falls, but does not attenuate"
    ev = (_fmt_rho(sp) + (f"; {_att_text(att, 'boundary ratio')}" if att else "")) if sp else "no fig2d data"
    out.append({"claim": "Error falls as the density of boundary patterns grows, and the gain attenuates (Fig. 2d).",
                "evidence": ev, "verdict": v})

    # 5. the headline number.
    h = [r for r in rows if r["nodes"] == 900 and r["patterns"] == 5000 and r["range_deg"] == 90
         and r["boundary_ratio"] is None]
    seen, hh = set(), []
    for r in h:  # one run may appear under several panels
        if (r["config"], r["rep"]) not in seen:
            seen.add((r["config"], r["rep"]))
            hh.append(r)
    if hh:
        rms = np.mean([r["e3_rms"] for r in hh])
        mean = np.mean([r["e3_mean"] for r in hh])
        # The paper does not say mean or RMS; RMS is the reading the
        # foundation's acceptance holds to 15%. Both are shown.
        v = "holds" if abs(rms / PAPER_E3 - 1) <= HEADLINE_BAND else "does not hold"
        ev = (f"{len(hh)} runs: 3D error RMS {rms:.3e} ({rms / PAPER_E3 - 1:+.1%} from 5.63e-2), "
              f"mean {mean:.3e} ({mean / PAPER_E3 - 1:+.1%}); holds when the RMS is within "
              f"{HEADLINE_BAND:.0%}")
    else:
        v, ev = "insufficient data", "no run at 900 nodes, 5000 patterns, 90 degrees"
    out.append({"claim": "Headline: 900 nodes, 5000 patterns, 90 degrees give a 3D error of 5.63e-2.",
                "evidence": ev, "verdict": v})
    return out


def _headline_table(rows):
    keys = ("e3_mean", "e3_rms", "valid_e3_mean", "invalid_e3_mean", "mse", "mse_per_component", "epochs", "seconds")
    h = {(r["config"], r["rep"]): r for r in rows if r["nodes"] == 900 and r["patterns"] == 5000
         and r["range_deg"] == 90 and r["boundary_ratio"] is None}
    if not h:
        return []
    out = []
    for k in keys:
        v = np.array([r[k] for r in h.values()], dtype=float)
        out.append((k, v.mean(), v.std(ddof=1) if len(v) > 1 else 0.0, len(v)))
    return out


def _machine():
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}"


def _versions():
    import scipy

    matplotlib = import_optional("matplotlib", extra="paper", purpose="The Figure 2 report")
    return f"jointsom {__version__}, Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, matplotlib {matplotlib.__version__}"


def _compare_results(out: Path) -> list[dict]:
    import json

    found = []
    for p in sorted(out.glob("compare-*.json")):
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and "methods" in doc and "region" in doc:
            found.append(doc)
    return found


def _motion_result(out: Path):
    import json

    p = out / "motion.json"
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and "datasets" in doc else None


def build_report(out, rows=None, *, meta=None) -> dict:
    """Figures, ``report.md`` and ``report.html`` in folder ``out`` from
    ``out/results.csv`` (or the given typed ``rows``). Returns the claims."""
    out = Path(out)
    if rows is None:
        rows = [parse_row(r) for r in CsvLog(out / "results.csv", RESULT_FIELDS).read_rows()]
    meta = dict(meta or {})
    panels = [p for p in EXPERIMENTS if any(r["experiment"] == p for r in rows)]
    for p in panels:
        figure2_panel([r for r in rows if r["experiment"] == p], p, out / f"{p}.png", out / f"{p}.svg")
    cl = claims(rows)
    head = _headline_table(rows)
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    config_lines = [
        f"- Date: {now}",
        f"- Machine: {_machine()}",
        f"- Versions: {_versions()}",
        f"- Runs in results.csv: {len(rows)} rows over panels {', '.join(panels) or 'none'}",
        "- Protocol: the one in docs/paper-reproduction.md (paper Table 1 schedule, "
        "uniform-by-area cap training data, 20,000 fresh uniform-sphere test directions per run, ideal = Lee's cone clamp); "
        "not varied: 900 nodes, 5000 patterns, 90 degrees.",
    ] + [f"- {k}: {v}" for k, v in meta.items()]

    md = ["# jointsom: Figure 2 of Jenkins & Dacey, reproduced", "", "## Configuration", "", *config_lines, ""]
    md += ["## Headline (900 nodes, 5000 patterns, 90 degrees)", ""]
    if head:
        md += ["| metric | mean | sd | runs |", "| --- | ---: | ---: | ---: |"]
        md += [f"| {k} | {m:.4g} | {s:.2g} | {n} |" for k, m, s, n in head]
        md += ["", f"Paper: 3D error 5.63e-2 (mean or RMS not stated).", ""]
    else:
        md += ["No run at the headline configuration.", ""]
    md += ["## Claims", "", "| claim | evidence | verdict |", "| --- | --- | --- |"]
    md += [f"| {c['claim']} | {c['evidence']} | **{c['verdict']}** |" for c in cl]
    md += ["", f"Verdicts: a trend 'holds' when the Spearman rank correlation of the per-run errors with the "
           f"varied quantity has the claimed sign with p < {ALPHA}; 'attenuates' when the first step's "
           "improvement of the mean error exceeds the last step's (or the last step improves nothing); "
           f"the headline holds when the mean RMS 3D error is within {HEADLINE_BAND:.0%} of 5.63e-2.", ""]
    md += ["## Panels", ""]
    for p in panels:
        md += [f"### {PANELS[p][4]}", "", f"![{p}]({p}.png)", "", f"[SVG]({p}.svg)", ""]
    compares = _compare_results(out)
    cmp_keys = ("e3_mean", "e3_rms", "angle_deg_mean", "valid_changed", "invalid_accepted", "us_per_query")
    if compares:
        md += ["## Beyond the paper: learned constraint against the baselines", "",
               "From `jointsom compare --region R --reps N --out DIR` (files compare-R.json and compare-R.png).", ""]
        for c in compares:
            md += [f"### {c['region']} ({c['reps']} seeds, {c['n_train']} training, {c['n_test']} test orientations)", "",
                   "| method | " + " | ".join(cmp_keys) + " |", "| --- |" + " ---: |" * len(cmp_keys)]
            md += [f"| {m} | " + " | ".join(f"{v[k]:.4g}" for k in cmp_keys) + " |" for m, v in c["methods"].items()]
            if (out / f"compare-{c['region']}.png").exists():
                md += ["", f"![compare-{c['region']}](compare-{c['region']}.png)"]
            md += [""]
    motion = _motion_result(out)
    if motion is not None:
        md += motion_markdown(motion)
    text_md = "\n".join(md) + "\n"

    def img(p):
        data = base64.b64encode((out / f"{p}.png").read_bytes()).decode()
        return f'<img alt="{p}" src="data:image/png;base64,{data}" style="max-width:100%">'

    h = ["<!doctype html><html><head><meta charset='utf-8'><title>jointsom Figure 2 report</title>",
         "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse}"
         "td,th{border:1px solid #ccc;padding:4px 8px;vertical-align:top}</style></head><body>",
         "<h1>jointsom: Figure 2 of Jenkins &amp; Dacey, reproduced</h1><h2>Configuration</h2><ul>"]
    h += [f"<li>{html.escape(line[2:])}</li>" for line in config_lines]
    h += ["</ul><h2>Headline (900 nodes, 5000 patterns, 90 degrees)</h2>"]
    if head:
        h += ["<table><tr><th>metric</th><th>mean</th><th>sd</th><th>runs</th></tr>"]
        h += [f"<tr><td>{k}</td><td>{m:.4g}</td><td>{s:.2g}</td><td>{n}</td></tr>" for k, m, s, n in head]
        h += ["</table><p>Paper: 3D error 5.63e-2 (mean or RMS not stated).</p>"]
    h += ["<h2>Claims</h2><table><tr><th>claim</th><th>evidence</th><th>verdict</th></tr>"]
    h += [f"<tr><td>{html.escape(c['claim'])}</td><td>{html.escape(c['evidence'])}</td>"
          f"<td><b>{html.escape(c['verdict'])}</b></td></tr>" for c in cl]
    h += ["</table><h2>Panels</h2>"]
    for p in panels:
        h += [f"<h3>{html.escape(PANELS[p][4])}</h3>", img(p)]
    if compares:
        h += ["<h2>Beyond the paper: learned constraint against the baselines</h2>"]
        for c in compares:
            h += [f"<h3>{html.escape(c['region'])} ({c['reps']} seeds)</h3><table><tr><th>method</th>"
                  + "".join(f"<th>{k}</th>" for k in cmp_keys) + "</tr>"]
            h += ["<tr><td>" + html.escape(m) + "</td>" + "".join(f"<td>{v[k]:.4g}</td>" for k in cmp_keys) + "</tr>"
                  for m, v in c["methods"].items()]
            h += ["</table>"]
            if (out / f"compare-{c['region']}.png").exists():
                h += [img(f"compare-{c['region']}")]
    if motion is not None:
        h += ["<h2>Recorded motion: held-out recall against volume</h2>",
              "<pre>" + html.escape("\n".join(motion_markdown(motion)[2:-4])) + "</pre>"]
        for p in ("motion-curves", "motion-sparse"):
            if (out / f"{p}.png").exists():
                h += [img(p)]
    h += ["</body></html>"]
    with atomic_write(out / "report.md", "w", encoding="utf-8") as f:
        f.write(text_md)
    with atomic_write(out / "report.html", "w", encoding="utf-8") as f:
        f.write("\n".join(h) + "\n")
    return {"claims": cl, "panels": panels}
