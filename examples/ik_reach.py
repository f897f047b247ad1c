"""Reaching with an arm under learned joint limits: CCD inverse kinematics.

A hand is sent to targets by cyclic coordinate descent (CCD) over one arm
chain of a BVH rig, with each joint's local rotation projected onto a limit
after every joint update of every iteration, in three variants:

``unconstrained``
    No limit.
``engine``
    The swing ellipse and twist range ``jointsom export --format
    engine-json`` fits per joint (:func:`jointsom.export.export_shapes`,
    shape ``"swing-twist"``: :class:`~jointsom.limits.SwingTwistLimit`
    trimmed to keep 99% of the training rotations).
``learned``
    The learned limits (:meth:`jointsom.skeleton.SkeletonConstraint.correct`).

The limits are fitted on some takes and the targets come from others:
(a) the hand positions of held-out frames whose chain rotations the learned
model accepts (each reachable by a valid pose), and (b) points uniform in
the ball around the shoulder whose radius is the chain's length. Each
target keeps the rig above the chain at one held-out frame's pose and
starts from the chain rotations of another held-out frame. The table gives,
per variant, the share of final poses valid under the learned model (every
chain joint valid), the share reached (error within ``tol``), the median
and 90th-percentile reach error (rig units and share of the arm's length),
the median time of one solve and the median number of iterations::

    python examples/ik_reach.py --data ../shared/data [--targets 300] [--seed 0]

``--write-targets DIR`` also writes, per rig, the learned model
(``DIR/<rig>-skeleton.json``) and the targets with this script's
answers (``DIR/<rig>-targets.json``) for the same loop in Rust, which
checks that its answers are these bit for bit::

    cargo run --release -p jointsom-core --example ik_reach -- DIR/<rig>-targets.json

The chains: the Character Creator rig's ``CC_Base_L_Clavicle ->
CC_Base_L_Upperarm -> CC_Base_L_Forearm`` reaching with ``CC_Base_L_Hand``,
and CMU ``01_01``'s ``LeftShoulder -> LeftArm -> LeftForeArm`` reaching
with ``LeftHand``. The hand's own rotation does not move the hand, so it is
not solved. The Character Creator twist and share bones
(``CC_Base_L_UpperarmTwist01`` ..., ``CC_Base_L_ElbowShareBone``) are
siblings of the chain's joints, not on the path from the clavicle to the
hand, so they do not move the hand either; they are left out (at their
recorded rotations).

Conventions: quaternions are scalar-last ``(x, y, z, w)`` (scipy's order),
Hamilton product, active rotations. A joint's world rotation is its
parent's times its local rotation (BVH: the rotation channels composed in
file order, intrinsic, :meth:`jointsom.motion.BvhMotion.local_quaternions`);
its world position is its parent's plus its offset rotated by the parent's
world rotation; the root's position is its offset plus its position
channels. Every operation on quaternions and vectors is one of
:mod:`jointsom.quat` (``multiply``, ``rotate``, ``conjugate``,
``normalize``: the core's kernels) or plain IEEE arithmetic written out in
a fixed order, so that the Rust example repeats it exactly.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import os
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jointsom import quat as jq
from jointsom.skeleton import SkeletonConstraint, read_take

#: Iterations (sweeps over the chain, tip to root) before a solve gives up.
ITERATIONS = 100
#: A solve stops when the hand is within this share of the arm's length of
#: the target.
TOL = 1e-3
#: A solve also stops when an iteration moved the hand by at most this share
#: of the arm's length: the limits hold the pose where it is (a target out
#: of the limits' reach). Near full extension an unconstrained arm still
#: moves about 1e-5 of its length per iteration, well above this.
STALL = 1e-6
VARIANTS = ("unconstrained", "engine", "learned")
TARGETS_FORMAT = "jointsom-ik-targets"

#: The two rigs of the shared data: the chain, the takes fitted on and the
#: held-out takes (a path, or a path and a range of frames).
RIGS = {
    "cc": {"label": "Character Creator (iclone-cmu)", "chain": ("CC_Base_L_Clavicle", "CC_Base_L_Upperarm",
                                                                "CC_Base_L_Forearm"),
           "effector": "CC_Base_L_Hand", "fit": ["001_01", "001_08", "003_01"], "held_out": ["001_14", "003_02"]},
    "cmu": {"label": "CMU 01_01", "chain": ("LeftShoulder", "LeftArm", "LeftForeArm"), "effector": "LeftHand",
            # One take: its first four fifths fitted as four takes (each held out in turn by the calibration),
            # the last fifth held out.
            "blocks": 5},
}


# -- the chain ------------------------------------------------------------------------


@dataclass(frozen=True)
class Chain:
    """The joints that move the effector, root to tip, and their offsets.

    ``offsets[0]`` is the first joint's offset from its parent (the *base*,
    posed by the take and not solved); ``offsets[i]`` (``0 < i < k``) is
    joint ``i``'s offset from joint ``i - 1``; ``offsets[k]`` is the
    effector's offset from the last joint. All in the rig's units, each in
    its parent's frame.
    """

    names: tuple[str, ...]
    effector: str
    base: str
    offsets: np.ndarray  # (k + 1, 3)

    @property
    def length(self) -> float:
        """The arm's length: the bones from the first joint to the effector."""
        o = self.offsets[1:]
        return float(np.sqrt(o[:, 0] * o[:, 0] + o[:, 1] * o[:, 1] + o[:, 2] * o[:, 2]).sum())


