"""A replay end to end (:func:`replay`: build, simulate, evaluate) and its robustness over drawn
perturbations (:func:`robustness`) (host only)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..io.plan import Plan
from ..io.planfile import as_plan
from .metrics import evaluate, series, summary
from .model import build_model
from .perturbation import NOMINAL, Perturbation, draw_perturbation
from .tracking import simulate


def replay(plan: Plan, settings=None, perturbation: Perturbation = NOMINAL, seed: int = 0):
    """Replay ``plan`` (a :class:`~jaxmanip.io.plan.Plan`, or what
    :func:`~jaxmanip.io.planfile.as_plan` takes) in MuJoCo.

    ``settings``: a :class:`~jaxmanip.config.ReplaySection` (default: the plan's own config's).
    Returns ``(report, trace)``: :func:`evaluate`'s mapping (plus ``perturbation`` and ``seed``)
    and the :class:`Trace`. Deterministic for a seed (the seed draws the torque noise and the
    pose offset).

    Host-side (numpy and Python; not traceable).
    """
    plan = as_plan(plan)
    if settings is None:
        from ..io.planfile import plan_model

        settings = plan_model(plan)[0].replay
    sim = build_model(plan, settings, perturbation)
    trace = simulate(sim, plan, settings, perturbation, seed)
    report = evaluate(plan, trace, sim, settings)
    report["series"] = series(plan, trace)
    report["feedback"] = settings.feedback
    report["perturbation"] = dataclasses.asdict(perturbation)
    report["seed"] = seed
    return report, trace


def robustness(plan: Plan, settings, n: int, seed: int = 0, on_run=None) -> dict:
    """``n`` replays under perturbations drawn from the ``[replay]`` ranges (run ``r`` uses
    ``numpy.random.default_rng([seed, r])``): the fraction within the robust tolerances and the
    worst run (largest final position error; a drop is worst)."""
    plan = as_plan(plan)
    runs = []
    for r in range(n):
        rng = np.random.default_rng([seed, r])
        pert = draw_perturbation(settings, rng)
        rep, _ = replay(plan, settings, pert, seed=int(rng.integers(2**31)))
        row = summary(rep)
        row["perturbation"] = rep["perturbation"]
        row["within_robust"] = rep["within_robust"]
        runs.append(row)
        if on_run is not None:
            on_run(r, row)
    key = lambda row: (row["dropped"], np.nan_to_num(row["pos_err_final"], nan=np.inf))  # noqa: E731
    worst = max(runs, key=key) if runs else None
    return {
        "runs": runs,
        "n": n,
        "seed": seed,
        "within": int(sum(r["within_robust"] for r in runs)),
        "fraction": float(np.mean([r["within_robust"] for r in runs])) if runs else float("nan"),
        "worst": worst,
        "tolerance": {"pos": settings.robust_pos_tol, "rot_deg": settings.robust_rot_tol_deg},
    }
