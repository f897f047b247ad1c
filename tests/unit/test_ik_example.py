"""examples/ik_reach.py: forward kinematics against scipy, the CCD solver
free and under the learned limits, on a synthetic chain and the shared
Character Creator and CMU takes."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "data"
needs_data = pytest.mark.skipif(not (DATA / "mocap" / "iclone-cmu" / "001_01.bvh").is_file(),
                                reason="the shared motion data is not here")


def _load_example():
    spec = importlib.util.spec_from_file_location("ik_reach", ROOT / "examples" / "ik_reach.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["ik_reach"] = mod  # dataclasses look their module up by name
    spec.loader.exec_module(mod)
    return mod


ik = _load_example()


def scipy_local(take, joint, frame):
    """A joint's local Rotation at ``frame``: its rotation channels in file
    order as intrinsic Euler angles (the identity without any)."""
    row = take.frames[frame]
    chans = joint.channels
    axes = "".join(c[0].upper() for c in chans if c.endswith("rotation"))
    angles = [row[joint.first_channel + i] for i, c in enumerate(chans) if c.endswith("rotation")]
    return Rotation.from_euler(axes, angles, degrees=True) if axes else Rotation.identity()


def scipy_world(take, frame):
    """World position and Rotation of every joint of ``take`` at ``frame``,
    composed with scipy from the raw channels (:func:`scipy_local`), the
    root placed at its offset plus its position channels."""
    row = take.frames[frame]
    pos, rot = {}, {}
    for j in take.joints:
        local = scipy_local(take, j, frame)
        if j.parent is None:
            shift = np.zeros(3)
            for i, c in enumerate(j.channels):
                if c.endswith("position"):
                    shift["XYZ".index(c[0])] = row[j.first_channel + i]
            pos[j.name], rot[j.name] = np.asarray(j.offset, float) + shift, local
        else:
            p = take.joints[j.parent].name
            pos[j.name] = pos[p] + rot[p].apply(j.offset)
            rot[j.name] = rot[p] * local
    return pos, rot


def scipy_effector(chain, base_p, base_q, local):
    """The effector's world position of each pose, composed with scipy."""
    out = []
    for bp, bq, loc in zip(base_p, base_q, local):
        p, r = np.array(bp, float), Rotation.from_quat(bq)
        for i in range(len(chain.names) + 1):
            p = p + r.apply(chain.offsets[i])
            if i < len(chain.names):
                r = r * Rotation.from_quat(loc[i])
        out.append(p)
    return np.array(out)


# -- a synthetic chain ----------------------------------------------------------------

SYNTH = ik.Chain(names=("shoulder", "elbow", "wrist"), effector="hand", base="chest",
                 offsets=np.array([[0.1, 0.3, 0.0], [0.0, 1.0, 0.0], [0.2, 0.8, 0.0], [0.0, 0.7, 0.1]]))


def synthetic_problems(n, seed):
    """Targets each reached by a random pose of the synthetic chain (under a
    random base pose), with starts from other random poses."""
    rng = np.random.default_rng(seed)
    base_p = rng.normal(size=(n, 3))
    base_q = Rotation.random(n, random_state=rng).as_quat()
    pose = Rotation.random(n * 3, random_state=rng).as_quat().reshape(n, 3, 4)
    start = Rotation.random(n * 3, random_state=rng).as_quat().reshape(n, 3, 4)
    target = scipy_effector(SYNTH, base_p, base_q, pose)
    return base_p, base_q, start, target


def test_shortest_arc_turns_each_direction_onto_the_other_as_scipy_measures_it():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(200, 3)) * rng.uniform(0.1, 10, (200, 1))
    b = rng.normal(size=(200, 3)) * rng.uniform(0.1, 10, (200, 1))
    b[:3] = -a[:3] * 2.5  # opposite: any axis perpendicular to a
    b[3] = a[3] * 0.5  # the same direction: the identity
    q = ik.shortest_arc(a, b, 1e-12)
    r = Rotation.from_quat(q)
    ua = a / np.linalg.norm(a, axis=1, keepdims=True)
    ub = b / np.linalg.norm(b, axis=1, keepdims=True)
    np.testing.assert_allclose(r.apply(ua), ub, atol=1e-12)
    # The shortest arc: its angle is the angle between the directions.
    between = np.arccos(np.clip(np.einsum("ij,ij->i", ua, ub), -1, 1))
    np.testing.assert_allclose(r.magnitude(), between, atol=1e-7)
    # A vector shorter than eps gives the identity.
    np.testing.assert_array_equal(ik.shortest_arc(np.zeros((1, 3)), b[:1], 1e-12), [[0.0, 0.0, 0.0, 1.0]])


