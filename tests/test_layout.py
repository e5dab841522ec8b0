"""The package layout of issue #20: the library (``r2zero``, ``common``, ``baselines``, ``envs``) stands alone, the
applications (``experiments``) stand on it, no module imports another in a circle, and files stay readable."""

from __future__ import annotations

import ast
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import sb3_r2
import sb3_r2.envs

ROOT = Path(sb3_r2.__file__).parent
LIBRARY = ("sb3_r2.r2zero", "sb3_r2.common", "sb3_r2.search", "sb3_r2.problems", "sb3_r2.baselines")
ENVS = Path(sb3_r2.envs.__file__).parent
BENCHMARKS = ROOT.parent / "benchmarks"
#: the one file allowed over the size limit: the CP-SAT model is one long formulation
LONG_FILES = {"baselines/cpsat.py"}
MAX_LINES = 500


def _modules(package: str) -> list[str]:
    pkg = __import__(package, fromlist=["_"])
    return [package, *(m.name for m in pkgutil.walk_packages(pkg.__path__, prefix=package + "."))]


def _library_modules() -> list[str]:
    return [m for p in LIBRARY for m in _modules(p)]


def _imports(path: Path) -> set[str]:
    """Every module named by an import statement of ``path`` (at any depth, so function-local ones too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("package", LIBRARY)
def test_the_library_never_imports_the_applications(package):
    folder = ROOT / package.split(".")[1]
    offenders = {
        str(path.relative_to(ROOT)): sorted(n for n in _imports(path) if n.startswith("sb3_r2.experiments"))
        for path in folder.rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_algorithm_does_not_import_the_method_registry():
    """``sb3_r2.r2zero`` is below ``sb3_r2.baselines``: the registry's adapters import the algorithm, not the reverse."""
    offenders = {
        str(path.relative_to(ROOT)): sorted(n for n in _imports(path) if n.startswith("sb3_r2.baselines"))
        for path in (ROOT / "r2zero").rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_algorithm_imports_no_env_module():
    """``sb3_r2.r2zero`` knows no problem: what it must not know is in the problem adapters (``sb3_r2.problems``)."""
    offenders = {
        str(path.relative_to(ROOT)): sorted(n for n in _imports(path) if n == "sb3_r2.envs" or n.startswith("sb3_r2.envs."))
        for path in (ROOT / "r2zero").rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_envs_do_not_import_the_adapters_or_the_algorithm():
    """The adapters stand on the envs, the algorithm on the adapters: no arrow back down."""
    above = ("sb3_r2.problems", "sb3_r2.r2zero", "sb3_r2.search", "sb3_r2.baselines", "sb3_r2.experiments")
    offenders = {
        str(path.relative_to(ENVS)): sorted(n for n in _imports(path) if n.startswith(above))
        for path in ENVS.rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_importing_the_library_loads_no_application():
    code = (
        "import sys, sb3_r2.r2zero, sb3_r2.baselines, sb3_r2.common, sb3_r2.search\n"
        "print(sorted(m for m in sys.modules if m.startswith('sb3_r2.experiments')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_library_module_imports_alone():
    """Each module imported first, with no other module of the package loaded (the envs and torch stay, for
    speed): an import circle fails here (a partially initialised module) when a module of it comes first."""
    optional = {"sb3_r2.baselines.cpsat"}  # needs ortools (sb3-r2[solvers])
    modules = [m for m in _library_modules() if m not in optional or _installed("ortools")]
    code = (
        "import importlib, sys, traceback\n"
        "import sb3_r2.envs, torch\n"
        "for m in sys.argv[1:]:\n"
        "    for k in [k for k in sys.modules if k.startswith('sb3_r2') and not k.startswith('sb3_r2.envs')]:\n"
        "        del sys.modules[k]\n"
        "    try:\n"
        "        importlib.import_module(m)\n"
        "    except Exception as e:\n"
        "        print(m, type(e).__name__, e)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, *modules], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == ""
    assert len(modules) > 20


def _installed(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


def test_no_file_over_the_size_limit():
    files = {str(p.relative_to(ROOT)): p for p in ROOT.rglob("*.py")}
    files.update({f"envs/{p.relative_to(ENVS)}": p for p in ENVS.rglob("*.py")})
    files.update({f"benchmarks/{p.relative_to(BENCHMARKS)}": p for p in BENCHMARKS.rglob("*.py")})  # none when installed
    sizes = {k: len(p.read_text(encoding="utf-8").splitlines()) for k, p in files.items()}
    assert {k: n for k, n in sizes.items() if n > MAX_LINES and k not in LONG_FILES} == {}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(["sb3_r2", *(parts[:-1] if parts[-1] == "__init__" else parts)])


def test_no_import_circle_even_through_local_or_type_checking_imports():
    """The import graph of the package (the envs too) has no cycle, counting every import statement: a function-local
    import or one under ``TYPE_CHECKING`` is still an arrow (the self-play collector knows no model)."""
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    files.update({_module_name(ROOT / "envs" / p.relative_to(ENVS)): p for p in ENVS.rglob("*.py")})
    graph = {m: {n for n in _imports(p) if n in files and n != m} for m, p in files.items()}
    circles, done, path = [], set(), []

    def visit(m: str) -> None:  # depth-first: an arrow back into the current path closes a circle
        path.append(m)
        for n in sorted(graph[m]):
            if n in path:
                circles.append(path[path.index(n) :] + [n])
            elif n not in done:
                visit(n)
        path.pop()
        done.add(m)

    for m in sorted(graph):
        if m not in done:
            visit(m)
    assert circles == []


@pytest.mark.parametrize("below", ["sb3_r2.baselines", "sb3_r2.envs"])
def test_the_search_never_imports_the_problems(below):
    """The search knows no problem: roll-outs and envs come in as objects from the caller that knows them."""
    offenders = {
        str(path.relative_to(ROOT)): sorted(n for n in _imports(path) if n == below or n.startswith(below + "."))
        for path in (ROOT / "search").rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


#: the modules whose strings may name project modules: registries of lazily imported entries (a method whose
#: optional dependency is missing fails only when asked for; a sub-command loads torch only when run)
REGISTRY_MODULES = {
    "__init__.py",
    "baselines/__init__.py",
    "baselines/tsp/__init__.py",
    "experiments/cli.py",
    "zoo/cli.py",
}
_MODULE_STRING = re.compile(r"^sb3_r2\.\w+(\.\w+)*(:\w+)?$")


def _module_strings(path: Path) -> list[str]:
    """The string constants of ``path`` (docstrings aside) that name a project module, ``"sb3_r2.x.y"`` or
    ``"sb3_r2.x.y:attr"``: what ``importlib.import_module`` (or gym's ``"module:Env"`` ids) would import."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    return [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in docstrings
        and _MODULE_STRING.match(node.value)
    ]


def test_only_registry_modules_name_project_modules_in_strings():
    """An import by string is an arrow no import test sees: only the registries hold them."""
    offenders = {
        str(p.relative_to(ROOT)): _module_strings(p)
        for p in ROOT.rglob("*.py")
        if str(p.relative_to(ROOT)) not in REGISTRY_MODULES
    }
    assert {k: v for k, v in offenders.items() if v} == {}


@pytest.mark.parametrize(
    ("source", "found"),
    [
        ('import importlib\nimportlib.import_module("sb3_r2.baselines.ep_rollout")\n', ["sb3_r2.baselines.ep_rollout"]),
        ('ROUTE = {"ep": "sb3_r2.baselines.ep_rollout:EpRollout"}\n', ["sb3_r2.baselines.ep_rollout:EpRollout"]),
        ("def f():\n    \"\"\"Uses sb3_r2.envs.binpack.\"\"\"\n    return 'sb3_r2.envs.binpack'\n", ["sb3_r2.envs.binpack"]),
        ('"""See sb3_r2.search.mcts."""\nX = "sb3_r2"\nY = "sb3_r2.search is here"\n', []),
    ],
)
def test_module_strings_are_found(tmp_path, source, found):
    path = tmp_path / "m.py"
    path.write_text(source, encoding="utf-8")
    assert _module_strings(path) == found
