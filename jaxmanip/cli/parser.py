"""The argument parser: one function per command adds that command's options.

Each command's parser sets three defaults that :func:`jaxmanip.cli.main` reads: ``func`` (the
command), ``validate`` (its option checks, run before JAX is set up; None when it has none) and
``needs_jax`` (whether it computes with JAX, so that main turns on float64 first).
"""

from __future__ import annotations

import argparse
import sys

from .plan import (
    cmd_check,
    cmd_goal,
    cmd_grasp,
    cmd_plan,
    cmd_refine,
    validate_plan,
    validate_refine,
)
from .sweep import cmd_report, cmd_sweep, validate_sweep
from .view import cmd_figures, cmd_replay, cmd_show, validate_figures

TASK_CONFIG = "task config TOML (default: the paper's task)"
PLAN_FILE = "plan file (.npz)"


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog.split()[0]} --help)", file=sys.stderr)
        sys.exit(2)


def _command(sub, name: str, help: str, func, needs_jax: bool, validate=None):
    """The parser of the command ``name``, with its defaults ``func``, ``needs_jax`` and
    ``validate`` (module docstring)."""
    p = sub.add_parser(name, help=help)
    p.set_defaults(func=func, needs_jax=needs_jax, validate=validate)
    return p


def _config_option(p, help: str = TASK_CONFIG) -> None:
    """The ``--config PATH`` option of a command (one definition for all of them)."""
    p.add_argument("--config", default=None, help=help)


def _search_option(p) -> None:
    """``--search``: the config's search, another, or the measured defaults over it."""
    p.add_argument(
        "--search",
        choices=("config", "paper", "tree", "path", "defaults"),
        default="config",
        help="'config': the search the config names (planner.search; left out: the search "
        "measured best, README 'Which search'); 'paper': the paper's EXTEND_RANDOM_TREE, every "
        "search option at the paper's value (Table II); 'tree': the tree with the config's "
        "options; 'path': the object-path search; 'defaults': every search key at its default",
    )


def _refine_options(p, prefix: str = "") -> None:
    """The refinement options shared by refine, plan --refine and sweep --refine."""
    p.add_argument(
        "--iterations",
        type=int,
        default=10,
        help=prefix + "optimiser iterations at most (default 10; 0: shortcuts only)",
    )
    p.add_argument(
        "--refine-batch",
        type=int,
        default=7,
        help=prefix + "edges per batched REACHABLE call: the path and (batch - 1) // 2 "
        "antithetic perturbation pairs (default 7)",
    )
    p.add_argument(
        "--fixed-durations",
        action="store_true",
        help=prefix + "keep every edge's duration (default: durations within trajectory.dT_range "
        "are optimised too)",
    )
    p.add_argument(
        "--plate-margin",
        type=float,
        default=None,
        metavar="M",
        help=prefix + "every new edge keeps its contacts M metres inside the plate edges "
        "(default: the plan's contact.plate_margin)",
    )


def _add_grasp(sub) -> None:
    g = _command(sub, "grasp", "solve and print the initial grasp and its statics", cmd_grasp, True)
    _config_option(g)


def _add_goal(sub) -> None:
    help = (
        "whether the goal pose admits a static grasp (exit 1 when none of the postures "
        "tried holds it)"
    )
    _config_option(_command(sub, "goal", help, cmd_goal, True))


def _add_plan(sub) -> None:
    help = "plan one seed on a task (default: the paper's) and print its Table II row"
    p = _command(sub, "plan", help, cmd_plan, True, validate_plan)
    _config_option(p)
    _search_option(p)
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--out", default=None, help="write the plan file (.npz) here")
    p.add_argument("--rerun", default=None, help="write a rerun recording (.rrd) here")
    p.add_argument(
        "--refine",
        action="store_true",
        help="refine the plan (jaxmanip refine, seeded by --seed) before writing it",
    )
    _refine_options(p, "with --refine: ")


def _add_sweep(sub) -> None:
    help = "plan many seeds, over a grid of config overrides too; one JSON line per task"
    sw = _command(sub, "sweep", help, cmd_sweep, True, validate_sweep)
    _config_option(sw)
    _search_option(sw)
    sw.add_argument("--seeds", required=True, help="START:STOP, N, or N,M,...")
    sw.add_argument(
        "--batch",
        type=int,
        default=None,
        help="trees grown in lockstep per process (default on a CPU: 8 with --workers 2 or "
        "more, else 1; 16 on a GPU; never more than a process's share of the seeds left); in a "
        "batch, a seed's time is the time its tree held a slot, shared with the others",
    )
    sw.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (or Ray workers), each with its own compiled planner, taking tasks from "
        "a shared queue (default 1; with --engine ray, one per CPU of the cluster)",
    )
    sw.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=V1,V2,...",
        help="a grid axis over any config key (repeatable: the grid is the product), e.g. "
        "--set task.goal_angle_deg=10,30,50 --set contact.friction=0.4,0.5",
    )
    sw.add_argument(
        "--tasks",
        default=None,
        metavar="random:N[:SEED]",
        help="N random goals drawn from the config's [tasks] ranges, as grid points",
    )
    _sweep_engine_options(sw)
    sw.add_argument(
        "--out", required=True, help="results file (.jsonl), appended as each seed finishes"
    )
    sw.add_argument("--resume", action="store_true", help="skip the seeds already in --out")
    _sweep_extra_options(sw)
    _refine_options(sw, "with --refine: ")


