"""Command line: ``jaxmanip COMMAND``: grasp, goal, plan, sweep, report, check, replay, show, figures.

Bad input (a config, model or plan file, an option) prints one line ``jaxmanip: error: ...`` on
stderr and exits with status 2; no traceback. Heavy imports happen inside the commands.

A command runs in three steps, in this order for every command (:func:`main`): its options are
checked (``validate``, before JAX is set up, so that bad input fails fast), JAX's float64 and
the persistent compilation cache (:func:`.cache.setup_default_cache`) are turned on when the
command computes with JAX (``needs_jax``: the one place the command line sets them), and the
command runs.

=============  ================================================================================
``parser.py``  :func:`build_parser`: one function per command adds its options
``plan.py``    grasp, goal, plan, refine, check
``sweep.py``   sweep, report; :func:`parse_seeds`, the progress line, ``--cache``
``cache.py``   the persistent compilation cache: its folder, on by default, off, or moved
``view.py``    replay, show, figures; :func:`_write_json`
=============  ================================================================================
"""

from __future__ import annotations

import sys

from ..errors import JaxmanipError
from .parser import build_parser as build_parser
from .plan import cmd_check as cmd_check
from .plan import cmd_goal as cmd_goal
from .plan import cmd_grasp as cmd_grasp
from .plan import cmd_plan as cmd_plan
from .plan import cmd_refine as cmd_refine
from .sweep import cmd_report as cmd_report
from .sweep import cmd_sweep as cmd_sweep
from .sweep import parse_seeds as parse_seeds
from .view import _write_json as _write_json
from .view import cmd_figures as cmd_figures
from .view import cmd_replay as cmd_replay
from .view import cmd_show as cmd_show


def main(argv: list[str] | None = None) -> int:
    """Run ``jaxmanip ARGV...`` (``sys.argv[1:]`` by default); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from ..xla_flags import apply_cpu_defaults, enable_float64

    apply_cpu_defaults()  # before any JAX computation: XLA reads its flags once
    try:
        if args.validate is not None:
            args.validate(args)  # bad options fail before JAX starts and anything compiles
        if args.needs_jax:
            enable_float64()
            from .cache import setup_default_cache

            setup_default_cache()  # off, or unusable: a warning, and no cache
        return args.func(args)
    except JaxmanipError as e:
        print(f"jaxmanip: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxmanip: interrupted", file=sys.stderr)
        return 130
