"""Test-wide settings: float64 on the CPU, strict dtype promotion, hypothesis profiles."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

# One persistent compilation cache for the test session and the CLI subprocesses it starts
# (they inherit the variable): the planner compiles once per batch size, not once per process.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", str(Path(tempfile.gettempdir()) / "jaxmanip-test-jax-cache")
)

# The XLA:CPU flags the command line runs with (jaxmanip/xla_flags.py), here too and in the CLI
# subprocesses the tests start, before the backend starts.
from jaxmanip.xla_flags import apply_cpu_defaults  # noqa: E402

apply_cpu_defaults()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile(
    "default",
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "ci",
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if os.environ.get("CI") else "default")


@pytest.fixture(autouse=True)
def _strict_promotion():
    with jax.numpy_dtype_promotion("strict"):
        yield


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """After each test module, drop JAX's in-memory caches of traced and compiled programs (the
    persistent compilation cache on disk stays). One pytest process compiles hundreds of XLA
    programs (planners of two hands, with and without gaiting, the regrasp kernel, ...); kept all
    at once, the suite's process aborted (SIGABRT, no Python traceback) in tests/test_tree.py,
    twice at the same test, after every module before it had run; the likely cause is the code
    mappings of every compiled program held at once against the per-process map limit
    (vm.max_map_count, 65530 here)."""
    yield
    import gc

    jax.clear_caches()
    gc.collect()