def arm_chain(take, effector: str, root: str) -> Chain:
    """The chain of ``take`` from joint ``root`` down to ``effector``
    (the joints on the path between them, by the parents)."""
    names = take.joint_names
    path = [names.index(effector)]
    while names[path[-1]] != root:
        parent = take.joints[path[-1]].parent
        if parent is None:
            raise ValueError(f"{root!r} is not an ancestor of {effector!r} in {take.path}.")
        path.append(parent)
    path = path[::-1]  # root ... effector
    if take.joints[path[0]].parent is None:
        raise ValueError(f"{root!r} is the rig's root; the chain needs a posed parent above it.")
    offsets = np.array([take.joints[i].offset for i in path], dtype=np.float64)
    return Chain(names=tuple(names[i] for i in path[:-1]), effector=effector,
                 base=names[take.joints[path[0]].parent], offsets=offsets)


def _position_channels(take, joint) -> np.ndarray:
    """The joint's position channels per frame, (n, 3) as x, y, z (zeros without any)."""
    out = np.zeros((take.n_frames, 3))
    for i, c in enumerate(joint.channels):
        if c.endswith("position"):
            out[:, "XYZ".index(c[0])] = take.frames[:, joint.first_channel + i]
    return out


def base_pose(take, chain: Chain, frames) -> tuple[np.ndarray, np.ndarray]:
    """World position (n, 3) and rotation (n, 4) of the chain's base joint
    on ``frames``: the rig from its root down to it, posed by the take."""
    frames = np.asarray(frames, dtype=np.intp)
    names = take.joint_names
    path = [names.index(chain.base)]
    while take.joints[path[-1]].parent is not None:
        path.append(take.joints[path[-1]].parent)
    path = path[::-1]
    root = take.joints[path[0]]
    pos = np.ascontiguousarray(root.offset + _position_channels(take, root)[frames])
    rot = np.ascontiguousarray(take.local_quaternions(root.name)[frames])
    for i in path[1:]:
        j = take.joints[i]
        pos = pos + jq.rotate(rot, np.ascontiguousarray(np.broadcast_to(j.offset, pos.shape)))
        rot = jq.multiply(rot, np.ascontiguousarray(take.local_quaternions(j.name)[frames]))
    return pos, rot


def chain_rotations(take, chain: Chain, frames) -> np.ndarray:
    """The chain joints' local rotations on ``frames``, (n, k, 4)."""
    frames = np.asarray(frames, dtype=np.intp)
    return np.stack([take.local_quaternions(n)[frames] for n in chain.names], axis=1)


