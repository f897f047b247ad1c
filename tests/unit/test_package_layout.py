"""The package's layout: the product apart from the paper's harness, an
import graph without cycles, optional dependencies that name their extra,
and no default path outside the project."""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

import jointsom as js
from jointsom.errors import MissingDependencyError

PACKAGE = Path(js.__file__).resolve().parent
OPTIONAL = ("matplotlib", "sklearn", "distributed")


# -- the import graph -------------------------------------------------------------------


def _module_name(path: Path) -> str:
    parts = ("jointsom", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1]) if parts[-1] == "__init__" else ".".join(parts)


def _is_source_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:])
    return (PACKAGE / rel).with_suffix(".py").is_file() or (PACKAGE / rel / "__init__.py").is_file()


def _is_module(name: str) -> bool:
    """A source or compiled module (``jointsom._core``), not a name in one."""
    try:
        return _is_source_module(name) or importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        return False


def import_graph() -> dict[str, dict[str, set[str]]]:
    """{module: {"module level": {...}, "in functions": {...}}}: the
    jointsom source modules each one imports (the compiled ``_core`` left
    out), read from the source with ``ast``."""
    graph = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = _module_name(path)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        edges = {"module level": set(), "in functions": set()}
        tree = ast.parse(path.read_text(encoding="utf-8"))
        in_function = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                in_function.update(id(n) for n in ast.walk(node) if n is not node)
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(base + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for alias in node.names:  # `from . import executors` imports a module
                    sub = f"{base}.{alias.name}"
                    targets.append(sub if _is_module(sub) else base)
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for t in targets:
                if t.split(".")[0] == "jointsom" and _is_source_module(t) and t != name:
                    edges["in functions" if id(node) in in_function else "module level"].add(t)
        graph[name] = edges
    return graph


def _cycle(graph):
    """One import cycle as a list of modules, or None."""
    edges = {m: e["module level"] | e["in functions"] for m, e in graph.items()}
    state = {}

    def visit(m, stack):
        state[m] = "open"
        stack.append(m)
        for n in sorted(edges.get(m, ())):
            if state.get(n) == "open":
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n, stack)):
                return found
        stack.pop()
        state[m] = "done"
        return None

    for m in sorted(edges):
        if m not in state and (found := visit(m, [])):
            return found
    return None


def test_the_import_graph_has_no_cycle_even_through_imports_inside_functions():
    graph = import_graph()
    assert {"jointsom.io", "jointsom.som", "jointsom.learned", "jointsom.paper.experiments"} <= set(graph)
    assert _cycle(graph) is None, f"import cycle: {' -> '.join(_cycle(graph))}"


def test_io_imports_no_model_module_and_the_models_reach_io_directly():
    graph = import_graph()
    io_imports = graph["jointsom.io"]["module level"] | graph["jointsom.io"]["in functions"]
    assert not io_imports & {"jointsom.som", "jointsom.learned", "jointsom.base", "jointsom"}, io_imports
    for model in ("jointsom.som", "jointsom.learned"):
        assert "jointsom.io" in graph[model]["module level"]


def test_io_touches_no_private_state_of_other_objects():
    """Model files go through the models' to_dict/from_dict: io reads no
    ``obj._name`` other than its own objects' (``self._f``)."""
    tree = ast.parse((PACKAGE / "io.py").read_text(encoding="utf-8"))
    private = [
        f"line {node.lineno}: {ast.unparse(node)}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
        and not (isinstance(node.value, ast.Name) and node.value.id == "self")
    ]
    assert private == []


def test_the_product_modules_import_nothing_from_the_paper_harness():
    graph = import_graph()
    product = [m for m in graph if not m.startswith("jointsom.paper") and m != "jointsom.cli"]
    for m in product:
        imported = graph[m]["module level"] | graph[m]["in functions"]
        assert not [t for t in imported if t.startswith("jointsom.paper")], m