def test_unconstrained_ccd_reaches_every_target_a_pose_of_the_chain_reaches():
    base_p, base_q, start, target = synthetic_problems(120, seed=3)
    tol = ik.TOL * SYNTH.length
    s = ik.ccd(SYNTH, base_p, base_q, start, target, None, iterations=400)
    assert (s.error <= tol).all(), f"{np.sum(s.error > tol)} targets missed, worst {s.error.max() / SYNTH.length:.2%}"
    # The reported error is the distance of the returned pose's hand, composed independently.
    hand = scipy_effector(SYNTH, base_p, base_q, s.local)
    np.testing.assert_allclose(np.linalg.norm(hand - target, axis=1), s.error, rtol=0, atol=1e-12)
    # It stopped as soon as it was within tol: from a start not at the target, one iteration at least.
    assert (s.iterations >= 1).all() and (s.iterations < 400).all()


def test_a_batch_solves_each_target_as_it_is_solved_alone():
    base_p, base_q, start, target = synthetic_problems(12, seed=5)
    batch = ik.ccd(SYNTH, base_p, base_q, start, target, None, iterations=60)
    assert len(set(batch.iterations.tolist())) > 1  # targets stop at different iterations
    for i in range(len(target)):
        one = ik.ccd(SYNTH, base_p[i:i + 1], base_q[i:i + 1], start[i:i + 1], target[i:i + 1], None, iterations=60)
        np.testing.assert_array_equal(one.local[0], batch.local[i])
        assert one.error[0] == batch.error[i] and one.iterations[0] == batch.iterations[i]


# -- the shared takes ---------------------------------------------------------------------


@pytest.mark.parametrize("rig, frame", [("cc", 901), ("cmu", 400)])
@needs_data
def test_forward_kinematics_matches_scipy_composition_of_the_bvh_channels(rig, frame):
    _, held = ik.rig_takes(DATA, rig)
    take = held[0]
    spec = ik.RIGS[rig]
    chain = ik.arm_chain(take, spec["effector"], spec["chain"][0])
    assert chain.names == spec["chain"]
    pos, rot = scipy_world(take, frame)
    base_p, base_q = ik.base_pose(take, chain, [frame])
    np.testing.assert_allclose(base_p[0], pos[chain.base], rtol=0, atol=1e-9)
    p, r = ik.forward(chain, base_p, base_q, ik.chain_rotations(take, chain, [frame]))
    for i, name in enumerate((*chain.names, chain.effector)):
        np.testing.assert_allclose(p[0, i], pos[name], rtol=0, atol=1e-9, err_msg=name)
    for i, name in enumerate(chain.names):
        assert (Rotation.from_quat(r[0, i]) * rot[name].inv()).magnitude() < 1e-9, name


@pytest.fixture(scope="module")
def cc():
    """The Character Creator rig: takes fitted on, held out, chain and learned limits."""
    fit, held = ik.rig_takes(DATA, "cc")
    spec = ik.RIGS["cc"]
    chain = ik.arm_chain(fit[0], spec["effector"], spec["chain"][0])
    return fit, held, chain, ik.fit_learned(fit, chain)


def take_frame(takes, index):
    """The (take, frame) of a frame counted through ``takes`` in order."""
    for t in takes:
        if index < t.n_frames:
            return t, index
        index -= t.n_frames
    raise IndexError(index)


