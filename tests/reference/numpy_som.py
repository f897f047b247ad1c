"""A plain NumPy, one-pattern-at-a-time implementation of the paper's SOM
protocol, written independently of the Rust core to check it. It replays the
core's random stream (initial weights and per-epoch orders) from
``jointsom._core.training_plan``, so results can be compared bit for bit."""

import numpy as np


def stepped(initial, factor, period, minimum, t):
    return max(minimum, initial * factor ** (t // period))


def train_numpy(data, rows, cols, init, orders, *, lr=(1.0, 0.5, 10, 0.02), radius=(4.0, 0.5, 10, 0.0)):
    """Returns (weights, n_epochs, converged). ``orders`` bounds the epochs."""
    w = init.copy()
    n = len(data)
    prev = np.full(n, -1)
    grid_r, grid_c = np.divmod(np.arange(rows * cols), cols)
    epochs, converged = 0, False
    for t, order in enumerate(orders):
        a = stepped(lr[0], lr[1], lr[2], lr[3], t)
        rad = int(np.floor(stepped(radius[0], radius[1], radius[2], radius[3], t)))
        cur = np.empty(n, dtype=int)
        for p in order:
            x = data[p]
            dx, dy, dz, dw = (w[:, 0] - x[0]), (w[:, 1] - x[1]), (w[:, 2] - x[2]), (w[:, 3] - x[3])
            d = dx * dx + dy * dy + dz * dz + dw * dw
            win = int(np.argmin(d))  # first minimum: ties go to the lowest index
            cur[p] = win
            near = (np.abs(grid_r - grid_r[win]) <= rad) & (np.abs(grid_c - grid_c[win]) <= rad)
            if a == 1.0:
                w[near] = x  # lr = 1 is an exact copy (w + (x - w) can miss x by an ulp)
            else:
                w[near] += a * (x - w[near])
        epochs = t + 1
        # Converged: no winner changed, with the neighbourhood at its final
        # size (the radius schedule's floor, or its constant value), both
        # capped where they cover the whole grid.
        last = int(np.floor(radius[3] if radius[1] < 1 else radius[0]))
        span = max(rows, cols) - 1
        if t >= 1 and np.array_equal(cur, prev) and min(rad, span) == min(last, span):
            converged = True
            break
        prev = cur
    return w, epochs, converged
