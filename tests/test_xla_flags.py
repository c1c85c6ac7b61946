"""When the command line adds its XLA:CPU flags (jaxmanip/xla_flags.py)."""

from __future__ import annotations

import os
import subprocess
import sys

from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.xla_flags import YNN_OFF, cpu_flags

MEASURED = "0.10.2"


def test_added_for_a_measured_jaxlib():
    assert cpu_flags("", MEASURED, None) == YNN_OFF
    assert cpu_flags("--xla_force_host_platform_device_count=2", MEASURED, None) == (
        "--xla_force_host_platform_device_count=2 " + YNN_OFF
    )


def test_left_alone_elsewhere():
    # an unmeasured jaxlib may not know the flag, and XLA aborts on an unknown flag
    assert cpu_flags("", "0.4.30", None) == ""
    assert cpu_flags("", "0.11.0", None) == ""
    assert cpu_flags("", None, None) == ""
    # opted out
    assert cpu_flags("", MEASURED, "0") == ""
    # the user's own setting of the same flag stands
    own = "--xla_cpu_experimental_ynn_fusion_type=LIBRARY_FUSION_TYPE_DOT"
    assert cpu_flags(own, MEASURED, None) == own


@given(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_=- 0123456789", max_size=60))
def test_keeps_the_users_flags(flags):
    """Whatever XLA_FLAGS holds stays, in order; the flag comes once at most."""
    out = cpu_flags(flags, MEASURED, None).split()
    assert out[: len(flags.split())] == flags.split()
    assert len(out) - len(flags.split()) in (0, 1)
    assert sum("xla_cpu_experimental_ynn_fusion_type" in f for f in out) <= max(
        1, sum("xla_cpu_experimental_ynn_fusion_type" in f for f in flags.split())
    )


def test_cli_process_starts_with_the_flag_and_runs():
    """A fresh process applies it before its backend starts; XLA accepts it (an unknown flag
    would abort the process) without complaint, and a computation with a dot and reductions
    runs."""
    script = (
        "import os\n"
        "from jaxmanip.xla_flags import apply_cpu_defaults\n"
        "changed = apply_cpu_defaults()\n"
        "import jax, jax.numpy as jnp\n"
        "a = jnp.arange(12.0).reshape(4, 3)\n"
        "f = lambda a: jnp.sum(jnp.sqrt(jnp.sum((a @ a.T)[:, :, None] * a[None], axis=-1)))\n"
        "x = float(jax.jit(f)(a)) > 0\n"
        "print(changed, os.environ.get('XLA_FLAGS', ''), x)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAXMANIP_XLA_DEFAULTS")}
    r = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 0, r.stderr
    changed, *flags, x = r.stdout.split()
    assert x == "True"
    # no log line per fusion (the flag's value LIBRARY_FUSION_TYPE_INVALID logged one each)
    assert "Unsupported fusion" not in r.stderr
    from importlib import metadata

    if metadata.version("jaxlib").startswith("0.10."):
        assert changed == "True" and YNN_OFF in flags
    else:
        assert changed == "False" and YNN_OFF not in flags


def test_not_applied_once_the_backend_started():
    script = (
        "import os, jax, jax.numpy as jnp\n"
        "jnp.zeros(1).block_until_ready()\n"
        "from jaxmanip.xla_flags import apply_cpu_defaults\n"
        "print(apply_cpu_defaults(), 'XLA_FLAGS' in os.environ)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "False"]
