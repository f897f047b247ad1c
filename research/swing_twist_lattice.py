"""Does swing-plus-twist data need a 3-D lattice? LearnedConstraint on a
swing cone of 80 degrees with twist in [-40, 40] degrees, 2-D 30 x 30 map
against a 3-D 10 x 10 x 9 one (900 nodes each), against the exact ideal.
Run: .venv/bin/python research/swing_twist_lattice.py"""

import time

import numpy as np
from scipy.spatial.transform import Rotation

import jointsom as js

ideal = js.SwingTwistConstraint(80, -40, 40)
for seed in (0, 1):
    rng = np.random.default_rng(seed)
    v = js.sample_cone_directions(5000, 80, rng)
    tau = np.radians(rng.uniform(-40, 40, 5000))
    train = js.multiply(js.from_limb(v), np.column_stack([np.sin(tau / 2), np.zeros((5000, 2)), np.cos(tau / 2)]))
    test = Rotation.random(20000, random_state=100 + seed).as_quat()
    valid = ideal.is_valid(test)
    for shape, k in (((30, 30, 1), 16), ((30, 30, 1), 32), ((10, 10, 9), 32)):
        lc = js.LearnedConstraint(*shape, k=k, random_state=seed).fit(train)
        t = time.perf_counter()
        out = lc.correct(test)
        dt = time.perf_counter() - t
        m = js.evaluate(lc, test, ideal)
        ang = np.degrees(js.angle_between(out, ideal.correct(test))).mean()
        paper = js.evaluate(lc.som_, test, ideal)
        pang = np.degrees(js.angle_between(lc.som_.correct(test), ideal.correct(test))).mean()
        print(f"seed {seed} lattice {shape} k {k}: e3 {m['e3_mean']:.4f} angle {ang:.2f} deg "
              f"valid changed {(out[valid] != test[valid]).any(1).mean():.3f} "
              f"invalid accepted {lc.is_valid(test[~valid]).mean():.3f} {dt / len(test) * 1e6:.1f} us/query | "
              f"paper e3 {paper['e3_mean']:.4f} angle {pang:.2f} deg", flush=True)
