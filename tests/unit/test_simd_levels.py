"""Every instruction-set level of the Rust kernels gives the same answers.

The core picks AVX-512, AVX2 or portable code when the process starts
(``JOINTSOM_SIMD`` = ``portable`` / ``avx2`` / ``avx512`` and
``JOINTSOM_KERNEL`` = ``scalar`` / ``avx2-f32`` / ... choose a lower one, read
once per process), so each level runs in its own interpreter and the outputs
of training, winner search, paper-mode correction and the learned constraint
(2-D and 3-D lattices) are compared bit for bit. A level the CPU lacks falls
back to the best one it has, so the comparison never needs a particular CPU.
"""
import os
import subprocess
import sys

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
h = hashlib.sha256()
outputs = [m.prototypes_, m.winner(qs), m.correct(qs)]
for lc in (flat, cube):
    outputs += [lc.is_valid(qs), lc.correct(qs), lc.is_valid(near), lc.correct(near), lc.signed_distance(near)]
for a in outputs:
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def digest(simd, kernel):
    env = dict(os.environ)
    env.pop("JOINTSOM_SIMD", None)
    env.pop("JOINTSOM_KERNEL", None)
    if simd:
        env["JOINTSOM_SIMD"] = simd
    if kernel:
        env["JOINTSOM_KERNEL"] = kernel
    r = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_every_level_gives_the_same_bits():
    best = digest(None, None)
    assert len(best) == 64
    assert digest("portable", "scalar") == best
    assert digest("avx2", "avx2-f32") == best
    assert digest("avx2", "avx2") == best