@needs_data
def test_held_out_targets_are_hand_positions_of_valid_held_out_frames(cc):
    _, held, chain, model = cc
    a, pool = ik.held_out_targets(held, chain, model, 30, np.random.default_rng(4))
    assert len(set(a.frame.tolist())) == 30 and (a.frame != a.start_frame).all()
    for i in range(len(a)):
        take, f = take_frame(held, int(a.frame[i]))
        np.testing.assert_allclose(a.target[i], scipy_world(take, f)[0][chain.effector], rtol=0, atol=1e-9)
        for n in chain.names:
            assert model.limits_[n].is_valid(scipy_local(take, take.joint(n), f).as_quat()), (i, n)
        start_take, g = take_frame(held, int(a.start_frame[i]))
        for k, n in enumerate(chain.names):
            start = scipy_local(start_take, take.joint(n), g)
            assert (Rotation.from_quat(a.start[i, k]) * start.inv()).magnitude() < 1e-9, (i, n)
    # Fewer frames qualify than the held-out takes have: the filter is not vacuous.
    assert pool < sum(t.n_frames for t in held)


@needs_data
def test_ball_targets_are_uniform_in_the_arm_s_reach_about_the_shoulder(cc):
    _, held, chain, _ = cc
    b = ik.ball_targets(held, chain, 400, np.random.default_rng(9))
    shoulder = []
    for i in range(len(b)):
        take, f = take_frame(held, int(b.frame[i]))
        shoulder.append(scipy_world(take, f)[0][chain.names[0]])
    r = np.linalg.norm(b.target - np.array(shoulder), axis=1) / chain.length
    assert r.max() <= 1.0
    # Uniform in the ball: (r / L)^3 is uniform on [0, 1] (mean 1/2, sd of the mean 0.014 for 400).
    assert abs(np.mean(r ** 3) - 0.5) < 0.06 and abs(np.mean(r ** 3 <= 0.25) - 0.25) < 0.07


def each_joint_valid(model, chain, local):
    ok = np.ones(len(local), dtype=bool)
    for i, name in enumerate(chain.names):
        ok &= np.asarray(model.limits_[name].is_valid(np.ascontiguousarray(local[:, i])))
    return ok


@needs_data
def test_every_final_pose_is_valid_under_the_learned_limits(cc):
    _, held, chain, model = cc
    rng = np.random.default_rng(11)
    a, _ = ik.held_out_targets(held, chain, model, 25, rng)
    b = ik.ball_targets(held, chain, 25, rng)
    free = ik.ccd(chain, b.base_p, b.base_q, b.start, b.target, None)
    # Unconstrained, the arm leaves the limits.
    assert np.sum(~each_joint_valid(model, chain, free.local)) >= 20
    # Starts that are invalid poses already at their targets: the solver must still end valid.
    hand = ik.forward(chain, b.base_p, b.base_q, free.local)[0][:, -1]
    c = ik.Targets("invalid starts at the target", b.base_p, b.base_q, free.local, hand)
    for t in (a, b, c):
        s = ik.ccd(chain, t.base_p, t.base_q, t.start, t.target, ik.projections("learned", chain, model))
        ok = each_joint_valid(model, chain, s.local)
        assert ok.all(), f"{t.name}: {np.sum(~ok)} of {len(ok)} final poses invalid"


@needs_data
def test_held_out_targets_reached_by_valid_poses_are_reached_under_the_learned_limits(cc):
    # Stated error: at least 90% of the targets within the solver's tolerance
    # (0.1% of the arm's length) and every one within 1% of the arm's length.
    _, held, chain, model = cc
    a, pool = ik.held_out_targets(held, chain, model, 40, np.random.default_rng(0))
    # (Each a hand position of a held-out frame whose every chain joint is
    # valid: test_held_out_targets_are_hand_positions_of_valid_held_out_frames.)
    assert len(a) == 40 and pool >= 40
    s = ik.ccd(chain, a.base_p, a.base_q, a.start, a.target, ik.projections("learned", chain, model))
    share = s.error / chain.length
    assert np.mean(share <= ik.TOL) >= 0.9, np.sort(share)[-8:]
    assert share.max() <= 0.01, share.max()
    hand = scipy_effector(chain, a.base_p, a.base_q, s.local)
    np.testing.assert_allclose(np.linalg.norm(hand - a.target, axis=1), s.error, rtol=0, atol=1e-9)
