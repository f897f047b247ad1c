"""The HTML violation report of a skeleton (``jointsom report ... --html``).

One self-contained page: a header (files, frames, flagged joints, limit
statuses), the ranking as a table, a timeline per flagged joint of the
degrees its rotations lie outside its limit and sphere plots of the worst
joints' limb directions. The images are PNG data URIs drawn by
:mod:`jointsom.plots` (matplotlib, ``pip install jointsom[plot]``) and
stored with a 64-colour palette; the page loads nothing from anywhere (its
Content-Security-Policy forbids it) and its one inline script only counts
the images that decoded whole (``<span id="images-status">``).

It stays light on long takes: every timeline is downsampled to at most
``max_points`` points by per-bin maxima (:func:`jointsom.plots.downsample_max`,
so no peak is lost), sphere clouds are subsampled (seeded), only the
``max_timelines`` worst joints get a timeline (the page names the others)
and each lists its first runs only. A synthetic report of 17 takes
(72,012 frames), 100 joints and 40 flagged ones (three with 34,000
one-frame runs each), drawn as 30 timelines and 5 sphere plots, measures
1.29 MB.
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import math
from collections import Counter
from pathlib import Path

import numpy as np

from . import plots
from .io import atomic_write

__all__ = ["write_report_html", "render_report_html", "MAX_TIMELINES", "MAX_POINTS"]

#: Flagged joints that get a timeline image, worst first.
MAX_TIMELINES = 30
#: Most points of one timeline, over all files.
MAX_POINTS = 1500
#: Runs listed under each timeline.
MAX_RUNS_LISTED = 40

_STATUSES = ("learned", "static", "root", "skipped")

_STYLE = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: #222; max-width: 1080px; margin: 24px auto; padding: 0 16px; }
h1 { font-size: 22px; margin: 0 0 6px; }
h2 { font-size: 17px; margin: 28px 0 8px; border-bottom: 1px solid #ddd; padding-bottom: 4px; }
.summary { display: flex; flex-wrap: wrap; gap: 10px; margin: 12px 0; }
.card { border: 1px solid #e3e3e3; border-radius: 6px; padding: 8px 12px; background: #fafafa; }
.card b { display: block; font-size: 20px; }
.card.bad b { color: #b2182b; }
table { border-collapse: collapse; width: 100%; font-size: 13px; }
th, td { padding: 4px 8px; border-bottom: 1px solid #eee; text-align: left; vertical-align: top; }
th { background: #f3f3f3; position: sticky; top: 0; }
td.n, th.n { text-align: right; font-variant-numeric: tabular-nums; }
tr.flagged td.pct { color: #b2182b; font-weight: 600; }
ol.compact { columns: 4 200px; font-size: 13px; color: #444; }
ol.compact .st { color: #888; font-size: 11px; }
figure { margin: 14px 0 22px; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 13px; color: #333; }
details { margin: 4px 0; font-size: 13px; }
summary { cursor: pointer; color: #245; }
.files { font-size: 13px; }
.muted { color: #777; font-size: 12px; }
code { font-size: 12px; }
#images-status.ok { color: #2a7d2a; }
#images-status.bad { color: #b2182b; font-weight: 600; }
"""

# Counts the images that decoded whole: the figures are opaque, so a
# transparent last pixel means the PNG ended early (a browser shows a
# truncated PNG as far as it goes). The Chromium test reads the result.
_SCRIPT = """
window.addEventListener("load", function () {
  var imgs = document.images, ok = 0;
  var c = document.createElement("canvas");
  c.width = c.height = 1;
  var g = c.getContext("2d", {willReadFrequently: true});
  for (var i = 0; i < imgs.length; i++) {
    var im = imgs[i];
    if (!im.complete || im.naturalWidth === 0) continue;
    try {
      g.clearRect(0, 0, 1, 1);
      g.drawImage(im, im.naturalWidth - 1, im.naturalHeight - 1, 1, 1, 0, 0, 1, 1);
      if (g.getImageData(0, 0, 1, 1).data[3] === 255) ok++;
    } catch (e) {}
  }
  var s = document.getElementById("images-status");
  s.textContent = "loaded " + ok + " of " + imgs.length + " images";
  s.className = ok === imgs.length ? "ok" : "bad";
});
"""


