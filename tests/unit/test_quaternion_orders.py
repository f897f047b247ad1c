"""Every public function and method that takes quaternions, in both orders
and as ``Rotation`` objects.

The contract (README, every docstring): quaternions are scalar-last
``(x, y, z, w)``; ``scalar_first=True`` reads ``(w, x, y, z)`` and returns
quaternion outputs in that order too; ``Rotation`` objects give the answers
of their ``as_quat()`` arrays. The input conversion is an exact column
permutation, so each answer must agree with the scalar-last one bit for bit
(quaternion outputs with their columns rolled).

The table is checked against the API itself: every public callable with a
``scalar_first`` parameter, and every one with a quaternion parameter
(``q``, ``a``, ``b``, ``test_q``), must have a row here, so a method added
later without coverage fails :func:`test_every_public_quaternion_method_is_in_the_table`.
"""

from __future__ import annotations

import functools
import inspect
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jointsom as js
from jointsom import constraint, hinge, io, learned, limits, metrics, motion, quat, sampling, skeleton, som
from jointsom.paper import baselines
from jointsom.motion import load_joint

TO_FIRST = [3, 0, 1, 2]  # (x, y, z, w) -> (w, x, y, z)

# -- data and fitted models (small: the table makes a few hundred checks) -------


@functools.cache
def train():
    """Cone data with every third row negated (the same rotations): fits must
    align the hemisphere themselves."""
    q = js.sample_cone(201, 60, rng=0)
    q[::3] *= -1
    return q


@functools.cache
def queries():
    """Training rows, random rotations (invalid for the learned constraint)
    and negated copies: every branch of the corrections (unchanged, moved,
    sign)."""
    rnd = Rotation.random(8, random_state=7).as_quat()
    q = np.concatenate([train()[1:7], rnd, -train()[10:12], -rnd[:2]])
    return np.ascontiguousarray(q)


@functools.cache
def queries_b():
    return np.ascontiguousarray(Rotation.random(len(queries()), random_state=8).as_quat())


@functools.cache
def model(kind):
    if kind == "som":
        return js.QuaternionSOM(6, 6, random_state=0).fit(train())
    if kind == "som-strict":
        return js.QuaternionSOM(6, 6, sign="strict", random_state=0).fit(train())
    if kind == "learned":
        return js.LearnedConstraint(6, 6, random_state=0).fit(train())
    if kind == "learned-paper":
        return js.LearnedConstraint(6, 6, mode="paper", random_state=0).fit(train())
    if kind == "cone":
        return js.ConeConstraint(60)
    if kind == "elliptic":
        return js.EllipticConeConstraint(50, 30)
    if kind == "kidney":
        return js.ConeMinusConeConstraint.kidney()
    if kind == "swing-twist":
        return js.SwingTwistConstraint(60, -30, 30)
    if kind == "swing-limit":
        return js.SwingTwistLimit(AXIS).fit(train())
    if kind == "euler-box":
        return js.EulerBoxLimit("ZXY").fit(train())
    if kind == "hinge":
        return js.HingeConstraint(AXIS, margin=5.0, off_axis_tol=40.0).fit(train())
    if kind == "skeleton":
        return js.SkeletonConstraint(rows=6, cols=6, progress=False).fit([_one_joint_take()])
    raise KeyError(kind)


@functools.cache
def _one_joint_take():
    """A BVH take of a root and one ball joint ("Arm", ZYX channels) whose
    rotations are train()'s."""
    zyx = Rotation.from_quat(train()).as_euler("ZYX", degrees=True)
    rows = "\n".join("0 0 0 0 0 0 " + " ".join(f"{v:.17g}" for v in r) for r in zyx)
    text = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation "
            "Yrotation Xrotation\n  JOINT Arm\n  {\n    OFFSET 1 0 0\n    CHANNELS 3 Zrotation Yrotation Xrotation\n"
            "    End Site\n    {\n      OFFSET 0 1 0\n    }\n  }\n}\n"
            f"MOTION\nFrames: {len(zyx)}\nFrame Time: 0.033333\n{rows}\n")
    path = Path(tempfile.mkdtemp()) / "one-joint.bvh"
    path.write_text(text)
    return js.read_take(path)


