"""The static figure of a MuJoCo replay, ``replay.png`` (``jaxmanip figures --replay``):
:func:`replay_figure`, drawn from the report's ``series`` alone, so from a saved JSON report
too (matplotlib, Agg, imported when drawing)."""

from __future__ import annotations

import dataclasses
import math
import textwrap
from pathlib import Path

import numpy as np

from ..errors import JaxmanipError, writable_file
from ..io.plan import Plan
from ..io.planfile import as_plan
from .plotting import (
    SIDE_LEGEND,
    edge_spans,
    figure_rc,
    finger_handles,
    new_figure,
    plot_per_edge,
    require_matplotlib,
    save_png,
)
from .views import (
    DEFAULT_DPI,
    DEFAULT_SIZE,
    DROP_COLOR,
    PATH_COLOR,
    finger_color,
    mode_names,
    perturbation_spec,
)


def _num(x, scale: float = 1.0, fmt: str = ".3f") -> str:
    """A report figure (None after a JSON load, NaN) for a title."""
    try:
        v = float(x) * scale
    except (TypeError, ValueError):
        return "n/a"
    return format(v, fmt) if math.isfinite(v) else "n/a"


def replay_figure(
    plan,
    report: dict,
    path,
    size: tuple[int, int] = DEFAULT_SIZE,
    dpi: int = DEFAULT_DPI,
) -> None:
    """A static PNG (matplotlib, Agg) of a replay, exactly ``size`` pixels, from
    ``report["series"]`` alone (so from a saved JSON report too: ``None`` is read as NaN): the
    object's position error [mm] and orientation error [deg] over time, the normal forces
    simulated (solid) and planned (dashed) per finger, and the slip speed per finger with the
    edges in which the plan has it slide shaded. Edge boundaries dotted, a drop in red."""
    matplotlib = require_matplotlib()
    plan = as_plan(plan)
    path = Path(path)
    rc, (w, h) = figure_rc(size, dpi)
    writable_file(path, "figure")
    ser = _report_series(report)
    mode = np.asarray(plan.edges.mode)
    E, F = mode.shape
    K, edge = len(ser.t), ser.edge
    if (
        K != len(plan.samples.t)
        or ser.fn_sim.shape[1] != F
        or (K and not 0 <= edge.min() <= edge.max() < E)
    ):
        raise JaxmanipError(
            f"replay report does not match the plan: {K} samples of {ser.fn_sim.shape[1]} fingers, "
            f"the plan has {len(plan.samples.t)} of {F} in {E} edges"
        )
    with matplotlib.rc_context(rc):
        _replay_figure(plan, report, ser, (w, h), dpi, path)


@dataclasses.dataclass(frozen=True)
class _ReplaySeries:
    """A replay report's ``series`` at the plan's K samples (F fingers), NaN where missing:
    ``t (K,)`` [s], ``edge (K,)``, ``pos (K,)`` the object's position error [mm], ``rot (K,)``
    its orientation error [deg], ``fn_sim (K, F)`` and ``fn_plan (K, F)`` the normal forces
    simulated and planned [N], ``slip (K, F)`` the slip speed [mm/s]."""

    t: np.ndarray
    edge: np.ndarray
    pos: np.ndarray
    rot: np.ndarray
    fn_sim: np.ndarray
    fn_plan: np.ndarray
    slip: np.ndarray


def _report_series(report: dict) -> _ReplaySeries:
    """``report["series"]`` as arrays; :class:`JaxmanipError` when it is missing or malformed."""
    try:
        ser = report["series"]
        t = np.asarray(ser["t"], dtype=np.float64)
        K = t.shape[0]
        return _ReplaySeries(
            t=t,
            edge=np.asarray(ser["edge"], dtype=np.int64),
            pos=np.asarray(ser["pos_err"], dtype=np.float64).reshape(K) * 1e3,
            rot=np.asarray(ser["rot_err_deg"], dtype=np.float64).reshape(K),
            fn_sim=np.asarray(ser["fn_sim"], dtype=np.float64).reshape(K, -1),
            fn_plan=np.asarray(ser["fn_plan"], dtype=np.float64).reshape(K, -1),
            slip=np.asarray(ser["slip"], dtype=np.float64).reshape(K, -1) * 1e3,
        )
    except (KeyError, TypeError, ValueError) as e:
        raise JaxmanipError(
            f"replay report has no usable series: {type(e).__name__}: {e}"
        ) from None


def _replay_figure(plan: Plan, report, ser: _ReplaySeries, size, dpi, path) -> None:
    mode = np.asarray(plan.edges.mode)
    fig = new_figure(size, dpi)
    axs = fig.subplots(4, 1, sharex=True, gridspec_kw=dict(height_ratios=[2, 2, 3, 3]))
    fig.subplots_adjust(left=0.08, right=0.8, top=0.9, bottom=0.07, hspace=0.12)
    spans = edge_spans(ser.t, ser.edge, mode.shape[0])
    plot_per_edge(
        axs[0], ser.t, ser.edge, ser.pos, color=PATH_COLOR, lw=1.5, label="simulated - plan"
    )
    axs[0].set_ylabel("position err. [mm]")
    plot_per_edge(
        axs[1], ser.t, ser.edge, ser.rot, color=PATH_COLOR, lw=1.5, label="simulated vs plan"
    )
    axs[1].set_ylabel("orientation err. [deg]")
    _plot_normal_forces(axs[2], ser)
    _plot_slip(axs[3], ser, mode, spans)
    _mark_edges(axs, spans, mode_names(mode))
    dropped_at = report.get("dropped_at")
    if dropped_at is not None:
        for a in axs:
            a.axvline(float(dropped_at), color=DROP_COLOR, lw=1.2)
        axs[0].plot([], [], color=DROP_COLOR, lw=1.2, label=f"dropped, t = {dropped_at:.3f} s")
    axs[0].legend(**SIDE_LEGEND)
    axs[1].legend(**SIDE_LEGEND)
    for a in axs:
        a.grid(True, lw=0.3, alpha=0.5)
    if len(ser.t):
        axs[-1].set_xlim(ser.t[0], ser.t[-1])
    _replay_title(fig, report, size)
    save_png(fig, path, dpi)


