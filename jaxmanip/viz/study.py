"""Figures of a study (``jaxmanip report --out DIR``; host only, lazy imports).

From sweep records alone (:mod:`jaxmanip.study.points` reads and tabulates them): the capability map
(success over goal angle and translation, one marker per grid point), the distribution of
planning times, and the reasons failed tasks stopped; as PNGs (matplotlib, the ``viz`` extra)
and as a rerun recording.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import JaxmanipError, writable_folder
from .plotting import figure_size, require_matplotlib
from .recording import recording_stream


def _base_config(records: list[dict]):
    """The config the sweep ran (the records' ``config`` path when it is still there, else the
    paper's): the goal of a point that does not override it."""
    from ..config import load_config

    for r in records:
        p = r.get("config")
        if p and Path(p).is_file():
            try:
                return load_config(p)
            except JaxmanipError:
                break
    return load_config()


def task_goal(rec: dict, base) -> tuple[float, float]:
    """A record's goal: (angle [deg], |translation| [m]), from its overrides or the base
    config."""
    ov = rec.get("overrides") or {}
    angle = float(ov.get("task.goal_angle_deg", base.task.goal_angle_deg))
    trans = np.asarray(ov.get("task.goal_translation", base.task.goal_translation), float)
    return abs(angle), float(np.linalg.norm(trans))


def capability(records: list[dict], base=None) -> list[dict]:
    """Per grid point: goal angle [deg], |translation| [m], tasks, successes."""
    from ..study.points import point_key

    base = base or _base_config(records)
    pts: dict[str, dict] = {}
    for r in records:
        key = point_key(r.get("overrides") or {})
        a, t = task_goal(r, base)
        p = pts.setdefault(key, {"angle_deg": a, "translation_m": t, "tasks": 0, "successes": 0})
        p["tasks"] += 1
        p["successes"] += bool(r["success"])
    return list(pts.values())


def _reason_totals(records: list[dict]) -> dict:
    from ..study.points import reasons

    tot: dict = {}
    for r in records:
        if not r["success"]:
            for k, v in reasons(r).items():
                tot[k] = tot.get(k, 0) + v
    return dict(sorted(tot.items(), key=lambda kv: -kv[1]))


def write_study_figures(records: list[dict], out_dir, size=(1200, 900), dpi=100) -> dict:
    """``capability.png``, ``times.png``, ``reasons.png`` in ``out_dir`` (created); name ->
    path. Each exactly ``size`` pixels."""
    require_matplotlib().use("Agg")
    import matplotlib.pyplot as plt

    out = writable_folder(out_dir, "--out")
    w, h = figure_size(size)
    figsize = (w / dpi, h / dpi)
    paths = {n: out / f"{n}.png" for n in ("capability", "times", "reasons")}

    cap = capability(records)
    fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
    a = np.array([p["angle_deg"] for p in cap])
    t = np.array([p["translation_m"] for p in cap]) * 1e3
    rate = np.array([p["successes"] / p["tasks"] for p in cap])
    n = np.array([p["tasks"] for p in cap])
    sc = ax.scatter(
        a, t, c=rate, cmap="RdYlGn", vmin=0, vmax=1, s=40 + 200 * n / n.max(), edgecolors="k"
    )
    fig.colorbar(sc, ax=ax, label="success rate")
    ax.set_xlabel("goal rotation angle [deg]")
    ax.set_ylabel("goal translation |dx| [mm]")
    ax.set_title(f"capability map: {len(cap)} grid points, {int(n.sum())} tasks")
    ax.grid(alpha=0.3)
    fig.savefig(paths["capability"], dpi=dpi)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
    times = {
        s: [r["time_s"] for r in records if bool(r["success"]) == s and r["time_s"] > 0]
        for s in (True, False)
    }
    allt = times[True] + times[False]
    # a list: matplotlib's stub types bins as int | Sequence[float] | str, not an ndarray
    bins = np.geomspace(max(min(allt), 1e-2), max(allt) * 1.01, 30).tolist() if allt else 10
    for s, colour, label in ((True, "#2a9d3a", "planned"), (False, "#c83737", "no plan")):
        if times[s]:
            ax.hist(
                times[s], bins=bins, color=colour, alpha=0.7, label=f"{label} ({len(times[s])})"
            )
    if allt:
        ax.set_xscale("log")
    ax.set_xlabel("time per task [s]")
    ax.set_ylabel("tasks")
    ax.set_title("planning time")
    ax.legend()
    fig.savefig(paths["times"], dpi=dpi)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
    tot = _reason_totals(records)
    names = list(tot)[:15][::-1]
    ax.barh(names, [tot[k] for k in names], color="#7a5195")
    ax.set_xlabel("count (edges by first failing check; tasks by stop reason)")
    nfail = sum(not r["success"] for r in records)
    ax.set_title(f"why {nfail} of {len(records)} tasks found no plan")
    fig.tight_layout()
    fig.savefig(paths["reasons"], dpi=dpi)
    plt.close(fig)
    return paths


def record_study(records: list[dict], path) -> None:
    """A rerun recording (.rrd) of the same three views: the capability map as 2-D points
    coloured by success rate, the time histogram and the reasons as bar charts."""
    import rerun as rr

    with recording_stream("jaxmanip-study", path, label=f"--rerun {path}") as rec:
        _log_study(rr, rec, records)


def _log_study(rr, rec, records: list[dict]) -> None:
    cap = capability(records)
    rate = np.array([p["successes"] / p["tasks"] for p in cap])
    colours = np.stack([255 * (1 - rate), 200 * rate, np.full_like(rate, 60)], axis=1)
    rec.log(
        "capability",
        rr.Points2D(
            [[p["angle_deg"], p["translation_m"] * 1e3] for p in cap],
            colors=colours.astype(np.uint8),
            radii=[1.0] * len(cap),
            labels=[f"{p['successes']}/{p['tasks']}" for p in cap],
        ),
    )
    times = np.array([r["time_s"] for r in records], float)
    counts, _ = np.histogram(times, bins=20)
    rec.log("times", rr.BarChart(counts))
    tot = _reason_totals(records)
    if tot:
        rec.log("reasons", rr.BarChart(np.array(list(tot.values()), float)))
        rec.log("reasons/names", rr.TextDocument("\n".join(f"{i}: {k}" for i, k in enumerate(tot))))