def test_import_jointsom_loads_neither_the_paper_harness_nor_an_optional_dependency():
    code = ("import sys, jointsom; print(sorted(m for m in sys.modules if m.startswith(('jointsom.paper', "
            "'jointsom.plots', 'jointsom.cli', 'matplotlib', 'sklearn', 'distributed'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
    assert not [n for n in js.__all__ if n in ("paper", "experiments", "baselines", "compare", "report")]


# -- optional dependencies ------------------------------------------------------------------


@pytest.fixture
def block(monkeypatch):
    """block(name): make ``import name`` (and its submodules) fail as if
    the package were not installed."""

    def block(name):
        monkeypatch.setitem(sys.modules, name, None)
        for m in [m for m in sys.modules if m.startswith(name + ".")]:
            monkeypatch.setitem(sys.modules, m, None)

    return block


@pytest.fixture(scope="module")
def learned():
    return js.LearnedConstraint(5, 5, k=8, random_state=0).fit(js.sample_cone(300, 60, rng=0))


def _plot_model(tmp_path, learned):
    from jointsom.plots import model_plot

    model_plot(tmp_path / "m.png", learned, grid=11, twists=4)


def _figure2_panel(tmp_path, learned):
    from jointsom.paper.figures import figure2_panel

    rows = [{"range_deg": r, "nodes": 100, "e3_mean": 0.1, "mse": 0.01} for r in (10.0, 20.0)]
    figure2_panel(rows, "fig2a", tmp_path / "a.png", tmp_path / "a.svg")


def _ocsvm(tmp_path, learned):
    from jointsom.paper.baselines import OneClassSVMBaseline

    OneClassSVMBaseline().fit(js.sample_cone(50, 60, rng=1))


def _dask(tmp_path, learned):
    from jointsom.executors import make_executor

    with make_executor("dask://127.0.0.1:9"):
        pass


@pytest.mark.parametrize("module,call,extra", [
    ("matplotlib", _plot_model, "plot"),
    ("matplotlib", _figure2_panel, "paper"),
    ("sklearn", _ocsvm, "paper"),
    ("distributed", _dask, "dask"),
], ids=["plots", "paper figures", "one-class SVM", "dask executor"])
def test_a_missing_optional_dependency_names_the_extra_that_installs_it(tmp_path, block, learned, module, call, extra):
    block(module)
    with pytest.raises(MissingDependencyError, match=rf"pip install 'jointsom\[{extra}\]'") as info:
        call(tmp_path, learned)
    assert isinstance(info.value, ImportError)
    assert info.value.extra == extra and info.value.name == module
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_the_extras_are_declared_in_pyproject():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    from jointsom._optional import EXTRAS

    root = PACKAGE.parents[1]
    declared = tomllib.loads((root / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra, packages in EXTRAS.items():
        names = {req.split(">")[0].split("=")[0].split("<")[0].strip() for req in declared[extra]}
        assert set(packages.values()) <= names, (extra, declared[extra])


def test_the_command_line_reports_a_missing_optional_dependency_in_one_line(tmp_path, learned):
    learned.save(tmp_path / "m.json")
    code = ("import sys; sys.modules['matplotlib'] = None; from jointsom.cli import main; "
            f"sys.exit(main(['plot', {str(tmp_path / 'm.json')!r}, '-o', {str(tmp_path / 'm.png')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("jointsom: error: ")
    assert "pip install 'jointsom[plot]'" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "m.png").exists()


# -- no default path outside the project -------------------------------------------------


def test_evaluate_motion_needs_the_data_folder_given(tmp_path):
    r = subprocess.run([sys.executable, "-m", "jointsom", "evaluate-motion", "--quick", "--out", str(tmp_path / "ev")],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2
    assert "the following arguments are required: --data" in r.stderr
    assert not (tmp_path / "ev").exists()
    from jointsom.paper.motion_eval import evaluate_motion

    with pytest.raises(TypeError, match="data"):
        evaluate_motion(quick=True)


def test_evaluate_motion_names_the_folder_it_found_no_recordings_in(tmp_path):
    r = subprocess.run([sys.executable, "-m", "jointsom", "evaluate-motion", "--quick", "--data", str(tmp_path),
                        "--out", str(tmp_path / "ev")], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert str(tmp_path / "mocap" / "cmu" / "01_01.bvh") in r.stderr and "--data" in r.stderr


def test_no_source_file_defaults_to_the_shared_workspace():
    offenders = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if "shared/data" in p.read_text()]
    assert offenders == []
