"""The HTML violation report (jointsom.report_html): the page's content,
escaping, the peak-keeping downsampling, its size on long takes, and the
page as headless Chromium renders it."""

import base64
import html
import io
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser

import numpy as np
import pytest
from PIL import Image  # matplotlib's own dependency (requirements-dev.txt)

from jointsom.errors import MissingDependencyError
from jointsom.plots import downsample_max, violation_timeline
from jointsom.report_html import MAX_TIMELINES, write_report_html

FPS = 60.0


# -- synthetic reports, computed here from the timelines with numpy --------------------------


def _runs(mask):
    """(first, last) frames, last inclusive, of each run of True."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def synthetic_report(rng, *, n_files, frames, names, n_flagged, n_flicker=0, n_spheres=5):
    """(report, timelines, frame_times, spheres) for joints ``names``: the
    first joints of a shuffled order are flagged with bumps of up to 30
    degrees, ``n_flicker`` of them with thousands of one-frame runs."""
    files = [f"take_{i:02d}.bvh" for i in range(n_files)]
    n = len(names)
    assert n >= 12
    statuses = ["learned"] * (n - 12) + ["static"] * 9 + ["root"] + ["skipped"] * 2
    order = rng.permutation([k for k in range(n) if statuses[k] in ("learned", "static")])
    flagged = set(order[:n_flagged].tolist())
    flicker = set(order[:n_flicker].tolist())
    total = n_files * frames
    joints, timelines = {}, {}
    for k, name in enumerate(names):
        joints[name] = {"status": statuses[k], "frames": 0 if statuses[k] == "skipped" else total,
                        "invalid_frames": 0, "invalid_fraction": 0.0, "worst": None, "runs": []}
        if k not in flagged:
            continue
        per = []
        for _ in range(n_files):
            x = np.zeros(frames)
            for _ in range(int(rng.integers(1, 6))):
                a, length = int(rng.integers(0, frames - 200)), int(rng.integers(1, 200))
                x[a:a + length] = np.maximum(x[a:a + length], rng.uniform(0.5, 30.0) * np.sin(
                    np.linspace(0.0, np.pi, length + 2)[1:-1]))
            if k in flicker:
                x[::2] = np.maximum(x[::2], rng.uniform(0.01, 0.5, len(x[::2])))
            per.append(x)
        timelines[name] = per
        invalid = sum(int((x > 0).sum()) for x in per)
        fi = int(np.argmax([x.max() for x in per]))
        fr = int(np.argmax(per[fi]))
        runs = [[f, int(a), int(b)] for f, x in enumerate(per) for a, b in zip(*_runs(x > 0))]
        joints[name].update(invalid_frames=invalid, invalid_fraction=invalid / total, runs=runs,
                            worst={"file": files[fi], "frame": fr, "outside_deg": float(per[fi][fr])})
    ranked = [nm for nm in names if joints[nm]["status"] in ("learned", "static")]
    ranking = sorted(ranked, key=lambda nm: -joints[nm]["invalid_fraction"])
    spheres = {}
    for name in [nm for nm in ranking if joints[nm]["invalid_frames"]][:n_spheres]:
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        train = c + 0.25 * rng.normal(size=(total, 3))
        train /= np.linalg.norm(train, axis=1, keepdims=True)
        flag = c + 0.6 * rng.normal(size=(joints[name]["invalid_frames"], 3))
        flag /= np.linalg.norm(flag, axis=1, keepdims=True)
        spheres[name] = {"train": train, "flagged": flag, "worst": flag[0]}
    report = {"frames": total, "files": files, "ranking": ranking, "joints": joints}
    return report, timelines, [1.0 / FPS] * n_files, spheres


class _Page(HTMLParser):
    """The texts of elements with class ``joint`` inside ``<section
    id=ranking>``, every ``<img>``'s attributes, and every element's text."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.ranking_names, self.images, self.cards = [], [], []
        self._stack, self._in_ranking, self._grab, self._card = [], False, None, None
        self.text = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a)
            return
        self._stack.append((tag, a))
        classes = (a.get("class") or "").split()
        if tag == "section" and a.get("id") == "ranking":
            self._in_ranking = True
        if self._in_ranking and "joint" in classes:
            self._grab = (len(self._stack), [])
        if "card" in classes:
            self._card = (len(self._stack), [])

    def handle_endtag(self, tag):
        if not self._stack:
            return
        depth = len(self._stack)
        if self._grab and self._grab[0] == depth:
            self.ranking_names.append("".join(self._grab[1]))
            self._grab = None
        if self._card and self._card[0] == depth:
            self.cards.append(" ".join(" ".join(self._card[1]).split()))
            self._card = None
        t, _ = self._stack.pop()
        if t == "section":
            self._in_ranking = False

    def handle_data(self, data):
        self.text.append(data)
        if self._grab:
            self._grab[1].append(data)
        if self._card:
            self._card[1].append(data)