def forward(chain: Chain, base_p, base_q, local) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: world positions (n, k + 1, 3) of the chain's
    joints and the effector, and world rotations (n, k, 4) of the joints,
    for local rotations ``local`` (n, k, 4) under the base pose."""
    n, k = local.shape[0], local.shape[1]
    pos = np.empty((n, k + 1, 3))
    rot = np.empty((n, k, 4))
    p, q = base_p, base_q
    for i in range(k + 1):
        off = np.ascontiguousarray(np.broadcast_to(chain.offsets[i], (n, 3)))
        p = p + jq.rotate(np.ascontiguousarray(q), off)
        pos[:, i] = p
        if i < k:
            q = jq.multiply(np.ascontiguousarray(q), np.ascontiguousarray(local[:, i]))
            rot[:, i] = q
    return pos, rot


def _norm3(v) -> np.ndarray:
    return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])


def _cross(a, b) -> np.ndarray:
    return np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])


def shortest_arc(a, b, eps: float) -> np.ndarray:
    """The rotations (n, 4) taking the directions of ``a`` onto those of
    ``b`` (n, 3) about ``a x b``; the identity where either is shorter than
    ``eps``. Without trigonometry: ``(u x v, 1 + u . v)`` normalised, for
    the unit vectors ``u, v``. Opposite directions (``1 + u . v`` at most
    1e-12): the axis is undefined; this picks ``u`` crossed with the
    coordinate axis least along it (the first on ties)."""
    n = len(a)
    out = np.zeros((n, 4))
    out[:, 3] = 1.0
    na, nb = _norm3(a), _norm3(b)
    ok = (na > eps) & (nb > eps)
    if not ok.any():
        return out
    u = a[ok] / na[ok][:, None]
    v = b[ok] / nb[ok][:, None]
    d = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]
    q = np.column_stack([_cross(u, v), 1.0 + d])
    opposite = q[:, 3] <= 1e-12
    if opposite.any():
        uo = u[opposite]
        helper = np.eye(3)[np.argmin(np.abs(uo), axis=1)]
        c = _cross(uo, helper)
        q[opposite] = np.column_stack([c, np.zeros(len(c))])
    out[ok] = jq.normalize(np.ascontiguousarray(q))
    return out


@dataclass
class Solve:
    """What :func:`ccd` ends with, per target: the chain's local rotations
    (n, k, 4), the reach error (rig units) and the iterations run."""

    local: np.ndarray
    error: np.ndarray
    iterations: np.ndarray


def _effector(chain, base_p, base_q, local) -> np.ndarray:
    return forward(chain, base_p, base_q, local)[0][:, -1]


def ccd(chain: Chain, base_p, base_q, start, target, project=None, *, iterations: int = ITERATIONS,
        tol: float | None = None) -> Solve:
    """Cyclic coordinate descent of the effector onto ``target`` (n, 3).

    Each iteration visits the joints from the tip to the root: the joint
    turns (in the world frame, about itself) by the shortest arc that takes
    the effector's direction onto the target's, the turn is taken into the
    joint's local frame (``conj(parent world) * turn * world``), normalised,
    and projected by ``project[i]`` (a function of (m, 4) local rotations,
    or None for no limit). The start pose is projected first. A target
    stops when, after an iteration, the effector is within ``tol`` (rig
    units; default ``TOL`` times the arm's length) of it, or moved by at
    most ``STALL`` times the arm's length in that iteration, or after
    ``iterations`` iterations. Targets are solved independently: a batch
    gives each target the answer it gets alone, bit for bit.
    """
    tol = TOL * chain.length if tol is None else float(tol)
    stall = STALL * chain.length
    eps = 1e-12 * chain.length
    base_p = np.ascontiguousarray(base_p, dtype=np.float64)
    base_q = np.ascontiguousarray(base_q, dtype=np.float64)
    target = np.ascontiguousarray(target, dtype=np.float64)
    local = np.array(start, dtype=np.float64)
    n, k = local.shape[0], local.shape[1]
    project = [None] * k if project is None else list(project)
    for i, f in enumerate(project):
        if f is not None:
            local[:, i] = f(np.ascontiguousarray(local[:, i]))
    hand = _effector(chain, base_p, base_q, local)
    error = _norm3(hand - target)
    done = np.zeros(n, dtype=np.intp)
    active = np.flatnonzero(error > tol)
    for it in range(1, iterations + 1):
        if not len(active):
            break
        bp, bq, tg = base_p[active], base_q[active], target[active]
        loc = local[active]
        for i in reversed(range(k)):
            pos, rot = forward(chain, bp, bq, loc)
            turn = shortest_arc(pos[:, -1] - pos[:, i], tg - pos[:, i], eps)
            parent = bq if i == 0 else np.ascontiguousarray(rot[:, i - 1])
            world = jq.multiply(turn, np.ascontiguousarray(rot[:, i]))
            new = jq.normalize(jq.multiply(jq.conjugate(parent), world))
            loc[:, i] = new if project[i] is None else project[i](new)
        local[active] = loc
        now = _effector(chain, bp, bq, loc)
        moved = _norm3(now - hand[active])
        hand[active] = now
        error[active] = _norm3(now - tg)
        done[active] = it
        active = active[(error[active] > tol) & (moved > stall)]
    return Solve(local=local, error=error, iterations=done)


# -- limits ---------------------------------------------------------------------------


def fit_learned(takes, chain: Chain, *, random_state: int = 0) -> SkeletonConstraint:
    """The learned limits of the chain's joints, fitted on ``takes`` (the
    skeleton's defaults; the other joints ``excluded``). A joint's limit
    does not depend on which other joints are fitted."""
    return SkeletonConstraint(joints=list(chain.names), random_state=random_state, progress=False).fit(takes)


def fit_engine(model: SkeletonConstraint, takes, chain: Chain, *, random_state: int = 0) -> dict:
    """Per chain joint, the engine shape ``jointsom export --format
    engine-json`` fits to ``takes`` (a :class:`SwingTwistLimit`)."""
    from jointsom.export import export_shapes

    # The shapes do not depend on `samples` (only the recall and volume numbers do).
    shapes = export_shapes(model, takes, "swing-twist", samples=2000, random_state=random_state)
    return {e.name: e.shape for e in shapes if e.name in chain.names}


def projections(variant: str, chain: Chain, model: SkeletonConstraint, engine: dict | None = None):
    """``project`` for :func:`ccd`: one function per chain joint (None for
    ``unconstrained``)."""
    if variant == "unconstrained":
        return None
    if variant == "learned":
        return [lambda q, n=n: np.asarray(model.correct(n, q)) for n in chain.names]
    if variant == "engine":
        return [lambda q, s=engine[n]: np.asarray(s.correct(q)) for n in chain.names]
    raise ValueError(f"Expected a variant among {', '.join(VARIANTS)}, got {variant!r}.")


def valid_poses(model: SkeletonConstraint, chain: Chain, local) -> np.ndarray:
    """Whether every chain joint of each pose (n, k, 4) is valid under ``model``."""
    ok = np.ones(len(local), dtype=bool)
    for i, n in enumerate(chain.names):
        ok &= np.asarray(model.is_valid(n, np.ascontiguousarray(local[:, i])))
    return ok


# -- targets --------------------------------------------------------------------------


@dataclass
class Targets:
    """Reach problems: base pose, start rotations (n, k, 4) and targets (n,
    3); ``frame`` and ``start_frame`` (n,): the held-out frames (counted
    through the takes in order) the base pose and the start come from."""

    name: str
    base_p: np.ndarray
    base_q: np.ndarray
    start: np.ndarray
    target: np.ndarray
    frame: np.ndarray | None = None
    start_frame: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.target)


def _poses(takes, chain):
    """Base poses and chain rotations of every frame of ``takes``, in order."""
    parts = [(*base_pose(t, chain, np.arange(t.n_frames)), chain_rotations(t, chain, np.arange(t.n_frames)))
             for t in takes]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def held_out_targets(takes, chain: Chain, model: SkeletonConstraint, n: int, rng) -> tuple[Targets, int]:
    """(a) ``n`` hand positions of held-out frames whose chain rotations
    ``model`` accepts (drawn without replacement), each with the rig above
    the chain at that frame and starting from another held-out frame's chain
    rotations; and how many frames qualified."""
    base_p, base_q, rots = _poses(takes, chain)
    frames = len(rots)
    ok = np.flatnonzero(valid_poses(model, chain, rots))
    pick = np.sort(rng.choice(ok, size=min(n, len(ok)), replace=False))
    other = (pick + rng.integers(1, frames, size=len(pick))) % frames
    pos, _ = forward(chain, base_p[pick], base_q[pick], rots[pick])
    return (Targets("held-out hand positions", base_p[pick], base_q[pick], rots[other], pos[:, -1], pick, other),
            int(len(ok)))


def ball_targets(takes, chain: Chain, n: int, rng) -> Targets:
    """(b) ``n`` points uniform in the ball of radius ``chain.length`` about
    the chain's first joint (the shoulder), each with the rig above the
    chain at a random held-out frame, starting from another's rotations."""
    base_p, base_q, rots = _poses(takes, chain)
    frames = len(rots)
    pick = rng.integers(0, frames, size=n)
    other = (pick + rng.integers(1, frames, size=n)) % frames
    shoulder = forward(chain, base_p[pick], base_q[pick], rots[pick])[0][:, 0]
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = chain.length * rng.random(n) ** (1.0 / 3.0)
    return Targets("random points in reach", base_p[pick], base_q[pick], rots[other], shoulder + d * r[:, None], pick,
                   other)


# -- running --------------------------------------------------------------------------


def solve_each(chain, targets: Targets, project, *, iterations=ITERATIONS, tol=None) -> tuple[Solve, np.ndarray]:
    """Every target solved alone (a batch of one), and the seconds each took."""
    parts, seconds = [], np.empty(len(targets))
    for i in range(len(targets)):
        t0 = time.perf_counter()
        parts.append(ccd(chain, targets.base_p[i:i + 1], targets.base_q[i:i + 1], targets.start[i:i + 1],
                         targets.target[i:i + 1], project, iterations=iterations, tol=tol))
        seconds[i] = time.perf_counter() - t0
    return Solve(local=np.concatenate([p.local for p in parts]), error=np.concatenate([p.error for p in parts]),
                 iterations=np.concatenate([p.iterations for p in parts])), seconds


def measures(model, chain, solve: Solve, seconds, tol) -> dict:
    e = solve.error
    return {"valid": float(np.mean(valid_poses(model, chain, solve.local))), "reached": float(np.mean(e <= tol)),
            "median": float(np.median(e)), "p90": float(np.percentile(e, 90)),
            "median_arm": float(np.median(e) / chain.length), "p90_arm": float(np.percentile(e, 90) / chain.length),
            "ms": float(np.median(seconds) * 1e3), "iterations": float(np.median(solve.iterations))}


def _sub_take(take, a, b):
    """Frames ``a:b`` of ``take`` as a take of its own (for fitting and reading rotations)."""
    return dataclasses.replace(take, frames=take.frames[a:b], path=Path(f"{take.path.name}[{a}:{b}]"),
                               _body=[], _row_line=None, _changed=None)


def rig_takes(data: Path, rig: str):
    """(takes fitted on, held-out takes) of one of ``RIGS``."""
    spec = RIGS[rig]
    if rig == "cc":
        folder = data / "mocap" / "iclone-cmu"
        if not folder.is_dir() or not glob.glob(str(folder / "*.bvh")):
            raise FileNotFoundError(f"{folder}: no BVH takes; pass --data pointing at the shared data folder.")
        return ([read_take(folder / f"{s}.bvh") for s in spec["fit"]],
                [read_take(folder / f"{s}.bvh") for s in spec["held_out"]])
    take = read_take(data / "mocap" / "cmu" / "01_01.bvh")
    cuts = np.linspace(0, take.n_frames, spec["blocks"] + 1).astype(int)
    parts = [_sub_take(take, int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]
    return parts[:-1], parts[-1:]


def run_rig(data: Path, rig: str, n_targets: int, seed: int, *, iterations=ITERATIONS, write_dir=None,
            out=sys.stdout) -> list[dict]:
    spec = RIGS[rig]
    fit_takes, held = rig_takes(data, rig)
    chain = arm_chain(fit_takes[0], spec["effector"], spec["chain"][0])
    if chain.names != spec["chain"]:
        raise ValueError(f"{rig}: the chain is {chain.names}, expected {spec['chain']}.")
    rng = np.random.default_rng([seed, zlib.crc32(rig.encode())])
    model = fit_learned(fit_takes, chain, random_state=seed)
    engine = fit_engine(model, fit_takes, chain, random_state=seed)
    a, pool = held_out_targets(held, chain, model, n_targets, rng)
    b = ball_targets(held, chain, n_targets, rng)
    tol = TOL * chain.length
    frames = sum(t.n_frames for t in held)
    print(f"\n{spec['label']}: chain {' -> '.join(chain.names)} -> {chain.effector}, arm length {chain.length:.3f}; "
          f"fitted on {', '.join(str(t.path.name) for t in fit_takes)} "
          f"({sum(t.n_frames for t in fit_takes)} frames); held out {', '.join(str(t.path.name) for t in held)} "
          f"({frames} frames, {pool} with every chain joint valid). Learned margins (deg): "
          + ", ".join(f"{n} {model.margin_deg_[n]:.2f}" for n in chain.names), file=out)
    rows, results = [], {}
    for targets in (a, b):
        for variant in VARIANTS:
            solve, seconds = solve_each(chain, targets, projections(variant, chain, model, engine),
                                        iterations=iterations, tol=tol)
            results[(targets.name, variant)] = solve
            rows.append({"rig": rig, "targets": targets.name, "n": len(targets), "variant": variant,
                         **measures(model, chain, solve, seconds, tol)})
    print_table(rows, out=out)
    if write_dir is not None:
        write_targets(Path(write_dir), rig, model, chain, (a, b), results, iterations, tol)
    return rows


def print_table(rows, out=sys.stdout) -> None:
    head = (f"{'targets':<24} {'variant':<14} {'n':>4} {'valid':>7} {'reached':>8} {'median err':>11} {'p90 err':>9} "
            f"{'median/arm':>11} {'p90/arm':>8} {'ms/solve':>9} {'iters':>6}")
    print(head, file=out)
    for r in rows:
        print(f"{r['targets']:<24} {r['variant']:<14} {r['n']:>4} {r['valid']:>7.1%} {r['reached']:>8.1%} "
              f"{r['median']:>11.4f} {r['p90']:>9.4f} {r['median_arm']:>11.2%} {r['p90_arm']:>8.2%} {r['ms']:>9.2f} "
              f"{r['iterations']:>6.0f}", file=out)


def write_targets(folder: Path, rig: str, model, chain, sets, results, iterations, tol) -> Path:
    """The learned model and the targets, with this script's unconstrained
    and learned answers, for ``crates/jointsom-core/examples/ik_reach.rs``."""
    folder.mkdir(parents=True, exist_ok=True)
    model_path = folder / f"{rig}-skeleton.json"
    model.save(model_path)
    doc = {"format": TARGETS_FORMAT, "version": 1, "quaternion_order": "xyzw", "model": model_path.name,
           "chain": list(chain.names), "effector": chain.effector, "offsets": chain.offsets.tolist(),
           "arm_length": chain.length, "iterations": int(iterations), "tol": float(tol),
           "stall": STALL * chain.length, "sets": []}
    for t in sets:
        entry = {"name": t.name, "base_position": t.base_p.tolist(), "base_rotation": t.base_q.tolist(),
                 "start": t.start.tolist(), "target": t.target.tolist(), "python": {}}
        for variant in ("unconstrained", "learned"):
            s = results[(t.name, variant)]
            entry["python"][variant] = {"final": s.local.tolist(), "error": s.error.tolist(),
                                        "iterations": s.iterations.tolist(),
                                        "valid": valid_poses(model, chain, s.local).tolist()}
        doc["sets"].append(entry)
    path = folder / f"{rig}-targets.json"
    path.write_text(json.dumps(doc) + "\n", encoding="utf-8")
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, type=Path, help="the shared data folder (holding mocap/)")
    p.add_argument("--targets", type=int, default=300, help="targets of each kind per rig (default 300)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=ITERATIONS, help=f"iteration cap (default {ITERATIONS})")
    p.add_argument("--rig", choices=[*RIGS, "all"], default="all")
    p.add_argument("--write-targets", type=Path, metavar="DIR",
                   help="write DIR/<rig>-skeleton.json and DIR/<rig>-targets.json for the Rust example")
    args = p.parse_args(argv)
    print(f"CCD: at most {args.iterations} iterations (sweeps tip to root), stopping within {TOL:g} of the arm's "
          f"length; errors in the rig's units; valid = every chain joint valid under the learned model; "
          f"ms/solve = median wall time of one target solved alone ({os.cpu_count()} cores, Python).")
    for rig in (RIGS if args.rig == "all" else [args.rig]):
        run_rig(args.data, rig, args.targets, args.seed, iterations=args.iterations, write_dir=args.write_targets)
    return 0


if __name__ == "__main__":
    sys.exit(main())
