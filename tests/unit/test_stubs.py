"""python/jointsom/_core.pyi describes the built extension module.

``mypy.stubtest`` compares the stub with the module as built: every
function, class, method, property and constant present on both sides, with
the same parameter names, defaults and kinds, and @final where the class
cannot be subclassed. It cannot see what a native function returns, nor
whether a getter is writable, so the other checks here call every entry of
the stub on small valid inputs and compare the values with the stub's return
annotations (NumPy dtypes included), and compare the runtime getters with
the stub's read-only properties.

After changing the bindings (crates/jointsom-py/src/lib.rs), rebuild the
module and run ``python -m pytest tests/unit/test_stubs.py``, or directly
``python -m mypy.stubtest jointsom._core --strict-type-check-only``.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jointsom as js
from jointsom import _core

pytest.importorskip("mypy.stubtest", reason="mypy is not installed (it is listed in requirements-dev.txt)")

STUB = Path(_core.__file__).with_name("_core.pyi")
STUBTEST = [sys.executable, "-m", "mypy.stubtest", "jointsom._core", "--strict-type-check-only"]


def run_stubtest(cwd: Path, mypypath: Path | None = None) -> subprocess.CompletedProcess:
    # stubtest writes a .mypy_cache into its working directory: keep it out
    # of the tree. MYPYPATH, when given, is searched before the installed
    # package, so a stub placed there is the one checked.
    env = dict(os.environ)
    env.pop("MYPYPATH", None)
    if mypypath is not None:
        env["MYPYPATH"] = str(mypypath)
    return subprocess.run(STUBTEST, cwd=cwd, env=env, capture_output=True, text=True)


def test_stub_matches_the_built_module(tmp_path):
    r = run_stubtest(tmp_path)
    assert r.returncode == 0, (
        "python/jointsom/_core.pyi disagrees with the built jointsom._core; "
        f"update the stub.\n--- stubtest output ---\n{r.stdout}{r.stderr}"
    )


def test_stubtest_reports_a_stale_stub(tmp_path):
    # The check above must be able to fail: a stub with a renamed function
    # and a renamed parameter is reported, naming both.
    text = STUB.read_text()
    assert "def quat_spread(q: _F64)" in text and "def quat_thin(q: _F64, min_angle: float)" in text
    stale = text.replace("def quat_spread(q: _F64)", "def quat_spread_old(q: _F64)").replace(
        "def quat_thin(q: _F64, min_angle: float)", "def quat_thin(q: _F64, min_spacing: float)"
    )
    pkg = tmp_path / "stubs" / "jointsom"
    pkg.mkdir(parents=True)
    (pkg / "__init__.pyi").write_text("")
    (pkg / "_core.pyi").write_text(stale)
    r = run_stubtest(tmp_path, tmp_path / "stubs")
    out = r.stdout + r.stderr
    assert r.returncode != 0, out
    assert "jointsom._core.quat_spread is not present in stub" in out, out
    assert "jointsom._core.quat_spread_old is not present at runtime" in out, out
    assert 'jointsom._core.quat_thin is inconsistent, stub parameter "min_spacing"' in out, out


def test_read_only_attributes_are_declared_as_properties(calls):
    # stubtest accepts a plain (writable) attribute in the stub for a
    # read-only getter at runtime; the stub must say `@property`, no setter.
    _, _, classes = stub_tree()
    checked = 0
    for name, cls in classes.items():
        runtime = getattr(_core, name, None)
        if not isinstance(runtime, type) or issubclass(runtime, BaseException):
            continue
        getters = {k for k, v in vars(runtime).items() if type(v).__name__ == "getset_descriptor"}
        decorators = {i.name: [ast.unparse(d) for d in i.decorator_list] for i in cls.body if isinstance(i, ast.FunctionDef)}
        props = {k for k, ds in decorators.items() if "property" in ds}
        assert props == getters, f"{name}: runtime getters {sorted(getters)}, stub properties {sorted(props)}"
        assert not [d for ds in decorators.values() for d in ds if d.endswith(".setter")], name
        obj = calls[f"{name}.__new__"][0]()
        for g in getters:
            with pytest.raises(AttributeError):
                setattr(obj, g, getattr(obj, g))
            checked += 1
    assert checked >= 5  # Som.shape, StaticJoint.tol, Learned.h, .locality, .margin


# -- return values against the stub's annotations -------------------------------------


def stub_tree():
    tree = ast.parse(STUB.read_text())
    aliases, classes = {}, {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            aliases[node.targets[0].id] = node.value
        elif isinstance(node, ast.ClassDef):
            classes[node.name] = node
    return tree, aliases, classes


def is_typed_dict(cls: ast.ClassDef) -> bool:
    return any(isinstance(b, ast.Name) and b.id == "TypedDict" for b in cls.bases)


def stub_entries():
    """``{"name" or "Class.member": return annotation}`` of every function,
    method (``__new__`` included) and property the stub declares."""
    tree, _, classes = stub_tree()
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            out[node.name] = node.returns
    for name, cls in classes.items():
        if is_typed_dict(cls) or any(isinstance(b, ast.Name) and b.id == "ValueError" for b in cls.bases):
            continue
        for item in cls.body:
            if isinstance(item, ast.FunctionDef):
                out[f"{name}.{item.name}"] = item.returns
    return out


def conforms(value, ann, aliases, classes) -> str | None:
    """None if ``value`` is of the annotated type, else what differs."""
    if isinstance(ann, ast.Constant) and ann.value is None:
        return None if value is None else f"expected None, got {type(value).__name__}"
    if isinstance(ann, ast.BinOp) and isinstance(ann.op, ast.BitOr):
        left, right = conforms(value, ann.left, aliases, classes), conforms(value, ann.right, aliases, classes)
        return None if left is None or right is None else f"{left}; or {right}"
    if isinstance(ann, ast.Name):
        if ann.id in aliases:
            return conforms(value, aliases[ann.id], aliases, classes)
        builtin = {"float": float, "int": int, "bool": bool, "str": str}.get(ann.id)
        if builtin is not None:
            if isinstance(value, bool) and builtin is not bool:
                return f"expected {ann.id}, got bool"
            return None if isinstance(value, builtin) else f"expected {ann.id}, got {type(value).__name__}"
        cls = classes[ann.id]
        if is_typed_dict(cls):
            fields = {ast.unparse(i.target): i.annotation for i in cls.body if isinstance(i, ast.AnnAssign)}
            if not isinstance(value, dict) or set(value) != set(fields):
                return f"expected a dict with keys {sorted(fields)}, got {value!r}"
            for k, a in fields.items():
                err = conforms(value[k], a, aliases, classes)
                if err:
                    return f"[{k!r}]: {err}"
            return None
        return None if isinstance(value, getattr(_core, ann.id)) else f"expected {ann.id}, got {type(value).__name__}"
    if isinstance(ann, ast.Subscript):
        head = ast.unparse(ann.value)
        args = ann.slice.elts if isinstance(ann.slice, ast.Tuple) else [ann.slice]
        if head == "npt.NDArray":
            want = np.dtype(getattr(np, ast.unparse(args[0]).removeprefix("np.")))
            if not isinstance(value, np.ndarray):
                return f"expected an ndarray of {want}, got {type(value).__name__}"
            return None if value.dtype == want else f"expected dtype {want}, got {value.dtype}"
        if head == "tuple":
            if not isinstance(value, tuple) or len(value) != len(args):
                return f"expected a tuple of {len(args)}, got {value!r}"
            for i, (v, a) in enumerate(zip(value, args)):
                err = conforms(v, a, aliases, classes)
                if err:
                    return f"[{i}]: {err}"
            return None
        if head == "list":
            if not isinstance(value, list):
                return f"expected a list, got {type(value).__name__}"
            for i, v in enumerate(value):
                err = conforms(v, args[0], aliases, classes)
                if err:
                    return f"[{i}]: {err}"
            return None
    raise AssertionError(f"the checker does not read the annotation {ast.unparse(ann)}; extend conforms()")


X = (1.0, 0.0, 0.0)
SCHEDULE = {
    "lr_initial": 1.0, "lr_min": 0.01, "lr_factor": 0.9, "lr_period": 2,
    "radius_initial": 2.0, "radius_min": 0.0, "radius_factor": 0.8, "radius_period": 2,
}


@pytest.fixture(scope="module")
def calls():
    """Every stub entry with calls of it on valid input (``X | None``
    returns are called on both the fast path and the path giving None)."""
    q = np.ascontiguousarray(js.sample_cone(200, 60, rng=np.random.default_rng(7)))
    v = np.ascontiguousarray(js.quat.limb(q))
    one, non_unit = np.ascontiguousarray(q[0]), np.ascontiguousarray(q[0] * 2.0)
    som, summary = _core.Som.train((4, 4, 1), SCHEDULE, 5, 0.1, q, 3)
    learned = _core.Learned(som, q, np.ascontiguousarray(summary["winners"]), 8, 0.5, 2, 16)
    static = _core.StaticJoint(q[:3], 0.02)
    cone = _core.Cone(X, 1.0)
    ell = _core.EllipticCone(X, (0.0, 1.0, 0.0), 1.0, 0.5)
    cmc = _core.ConeMinusCone(X, 1.2, (1.0, 0.3, 0.0), 0.2)
    st = _core.SwingTwist(X, 1.0, -0.5, 0.5)
    hinge = _core.HingeJoint(X, -1.0, 0.5, 0.01)

    def set_threads():
        with js.num_threads(1):  # restores the process's setting after
            return _core.set_num_threads(1)

    table = {
        "set_num_threads": [set_threads],
        "get_num_threads": [_core.get_num_threads],
        "quat_multiply": [lambda: _core.quat_multiply(q, q)],
        "quat_conjugate": [lambda: _core.quat_conjugate(q)],
        "quat_scan": [lambda: _core.quat_scan(q, 1e-6)],
        "quat_normalize": [lambda: _core.quat_normalize(q)],
        "quat_canonical": [lambda: _core.quat_canonical(q)],
        "quat_rotate": [lambda: _core.quat_rotate(q, v)],
        "quat_angle_between": [lambda: _core.quat_angle_between(q, q)],
        "quat_to_limbs": [lambda: _core.quat_to_limbs(q, X)],
        "limbs_to_quat": [lambda: _core.limbs_to_quat(v, X)],
        "quat_swing_twist": [lambda: _core.quat_swing_twist(q, X)],
        "quat_twist_angle": [lambda: _core.quat_twist_angle(q, X)],
        "quat_thin": [lambda: _core.quat_thin(q, 0.01)],
        "HingeJoint.__new__": [lambda: _core.HingeJoint(X, -1.0, 0.5, 0.01)],
        "HingeJoint.axis": [lambda: hinge.axis],
        "HingeJoint.lo": [lambda: hinge.lo],
        "HingeJoint.hi": [lambda: hinge.hi],
        "HingeJoint.off_axis_tol": [lambda: hinge.off_axis_tol],
        "HingeJoint.angles": [lambda: hinge.angles(q)],
        "HingeJoint.is_valid": [lambda: hinge.is_valid(q)],
        "HingeJoint.correct": [lambda: hinge.correct(q)],
        "HingeJoint.signed_distance": [lambda: hinge.signed_distance(q)],
        "quat_log_at": [lambda: _core.quat_log_at((0.0, 0.0, 0.0, 1.0), q)],
        "quat_exp_at": [lambda: _core.quat_exp_at((0.0, 0.0, 0.0, 1.0), np.ascontiguousarray(q[:, :3]))],
        "quat_spread": [lambda: _core.quat_spread(q)],
        "training_plan": [lambda: _core.training_plan(16, 0.1, 20, 3, 5)],
        "simd_info": [_core.simd_info],
        "Cone.__new__": [lambda: _core.Cone(X, 1.0)],
        "Cone.swing_angle": [lambda: cone.swing_angle(q)],
        "Cone.is_valid": [lambda: cone.is_valid(q)],
        "Cone.correct": [lambda: cone.correct(q)],
        "StaticJoint.__new__": [lambda: _core.StaticJoint(q[:3], 0.02)],
        "StaticJoint.refs": [static.refs],
        "StaticJoint.tol": [lambda: static.tol],
        "StaticJoint.is_valid": [lambda: static.is_valid(q)],
        "StaticJoint.correct": [lambda: static.correct(q)],
        "StaticJoint.signed_distance": [lambda: static.signed_distance(q)],
        "SwingTwist.__new__": [lambda: _core.SwingTwist(X, 1.0, -0.5, 0.5)],
        "SwingTwist.angles": [lambda: st.angles(q)],
        "SwingTwist.clamp_separately": [lambda: st.clamp_separately(q)],
        "SwingTwist.is_valid": [lambda: st.is_valid(q)],
        "SwingTwist.correct": [lambda: st.correct(q)],
        "Som.__new__": [lambda: _core.Som((4, 4, 1), som.prototypes())],
        "Som.train": [lambda: _core.Som.train((2, 2, 1), SCHEDULE, 3, 0.1, q, 1, lambda *a: True, 0.0)],
        "Som.shape": [lambda: som.shape],
        "Som.prototypes": [som.prototypes],
        "Som.winners": [lambda: som.winners(q, False)],
        "Som.winner_indices": [lambda: som.winner_indices(q, True)],
        "Som.winner_one": [lambda: som.winner_one(one, False, 1e-6), lambda: som.winner_one(non_unit, False, 1e-6)],
        "Som.correct_one": [lambda: som.correct_one(one, False, 1e-6), lambda: som.correct_one(non_unit, False, 1e-6)],
        "Som.correct": [lambda: som.correct(q, False)],
        "Som.quantization_error": [lambda: som.quantization_error(q, False)],
        "Som.topographic_error": [lambda: som.topographic_error(q, False)],
        "Learned.__new__": [lambda: _core.Learned(som, q, np.ascontiguousarray(summary["winners"]), 8, 0.5, 2, 16)],
        "Learned.h": [lambda: learned.h],
        "Learned.locality": [lambda: learned.locality],
        "Learned.margin": [lambda: learned.margin],
        "Learned.set_margin": [lambda: learned.set_margin(0.5)],
        "Learned.boundary_samples": [learned.boundary_samples],
        "Learned.hull_distance": [lambda: learned.hull_distance(q)],
        "Learned.is_valid_one": [lambda: learned.is_valid_one(one, 1e-6), lambda: learned.is_valid_one(non_unit, 1e-6)],
        "Learned.correct_one": [lambda: learned.correct_one(one, 1e-6), lambda: learned.correct_one(non_unit, 1e-6)],
        "Learned.is_valid": [lambda: learned.is_valid(q)],
        "Learned.correct": [lambda: learned.correct(q)],
        "Learned.signed_distance": [lambda: learned.signed_distance(q)],
    }
    for name, c in (("EllipticCone", ell), ("ConeMinusCone", cmc)):
        table[f"{name}.is_valid"] = [lambda c=c: c.is_valid(q)]
        table[f"{name}.correct"] = [lambda c=c: c.correct(q)]
        table[f"{name}.signed_distance"] = [lambda c=c: c.signed_distance(q)]
    table["EllipticCone.__new__"] = [lambda: _core.EllipticCone(X, (0.0, 1.0, 0.0), 1.0, 0.5)]
    table["ConeMinusCone.__new__"] = [lambda: _core.ConeMinusCone(X, 1.2, (1.0, 0.3, 0.0), 0.2)]
    return table


def test_every_stub_entry_has_a_sample_call(calls):
    declared = set(stub_entries())
    assert not declared - set(calls), f"add sample calls for {sorted(declared - set(calls))}"
    assert not set(calls) - declared, f"sample calls for entries the stub lacks: {sorted(set(calls) - declared)}"


def test_return_values_have_the_types_the_stub_declares(calls):
    _, aliases, classes = stub_tree()
    wrong = []
    for name, ann in stub_entries().items():
        values = [call() for call in calls.get(name, [])]
        for value in values:
            err = conforms(value, ann, aliases, classes)
            if err:
                wrong.append(f"{name} -> {ast.unparse(ann)}: {err}")
        # An `X | None` return is only checked if the calls take both branches.
        if isinstance(ann, ast.BinOp) and "None" in ast.unparse(ann).split(" | "):
            if not (any(v is None for v in values) and any(v is not None for v in values)):
                wrong.append(f"{name}: the sample calls must return both None and a value")
    assert not wrong, "\n".join(wrong)