def _limit_state(m):
    """What an engine-style limit's fit leaves, as arrays."""
    return (m.is_valid(queries()), m.correct(queries()), m.signed_distance(queries()))


def _fit_state(m):
    """What a fit leaves, as arrays (compared bit for bit)."""
    if isinstance(m, js.LearnedConstraint):
        return (m.samples_, np.float64(m.h_), np.float64(m.locality_), m.owners_, m.som_.prototypes_,
                m.is_valid(queries()), m.correct(queries()))
    return (m.prototypes_, m.training_winners_, np.int64(m.n_epochs_), m.correct(queries()))


# -- the table ---------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One row: ``call(*quats, **kw)``.

    ``out``: "q" for a quaternion result, "x" for any other, "dict", or a
    tuple of those for tuple results. ``rowwise``: one quaternion's answer
    is the batch answer's row. ``singles``: one-quaternion inputs are
    checked too. ``data``: "queries" or "train" (for fits). ``nonunit``:
    inputs scaled off unit length (what ``normalize`` is for).
    ``equivariant``: the result does not depend on the order at all
    (normalising rolled components gives rolled results), so the flag
    cannot be seen in it.
    """

    call: Callable
    out: object
    rowwise: bool = True
    singles: bool = True
    arity: int = 1
    data: str = "queries"
    nonunit: bool = False
    equivariant: bool = False


def _method(kind, name, **fixed):
    return lambda *q, **kw: getattr(model(kind), name)(*q, **fixed, **kw)


def _joint(name):
    """A SkeletonConstraint method on its one limited joint, "Arm"."""
    return lambda *q, **kw: getattr(model("skeleton"), name)("Arm", *q, **kw)


def _fit(cls):
    return lambda q, **kw: _fit_state(cls(6, 6, random_state=0).fit(q, **kw))


V = np.array([0.3, -1.2, 2.0])
AXIS = (0.0, 0.6, 0.8)

ORDER_CASES = {
    # quat.py
    "multiply": Case(js.multiply, "q", arity=2),
    "conjugate": Case(js.conjugate, "q"),
    "normalize": Case(js.normalize, "q", nonunit=True, equivariant=True),
    "canonical": Case(js.canonical, "q"),
    "rotate": Case(lambda q, **kw: js.rotate(q, V, **kw), "x"),
    "angle_between": Case(js.angle_between, "x", arity=2),
    "angle_between(degrees)": Case(lambda a, b, **kw: js.angle_between(a, b, degrees=True, **kw), "x", arity=2),
    "limb": Case(lambda q, **kw: js.limb(q, AXIS, **kw), "x"),
    "swing_twist": Case(lambda q, **kw: js.swing_twist(q, AXIS, **kw), ("q", "q")),
    "twist_angle": Case(lambda q, **kw: js.twist_angle(q, AXIS, degrees=True, **kw), "x"),
    "align_hemisphere": Case(js.align_hemisphere, "q", rowwise=False),
    # constraint.py
    "ConeConstraint.swing_angle": Case(_method("cone", "swing_angle"), "x"),
    "ConeConstraint.is_valid": Case(_method("cone", "is_valid"), "x"),
    "ConeConstraint.correct": Case(_method("cone", "correct"), "q"),
    "EllipticConeConstraint.is_valid": Case(_method("elliptic", "is_valid"), "x"),
    "EllipticConeConstraint.correct": Case(_method("elliptic", "correct"), "q"),
    "EllipticConeConstraint.signed_distance": Case(_method("elliptic", "signed_distance"), "x"),
    "ConeMinusConeConstraint.is_valid": Case(_method("kidney", "is_valid"), "x"),
    "ConeMinusConeConstraint.correct": Case(_method("kidney", "correct"), "q"),
    "ConeMinusConeConstraint.signed_distance": Case(_method("kidney", "signed_distance", degrees=True), "x"),
    "SwingTwistConstraint.is_valid": Case(_method("swing-twist", "is_valid"), "x"),
    "SwingTwistConstraint.correct": Case(_method("swing-twist", "correct"), "q"),
    "SwingTwistConstraint.angles": Case(_method("swing-twist", "angles"), ("x", "x")),
    "SwingTwistConstraint.clamp_separately": Case(_method("swing-twist", "clamp_separately"), "q"),
    # som.py
    "QuaternionSOM.fit": Case(_fit(js.QuaternionSOM), ("x",) * 4, rowwise=False, singles=False, data="train"),
    "QuaternionSOM.winner": Case(_method("som", "winner"), "x"),
    "QuaternionSOM.winner(strict)": Case(_method("som-strict", "winner"), "x"),
    "QuaternionSOM.distance": Case(_method("som", "distance"), "x"),
    "QuaternionSOM.correct": Case(_method("som", "correct"), "q"),
    "QuaternionSOM.correct(strict)": Case(_method("som-strict", "correct"), "q"),
    "QuaternionSOM.quantization_error": Case(_method("som", "quantization_error"), "x", rowwise=False),
    "QuaternionSOM.topographic_error": Case(_method("som", "topographic_error"), "x", rowwise=False),
    # learned.py
    "LearnedConstraint.fit": Case(_fit(js.LearnedConstraint), ("x",) * 7, rowwise=False, singles=False, data="train"),
    "LearnedConstraint.hull_distance": Case(_method("learned", "hull_distance"), "x"),
    # (one quaternion: see test_learned_limbs_of_one_quaternion_has_no_leading_axis)
    "LearnedConstraint.limbs": Case(_method("learned", "limbs"), "x", singles=False),
    "LearnedConstraint.is_valid": Case(_method("learned", "is_valid"), "x"),
    "LearnedConstraint.correct": Case(_method("learned", "correct"), "q"),
    "LearnedConstraint.correct(paper)": Case(_method("learned-paper", "correct"), "q"),
    "LearnedConstraint.signed_distance": Case(_method("learned", "signed_distance"), "x"),
    "LearnedConstraint.signed_distance(degrees)": Case(_method("learned", "signed_distance", degrees=True), "x"),
    # limits.py
    "SwingTwistLimit.fit": Case(lambda q, **kw: _limit_state(js.SwingTwistLimit(AXIS).fit(q, **kw)), ("x",) * 3,
                                rowwise=False, singles=False, data="train"),
    "SwingTwistLimit.is_valid": Case(_method("swing-limit", "is_valid"), "x"),
    "SwingTwistLimit.correct": Case(_method("swing-limit", "correct"), "q"),
    "SwingTwistLimit.signed_distance": Case(_method("swing-limit", "signed_distance"), "x"),
    "SwingTwistLimit.outside_deg": Case(_method("swing-limit", "outside_deg"), "x"),
    "SwingTwistLimit.margin_needed": Case(_method("swing-limit", "margin_needed"), "x"),
    "EulerBoxLimit.fit": Case(lambda q, **kw: _limit_state(js.EulerBoxLimit("ZXY").fit(q, **kw)), ("x",) * 3,
                              rowwise=False, singles=False, data="train"),
    "EulerBoxLimit.is_valid": Case(_method("euler-box", "is_valid"), "x"),
    "EulerBoxLimit.correct": Case(_method("euler-box", "correct"), "q"),
    "EulerBoxLimit.signed_distance": Case(_method("euler-box", "signed_distance"), "x"),
    "EulerBoxLimit.outside_deg": Case(_method("euler-box", "outside_deg"), "x"),
    "EulerBoxLimit.margin_needed": Case(_method("euler-box", "margin_needed"), "x"),
    # hinge.py
    "HingeConstraint.fit": Case(lambda q, **kw: _limit_state(js.HingeConstraint(AXIS, off_axis_tol=40.0).fit(q, **kw)),
                                ("x",) * 3, rowwise=False, singles=False, data="train"),
    "HingeConstraint.is_valid": Case(_method("hinge", "is_valid"), "x"),
    "HingeConstraint.correct": Case(_method("hinge", "correct"), "q"),
    "HingeConstraint.signed_distance": Case(_method("hinge", "signed_distance"), "x"),
    "HingeConstraint.outside_deg": Case(_method("hinge", "outside_deg"), "x"),
    "HingeConstraint.hinge_angle": Case(_method("hinge", "hinge_angle"), "x"),
    "HingeConstraint.off_axis_angle": Case(_method("hinge", "off_axis_angle"), "x"),
    # skeleton.py: one joint of a fitted rig
    "SkeletonConstraint.is_valid": Case(_joint("is_valid"), "x"),
    "SkeletonConstraint.correct": Case(_joint("correct"), "q"),
    "SkeletonConstraint.outside_deg": Case(_joint("outside_deg"), "x"),
    "SkeletonConstraint.signed_distance": Case(_joint("signed_distance"), "x"),
    # metrics.py
    "evaluate": Case(lambda q, **kw: js.evaluate(model("learned"), q, model("cone"), **kw), "dict",
                     rowwise=False, singles=False),
}

#: Callables with a ``scalar_first`` parameter checked by dedicated tests
#: below: file readers, and ``from_limb`` (no quaternion input).
OTHER_ORDER_CASES = {"read_quaternions", "load_joint", "from_limb", "BvhMotion.set_local_quaternions",
                     "rotation_speed"}


def _new_baseline(name):
    cls = getattr(baselines, name)
    return cls(4, 4, random_state=0) if name == "PaperBaseline" else cls()


@functools.cache
def _fitted_baseline(name):
    return _new_baseline(name).fit(train())


def _baseline_call(name, method):
    def call(q):
        if method == "fit":
            b = _new_baseline(name).fit(q)
            return b.is_valid(queries()), b.correct(queries())
        return getattr(_fitted_baseline(name), method)(q)

    return call


#: Callables that take quaternions without a ``scalar_first`` parameter
#: (scalar-last only): a ``Rotation`` must still give its ``as_quat()``
#: answer. Batches only (some baselines answer one row as a batch).
ROTATION_CASES = {f"{b}.{m}": _baseline_call(b, m) for b in baselines.__all__ for m in ("fit", "is_valid", "correct")}
#: ... and the CSV writer, checked by a dedicated test below.
OTHER_ROTATION_CASES = {"write_quaternions_csv",
                        # not quaternions: two rigs named a and b
                        "hierarchy_difference", "Rig.difference"}


def _rot(q):
    return Rotation.from_quat(q)


def _as_first(q):
    """The scalar-first spelling of a scalar-last input (array or list)."""
    if isinstance(q, list):
        return [q[i] for i in TO_FIRST]
    return np.ascontiguousarray(np.asarray(q)[..., TO_FIRST])


def _roll(out, spec):
    """Quaternion outputs of a scalar-last call, in scalar-first order."""
    if isinstance(spec, tuple):
        return tuple(_roll(o, s) for o, s in zip(out, spec))
    return np.asarray(out)[..., TO_FIRST] if spec == "q" else out


def _row(out, i):
    return tuple(np.asarray(o)[i] for o in out) if isinstance(out, tuple) else np.asarray(out)[i]


def assert_identical(got, want, what):
    """Same kind of result, shape, dtype and bits."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), what
        for k in want:
            assert_identical(got[k], want[k], f"{what}[{k!r}]")
        return
    if isinstance(want, tuple):
        assert isinstance(got, tuple) and len(got) == len(want), what
        for i, (g, w) in enumerate(zip(got, want)):
            assert_identical(g, w, f"{what}[{i}]")
        return
    g, w = np.asarray(got), np.asarray(want)
    assert g.shape == w.shape and g.dtype == w.dtype, f"{what}: {g.shape} {g.dtype} vs {w.shape} {w.dtype}"
    assert g.tobytes() == w.tobytes(), f"{what}: not bit-identical\n{g}\nvs\n{w}"