def parse(page):
    p = _Page()
    p.feed(page)
    p.close()
    return p


@pytest.fixture(scope="module")
def long_report(tmp_path_factory):
    """17 takes of 4,236 frames (72,012), 100 joints, 40 flagged (3 with
    thousands of one-frame runs), 5 sphere plots: the page and its inputs."""
    rng = np.random.default_rng(20240601)
    names = [f"CC_Base_J{i:03d}" for i in range(100)]
    inputs = synthetic_report(rng, n_files=17, frames=4236, names=names, n_flagged=40, n_flicker=3)
    path = tmp_path_factory.mktemp("long") / "report.html"
    write_report_html(path, *inputs, title="Seventeen takes")
    return path, inputs


HOSTILE = "</script><script>alert('x')</script><img src=x onerror=alert(1)> $\\alpha$ & \"Knee\""
HOSTILE_FILE = "<b>take</b> & 'one' $\\frac$.bvh"


@pytest.fixture(scope="module")
def hostile_report(tmp_path_factory):
    """A small report whose worst joint and a file are named with markup."""
    rng = np.random.default_rng(7)
    names = [f"L_Joint{i}" for i in range(20)]
    inputs = synthetic_report(rng, n_files=2, frames=900, names=names, n_flagged=4, n_spheres=2)
    report, timelines, frame_times, spheres = inputs
    worst = report["ranking"][0]
    rename = {worst: HOSTILE}
    report["ranking"] = [rename.get(n, n) for n in report["ranking"]]
    report["joints"] = {rename.get(n, n): j for n, j in report["joints"].items()}
    timelines = {rename.get(n, n): v for n, v in timelines.items()}
    spheres = {rename.get(n, n): v for n, v in spheres.items()}
    # limbs() of a single rotation is one (3,) direction.
    one = [n for n in spheres if n != HOSTILE][0]
    spheres[one]["flagged"] = spheres[one]["flagged"][0]
    old = report["files"][0]
    report["files"][0] = HOSTILE_FILE
    for j in report["joints"].values():
        if j["worst"] and j["worst"]["file"] == old:
            j["worst"]["file"] = HOSTILE_FILE
    path = tmp_path_factory.mktemp("hostile") / "report.html"
    write_report_html(path, report, timelines, frame_times, spheres)
    return path, (report, timelines, frame_times, spheres)


# -- downsampling --------------------------------------------------------------------------


def test_downsampling_keeps_a_single_frame_spike_of_a_72000_frame_series():
    rng = np.random.default_rng(3)
    v = rng.uniform(0.0, 0.2, 72_000)
    v[41_337] = 17.5
    frames, peaks = downsample_max(v, 1500)
    assert len(frames) <= 1500
    assert peaks.max() == 17.5 and frames[np.argmax(peaks)] == 41_337


@pytest.mark.parametrize("n,max_points", [(1, 1500), (1500, 1500), (1501, 1500), (72_000, 1500),
                                          (72_001, 1500), (9_999, 7), (50, 1)])
