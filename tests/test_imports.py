"""The import graph of ``eic_drake``: no cycle, and the library never imports an experiment.

The graph is read from the source with :mod:`ast` (every ``import`` statement, at module
level or inside a function), so a cycle hidden in a function-level import counts too.
Experiments are reached only through the string table of :mod:`eic_drake.registry`
(docs/architecture.md#registry).
"""

from __future__ import annotations

import ast
import sys
import zipfile
from pathlib import Path

import pytest

import eic_drake
import eic_drake.diagrams
from eic_drake import registry
from eic_drake.experiment import Experiment, experiment_names, get_experiment

#: Top-level package name -> source folder.
PACKAGES = {"eic_drake": Path(eic_drake.__file__).parent,
            "eic_drake.diagrams": Path(eic_drake.diagrams.__file__).parent}
EXPERIMENTS = "eic_drake.diagrams"
ROOT = Path(__file__).resolve().parents[1]


def module_files() -> dict:
    """Module name -> source file of every module of the package (experiments included)."""
    out = {}
    for prefix, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([prefix] + parts)] = path
    return out


def imports_of(name: str, path: Path, known) -> set:
    """The package's modules that ``name`` imports (absolute and relative, at any level)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            targets = [module] + [f"{module}.{alias.name}" for alias in node.names]
        for target in targets:
            if target.split(".")[0] == "diagrams":  # the source folder's own name
                target = "eic_drake." + target
            if target in known and target != name:
                found.add(target)
    return found


def import_graph() -> dict:
    """Module -> set of package modules it imports."""
    files = module_files()
    return {name: imports_of(name, path, files) for name, path in files.items()}


def find_cycle(graph: dict):
    """One import cycle as a list of modules (first == last), or ``None``."""
    state = {}
    stack = []

    def visit(v):
        state[v] = "open"
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == "open":
                return stack[stack.index(w):] + [w]
            if w not in state:
                cycle = visit(w)
                if cycle:
                    return cycle
        stack.pop()
        state[v] = "done"
        return None

    for v in sorted(graph):
        if v not in state:
            cycle = visit(v)
            if cycle:
                return cycle
    return None


def is_core(name: str) -> bool:
    return not (name == EXPERIMENTS or name.startswith(EXPERIMENTS + "."))


def test_the_graph_sees_the_package():
    graph = import_graph()
    assert "eic_drake.simulation" in graph and "eic_drake.diagrams.furuta" in graph
    # An edge known from the source: the furuta experiments build on the EIC setup.
    assert "eic_drake.eic_setup" in graph["eic_drake.diagrams.furuta"]


def test_find_cycle_detects_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_import_graph_has_no_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_core_module_imports_an_experiment():
    graph = import_graph()
    bad = sorted(f"{a} -> {b}" for a, deps in graph.items() if is_core(a) for b in deps if not is_core(b))
    assert not bad, "core modules importing experiments:\n" + "\n".join(bad)


def test_importing_the_library_imports_no_experiment():
    # A fresh interpreter: importing the run machinery must not load eic_drake.diagrams.*.
    import subprocess

    code = ("import sys, eic_drake.experiment, eic_drake.cli; "
            "print(sorted(m for m in sys.modules if m.startswith('eic_drake.diagrams')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_registry_entries_load_the_named_experiment():
    for name, entry in registry.EXPERIMENTS.items():
        experiment = get_experiment(name)
        assert isinstance(experiment, Experiment) and experiment.name == name, entry
        assert entry.startswith(EXPERIMENTS + ".")
    assert experiment_names() == sorted(registry.EXPERIMENTS)


def test_registry_load_names_a_bad_entry():
    from eic_drake.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="not 'module:attribute'"):
        registry.load("eic_drake.diagrams.furuta")
    with pytest.raises(ConfigurationError, match="has no 'nope'"):
        registry.load("eic_drake.diagrams.furuta:nope")
    with pytest.raises(ConfigurationError, match="not found"):
        registry.load("eic_drake.no_such_module:x")


def test_version_is_the_package_metadata_version():
    from importlib.metadata import version

    assert eic_drake.__version__ == version("eic-drake")


def test_cli_prints_the_version(capsys):
    from eic_drake.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"eic-drake {eic_drake.__version__}"


@pytest.mark.slow
def test_wheel_installs_only_eic_drake(tmp_path):
    # Build the wheel the way `pip install .` does and list its top-level names.
    import subprocess

    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
                   check=True, capture_output=True)
    wheel = next(tmp_path.glob("eic_drake-*.whl"))
    tops = {name.split("/")[0] for name in zipfile.ZipFile(wheel).namelist()}
    assert {t for t in tops if not t.endswith((".dist-info", ".data"))} == {"eic_drake"}
    names = zipfile.ZipFile(wheel).namelist()
    assert "eic_drake/diagrams/furuta.py" in names and "eic_drake/urdf/furuta.urdf" in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") or n.endswith(".dist-info/LICENSE") for n in names)


def test_tests_benchmarks_and_notebooks_import_experiments_from_the_package():
    # `diagrams` is only the source folder's name: nothing of that name is installed.
    import re

    bad = []
    pattern = re.compile(r"^\s*\"?\s*(from diagrams[ .]|import diagrams\b)", re.M)
    for folder, suffixes in (("tests", (".py",)), ("benchmarks", (".py",)), ("notebooks", (".ipynb",))):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix in suffixes and pattern.search(path.read_text()):
                bad.append(str(path.relative_to(ROOT)))
    assert not bad, "import eic_drake.diagrams instead of diagrams in: " + ", ".join(bad)


def test_every_subpackage_is_listed_in_pyproject():
    """A non-editable ``pip install .`` ships only the packages pyproject lists: a new
    subpackage (a folder with ``__init__.py``) missing there imports in the source tree but
    not from site-packages (``ImportError`` on a fresh install)."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "eic_drake").rglob("__init__.py")}
    found |= {"eic_drake.diagrams." + ".".join(p.parent.relative_to(root / "diagrams").parts)
              for p in (root / "diagrams").rglob("__init__.py") if p.parent != root / "diagrams"}
    missing = sorted(found - listed)
    assert not missing, f"pyproject.toml [tool.setuptools] packages is missing {missing}"