def _sweep_engine_options(sw) -> None:
    """``sweep --engine`` and ``--address``."""
    sw.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool on this machine (default); ray: Ray tasks on a Ray cluster",
    )
    sw.add_argument(
        "--address",
        default=None,
        help="with --engine ray: the cluster to join (e.g. ray://head:10001 or auto); default a "
        "local Ray instance started for the sweep",
    )


def _sweep_extra_options(sw) -> None:
    """``sweep --replay``, ``--cache`` and ``--refine``."""
    sw.add_argument(
        "--replay",
        action="store_true",
        help="replay each successful plan in MuJoCo (jaxmanip replay) and add its figures to "
        "the seed's record and a replay column to the table",
    )
    sw.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="persistent compilation cache: a later sweep of the same task loads the compiled "
        "planner from DIR; with --workers the first process compiles, the others load it "
        "(without --cache, from a temporary folder removed after the sweep)",
    )
    sw.add_argument(
        "--refine",
        action="store_true",
        help="refine each successful plan (jaxmanip refine, seeded by its seed); its record "
        "gains cost, edges and duration before and after under 'refine'",
    )


def _add_check(sub) -> None:
    help = "re-verify a plan file from its samples and the model it names"
    _command(sub, "check", help, cmd_check, False).add_argument("plan", help=PLAN_FILE)


def _add_refine(sub) -> None:
    help = (
        "shorten and cheapen a plan with the batched local planner: shortcuts, then its "
        "subgoals and durations optimised (Adam); a normal plan file, checked"
    )
    rf = _command(sub, "refine", help, cmd_refine, True, validate_refine)
    rf.add_argument("plan", help=PLAN_FILE)
    rf.add_argument("--out", required=True, help="write the refined plan file (.npz) here")
    rf.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")
    _refine_options(rf)


def _add_show(sub) -> None:
    help = "the plan's rerun recording: tree, Gauss map, hand and object animated, plots"
    sh = _command(sub, "show", help, cmd_show, True)
    sh.add_argument("plan", help=PLAN_FILE)
    sh.add_argument(
        "--rerun",
        default=None,
        help="write the recording (.rrd) here; without it, open the rerun viewer when a display "
        "is available, else write PLAN.rrd beside the plan",
    )


def _add_report(sub) -> None:
    help = (
        "a study's results: success rate with its 95 %% interval, times, candidates and "
        "reasons per grid point; figures (capability map, times, reasons)"
    )
    rpt = _command(sub, "report", help, cmd_report, False)
    rpt.add_argument("results", help="results file of jaxmanip sweep (.jsonl)")
    rpt.add_argument(
        "--by", default=None, metavar="KEY", help="group by this grid key instead of per point"
    )
    rpt.add_argument(
        "--out", default=None, help="folder for capability.png, times.png, reasons.png"
    )
    rpt.add_argument("--size", default="1200x900", help="WIDTHxHEIGHT of the PNGs")
    rpt.add_argument("--rerun", default=None, help="write a rerun recording (.rrd) here")
    rpt.add_argument("--json", default=None, help="write the per-group figures here")


def _add_replay(sub) -> None:
    help = (
        "execute a plan in MuJoCo (an independent physics engine) and report how it tracks; "
        "exit 1 outside the [replay] tolerances"
    )
    rp = _command(sub, "replay", help, cmd_replay, False)
    rp.add_argument("plan", help=PLAN_FILE)
    _config_option(rp, "take the [replay] section from this config (default: the plan's own)")
    rp.add_argument("--json", default=None, help="write the figures (per edge, at the goal) here")
    rp.add_argument(
        "--rerun", default=None, help="write a recording of the replay over the plan (.rrd) here"
    )
    rp.add_argument(
        "--perturb",
        default=None,
        metavar="SPEC",
        help="model error in the simulator, e.g. friction=0.8,mass=1.1,radii=1.02,"
        "torque_noise=0.05,pose=0.002 (factors, a noise level, an offset in m)",
    )
    rp.add_argument(
        "--robustness",
        type=int,
        default=None,
        metavar="N",
        help="N replays under perturbations drawn from the [replay] ranges; exit 0 when at "
        "least replay.robust_fraction of them are within the robust tolerances",
    )
    rp.add_argument(
        "--seed", type=int, default=0, help="seed of the noise and of --robustness (default 0)"
    )
    rp.add_argument(
        "--feedback",
        choices=("none", "object"),
        default=None,
        help="object: the motors also carry a grasp impedance on the object's pose "
        "(replay.feedback; default: the [replay] section's, open loop unless it says)",
    )


def _add_figures(sub) -> None:
    help = "static PNGs: tree.png (Fig. 8), gauss.png (Fig. 9), hand.png (Fig. 10), timeseries.png"
    fg = _command(sub, "figures", help, cmd_figures, True, validate_figures)
    fg.add_argument("plan", help=PLAN_FILE)
    fg.add_argument("--out", required=True, help="folder for the PNGs (created if missing)")
    fg.add_argument(
        "--replay",
        default=None,
        metavar="JSON",
        help="also replay.png from a replay report of this plan (jaxmanip replay PLAN --json JSON)",
    )
    fg.add_argument(
        "--size",
        default="1200x900",
        help="WIDTHxHEIGHT of every figure in pixels (default 1200x900)",
    )


COMMANDS = (
    _add_grasp,
    _add_goal,
    _add_plan,
    _add_sweep,
    _add_check,
    _add_refine,
    _add_show,
    _add_report,
    _add_replay,
    _add_figures,
)  # in the order of ``jaxmanip --help``


def build_parser() -> argparse.ArgumentParser:
    from . import __doc__ as doc

    p = _Parser(prog="jaxmanip", description=(doc or "").split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for add in COMMANDS:
        add(sub)
    return p
