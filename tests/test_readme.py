"""The README's Python code blocks run as a user would run them (a fresh interpreter), and print
what the README says they print."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_a_python_example():
    assert _python_blocks(), "the README's Python API section lost its example"


def test_readme_python_blocks_run(tmp_path):
    for i, code in enumerate(_python_blocks()):
        script = tmp_path / f"block{i}.py"
        script.write_text(code)
        r = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, timeout=600
        )
        assert r.returncode == 0, f"README block {i} failed:\n{r.stderr[-3000:]}"
        if "jm.reachable" in code:
            out = r.stdout
            assert "RRR fails at step 32: off plate" in out, out
            for m in ("RRS", "RSR", "SRR"):
                assert re.search(rf"{m} fails at step \d+: force", out), out
            assert "0.50 kg: held" in out and "12.00 kg: not held" in out, out


def test_public_api_is_complete_and_light():
    """Every name of __all__ resolves; importing the package imports no JAX."""
    code = (
        "import sys, jaxmanip as jm; assert 'jax' not in sys.modules; "
        "[getattr(jm, n) for n in jm.__all__]; "
        "import jaxmanip.planning.local_planner, jaxmanip.sim; "
        "assert callable(jm.reachable) and callable(jm.replay_plan)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_public_functions_say_jitted_or_host_side_and_are():
    """Each public function's docstring gives shapes and says whether it is jitted at its own
    boundary or host-side; the ones that say jitted are jax.jit-wrapped (they can be lowered)."""
    import inspect

    import jaxmanip as jm

    for name in jm.__all__:
        obj = getattr(jm, name, None)
        if not callable(obj) or inspect.isclass(obj):
            continue
        doc = inspect.getdoc(obj) or ""
        jitted = "jitted at its own boundary" in doc.lower()
        host = "host-side" in doc.lower()
        assert jitted or host, f"{name}: docstring says neither jitted nor host-side"
        assert "(" in doc, f"{name}: docstring gives no shapes"
        assert jitted == hasattr(obj, "lower"), (
            f"{name}: jitted={jitted} but has lower={hasattr(obj, 'lower')}"
        )
