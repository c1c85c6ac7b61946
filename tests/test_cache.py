"""The command line's persistent compilation cache (jaxmanip/cli/cache.py): the folder's rule, a
folder that cannot be used, and a second run that loads what the first compiled."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest
from _planner_cases import cli_argv

from jaxmanip.cli.cache import (
    JAX_VAR,
    JAXMANIP_VAR,
    MIN_TIME_VAR,
    cache_folder,
    setup_default_cache,
)

HOME = Path("/home/someone")

# A CLI run that counts the compilations that asked the persistent cache and those it served.
COUNTING = """
import sys
import jax.monitoring as m
counts = {"requests": 0, "hits": 0}
names = {"/jax/compilation_cache/compile_requests_use_cache": "requests",
         "/jax/compilation_cache/cache_hits": "hits"}
def count(event, **kw):
    if event in names:
        counts[names[event]] += 1
m.register_event_listener(count)
from jaxmanip.cli import main
rc = main(sys.argv[1:])
print(f"cache requests {counts['requests']} hits {counts['hits']}", file=sys.stderr)
sys.exit(rc)
"""


def _env(**set_vars: str) -> dict[str, str]:
    """This environment on the CPU with no cache setting of its own, plus ``set_vars``."""
    env = {k: v for k, v in os.environ.items() if k not in (JAX_VAR, JAXMANIP_VAR, MIN_TIME_VAR)}
    return {**env, "JAX_PLATFORMS": "cpu", **set_vars}


@pytest.fixture
def jax_cache_config():
    """The cache settings of this process (the suite's cache, tests/conftest.py) restored after
    a test that changes them."""
    names = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")
    saved = {n: getattr(jax.config, n) for n in names}
    yield
    for n, v in saved.items():
        jax.config.update(n, v)


@pytest.mark.parametrize(
    "environ, want",
    [
        ({JAX_VAR: "/a", JAXMANIP_VAR: "/b", "XDG_CACHE_HOME": "/c"}, "/a"),
        ({JAX_VAR: "/a", JAXMANIP_VAR: "off"}, "/a"),  # JAX's own setting stands
        ({JAX_VAR: "", JAXMANIP_VAR: "/b", "XDG_CACHE_HOME": "/c"}, "/b"),
        ({JAXMANIP_VAR: "/b", "XDG_CACHE_HOME": "/c"}, "/b"),
        ({"XDG_CACHE_HOME": "/c"}, "/c/jaxmanip/jax"),
        ({"XDG_CACHE_HOME": "relative"}, "/home/someone/.cache/jaxmanip/jax"),  # XDG: ignored
        ({"XDG_CACHE_HOME": ""}, "/home/someone/.cache/jaxmanip/jax"),
        ({}, "/home/someone/.cache/jaxmanip/jax"),
    ],
)
def test_the_folder_rule(environ, want):
    assert cache_folder(environ, HOME) == Path(want)


@pytest.mark.parametrize("off", ["off", "OFF", " 0 ", "none", "None", ""])
def test_jaxmanip_cache_dir_turns_the_cache_off(off):
    assert cache_folder({JAXMANIP_VAR: off, "XDG_CACHE_HOME": "/c"}, HOME) is None
    assert cache_folder({JAXMANIP_VAR: f"/x/{off.strip()}"}, HOME) is not None  # a folder


def test_the_default_cache_is_turned_on_and_handed_to_workers(tmp_path, jax_cache_config):
    environ = {JAXMANIP_VAR: str(tmp_path / "a" / "cache")}
    folder = setup_default_cache(environ)
    assert folder == (tmp_path / "a" / "cache").resolve() and folder.is_dir()
    assert environ[JAX_VAR] == str(folder)  # worker processes inherit it
    assert jax.config.jax_compilation_cache_dir == str(folder)
    assert jax.config.jax_persistent_cache_min_compile_time_secs < 1.0  # JAX's default: 1 s
    assert float(environ[MIN_TIME_VAR]) < 1.0  # and the workers'


def test_a_threshold_of_the_users_own_stands(tmp_path, jax_cache_config):
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.5)  # as JAX read it
    environ = {JAXMANIP_VAR: str(tmp_path), MIN_TIME_VAR: "2.5"}
    assert setup_default_cache(environ) == tmp_path.resolve()
    assert environ[MIN_TIME_VAR] == "2.5"
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 2.5


def test_off_sets_nothing(tmp_path, jax_cache_config, capsys):
    environ = {JAXMANIP_VAR: "off", "XDG_CACHE_HOME": str(tmp_path)}
    assert setup_default_cache(environ) is None
    assert environ == {JAXMANIP_VAR: "off", "XDG_CACHE_HOME": str(tmp_path)}
    assert not any(tmp_path.iterdir()) and capsys.readouterr().err == ""


@pytest.mark.parametrize("var", [JAXMANIP_VAR, JAX_VAR])
def test_an_unusable_folder_warns_and_runs_without(tmp_path, jax_cache_config, capsys, var):
    (tmp_path / "a-file").write_text("")
    bad = tmp_path / "a-file" / "cache"
    environ = {var: str(bad)}
    assert setup_default_cache(environ) is None
    assert JAX_VAR not in environ  # no worker inherits it
    assert jax.config.jax_compilation_cache_dir is None
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("jaxmanip: warning: ") and str(bad) in line and "without" in line


def test_an_unusable_folder_does_not_stop_a_command(tmp_path):
    (tmp_path / "a-file").write_text("")
    bad = tmp_path / "a-file" / "cache"
    env = _env(**{JAXMANIP_VAR: str(bad)})
    r = subprocess.run(cli_argv(["grasp"]), capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "FEASIBLE" in r.stdout
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("jaxmanip: warning:")]
    assert len(warnings) == 1 and str(bad) in warnings[0], r.stderr
    assert "Traceback" not in r.stderr


def _counted_grasp(env) -> tuple[int, int]:
    """(compilations that asked the cache, those it served) of one ``jaxmanip grasp``."""
    argv = [sys.executable, "-c", COUNTING, "grasp"]
    r = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    words = r.stderr.strip().splitlines()[-1].split()
    assert words[:2] == ["cache", "requests"], r.stderr
    return int(words[2]), int(words[4])


def test_a_second_run_loads_what_the_first_compiled(tmp_path):
    """By default (no cache variable set) the cache is in $XDG_CACHE_HOME/jaxmanip/jax: the
    first run compiles and writes its programs there, the second loads every one of them."""
    env = _env(XDG_CACHE_HOME=str(tmp_path / "xdg"))
    folder = tmp_path / "xdg" / "jaxmanip" / "jax"
    requests, hits = _counted_grasp(env)
    assert requests > 0 and hits == 0
    entries = sorted(p.name for p in folder.iterdir())
    assert len(entries) > 0  # every program written, however short its compile
    requests2, hits2 = _counted_grasp(env)
    assert requests2 == requests and hits2 == requests  # nothing compiled anew
    assert sorted(p.name for p in folder.iterdir()) == entries
