"""Thread count: settable, and answers identical for any count."""

import subprocess
import sys

import numpy as np
import pytest

import jointsom as js


@pytest.fixture(scope="module")
def models():
    train = js.sample_cone(3000, 90, rng=0)
    som = js.QuaternionSOM(20, 20, random_state=0).fit(train)
    lc = js.LearnedConstraint(15, 15, random_state=0).fit(train)
    return som, lc, js.sample_sphere(30000, rng=1)


def answers(som, lc, q):
    return (som.winner(q), som.distance(q), som.correct(q), lc.is_valid(q), lc.correct(q),
            lc.signed_distance(q), js.quat.limb(q), js.quat.swing_twist(q)[0])


def test_results_are_identical_for_any_thread_count(models):
    som, lc, q = models
    with js.num_threads(1):
        assert js.get_num_threads() == 1
        want = answers(som, lc, q)
    for n in (2, 3, 8):
        with js.num_threads(n):
            assert js.get_num_threads() == n
            got = answers(som, lc, q)
        for a, b in zip(want, got):
            np.testing.assert_array_equal(a, b)
    assert js.get_num_threads() >= 1


def test_learned_batches_in_morton_order_answer_as_small_ones(models):
    # Batches of 4096 rows and more are computed in Morton order of the
    # rows (for cache reuse), smaller ones row by row: the answers must be
    # the same bits either way, in the input order.
    _, lc, q = models
    chunks = [q[i:i + 1000] for i in range(0, len(q), 1000)]
    for f in (lc.is_valid, lc.correct, lc.signed_distance, lc.hull_distance):
        whole = f(q)
        np.testing.assert_array_equal(whole, np.concatenate([f(c) for c in chunks]))
        # One row at a time: no hint from a previous row (batches pass one
        # from row to row within a task; it must not change an answer).
        for i in range(0, len(q), 97):
            np.testing.assert_array_equal(f(q[i:i + 1])[0], whole[i])
    assert 0.3 < lc.is_valid(q).mean() < 0.7


def test_bad_thread_counts_are_refused():
    with pytest.raises(js.InvalidParameterError, match="n"):
        js.set_num_threads(-1)
    r = subprocess.run([sys.executable, "-c", "import jointsom"], capture_output=True, text=True,
                       env={"JOINTSOM_NUM_THREADS": "many", "PATH": ""})
    assert r.returncode != 0 and "JOINTSOM_NUM_THREADS is 'many'" in r.stderr


def test_environment_and_cli_set_the_count(tmp_path):
    import os

    env = {**os.environ, "JOINTSOM_NUM_THREADS": "3"}
    r = subprocess.run([sys.executable, "-c", "import jointsom; print(jointsom.get_num_threads())"],
                       capture_output=True, text=True, env=env)
    assert r.stdout.strip() == "3", r.stderr
    r = subprocess.run([sys.executable, "-m", "jointsom", "--threads", "1", "reproduce", "--reps", "1",
                        "--patterns", "300", "--nodes", "100", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