def _flat(out):
    """Every number of a result, as one float array."""
    if isinstance(out, dict):
        return np.concatenate([_flat(v) for v in out.values()])
    if isinstance(out, tuple):
        return np.concatenate([_flat(v) for v in out])
    return np.ravel(np.asarray(out, dtype=float))


#: Rows of queries() checked one at a time: a training row (valid for every
#: constraint here but the elliptic cone), a random rotation invalid for all.
SINGLE_ROWS = (1, 8)
SCALE = np.linspace(0.5, 3.0, len(queries()))[:, None]


def _batch_args(case):
    if case.data == "train":
        return [train()]
    qs = [queries(), queries_b()][: case.arity]
    return [q * SCALE for q in qs] if case.nonunit else qs


def _args(case, form, row):
    """The quaternion arguments of one row of the table, scalar-last."""
    batch = _batch_args(case)
    if form in ("batch", "rotation batch"):
        return batch
    assert case.singles
    rows = [q[row].copy() for q in batch]
    return [r.tolist() for r in rows] if form == "single list" else rows


FORMS = [("batch", None), ("rotation batch", None)] + [
    (f, row) for row in SINGLE_ROWS for f in ("single", "single list", "rotation single")]
ROWS = [(n, f, row) for n, c in ORDER_CASES.items() for f, row in FORMS if c.singles or row is None]


