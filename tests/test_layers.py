"""The package's layers, by its own imports (issue 21): data flows one way, config -> model ->
kernels -> planner -> files and tools. The kernels import nothing of the planner or the host
periphery (the file formats, studies, simulation, viewing, the command line), anywhere in the
module, function-level imports included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxmanip"

# the leaves and the kernels: pure functions of arrays and static models
KERNELS = (
    "_pytree", "errors", "linalg", "batch_minor", "geometry", "ellipsoid", "hand", "dynamics",
    "contact", "friction", "friction_batch", "collision", "instant", "local_planner", "regrasp",
)  # fmt: skip
LEAVES = ("_pytree", "errors", "linalg", "batch_minor", "geometry")


def imported_modules(name: str) -> set[str]:
    """The jaxmanip modules (top-level names under the package) that ``jaxmanip/<name>.py``
    imports, wherever in the file."""
    tree = ast.parse((PACKAGE / f"{name}.py").read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level == 1 and not mod:  # from . import a, b
                out |= {a.name for a in node.names}
            elif node.level == 1:  # from .a.b import c
                out.add(mod.split(".")[0])
            elif mod == "jaxmanip":
                out |= {a.name for a in node.names}
            elif mod.startswith("jaxmanip."):
                out.add(mod.split(".")[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("jaxmanip.")}
    return out


def test_the_import_reader_sees_every_form():
    """The reader itself: every import form in local_planner and check is found (a reader that
    found nothing would pass the layer test below)."""
    assert {"friction_batch", "collision", "hand", "instant"} <= imported_modules("local_planner")
    assert {"dynamics", "friction", "collision", "contact", "hand"} <= imported_modules("instant")
    assert {"io", "dynamics", "ellipsoid", "hand", "params", "collision"} <= (
        imported_modules("check")
    )


@pytest.mark.parametrize("name", KERNELS)
def test_kernels_import_only_kernels(name):
    allowed = set(LEAVES) if name in LEAVES else set(KERNELS)
    bad = imported_modules(name) - allowed
    assert not bad, f"jaxmanip/{name}.py imports {sorted(bad)}, outside its layer"


PLANNER = ("params", "grasp", "goal", "tree", "path", "task")
# refinement works on plan files (reads them, checks and writes them): the planner's one tool
PLANNER_TOOLS = ("refine",)


@pytest.mark.parametrize("name", PLANNER + PLANNER_TOOLS)
def test_planner_imports_no_periphery(name):
    """The planner imports kernels, the planner, the config and the errors; refinement also
    the plan files and the checker it re-checks with. None of them imports studies,
    simulation, viewing or the command line."""
    allowed = set(KERNELS) | set(PLANNER) | {"config", "errors", "__version__"}
    if name in PLANNER_TOOLS:
        allowed |= {"io", "check"}
    bad = imported_modules(name) - allowed
    assert not bad, f"jaxmanip/{name}.py imports {sorted(bad)}, outside its layer"


def test_every_module_is_placed():
    """A new module joins a layer knowingly: every module of the package is a kernel or one of
    the known planner and periphery modules, and every subpackage a known part of the
    periphery (update these lists when adding one)."""
    planner = set(PLANNER) | set(PLANNER_TOOLS)
    periphery = {
        "__init__", "__main__", "config", "check", "testing", "xla_flags",
    }  # fmt: skip
    shims = set(MOVED)  # deprecated names of modules now in the periphery's packages
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    assert modules - set(KERNELS) - planner - periphery - shims == set()
    packages = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert packages == {"io", "study", "sim", "viz", "cli"}


# old module name -> where it lives now (issue 21: the periphery grouped by job)
MOVED = {
    "planfile": "io.planfile",
    "files": "io.files",
    "sweep": "study.sweep",
    "tasks": "study.tasks",
    "engines": "study.engines",
    "report": "study.report",
    "replay": "sim",
}


@pytest.mark.parametrize("old", sorted(MOVED))
def test_moved_modules_keep_their_old_names(old):
    """``import jaxmanip.<old>`` still works, warns that it is deprecated, and gives the names
    of the new module; nothing inside the package imports an old name."""
    import subprocess
    import sys

    code = (
        "import importlib, warnings\n"
        "warnings.simplefilter('error', DeprecationWarning)\n"
        f"new = importlib.import_module('jaxmanip.{MOVED[old]}')\n"  # no warning: the new path
        "warnings.simplefilter('always', DeprecationWarning)\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        f"    mod = importlib.import_module('jaxmanip.{old}')\n"
        "assert any(issubclass(x.category, DeprecationWarning) for x in w), w\n"
        "public = getattr(new, '__all__', [n for n in dir(new) if not n.startswith('_')])\n"
        "assert all(getattr(mod, n) is getattr(new, n) for n in public), public\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    users = [
        str(p.relative_to(PACKAGE))
        for p in PACKAGE.rglob("*.py")
        if p.stem != old or p.parent != PACKAGE
        if old in _imports_of(p)
    ]
    assert not users, f"{users} import the deprecated jaxmanip.{old}"


def _imports_of(path: Path) -> set[str]:
    """The top-level jaxmanip modules (first dotted part below the package) ``path`` imports,
    relative imports resolved against its own package."""
    depth = len(path.relative_to(PACKAGE).parts) - 1  # 0: a top-level module
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level == depth + 1:  # relative to the package root
                out |= {a.name for a in node.names} if not mod else {mod.split(".")[0]}
            elif node.level == 0 and mod.startswith("jaxmanip."):
                out.add(mod.split(".")[1])
            elif node.level == 0 and mod == "jaxmanip":
                out |= {a.name for a in node.names}
    return out


def test_every_subpackage_ships():
    """pyproject lists every subpackage (a wheel built from it holds them all: the command
    line's entry point lives in one)."""
    import tomllib

    cfg = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())
    listed = set(cfg["tool"]["setuptools"]["packages"])
    packages = {f"jaxmanip.{p.parent.name}" for p in PACKAGE.glob("*/__init__.py")}
    assert packages <= listed, sorted(packages - listed)
