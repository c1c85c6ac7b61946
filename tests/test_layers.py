"""The package's layers, by its own imports: data flows one way, config -> kernels -> planning ->
files and tools. The folders are the layers (docs/design.md, "Layout"): ``jaxmanip/kernels/``
imports nothing of the planner or the host periphery, ``jaxmanip/planning/`` nothing of the
periphery (the file formats, studies, simulation, viewing, the command line), anywhere in a
module, function-level imports included; and no two modules import each other, even through
others."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxmanip"

# the modules outside the layers' folders: the public surface, the config and its errors, the
# plan checker and the tools around the package
TOP_LEVEL = {"__init__", "__main__", "config", "errors", "check", "testing", "xla_flags"}
SUBPACKAGES = {"kernels", "planning", "io", "checks", "study", "sim", "viz", "cli"}


def module_name(path: Path) -> str:
    """``jaxmanip/kernels/hand.py`` -> ``jaxmanip.kernels.hand`` (a package: its folder)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(name: str, path: Path, level: int, module: str | None) -> str:
    base = name.split(".")
    if path.name != "__init__.py":
        base = base[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([module] if module else []))


def imported_modules(name: str) -> set[str]:
    """The jaxmanip modules that module ``name`` imports, wherever in the file, as dotted names
    (``from .kernels import hand`` gives ``jaxmanip.kernels.hand``; ``from .hand import X`` the
    module ``hand``, not ``X``)."""
    path = MODULES[name]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            mod = _resolve(name, path, node.level, node.module) if node.level else node.module
            if not mod or not mod.startswith("jaxmanip"):
                continue
            for a in node.names:
                sub = f"{mod}.{a.name}"
                out.add(sub if sub in MODULES else mod)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("jaxmanip")}
    return {m for m in out if m in MODULES} - {name}


def layer(name: str) -> str:
    """``kernels``, ``planning``, or ``periphery`` (everything else)."""
    parts = name.split(".")
    return parts[1] if len(parts) > 2 and parts[1] in ("kernels", "planning") else "periphery"


def test_the_import_reader_sees_every_form():
    """The reader itself: module-level relative imports, ``from . import a, b`` and
    function-level imports are all found (a reader that found nothing would pass the layer
    tests below)."""
    lp = imported_modules("jaxmanip.planning.local_planner")
    assert {"jaxmanip.kernels.friction_batch", "jaxmanip.planning.instant"} <= lp
    assert {"jaxmanip.kernels.dynamics", "jaxmanip.kernels.shape"} <= imported_modules(
        "jaxmanip.checks.dynamics"
    )
    assert "jaxmanip.planning.planners" in imported_modules("jaxmanip.cli.plan")


@pytest.mark.parametrize("name", sorted(n for n in MODULES if layer(n) == "kernels"))
def test_kernels_import_only_kernels(name):
    bad = {m for m in imported_modules(name) if layer(m) != "kernels" and m != "jaxmanip.errors"}
    assert not bad, f"{name} imports {sorted(bad)}, outside its layer"


# refinement works on plan files (reads them, checks and writes them): the planner's one tool
PLANNER_TOOLS = {
    "jaxmanip.planning.refine": {"jaxmanip.io", "jaxmanip.io.planfile", "jaxmanip.check"}
}


@pytest.mark.parametrize("name", sorted(n for n in MODULES if layer(n) == "planning"))
def test_planning_imports_no_periphery(name):
    """The planner imports kernels, the planner, the config and the errors; refinement also
    the plan files and the checker it re-checks with. None of them imports studies,
    simulation, viewing or the command line."""
    allowed = {"jaxmanip", "jaxmanip.config", "jaxmanip.errors"} | PLANNER_TOOLS.get(name, set())
    bad = {m for m in imported_modules(name) if layer(m) == "periphery"} - allowed
    assert not bad, f"{name} imports {sorted(bad)}, outside its layer"


def test_no_import_cycle():
    """The module graph (every import, function-level ones included; a package's
    ``__init__`` left out, since it only names the modules below it) has no cycle."""
    graph = {
        n: {m for m in imported_modules(n) if not MODULES[m].name == "__init__.py"}
        for n in MODULES
        if MODULES[n].name != "__init__.py"
    }
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]):
        state[n] = 1
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                pytest.fail("import cycle: " + " -> ".join(stack[stack.index(m) :] + [m]))
            if m not in state:
                visit(m, stack + [m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])


def test_every_module_is_placed():
    """A new module joins a layer knowingly: the package's top level holds only the known
    modules, and its subpackages are the known layers and periphery (update these lists when
    adding one)."""
    assert {p.stem for p in PACKAGE.glob("*.py")} == TOP_LEVEL
    assert {p.parent.name for p in PACKAGE.glob("*/__init__.py")} == SUBPACKAGES


def test_every_subpackage_ships():
    """pyproject lists every subpackage (a wheel built from it holds them all: the command
    line's entry point lives in one)."""
    import tomllib

    cfg = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())
    listed = set(cfg["tool"]["setuptools"]["packages"])
    packages = {f"jaxmanip.{p.parent.name}" for p in PACKAGE.glob("*/__init__.py")}
    assert packages <= listed, sorted(packages - listed)
