"""Command line: ``jaxmanip grasp | plan | sweep | check``.

Bad input (a config, model or plan file, an option) prints one line ``jaxmanip: error: ...`` on
stderr and exits with status 2; no traceback. Heavy imports happen inside the commands.
"""

from __future__ import annotations

import argparse
import sys

from .errors import JaxmanipError


def _x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def cmd_grasp(args) -> int:
    _x64()
    from .config import load_config, load_model

    cfg = load_config(args.config)
    model = load_model(cfg)
    from .grasp import format_grasp, initial_grasp

    g = initial_grasp(cfg, model)
    print(format_grasp(g, model, cfg))
    return 0 if g.feasible else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxmanip", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    g = sub.add_parser("grasp", help="solve and print the initial grasp and its statics")
    g.add_argument("--config", default=None, help="task config TOML (default: the paper's task)")
    g.set_defaults(func=cmd_grasp)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except JaxmanipError as e:
        print(f"jaxmanip: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxmanip: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
