"""The commands that look at a finished plan: ``replay`` (MuJoCo), ``show`` (rerun) and
``figures`` (PNGs), and the JSON writer of the reports.
"""

from __future__ import annotations

import dataclasses
import sys

from ..errors import JaxmanipError, writable_file


def _write_json(path: str, obj) -> None:
    """Write ``obj`` as JSON atomically (NaN written as null)."""
    import json
    import math

    from ..io.files import atomic_open

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    with atomic_open(path, "w") as f:
        json.dump(clean(obj), f, indent=1)


def _replay_options(args, plan):
    """(replay settings, perturbation) of ``replay``'s options, checked; the settings from
    ``--config``, else from the config of ``plan`` (a read plan file)."""
    from ..io.planfile import plan_model
    from ..sim import Perturbation, parse_perturbation

    if args.config:
        from ..config import load_config

        settings = load_config(args.config).replay
    else:
        settings = plan_model(plan)[0].replay
    if args.feedback is not None:
        settings = dataclasses.replace(settings, feedback=args.feedback)
    pert = parse_perturbation(args.perturb) if args.perturb else Perturbation()
    if args.robustness is not None:
        if args.robustness < 1:
            raise JaxmanipError(f"--robustness must be >= 1, got {args.robustness}")
        if args.perturb:
            raise JaxmanipError(
                "--perturb and --robustness exclude each other (--robustness draws its own)"
            )
        if args.rerun:
            raise JaxmanipError("--rerun records one replay: leave out --robustness")
    if args.seed < 0:
        raise JaxmanipError(f"--seed must be >= 0, got {args.seed}")
    for path, what in ((args.json, "--json"), (args.rerun, "--rerun")):
        if path:
            writable_file(path, what)
    return settings, pert


def cmd_replay(args) -> int:
    from ..io.planfile import read_plan
    from ..sim import format_edges, format_report, replay

    plan = read_plan(args.plan)
    settings, pert = _replay_options(args, plan)
    if args.robustness is not None:
        return _robustness(args, plan, settings)
    rep, trace = replay(plan, settings, pert, seed=args.seed)
    print(format_edges(rep))
    if not pert.is_nominal():
        print(f"perturbation: {pert.spec()}")
    print(format_report(rep))
    if args.json:
        _write_json(args.json, {"plan": str(args.plan), **rep})
    if args.rerun:
        from ..viz import record_replay

        record_replay(plan, trace, rep, args.rerun)
        print(f"recording written to {args.rerun}", file=sys.stderr)
    return 0 if rep["within"] else 1


def _robustness(args, plan, settings) -> int:
    """``replay --robustness N``: N perturbed replays, a line each on stderr; exit 0 when at
    least ``replay.robust_fraction`` of them are within the robust tolerances."""
    from ..sim import format_robustness, robustness

    def on_run(r, row):
        print(
            f"  run {r + 1}/{args.robustness}: {'ok  ' if row['within_robust'] else 'FAIL'} "
            f"{row['pos_err_final'] * 1e3:.2f} mm / {row['rot_err_final_deg']:.2f} deg"
            f"{' DROPPED' if row['dropped'] else ''}  ("
            + ",".join(f"{k}={v:.3g}" for k, v in row["perturbation"].items())
            + ")",
            file=sys.stderr,
            flush=True,
        )

    rob = robustness(plan, settings, args.robustness, args.seed, on_run=on_run)
    print(format_robustness(rob))
    if args.json:
        _write_json(args.json, {"plan": str(args.plan), "robustness": rob})
    return 0 if rob["fraction"] >= settings.robust_fraction else 1


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def cmd_show(args) -> int:
    from pathlib import Path

    from ..io.planfile import read_plan

    plan = read_plan(args.plan)
    if args.rerun:
        writable_file(args.rerun, "--rerun")
    from ..viz import ViewerUnavailable, record_plan

    if args.rerun:
        record_plan(plan, args.rerun)
        print(f"rerun recording written to {args.rerun}")
        return 0
    if _has_display():
        try:
            record_plan(plan, None, spawn=True)
            print("plan sent to the rerun viewer")
            return 0
        except ViewerUnavailable as e:
            print(f"jaxmanip: cannot start the rerun viewer ({e}); saving instead", file=sys.stderr)
    out = Path(args.plan).with_suffix(".rrd")
    writable_file(str(out), "recording")
    record_plan(plan, out)
    print(f"rerun recording written to {out}; view it with: rerun {out}")
    return 0


def validate_figures(args) -> None:
    """A bad ``--size`` of ``figures`` fails here, before anything compiles."""
    from ..viz import parse_size

    parse_size(args.size)


def cmd_figures(args) -> int:
    from ..io.planfile import read_plan
    from ..viz import parse_size, write_figures

    size = parse_size(args.size)
    plan = read_plan(args.plan)
    paths = write_figures(plan, args.out, size=size)
    if args.replay:
        from pathlib import Path

        from ..viz import replay_figure

        report = _read_replay_report(args.replay)
        paths["replay"] = Path(args.out) / "replay.png"
        replay_figure(plan, report, paths["replay"], size=size)
    for p in paths.values():
        print(f"{p}")
    return 0


def _read_replay_report(path: str) -> dict:
    """The replay report (``jaxmanip replay PLAN --json FILE``) of ``figures --replay``."""
    import json
    from pathlib import Path

    try:
        report = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise JaxmanipError(f"--replay {path}: not a readable replay JSON ({e})") from None
    if not isinstance(report, dict) or "series" not in report:
        raise JaxmanipError(
            f"--replay {path}: not a replay report (write one with jaxmanip replay "
            "PLAN --json FILE)"
        )
    return report