def test_downsampling_is_the_maximum_of_each_bin_of_equal_width(n, max_points):
    rng = np.random.default_rng(n)
    v = rng.standard_normal(n)
    frames, peaks = downsample_max(v, max_points)
    width = max(1, -(-n // max_points))
    expected = np.array([v[a:a + width].max() for a in range(0, n, width)])
    assert len(frames) <= max_points
    np.testing.assert_array_equal(peaks, expected)
    np.testing.assert_array_equal(v[frames], peaks)
    np.testing.assert_array_equal(frames // width, np.arange(len(expected)))


def test_the_timeline_image_shows_a_one_frame_spike_of_a_long_take():
    series = [np.zeros(36_000), np.zeros(36_000)]
    series[1][20_001] = 12.0
    buf = io.BytesIO()
    violation_timeline(buf, series, [1 / FPS, 1 / FPS], max_points=1500)
    rgb = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB")).astype(int)
    red = (rgb[..., 0] > 120) & (rgb[..., 1] < 90) & (rgb[..., 2] < 90)
    rows = np.flatnonzero(red.any(axis=1))
    # The zero line is a couple of rows; the spike rises most of the plot.
    assert rows.max() - rows.min() > 0.5 * rgb.shape[0], (rows.min(), rows.max(), rgb.shape)


# -- content -------------------------------------------------------------------------------


def test_the_page_names_every_ranked_joint_in_order(long_report):
    path, (report, *_) = long_report
    page = parse(path.read_text(encoding="utf-8"))
    assert page.ranking_names == report["ranking"]
    assert len(report["ranking"]) == 97


def test_the_header_counts_flagged_joints_and_limit_statuses(long_report):
    path, (report, *_) = long_report
    page = parse(path.read_text(encoding="utf-8"))
    flagged = sum(1 for n in report["ranking"] if report["joints"][n]["invalid_frames"] > 0)
    assert flagged == 40
    assert f"{flagged} of 97 joints flagged" in page.cards
    assert "88 learned · 9 static · 1 root · 2 skipped limits" in page.cards
    assert "72,012 frames" in page.cards


def test_a_joint_name_with_markup_is_shown_as_text_and_never_parsed(hostile_report):
    path, (report, timelines, _, spheres) = hostile_report
    assert HOSTILE in timelines and HOSTILE in spheres
    text = path.read_text(encoding="utf-8")
    assert text.count("<script") == 1  # the page's own
    assert "<img src=x" not in text and "<b>take</b>" not in text
    page = parse(text)
    assert page.ranking_names[0] == HOSTILE  # what a reader sees, not double-escaped
    assert all(im["src"].startswith("data:image/png;base64,") for im in page.images)
    assert any(HOSTILE in im["alt"] for im in page.images)
    assert HOSTILE_FILE in "".join(page.text)
    assert re.search(r"and 1 flagged frame(?!s)", "".join(page.text))


def test_one_image_per_flagged_joint_shown_plus_one_per_sphere_plot(long_report, hostile_report):
    path, (report, timelines, _, spheres) = long_report
    flagged = [n for n in report["ranking"] if report["joints"][n]["invalid_frames"] > 0]
    page = parse(path.read_text(encoding="utf-8"))
    assert len(flagged) > MAX_TIMELINES
    assert len(page.images) == MAX_TIMELINES + len(spheres) == 35
    left_out = flagged[MAX_TIMELINES:]
    assert f"{MAX_TIMELINES} of {len(flagged)} flagged joints drawn; {len(left_out)} left out: " \
           + ", ".join(left_out) + "." in "".join(page.text)
    for im in page.images:
        png = base64.b64decode(im["src"].split(",", 1)[1])
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert Image.open(io.BytesIO(png)).size == (int(im["width"]), int(im["height"]))

    path, (report, timelines, _, spheres) = hostile_report
    flagged = [n for n in report["ranking"] if report["joints"][n]["invalid_frames"] > 0]
    assert len(parse(path.read_text(encoding="utf-8")).images) == len(flagged) + len(spheres) == 6


def test_the_page_loads_nothing_from_outside(long_report):
    path, _ = long_report
    text = path.read_text(encoding="utf-8")
    assert re.findall(r"""(?:src|href)\s*=\s*['"](?!data:image/png;base64,|#)""", text) == []
    assert "http://" not in text and "https://" not in text
    assert "default-src 'none'" in text


def test_a_72000_frame_report_with_40_flagged_joints_stays_under_2_5_mb(long_report):
    path, (report, *_) = long_report
    assert report["frames"] == 72_012
    # Measured: about 1.2 MB (30 timelines, 5 sphere plots, three joints
    # with 35,000 runs each).
    size = path.stat().st_size
    assert size < 2.5e6, f"{size / 1e6:.2f} MB"


def test_timelines_that_do_not_fit_the_report_are_refused(tmp_path):
    rng = np.random.default_rng(1)
    report, timelines, frame_times, spheres = synthetic_report(
        rng, n_files=2, frames=300, names=[f"J{i}" for i in range(14)], n_flagged=2, n_spheres=0)
    name = next(iter(timelines))
    with pytest.raises(ValueError, match=r"expected one timeline per file \(2\), got 1"):
        write_report_html(tmp_path / "r.html", report, {name: timelines[name][:1]}, frame_times, spheres)
    bad = [timelines[name][0], -timelines[name][1]]
    with pytest.raises(ValueError, match=r"finite degrees outside the limit \(>= 0\)"):
        write_report_html(tmp_path / "r.html", report, {name: bad}, frame_times, spheres)
    assert list(tmp_path.iterdir()) == []


def test_without_matplotlib_the_page_asks_for_the_plot_extra_and_writes_nothing(tmp_path, monkeypatch):
    rng = np.random.default_rng(2)
    inputs = synthetic_report(rng, n_files=1, frames=300, names=[f"J{i}" for i in range(14)], n_flagged=2,
                              n_spheres=1)
    for m in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.setitem(sys.modules, m, None)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'jointsom\[plot\]'"):
        write_report_html(tmp_path / "r.html", *inputs)
    assert list(tmp_path.iterdir()) == []


# -- the page in a browser -----------------------------------------------------------------


def _chromium(tmp_path, *args):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.fail("Chromium is not installed; the HTML report's browser test needs it. `make test` installs it "
                    "(Debian: apt-get install -y chromium).")
    profile = tmp_path / f"profile-{len(list(tmp_path.iterdir()))}"
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--hide-scrollbars", f"--user-data-dir={profile}", "--virtual-time-budget=20000", *args]
    # A hang guard only: rendering takes seconds.
    r = subprocess.run(cmd, capture_output=True, timeout=300)
    assert r.returncode == 0, r.stderr.decode(errors="replace")[-2000:]
    return r.stdout.decode("utf-8", errors="replace")


def test_chromium_renders_the_page_with_every_image_loaded(long_report, hostile_report, tmp_path):
    path, (report, _, _, spheres) = long_report
    dom = _chromium(tmp_path, "--dump-dom", path.as_uri())
    assert re.search(r'<span id="images-status" class="ok">loaded 35 of 35 images</span>', dom), \
        re.findall(r'<span id="images-status".*?</span>', dom)
    assert len(re.findall(r'class="joint"', dom)) == len(report["ranking"])

    shot = tmp_path / "page.png"
    _chromium(tmp_path, f"--screenshot={shot}", "--window-size=1200,2400", path.as_uri())
    rgb = np.asarray(Image.open(shot).convert("RGB"))
    assert rgb.shape[:2] == (2400, 1200)
    colours = np.unique(rgb.reshape(-1, 3), axis=0)
    assert len(colours) > 50 and rgb.std() > 10, (len(colours), rgb.std())
    # Red (the flagged percentages, the first timelines) is on screen.
    assert ((rgb[..., 0] > 150) & (rgb[..., 1] < 60) & (rgb[..., 2] < 70)).sum() > 200

    path, (report, _, _, spheres) = hostile_report
    dom = _chromium(tmp_path, "--dump-dom", path.as_uri())
    assert '<span id="images-status" class="ok">loaded 6 of 6 images</span>' in dom
    assert html.escape(HOSTILE, quote=False) in dom
