"""XLA:CPU settings the command line applies before JAX starts its backend, and float64.

``--xla_cpu_experimental_ynn_fusion_type=`` (an empty list of fusion types) turns off XLA:CPU's
YNNPACK fusions, which the planner's many small batched ops run slower with (docs/kernels.md,
"XLA:CPU flags"). The flag is added to ``XLA_FLAGS`` only for the jaxlib releases it was
measured with (:data:`MEASURED_JAXLIB`), only while no backend has started, and never over a
setting of the same flag already there. Opt out with ``JAXMANIP_XLA_DEFAULTS=0``. In your own
process, set ``XLA_FLAGS`` before the first JAX computation, or call
:func:`apply_cpu_defaults` first; then :func:`enable_float64` (docs/kernels.md, "Float64").
"""

from __future__ import annotations

import os
import sys

YNN_OFF = "--xla_cpu_experimental_ynn_fusion_type="
MEASURED_JAXLIB = ("0.10.",)  # jaxlib releases with the flag, where the gain was measured


def _backend_started() -> bool:
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except Exception:  # noqa: BLE001 - a jax without this helper: assume the worst
        return True


def _jaxlib_version() -> str | None:
    from importlib import metadata

    try:
        return metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        return None


def cpu_flags(xla_flags: str, jaxlib_version: str | None, opt_out: str | None) -> str:
    """``XLA_FLAGS`` with this module's defaults added where they apply (pure; see the module
    docstring for when)."""
    if opt_out == "0" or jaxlib_version is None:
        return xla_flags
    if not jaxlib_version.startswith(MEASURED_JAXLIB):
        return xla_flags
    if "xla_cpu_experimental_ynn_fusion_type" in xla_flags:  # the user's own setting stands
        return xla_flags
    return f"{xla_flags} {YNN_OFF}".strip()


def apply_cpu_defaults() -> bool:
    """Add the defaults to ``os.environ['XLA_FLAGS']`` (inherited by worker processes) unless
    a JAX backend has started already; True if ``XLA_FLAGS`` changed."""
    if _backend_started():
        return False
    old = os.environ.get("XLA_FLAGS", "")
    new = cpu_flags(old, _jaxlib_version(), os.environ.get("JAXMANIP_XLA_DEFAULTS"))
    if new != old:
        os.environ["XLA_FLAGS"] = new
    return new != old


def enable_float64() -> None:
    """Turn on JAX's float64 (``jax_enable_x64``), as the processes of the command line that
    compute with JAX run (its commands but check, replay and report, which compute in a
    ``jax.enable_x64`` context of their own; sweep and Ray workers; the benchmarks): the one
    place it is set.
    Call it after :func:`apply_cpu_defaults` (which must run before JAX starts its backend) and
    before the first computation of the process."""
    import jax

    jax.config.update("jax_enable_x64", True)
