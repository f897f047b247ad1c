"""Measures jointsom.LearnedConstraint on the 90-degree cone and the kidney
(900 nodes, 5000 patterns, 20,000 test orientations): e3_mean, e3_rms, valid
changed, invalid accepted, microseconds per query, and the paper mode e3_mean.
Run: .venv/bin/python research/learned_constraint_eval.py [N_SEEDS]."""
import sys, time, numpy as np, jointsom as js
seeds = range(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
for name, make_ideal, sampler in [
    ("cone", lambda: js.ConeConstraint(90), lambda n, rng: js.sample_cone(n, 90, rng)),
    ("kidney", js.ConeMinusConeConstraint.kidney, None),
]:
    ideal = make_ideal()
    rows = []
    for s in seeds:
        rng = np.random.default_rng(s)
        if sampler:
            train = sampler(5000, rng)
        else:
            v = np.empty((0, 3))
            while len(v) < 5000:
                c = js.sample_cone_directions(5000, 80, rng)
                v = np.concatenate([v, c[ideal.is_valid(js.from_limb(c))]])
            train = js.from_limb(v[:5000])
        test = js.sample_sphere(20000, rng=1000 + s)
        lc = js.LearnedConstraint(random_state=s).fit(train)
        t = time.perf_counter(); out = lc.correct(test); dt = time.perf_counter() - t
        m = js.evaluate(lc, test, ideal)
        valid = ideal.is_valid(test)
        changed = (out[valid] != test[valid]).any(axis=1).mean()
        acc = lc.is_valid(test[~valid]).mean()
        pm = js.evaluate(lc.som_, test, ideal)
        rows.append((m["e3_mean"], m["e3_rms"], changed, acc, dt / len(test) * 1e6, pm["e3_mean"]))
        print(name, s, " ".join(f"{x:.4g}" for x in rows[-1]), flush=True)
    print(name, "mean", " ".join(f"{x:.4g}" for x in np.mean(rows, axis=0)), "(e3_mean e3_rms valid_changed invalid_accepted us/query paper_e3_mean)")
