"""Every instruction-set level of the Rust kernels gives the same answers.

The core picks AVX-512, AVX2 or portable code for everything when the
process starts (``JOINTSOM_SIMD`` = ``portable`` / ``avx2`` / ``avx512``
chooses a lower level, read once per process), so each level runs in its own
interpreter and the outputs of training, winner search, paper-mode correction
and the learned constraint (2-D and 3-D lattices) are compared bit for bit. A
level the CPU lacks falls back to the best one it has: each run reports the
level and the winner-search kernel it used, and every level of this CPU
(``jointsom._core.simd_info()``) is compared. (The f64 kernels of a level,
which training can run instead of its f32 screen, are compared with it in the
Rust tests.)
"""
import os
import subprocess
import sys

import jointsom as js

SCRIPT = r"""
import hashlib
import numpy as np
import jointsom as js

train = js.sample_cone(1500, 90, rng=0)
qs = js.sample_sphere(3000, rng=1)
near = js.sample_cone(3000, 110, rng=2)
m = js.QuaternionSOM(12, 12, random_state=0).fit(train)
flat = js.LearnedConstraint(12, 12, random_state=0).fit(train)
cube = js.LearnedConstraint(5, 5, 4, random_state=0).fit(train)
info = js._core.simd_info()
h = hashlib.sha256()
outputs = [m.prototypes_, m.winner(qs), m.correct(qs)]
for lc in (flat, cube):
    outputs += [lc.is_valid(qs), lc.correct(qs), lc.is_valid(near), lc.correct(near), lc.signed_distance(near)]
for a in outputs:
    h.update(np.ascontiguousarray(a).tobytes())
print(info["level"], info["kernel"], h.hexdigest())
"""


def digest(simd):
    env = dict(os.environ)
    env.pop("JOINTSOM_SIMD", None)
    if simd:
        env["JOINTSOM_SIMD"] = simd
    r = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    level, kernel, hexdigest = r.stdout.split()
    # The run used what was asked for (a silent fallback would compare the
    # best level with itself), training included: the level's default
    # kernel, its f32 screen (none at the portable level).
    if simd is not None:
        assert level == simd, (simd, level)
        assert kernel == ("scalar" if simd == "portable" else f"{simd}-f32"), (simd, kernel)
    return hexdigest


def levels():
    """Every level this CPU has, portable included."""
    out = js._core.simd_info()["levels"]
    assert "portable" in out
    return out


def test_every_level_gives_the_same_bits():
    best = digest(None)
    assert len(best) == 64
    for simd in levels():
        assert digest(simd) == best, simd


def test_the_cpu_levels_are_all_compared():
    """On an x86-64 CPU with AVX2 (every CI machine), the AVX2 code is among
    the levels compared; with AVX-512F, the AVX-512 code too."""
    flags = open("/proc/cpuinfo").read().split() if os.path.exists("/proc/cpuinfo") else []
    compared = set(levels())
    if "avx2" in flags and "fma" in flags:
        assert "avx2" in compared
    if "avx512f" in flags:
        assert "avx512" in compared
