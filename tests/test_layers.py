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
    "_pytree", "errors", "linalg", "geometry", "ellipsoid", "hand", "dynamics", "contact",
    "friction", "collision", "local_planner",
)  # fmt: skip
LEAVES = ("_pytree", "errors", "linalg", "geometry")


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
    assert {"dynamics", "ellipsoid", "friction", "collision", "contact", "hand"} <= (
        imported_modules("local_planner")
    )
    assert {"planfile", "dynamics", "ellipsoid", "hand", "params", "collision"} <= (
        imported_modules("check")
    )


@pytest.mark.parametrize("name", KERNELS)
def test_kernels_import_only_kernels(name):
    allowed = set(LEAVES) if name in LEAVES else set(KERNELS)
    bad = imported_modules(name) - allowed
    assert not bad, f"jaxmanip/{name}.py imports {sorted(bad)}, outside its layer"


def test_every_module_is_placed():
    """A new module joins a layer knowingly: every module of the package is a kernel or one of
    the known planner and periphery modules (update this list when adding one)."""
    planner = {"params", "grasp", "goal", "tree", "refine"}
    periphery = {
        "__init__", "__main__", "config", "planfile", "files", "sweep", "study", "tasks",
        "engines", "report", "replay", "check", "cli", "testing", "xla_flags",
    }  # fmt: skip
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    assert modules - set(KERNELS) - planner - periphery == set()