def _csp_hash(text):
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode("ascii") + "'"


def _e(text):
    return html.escape(str(text), quote=True)


def _png(draw, *args, **kwargs):
    """(data URI, width, height) of a figure drawn into memory."""
    buf = io.BytesIO()
    draw(buf, *args, **kwargs)
    # A 64-colour palette: a third of the size of matplotlib's RGBA PNG
    # and no visible loss on these flat-coloured figures. Pillow is a
    # dependency of matplotlib, so it is here whenever drawing worked.
    from PIL import Image

    buf.seek(0)
    with Image.open(buf) as im:
        small = im.convert("RGB").quantize(colors=64, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    out = io.BytesIO()
    small.save(out, format="PNG", optimize=True)
    data = out.getvalue()
    # PNG IHDR: width and height, big-endian, at bytes 16..24.
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii"), w, h


def _check(report, timelines, frame_times, spheres):
    """The arrays as float arrays, or a ValueError saying what is wrong."""
    for key in ("frames", "files", "ranking", "joints"):
        if key not in report:
            raise ValueError(f"The report has no {key!r} entry: expected the report JSON of jointsom report "
                             f"(keys frames, files, ranking, joints), got keys {sorted(report)}.")
    files = list(report["files"])
    if len(frame_times) != len(files):
        raise ValueError(f"Expected one frame time per file ({len(files)} files), got {len(frame_times)}.")
    dt = [float(t) for t in frame_times]
    if not all(math.isfinite(t) and t > 0 for t in dt):
        raise ValueError(f"Frame times must be positive seconds per frame, got {dt}.")
    lines = {}
    for name, per_file in timelines.items():
        if name not in report["joints"]:
            raise ValueError(f"Timeline of joint {name!r}, which the report does not list.")
        per_file = [np.asarray(s, dtype=float) for s in per_file]
        if len(per_file) != len(files):
            raise ValueError(f"Joint {name!r}: expected one timeline per file ({len(files)}), got {len(per_file)}.")
        for i, s in enumerate(per_file):
            if s.ndim != 1 or not np.all(np.isfinite(s)) or (len(s) and s.min() < 0):
                raise ValueError(f"Joint {name!r}, file {i}: expected finite degrees outside the limit (>= 0), "
                                 f"one per frame, shape (n,); got shape {s.shape}"
                                 + ("" if s.ndim != 1 or not len(s) else f", values {s.min():.3g} to {s.max():.3g}")
                                 + ".")
        lines[name] = per_file
    clouds = {}
    for name, sp in spheres.items():
        if name not in report["joints"]:
            raise ValueError(f"Sphere plot of joint {name!r}, which the report does not list.")
        got = {}
        for key in ("train", "flagged"):
            v = np.asarray(sp.get(key, np.zeros((0, 3))), dtype=float)
            if v.size == 0:
                v = v.reshape(0, 3)
            elif v.shape == (3,):  # one direction, as limbs() of one rotation returns it
                v = v[None]
            if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
                raise ValueError(f"Joint {name!r}: expected {key!r} limb directions of shape (n, 3), finite; "
                                 f"got shape {v.shape}.")
            got[key] = v
        w = sp.get("worst")
        if w is not None:
            w = np.asarray(w, dtype=float)
            if w.shape != (3,) or not np.all(np.isfinite(w)):
                raise ValueError(f"Joint {name!r}: expected the worst limb direction of shape (3,), finite; "
                                 f"got shape {w.shape}.")
        got["worst"] = w
        clouds[name] = got
    return files, dt, lines, clouds


def _seconds(s):
    return f"{s:,.2f} s" if s < 600 else f"{s / 60:,.1f} min"


def _file_index(worst, files):
    """Index of the worst frame's file (the report names it)."""
    if not worst:
        return None
    f = worst["file"]
    if isinstance(f, (int, np.integer)):
        return int(f)
    return files.index(f) if f in files else None


def _worst_cell(worst, files, dt):
    if not worst:
        return "<td>&ndash;</td>"
    fi, frame = _file_index(worst, files), int(worst["frame"])
    if fi is None:
        where, tip = _e(worst["file"]), _e(worst["file"])
    else:
        where, tip = f"#{fi + 1}, {frame * dt[fi]:.2f} s", _e(files[fi])
    return (f"<td class='n' title='{tip}'>{float(worst['outside_deg']):.1f}&deg; "
            f"<span class='muted'>frame {frame:,} (file {where})</span></td>")


def _plural(count, word):
    return f"{count:,} {word}{'' if count == 1 else 's'}"


def _header(title, report, files, dt, lengths, ranking, flagged):
    statuses = Counter(j.get("status", "?") for j in report["joints"].values())
    limits = " &middot; ".join(f"{statuses[s]} {s}" for s in _STATUSES if statuses[s]) + "".join(
        f" &middot; {c} {_e(s)}" for s, c in sorted(statuses.items()) if s not in _STATUSES)
    cards = [("frames", f"{int(report['frames']):,}", ""),
             ("joints flagged", f"{len(flagged)} of {len(ranking)}", " bad" if flagged else ""),
             ("worst joint", _e(flagged[0]) if flagged else "none", " bad" if flagged else ""),
             ("limits", limits or "none", "")]
    h = [f"<h1>{_e(title)}</h1>",
         f"<p class='muted'>{_plural(len(files), 'file')}, {_plural(int(report['frames']), 'frame')}; a frame is "
         "flagged when a joint's rotation lies outside its learned limit (degrees outside: 0 inside).</p>",
         "<div class='summary'>" + "".join(f"<div class='card{cls}'><b>{v}</b>{_e(k)}</div>" for k, v, cls in cards)
         + "</div>",
         f"<details class='files'{' open' if len(files) <= 6 else ''}><summary>{_plural(len(files), 'file')}"
         "</summary><ol>"]
    for i, f in enumerate(files):
        extra = f", {lengths[i]:,} frames, {_seconds(lengths[i] * dt[i])}" if lengths else ""
        h.append(f"<li><code>{_e(f)}</code> <span class='muted'>({1 / dt[i]:.4g} fps{extra})</span></li>")
    h.append("</ol></details>")
    return h


def _ranking(joints, ranking, flagged, anchor, files, dt):
    quiet = [n for n in ranking if n not in set(flagged)]
    unranked = [n for n in joints if n not in set(ranking)]
    h = ["<section id='ranking'><h2>Ranking</h2>"]
    if flagged:
        h.append("<table><thead><tr><th class='n'>#</th><th>joint</th><th>status</th><th class='n'>frames</th>"
                 "<th class='n'>invalid frames</th><th class='n'>invalid</th><th class='n'>worst</th>"
                 "<th class='n'>runs</th></tr></thead><tbody>")
        for k, n in enumerate(flagged):
            j = joints[n]
            name = f"<a href='#{anchor[n]}'>{_e(n)}</a>" if n in anchor else _e(n)
            h.append(f"<tr class='flagged'><td class='n'>{k + 1}</td><td class='joint'>{name}</td>"
                     f"<td>{_e(j.get('status', ''))}</td><td class='n'>{int(j.get('frames', 0)):,}</td>"
                     f"<td class='n'>{int(j.get('invalid_frames', 0)):,}</td>"
                     f"<td class='n pct'>{100 * float(j.get('invalid_fraction', 0.0)):.2f}%</td>"
                     f"{_worst_cell(j.get('worst'), files, dt)}<td class='n'>{len(j.get('runs', [])):,}</td></tr>")
        h.append("</tbody></table>")
    else:
        h.append("<p>No joint has a frame outside its limit.</p>")
    if quiet:
        h.append(f"<details><summary>{_plural(len(quiet), 'joint')} with no invalid frame</summary>"
                 f"<ol class='compact' start='{len(flagged) + 1}'>")
        h += [f"<li><span class='joint'>{_e(n)}</span> <span class='st'>{_e(joints[n].get('status', ''))}</span>"
              "</li>" for n in quiet]
        h.append("</ol></details>")
    if unranked:
        h.append(f"<details><summary>{_plural(len(unranked), 'joint')} not checked</summary><p class='muted'>"
                 + ", ".join(f"{_e(n)} ({_e(joints[n].get('status', ''))})" for n in unranked) + "</p></details>")
    h.append("</section>")
    return h


def _timeline(name, j, series, anchor, files, dt, max_points):
    w = j.get("worst")
    fi = _file_index(w, files)
    worst = None if fi is None else (fi, int(w["frame"]), float(w["outside_deg"]))
    runs = j.get("runs", [])
    uri, pw, ph = _png(plots.violation_timeline, series, dt, runs=runs, worst=worst, files=files,
                       max_points=max_points)
    caption = (f"<b>{_e(name)}</b> ({_e(j.get('status', ''))}): {100 * float(j.get('invalid_fraction', 0)):.2f}% "
               f"invalid ({int(j.get('invalid_frames', 0)):,} of {int(j.get('frames', 0)):,} frames) in "
               f"{_plural(len(runs), 'run')}")
    if worst is not None:
        caption += f"; worst {worst[2]:.1f}&deg; at frame {worst[1]:,} ({worst[1] * dt[fi]:.2f} s) of file #{fi + 1}"
    h = [f"<figure id='{anchor}'><img src='{uri}' width='{pw}' height='{ph}' "
         f"alt='degrees outside the limit of {_e(name)} over time'><figcaption>{caption}."]
    if runs:
        h.append("<details><summary>runs</summary><table><thead><tr><th class='n'>file</th>"
                 "<th class='n'>first frame</th><th class='n'>last frame</th><th class='n'>from</th>"
                 "<th class='n'>to</th></tr></thead><tbody>")
        for f, a, b in runs[:MAX_RUNS_LISTED]:
            f, a, b = int(f), int(a), int(b)
            h.append(f"<tr><td class='n' title='{_e(files[f])}'>#{f + 1}</td><td class='n'>{a:,}</td>"
                     f"<td class='n'>{b:,}</td><td class='n'>{a * dt[f]:.2f} s</td>"
                     f"<td class='n'>{(b + 1) * dt[f]:.2f} s</td></tr>")
        h.append("</tbody></table>")
        if len(runs) > MAX_RUNS_LISTED:
            h.append(f"<p class='muted'>and {len(runs) - MAX_RUNS_LISTED:,} more runs (all in the JSON report).</p>")
        h.append("</details>")
    h.append("</figcaption></figure>")
    return h


def _sphere(name, cloud, seed):
    uri, pw, ph = _png(plots.limb_directions_plot, cloud["train"], cloud["flagged"], cloud["worst"],
                       random_state=seed)
    return [f"<figure><img src='{uri}' width='{pw}' height='{ph}' alt='limb directions of {_e(name)}'>"
            f"<figcaption><b>{_e(name)}</b>: limb directions of {_plural(len(cloud['train']), 'training frame')} "
            f"and {_plural(len(cloud['flagged']), 'flagged frame')}</figcaption></figure>"]


def render_report_html(report, timelines, frame_times, spheres, *, title=None,
                       max_timelines=MAX_TIMELINES, max_points=MAX_POINTS):
    """The page of :func:`write_report_html`, as a string."""
    files, dt, lines, clouds = _check(report, timelines, frame_times, spheres)
    joints = report["joints"]
    ranking = [n for n in report["ranking"] if n in joints]
    flagged = [n for n in ranking if joints[n].get("invalid_frames", 0) > 0]
    drawn = [n for n in flagged if n in lines][: max(0, int(max_timelines))]
    not_drawn = [n for n in flagged if n not in set(drawn)]
    anchor = {n: f"j{i}" for i, n in enumerate(drawn)}
    lengths = next(([len(s) for s in lines[n]] for n in lines), None)
    title = title or "jointsom: joint-limit violations"

    h = _header(title, report, files, dt, lengths, ranking, flagged)
    h += _ranking(joints, ranking, flagged, anchor, files, dt)
    if flagged:
        h.append("<section id='timelines'><h2>Degrees outside the limit over time</h2>")
        h.append(f"<p class='muted'>Each line is the per-bin maximum of at most {int(max_points):,} bins (no peak "
                 "is lost); shaded bands are runs of invalid frames, dotted lines separate the files "
                 "(numbered as above).</p>")
        if not_drawn:
            h.append(f"<p>{len(drawn)} of {len(flagged)} flagged joints drawn; {len(not_drawn)} left out: "
                     + ", ".join(_e(n) for n in not_drawn) + ".</p>")
        for n in drawn:
            h += _timeline(n, joints[n], lines[n], anchor[n], files, dt, max_points)
        h.append("</section>")
    sphere_names = [n for n in ranking if n in clouds] + [n for n in clouds if n not in set(ranking)]
    if sphere_names:
        h.append("<section id='spheres'><h2>Limb directions of the worst joints</h2>")
        h.append("<p class='muted'>Where the bone points: grey, the training frames; red, the flagged frames; "
                 "the star, the worst frame. Left, a map about the mean training direction (distance from the "
                 "centre = angle); right, the sphere. Large clouds are subsampled. A flagged frame can point "
                 "inside the grey cloud when its twist about the bone is what lies outside.</p>")
        for k, n in enumerate(sphere_names):
            h += _sphere(n, clouds[n], k)
        h.append("</section>")

    images = len(drawn) + len(sphere_names)
    h.append(f"<p class='muted'>Written by jointsom. <span id='images-status'>{images} images "
             "(not counted: scripts are off)</span></p>")
    csp = (f"default-src 'none'; img-src data:; style-src {_csp_hash(_STYLE)}; script-src {_csp_hash(_SCRIPT)}; "
           "base-uri 'none'; form-action 'none'")
    head = ("<!doctype html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<meta http-equiv='Content-Security-Policy' content=\"{csp}\">"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>{_e(title)}</title><style>{_STYLE}</style></head><body>\n")
    return head + "\n".join(h) + f"\n<script>{_SCRIPT}</script>\n</body></html>\n"


def write_report_html(path, report, timelines, frame_times, spheres, *, title=None,
                      max_timelines=MAX_TIMELINES, max_points=MAX_POINTS):
    """Write the violation report of ``jointsom report --html`` to ``path``.

    Parameters
    ----------
    path : str or path-like
        The page, written atomically (nothing is written if drawing fails).
    report : dict
        The JSON report: ``frames``, ``files``, ``ranking`` (joints by
        invalid fraction, highest first) and ``joints`` (per joint:
        ``status``, ``frames``, ``invalid_frames``, ``invalid_fraction``,
        ``worst`` ``{file, frame, outside_deg}`` or None, ``runs``
        ``[[file_index, first_frame, last_frame], ...]``, last inclusive).
    timelines : dict of str to list of ndarray
        Per flagged joint, one array per file: degrees outside the limit
        of each frame (0 where valid, >= 0).
    frame_times : list of float
        Seconds per frame of each file.
    spheres : dict of str to dict
        For the joints to draw on the sphere: ``train`` (n, 3) and
        ``flagged`` (m, 3) unit limb directions, ``worst`` (3,).
    title : str, optional
        The page's title.
    max_timelines : int, default=30
        Flagged joints that get a timeline, worst first; the page names
        the ones left out.
    max_points : int, default=1500
        Most points of one timeline (per-bin maxima).

    Raises
    ------
    ValueError
        Inputs that do not fit the report (a timeline per file, finite
        degrees >= 0, directions of shape (n, 3)).
    jointsom.errors.MissingDependencyError
        matplotlib is not installed (``pip install 'jointsom[plot]'``).
    """
    page = render_report_html(report, timelines, frame_times, spheres, title=title,
                              max_timelines=max_timelines, max_points=max_points)
    with atomic_write(Path(path), "w", encoding="utf-8") as f:
        f.write(page)
