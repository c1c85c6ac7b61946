"""The command line's persistent XLA compilation cache: where it lives, and turning it on.

Every command that computes with JAX keeps its compiled programs on disk, so that a second run
of the same hand loads REACHABLE's executable instead of compiling it again (docs/design.md,
"The compilation cache"). The folder, first rule that applies (:func:`cache_folder`):

1. ``JAX_COMPILATION_CACHE_DIR``, when set and not empty: JAX's own setting, used as it is;
2. ``JAXMANIP_CACHE_DIR``, when set: ``off``, ``0``, ``none`` or empty (any case, spaces
   around ignored) turn the cache off; anything else is the folder;
3. ``$XDG_CACHE_HOME/jaxmanip/jax``, when ``XDG_CACHE_HOME`` is an absolute path;
4. ``~/.cache/jaxmanip/jax``.

``jaxmanip sweep --cache DIR`` moves it to ``DIR`` (:func:`use_compilation_cache`). The folder
is put in ``JAX_COMPILATION_CACHE_DIR`` too, so that the worker processes a command starts (a
sweep's pool, Ray actors) share it. A folder that cannot be created or written is no error for
the default cache (:func:`setup_default_cache`): one warning line on stderr, and the command
runs without a cache. Host-side only: nothing here computes with JAX.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, MutableMapping
from pathlib import Path

from ..errors import JaxmanipError, writable_folder

JAX_VAR = "JAX_COMPILATION_CACHE_DIR"  # JAX's own variable, inherited by worker processes
JAXMANIP_VAR = "JAXMANIP_CACHE_DIR"  # the user's folder for jaxmanip's cache, or "off"
OFF = frozenset({"off", "0", "none", ""})  # values of JAXMANIP_CACHE_DIR that turn it off
MIN_TIME_VAR = "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"  # JAX's threshold, read at import
MIN_COMPILE_S = 0.0  # programs compiled in at least this long are cached (JAX's default: 1 s)


def cache_folder(environ: Mapping[str, str], home: Path) -> Path | None:
    """The compilation cache's folder by the module docstring's rule, from the environment
    ``environ`` and the home folder ``home``; None when the cache is turned off (pure)."""
    jax_dir = environ.get(JAX_VAR)
    if jax_dir:
        return Path(jax_dir)
    if JAXMANIP_VAR in environ:
        value = environ[JAXMANIP_VAR].strip()
        return None if value.lower() in OFF else Path(value).expanduser()
    xdg = environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else home / ".cache"
    return base / "jaxmanip" / "jax"


def use_compilation_cache(
    folder, what: str, environ: MutableMapping[str, str] | None = None
) -> Path:
    """Turn the persistent compilation cache on in ``folder`` (created with its parents) for
    this process and the worker processes it starts (``JAX_COMPILATION_CACHE_DIR`` set in
    ``environ``, ``os.environ`` by default), before anything compiles. Every program is cached,
    however short its compile (:data:`MIN_COMPILE_S`, in ``environ`` too for the workers,
    unless ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`` is set there: the user's own stands)
    and whatever its size (JAX's default). Returns the folder, absolute; a JaxmanipError naming
    ``what`` (e.g. ``--cache``) when it cannot be created or written."""
    import jax

    environ = os.environ if environ is None else environ
    path = writable_folder(folder, what).resolve()
    environ[JAX_VAR] = str(path)
    jax.config.update("jax_compilation_cache_dir", str(path))
    if MIN_TIME_VAR not in environ:
        environ[MIN_TIME_VAR] = str(MIN_COMPILE_S)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return path


def setup_default_cache(environ: MutableMapping[str, str] | None = None) -> Path | None:
    """The command line's default cache (:func:`cache_folder` of ``environ``, ``os.environ``
    by default), turned on (:func:`use_compilation_cache`); its folder, or None when it is
    turned off or cannot be used. A folder that cannot be created or written prints one line
    ``jaxmanip: warning: ...`` on stderr, and the command runs without a persistent cache
    (also without one inherited from ``JAX_COMPILATION_CACHE_DIR``, removed from ``environ``)."""
    environ = os.environ if environ is None else environ
    try:
        folder = cache_folder(environ, Path.home())
        if folder is None:
            return None
        return use_compilation_cache(folder, "compilation cache", environ)
    except (JaxmanipError, RuntimeError, KeyError) as e:  # Path.home(): no home folder known
        import jax

        print(f"jaxmanip: warning: {e}; running without it", file=sys.stderr)
        environ.pop(JAX_VAR, None)
        jax.config.update("jax_compilation_cache_dir", None)
        return None