@pytest.mark.parametrize("name,form,row", ROWS)
def test_scalar_first_and_rotation_inputs_give_the_scalar_last_answers(name, form, row):
    case = ORDER_CASES[name]
    qs = _args(case, form, row)
    if form.startswith("rotation"):
        rots = [_rot(q) for q in qs]
        want = case.call(*[r.as_quat() for r in rots])
        # A Rotation gives the answer of its as_quat() array, and
        # scalar_first=True asks for quaternion outputs as (w, x, y, z).
        assert_identical(case.call(*rots), want, f"{name} on a {form}")
        assert_identical(case.call(*rots, scalar_first=True), _roll(want, case.out),
                         f"{name} on a {form}, scalar_first")
        return
    want = case.call(*qs)
    assert_identical(case.call(*[_as_first(q) for q in qs], scalar_first=True), _roll(want, case.out),
                     f"{name} on a {form}, scalar_first=True")
    assert_identical(case.call(*qs, scalar_first=False), want, f"{name} on a {form}, scalar_first=False")
    if form != "batch" and case.rowwise:
        # One quaternion in, one answer out, without the leading axis: the
        # batch answer's row, bit for bit (single-row fast paths included).
        assert_identical(want, _row(case.call(*_batch_args(case)), row), f"{name}: {form} against the batch row")


