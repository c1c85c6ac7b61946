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


# ------------------------------------------------------------------------------------------
# Runs that several test modules need, each made once per session (planning the same task
# twice compiled, or loaded, the same programs twice). Only results are kept, never a
# compiled planner: its programs go with the module's caches (_release_compiled_programs).
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def four_finger_run():
    """(model, PlanResult): the four-finger hand's plan of the +-45 deg task
    (``_planner_cases.CFG4``, seed ``SEED4``, batch 1), for tests/test_hands.py and
    tests/test_check_lifted.py, which each planned exactly this (a run that succeeds is the
    same with or without ``explain``)."""
    from _planner_cases import CFG4, SEED4

    from jaxmanip import Planner, load_model

    model = load_model(CFG4)
    (result,) = Planner(CFG4, model, batch=1).run([SEED4])
    return model, result


@pytest.fixture(scope="session")
def sweep_1to4(tmp_path_factory):
    """(config path, CompletedProcess, results path): ``jaxmanip sweep`` of seeds 1:4 of the
    +-45 deg task at batch 1 (the CPU's default), undisturbed: the reference records of
    tests/test_cli_planner.py's killed-and-resumed sweep and of tests/test_ray_faults.py's Ray
    sweep, which each ran this same sweep. Records name their config file: sweeps compared
    with it use this config path."""
    from _planner_cases import run_cli, write_config

    folder = tmp_path_factory.mktemp("sweep_1to4")
    cfg = write_config(folder)
    out = folder / "full.jsonl"
    r = run_cli(
        ["sweep", "--config", str(cfg), "--seeds", "1:4", "--batch", "1", "--out", str(out)]
    )
    return cfg, r, out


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