def _plot_normal_forces(ax, ser: _ReplaySeries) -> None:
    """Per finger, the simulated normal force (solid) and the planned one (dashed)."""
    from matplotlib.lines import Line2D

    F = ser.fn_sim.shape[1]
    for i in range(F):
        col = finger_color(i)
        plot_per_edge(
            ax, ser.t, ser.edge, ser.fn_sim[:, i], color=col, lw=1.5, label=f"finger {i + 1}"
        )
        plot_per_edge(ax, ser.t, ser.edge, ser.fn_plan[:, i], color=col, lw=1.2, ls="--")
    ax.set_ylabel("normal force [N]")
    handles = finger_handles(F, lw=3)
    handles += [
        Line2D([], [], color="k", lw=1.5, label="simulated"),
        Line2D([], [], color="k", lw=1.2, ls="--", label="plan"),
    ]
    ax.legend(handles=handles, **SIDE_LEGEND)


def _plot_slip(ax, ser: _ReplaySeries, mode: np.ndarray, spans: dict) -> None:
    """The slip speed per finger on a log scale (rolling slip is orders of magnitude below
    planned sliding; zeros and NaN are gaps). Planned sliding (``mode (E, F)``, code 1): a
    light band over the panel and a strip per finger on top; a lifted finger (code 2): a
    hatched strip."""
    from matplotlib.patches import Patch

    from ..kernels.contact import LIFTED, SLIDING

    F = mode.shape[1]
    positive = np.where(ser.slip > 0, ser.slip, np.nan)
    for i in range(F):
        col = finger_color(i)
        plot_per_edge(
            ax, ser.t, ser.edge, positive[:, i], color=col, lw=1.3, label=f"finger {i + 1}"
        )
        for e, (t0, t1) in spans.items():
            strip = dict(ymin=1 - 0.04 * (i + 1), ymax=1 - 0.04 * i)
            if mode[e, i] == SLIDING:
                ax.axvspan(t0, t1, color=col, alpha=0.08, lw=0)
                ax.axvspan(t0, t1, **strip, color=col, lw=0)
            elif mode[e, i] == LIFTED:
                ax.axvspan(t0, t1, **strip, facecolor="none", edgecolor=col, hatch="////", lw=0)
    if np.isfinite(positive).any():
        ax.set_yscale("log")
        # headroom: the data below the strips
        lo, hi = (math.log10(v) for v in ax.get_ylim())
        ax.set_ylim(top=10 ** (lo + (hi - lo) / (1 - 0.04 * F - 0.03)))
    ax.set_ylabel("slip speed [mm/s]")
    ax.set_xlabel("t [s]")
    handles = finger_handles(F, lw=1.3)
    handles.append(Patch(color="#bbbbbb", label="planned sliding\n(strip: which finger)"))
    if (mode == LIFTED).any():
        handles.append(
            Patch(facecolor="none", edgecolor="#777777", hatch="////", label="lifted (strip)")
        )
    ax.legend(handles=handles, **SIDE_LEGEND)


def _mark_edges(axs, spans: dict, names: list[str]) -> None:
    """Each edge's mode name above the first panel, its start dotted on every panel."""
    for e, (t0, t1) in spans.items():
        axs[0].text(
            (t0 + t1) / 2,
            1.02,
            names[e],
            ha="center",
            va="bottom",
            fontsize="x-small",
            transform=axs[0].get_xaxis_transform(),
        )
        if e > 0:
            for a in axs:
                a.axvline(t0, color="#bbbbbb", lw=0.8, ls=":")


def _replay_title(fig, report: dict, size) -> None:
    """The title (the perturbation, the verdict, the goal and force errors), wrapped to the
    figure's width, and the axes moved below it."""
    within = report.get("within")
    verdict = (
        "within tolerance"
        if within
        else "OUTSIDE tolerance: " + "; ".join(report.get("failures") or [])
        if within is not None
        else ""
    )
    spec = perturbation_spec(report.get("perturbation"))
    sub = (
        f"goal error {_num(report.get('pos_err_final'), 1e3)} mm / "
        f"{_num(report.get('rot_err_final_deg'))} deg (max {_num(report.get('pos_err_max'), 1e3)}"
        f" mm / {_num(report.get('rot_err_max_deg'))} deg); normal forces "
        f"{_num(report.get('force_err_median'), 100, '.2f')} % median"
    )
    font_px = _font_points() * fig.get_dpi() / 72
    chars = max(40, int(size[0] / (0.6 * font_px)))
    title = "\n".join(
        textwrap.fill(line, chars)
        for line in (
            "Replay in MuJoCo against the plan" + (f" (perturbation {spec})" if spec else ""),
            verdict,
            sub,
        )
        if line
    )
    fig.suptitle(title, fontsize="medium", y=1 - 0.6 * font_px / size[1], va="top")
    # the axes below the title's lines and the mode labels above the first panel
    fig.subplots_adjust(top=1 - (1.25 * (title.count("\n") + 1) + 2.2) * font_px / size[1])


def _font_points() -> float:
    """The size of rc's 'medium' font [pt]."""
    import matplotlib

    return float(matplotlib.rcParams["font.size"])
