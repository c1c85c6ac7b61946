"""Shared set-up of the planner tests: the paper task with rotations sampled within +-45 deg
(docs/design.md, "The system": solved in a few candidates), so end-to-end runs take seconds after compiling."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import jax

from jaxmanip.config import load_config, load_model, with_search

BASE = with_search(load_config(), "paper")  # the paper's EXTEND_RANDOM_TREE
CFG = dataclasses.replace(
    BASE, planner=dataclasses.replace(BASE.planner, angle_range_deg=45.0, max_iterations=150)
)
MODEL = load_model(CFG)

# The four-finger hand (configs/yashima4f.toml) on the same +-45 deg task, and the seed its
# plan is made with (tests/conftest.py's four_finger_run: tests/test_hands.py and
# tests/test_check_lifted.py).
CONFIG4 = Path(__file__).resolve().parents[1] / "configs" / "yashima4f.toml"
BASE4 = with_search(load_config(CONFIG4), "paper")
CFG4 = dataclasses.replace(
    BASE4, planner=dataclasses.replace(BASE4.planner, angle_range_deg=45.0, max_iterations=150)
)
SEED4 = 0

# The checks of jaxmanip check (jaxmanip/check.py), one each, in this order.
CHECK_NAMES = [
    "counts",
    "continuity",
    "regrasp edges",
    "start and goal",
    "contact on object",
    "contact on plate",
    "contact inside plate",
    "contact normals",
    "friction cones",
    "no slip (rolling)",
    "normal velocity",
    "sliding friction",
    "object Newton-Euler",
    "hand dynamics (eq. 11)",
    "clearance",
    "joint limits",
    "torque limits",
]


def toml_text(cfg=CFG) -> str:
    """The config as TOML (absolute URDF path), for the CLI."""
    out = []
    for sec, table in cfg.to_dict().items():
        out.append(f"[{sec}]")
        for k, v in table.items():
            if isinstance(v, bool):
                val = "true" if v else "false"
            elif isinstance(v, str):
                val = '"' + v + '"'
            else:
                val = repr(list(v)) if isinstance(v, list) else repr(v)
            out.append(f"{k} = {val}")
    return "\n".join(out) + "\n"


def write_config(dirpath: Path, cfg=CFG) -> Path:
    p = Path(dirpath) / "task45.toml"
    p.write_text(toml_text(cfg))
    return p


LOWERING = "/jax/core/compile/jaxpr_to_mlir_module_duration"  # every new lowering, cached or not


def lowered_during(fn):
    """``(fn(), names of the programs lowered, so compiled, while it ran)``."""
    lowered, active = [], [True]

    def on_event(event, duration, **kw):
        if active[0] and event == LOWERING:
            lowered.append(kw.get("fun_name", "?"))

    jax.monitoring.register_event_duration_secs_listener(on_event)
    try:
        out = fn()
    finally:
        active[0] = False
    return out, lowered


def cli_argv(args) -> list[str]:
    """The command line of ``python -m jaxmanip ARGS`` (this interpreter)."""
    return [sys.executable, "-m", "jaxmanip", *map(str, args)]


def cli_env() -> dict[str, str]:
    """The environment of a CLI child process: this one's, on the CPU whatever it says."""
    return {**os.environ, "JAX_PLATFORMS": "cpu"}


def run_cli(args, timeout=900, **kw) -> subprocess.CompletedProcess:
    """``python -m jaxmanip ARGS`` in a child process on the CPU, output captured as text: the
    one runner of the command line for the tests (``cli_argv`` and ``cli_env`` for a child
    that must be started and stopped by hand)."""
    return subprocess.run(
        cli_argv(args), capture_output=True, text=True, env=cli_env(), timeout=timeout, **kw
    )


def one_line_error(r: subprocess.CompletedProcess) -> str:
    """The single stderr line of a run that refused its input (exit 2, no traceback)."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in r.stderr, r.stderr
    return lines[0]