@pytest.mark.parametrize("name", [n for n, c in ORDER_CASES.items() if not c.equivariant])
def test_each_row_of_the_table_tells_the_orders_apart(name):
    # Scalar-first data read as scalar-last gives another answer, so a call
    # that ignored the flag (or the order of its output) would fail the
    # table above.
    case = ORDER_CASES[name]
    qs = _batch_args(case)
    misread = case.call(*[_as_first(q) for q in qs])
    assert not np.array_equal(_flat(misread), _flat(_roll(case.call(*qs), case.out)), equal_nan=True)


def test_one_row_broadcasts_against_many_in_either_order():
    a, b = queries()[3], queries_b()
    for fn, out in ((js.multiply, "q"), (js.angle_between, "x")):
        want = fn(a, b)
        assert_identical(fn(_as_first(a), _as_first(b), scalar_first=True), _roll(want, out), fn.__name__)
        assert_identical(fn(_rot(a), _rot(b)), fn(_rot(a).as_quat(), _rot(b).as_quat()), fn.__name__)
        assert_identical(fn(b, a), fn(b, np.broadcast_to(a, b.shape).copy()), fn.__name__)


def test_learned_limbs_of_one_quaternion_has_no_leading_axis():
    # Every other one-quaternion query answers without the leading axis
    # (quat.limb(q) is (3,)).
    lc = model("learned")
    q = queries()[8]
    assert lc.limbs(q).shape == (3,)
    np.testing.assert_array_equal(lc.limbs(q), lc.limbs(queries())[8])


def test_from_limb_returns_the_order_asked_for():
    # No quaternion input: scalar_first only orders the output.
    v = np.array([[1.0, 0.0, 0.0], [0.2, 0.9, -0.3], [-0.5, 0.1, 0.4]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    want = js.from_limb(v, (0.0, 0.6, 0.8))
    assert_identical(js.from_limb(v, (0.0, 0.6, 0.8), scalar_first=True), want[:, TO_FIRST], "from_limb")
    assert_identical(js.from_limb(v[1], scalar_first=True), js.from_limb(v[1])[TO_FIRST], "from_limb single")
    # Scalar-last as scipy reads it: the rest axis turns onto each direction.
    np.testing.assert_allclose(Rotation.from_quat(want).apply([0.0, 0.6, 0.8]), v, atol=1e-12)


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 0.6, 0.8)])
def test_samplers_return_scalar_last_quaternions(axis):
    # scipy reads the rows as (x, y, z, w): each turns the rest axis onto the
    # direction drawn with the same seed; the shortest arc has w >= 0 and no
    # component along the axis.
    for n, draw, dirs in (
        (500, lambda: js.sample_cone(500, 70, rng=3, axis=axis),
         lambda: js.sample_cone_directions(500, 70, rng=3, axis=axis)),
        (500, lambda: js.sample_sphere(500, rng=4, axis=axis),
         lambda: js.sample_sphere_directions(500, rng=4, exclude=tuple(-c for c in axis))),
    ):
        q = draw()
        assert q.shape == (n, 4)
        np.testing.assert_allclose(Rotation.from_quat(q).apply(axis), dirs(), atol=1e-12)
        assert (q[:, 3] >= 0).all()
        np.testing.assert_allclose(q[:, :3] @ np.asarray(axis), 0.0, atol=1e-15)


