"""Spike (not part of `make bench`): correction by the nearest point of a
precomputed boundary set, against LearnedConstraint.correct() and the true
cone. Run: .venv/bin/python benchmarks/spikes/mesh_correction.py

Results and discussion: docs/design/learned-constraint.md, "A precomputed
boundary instead of the correction loop". Quaternions are scalar-last
(x, y, z, w) throughout.
"""
import numpy as np
from scipy.spatial import cKDTree

import jointsom as js


def degrees(a, b):
    return np.degrees(js.angle_between(a, b))


def main():
    cone = js.ConeConstraint(90)
    train = js.sample_cone(5000, 90, rng=0)
    lc = js.LearnedConstraint(30, 30, random_state=0).fit(train)
    test = js.sample_sphere(60_000, rng=9)
    test = test[~lc.is_valid(test)][:20_000]
    exact = lc.correct(test)
    truth = cone.correct(test)
    e_exact = degrees(exact, truth)
    print(f"correct(): error to the true cone's projection, median {np.median(e_exact):.2f} deg, "
          f"p95 {np.percentile(e_exact, 95):.2f} deg ({len(test):,} invalid sphere queries)")
    for n_mesh in (20_000, 100_000):
        src = js.sample_sphere(n_mesh * 2, rng=5)
        src = src[~lc.is_valid(src)][:n_mesh]
        mesh_points = lc.correct(src)  # valid points on the learned boundary
        both = np.vstack([mesh_points, -mesh_points])  # q and -q are one rotation
        _, i = cKDTree(both).query(test, workers=-1)
        mesh = both[i]
        e_mesh, d = degrees(mesh, truth), degrees(mesh, exact)
        print(f"nearest of {len(mesh_points):,} boundary points: error median {np.median(e_mesh):.2f} deg, "
              f"p95 {np.percentile(e_mesh, 95):.2f} deg; from correct()'s answer median {np.median(d):.2f}, "
              f"p95 {np.percentile(d, 95):.2f} deg; valid {lc.is_valid(mesh).mean():.4f}")


if __name__ == "__main__":
    main()