@pytest.mark.parametrize("name", list(ROTATION_CASES))
def test_scalar_last_only_callables_take_rotation_batches(name):
    r = _rot(queries())
    assert_identical(ROTATION_CASES[name](r), ROTATION_CASES[name](r.as_quat()), name)


def test_write_quaternions_csv_takes_a_rotation(tmp_path):
    r = _rot(queries())
    io.write_quaternions_csv(tmp_path / "r.csv", r)
    io.write_quaternions_csv(tmp_path / "a.csv", r.as_quat())
    assert (tmp_path / "r.csv").read_bytes() == (tmp_path / "a.csv").read_bytes()


def test_read_quaternions_returns_npy_rows_as_stored_in_either_order(tmp_path):
    # Documented: NPY arrays come back in the order stored (scalar_first is
    # for the functions that use them); CSV columns are named, scalar-last.
    q = queries()
    np.save(tmp_path / "first.npy", _as_first(q))
    for flag in (False, True):
        assert_identical(io.read_quaternions(tmp_path / "first.npy", scalar_first=flag), _as_first(q), "npy")
    io.write_quaternions_csv(tmp_path / "t.csv", q)
    for flag in (False, True):
        assert_identical(io.read_quaternions(tmp_path / "t.csv", scalar_first=flag), q, "csv")


def test_load_joint_reads_scalar_first_npy_tracks(tmp_path):
    q = queries()
    np.save(tmp_path / "first.npy", _as_first(q))
    np.save(tmp_path / "last.npy", q)
    assert_identical(load_joint(tmp_path / "first.npy", scalar_first=True).quaternions, q, "npy scalar_first")
    assert_identical(load_joint(tmp_path / "last.npy").quaternions, q, "npy scalar-last")


def test_load_joint_leaves_named_csv_columns_alone_with_scalar_first(tmp_path):
    # Documented: "scalar_first: NPY rows are (w, x, y, z)"; a CSV names its
    # columns (qx,qy,qz,qw), so the flag must not reorder them.
    q = queries()
    io.write_quaternions_csv(tmp_path / "t.csv", q)
    assert_identical(load_joint(tmp_path / "t.csv", scalar_first=True).quaternions, q, "csv with scalar_first")


# -- the table covers the API ----------------------------------------------------------

MODULES = (quat, som, learned, constraint, metrics, io, motion, sampling, baselines, limits, skeleton, hinge)
QUAT_PARAMS = {"q", "a", "b", "test_q"}


def _public_callables():
    for mod in MODULES:
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.isclass(obj):
                for mname, member in inspect.getmembers(obj):
                    if not mname.startswith("_") and callable(member):
                        yield f"{name}.{mname}", member
            elif callable(obj):
                yield name, obj


def _params(fn):
    try:
        return set(inspect.signature(fn).parameters)
    except (TypeError, ValueError):  # builtins of exception classes
        return set()


def test_every_public_quaternion_method_is_in_the_table():
    order = {n for n, fn in _public_callables() if "scalar_first" in _params(fn)}
    assert len(order) > 30  # the walk found the API
    covered = {n.split("(")[0] for n in ORDER_CASES} | OTHER_ORDER_CASES
    assert order - covered == set(), "public callables taking scalar_first without a row in ORDER_CASES"
    assert covered - order == set(), "rows for callables that take no scalar_first (any more)"
    plain = {n for n, fn in _public_callables() if _params(fn) & QUAT_PARAMS and "scalar_first" not in _params(fn)}
    assert plain - set(ROTATION_CASES) - OTHER_ROTATION_CASES == set(), (
        "public callables taking quaternions without a row in ROTATION_CASES")
