"""The visual record of a MuJoCo replay (:mod:`jaxmanip.replay`) over its plan: a rerun
recording (:func:`record_replay`, ``jaxmanip replay --rerun``) and one PNG
(:func:`replay_figure`, from the report's ``series``, so from a saved JSON report too)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from ..errors import JaxmanipError, writable_file
from ..planfile import as_plan
from .figures import figure_rc, new_figure, plot_per_edge, require_matplotlib, save_png
from .recording import log_contacts, log_hand, log_palm, recording_stream, rgb
from .views import (
    DEFAULT_DPI,
    DEFAULT_SIZE,
    MODE_COLORS,
    PATH_COLOR,
    finger_color,
    finger_names,
    force_scale,
    hand_track,
    mode_names,
    model_and_cfg,
    quat_xyzw,
)

PLAN_GHOST = "#3a7bd5"  # the plan, drawn under the simulated hand and object
PLAN_ALPHA = 110  # of 255
DROP_COLOR = "#d62728"


def _rgba(hex_color: str, alpha: int = 255) -> list[int]:
    return rgb(hex_color) + [int(alpha)]


def _lighter(hex_color: str, amount: float = 0.5) -> list[int]:
    return [round(c + (255 - c) * amount) for c in rgb(hex_color)]


# ----------------------------------------------------------------------------- rerun


def _replay_blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="Replay: simulated (solid) over the plan (translucent blue)",
                    origin="/world",
                ),
                rrb.TextDocumentView(name="Replay", origin="/info"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    name="Object position error [mm]", origin="/plots/position_error"
                ),
                rrb.TimeSeriesView(
                    name="Object orientation error [deg]", origin="/plots/orientation_error"
                ),
                rrb.TimeSeriesView(
                    name="Normal forces, sim and plan [N]", origin="/plots/normal_force"
                ),
                rrb.TimeSeriesView(name="Slip speed [mm/s]", origin="/plots/slip"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def replay_frames(plan: dict, trace) -> tuple[np.ndarray, np.ndarray]:
    """``(states, alive)``: the trace's state indices drawn by :func:`record_replay` (the state
    of every plan sample the replay reached, once each, and its last state), and per plan sample
    (K,) whether the replay reached it (a dropped or truncated trace stops early)."""
    n = int(np.asarray(trace.object_pos).shape[0])
    sample = np.asarray(trace.sample, dtype=np.int64)
    alive = (np.asarray(plan["t"], dtype=np.float64) <= float(trace.time[-1]) + 1e-9) & (sample < n)
    return np.unique(np.append(sample[alive], n - 1)), alive


def record_replay(
    plan: dict, trace, report: dict, path, *, application_id: str = "jaxmanip-replay"
) -> None:
    """Write the rerun recording of a replay (:func:`jaxmanip.replay.replay`'s ``trace`` and
    ``report``) over its plan to ``path`` (atomically).

    The simulated hand and object are drawn solid, the plan's translucent blue (wireframes), at
    the state of every plan sample the replay reached and at its last state (a dropped replay
    stops there; the plan goes on); contact forces of both as arrows ending at their contact
    points (the simulated ones of the plates that touch, the plan's scale for both). One
    timeline, ``time`` [s]. Entity paths (palm frame {U}, metres)::

      info                              TextDocument: summary, per-edge table, legend   static
      world/hand/palm                   Points3D, the palm origin                       static
      world/sim/object                  Ellipsoids3D, the simulated object (its radii)
      world/sim/trail                   LineStrips3D, its centre over the drawn states  static
      world/sim/hand/{links,plates,skeleton}  as record_plan's world/hand/*, from trace.q
      world/sim/contacts/points         Points3D, touching plates' contact points
      world/sim/contacts/forces         Arrows3D, plate-on-object forces
      world/sim/dropped                 Points3D at the last state (a dropped replay only)
      world/plan/object, world/plan/trail, world/plan/hand/*, world/plan/contacts/*  the plan
      plots/position_error              Scalars [mm], at the plan samples reached
      plots/orientation_error           Scalars [deg], at the plan samples reached
      plots/normal_force/<finger>/sim   Scalars [N], every simulated step
      plots/normal_force/<finger>/plan  Scalars [N], at every plan sample
      plots/slip/<finger>               Scalars [mm/s], every simulated step
    """
    import rerun as rr

    plan = as_plan(plan)
    cfg, model = model_and_cfg(plan)
    urdf_xml = plan["meta"].get("model", {}).get("urdf_xml")
    states, alive = replay_frames(plan, trace)
    ht_plan = hand_track(model, plan["q"], urdf_xml)
    ht_sim = hand_track(model, np.asarray(trace.q)[states], urdf_xml)
    with recording_stream(application_id, path, blueprint=_replay_blueprint()) as rec:
        _log_replay(rr, rec, plan, trace, report, cfg, ht_plan, ht_sim, states, alive)


def _log_replay(rr, rec, plan, trace, report, cfg, ht_plan, ht_sim, states, alive) -> None:
    from ..replay import format_edges, format_report
    from ..replay import series as replay_series

    t = np.asarray(plan["t"], dtype=np.float64)
    K = len(t)
    c, f = plan["contact_point"], plan["contact_force"]
    F = c.shape[1]
    fingers = finger_names(F)
    edge_modes = mode_names(plan["mode"])  # (E,) e.g. "RSR"
    letters = [edge_modes[e] for e in np.asarray(plan["edge"])]  # (K,)
    pert = report.get("perturbation") or {}
    radii_plan = np.asarray(cfg.object.radii, dtype=np.float64)
    radii_sim = radii_plan * float(pert.get("radii", 1.0))
    scale = force_scale(f)
    time_s = np.asarray(trace.time, dtype=np.float64)
    pos_s = np.asarray(trace.object_pos, dtype=np.float64)
    rot_s = np.asarray(trace.object_rot, dtype=np.float64)
    force_s = np.asarray(trace.force, dtype=np.float64)
    cpt_s = np.asarray(trace.contact_point, dtype=np.float64)
    edge_s = np.asarray(trace.edge)
    n_steps = force_s.shape[0]
    dropped_at = trace.dropped_at
    ghost = _rgba(PLAN_GHOST, PLAN_ALPHA)

    # --- text
    try:
        summary = format_report(report)
        table = format_edges(report)
    except (KeyError, TypeError, ValueError):  # a partial report: the figures it has not
        summary, table = "replay", ""
    spec = _perturbation_spec(pert)
    lines = [
        "# jaxmanip replay (MuJoCo)",
        summary,
        f"perturbation: {spec}" if spec else "",
        f"**dropped at t = {dropped_at:.3f} s**: the simulated object is drawn up to then"
        if dropped_at is not None
        else "",
        "## Legend\nSimulated hand and object solid (plates in finger colours), the plan's "
        "translucent blue. Contacts blue rolling, orange sliding (the planned mode); force arrows "
        f"end at the contact point, {scale * 100:g} cm per N, simulated ones where a plate "
        f"touches. {len(states)} simulated states drawn, of {len(time_s)}.",
        f"## Per edge\n```\n{table}\n```" if table else "",
    ]
    text = "\n\n".join(s for s in lines if s)
    rec.log("info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    log_palm(rr, rec)
    rec.log(
        "world/plan/trail",
        rr.LineStrips3D([plan["object_pos"]], radii=0.0008, colors=ghost),
        static=True,
    )
    rec.log(
        "world/sim/trail",
        rr.LineStrips3D([pos_s[states]], radii=0.001, colors=rgb(PATH_COLOR)),
        static=True,
    )

    # --- the plan, at every sample
    q_obj = quat_xyzw(np.asarray(plan["object_rot"], dtype=np.float64))
    for k in range(K):
        rec.set_time("time", duration=float(t[k]))
        rec.log(
            "world/plan/object",
            rr.Ellipsoids3D(
                half_sizes=[radii_plan],
                centers=[plan["object_pos"][k]],
                quaternions=[rr.Quaternion(xyzw=q_obj[k])],
                colors=[ghost],
                line_radii=0.0006,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
        )
        log_hand(rr, rec, "world/plan/hand", ht_plan, k, fingers, ghost=ghost)
        log_contacts(
            rr,
            rec,
            "world/plan/contacts",
            c[k],
            scale * f[k],
            [ghost],
            [f"{fingers[i]} {letters[k][i]} plan" for i in range(F)],
            [f"{fingers[i]} plan {np.linalg.norm(f[k, i]):.2f} N" for i in range(F)],
            radii=(0.004, 0.0015),
            show_labels=False,
        )

    # --- the simulation, at the states drawn
    q_sim = quat_xyzw(rot_s[states])
    for row, s in enumerate(states):
        rec.set_time("time", duration=float(time_s[s]))
        rec.log(
            "world/sim/object",
            rr.Ellipsoids3D(
                half_sizes=[radii_sim],
                centers=[pos_s[s]],
                quaternions=[rr.Quaternion(xyzw=q_sim[row])],
                colors=[[200, 170, 120]],
                line_radii=0.0008,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
        )
        log_hand(rr, rec, "world/sim/hand", ht_sim, row, fingers)
        if n_steps == 0:
            continue
        j = min(int(s), n_steps - 1)  # the last state has no step: its step's contacts
        on = np.nonzero(np.all(np.isfinite(cpt_s[j]), axis=1))[0]
        mj = edge_modes[int(edge_s[j])]
        log_contacts(
            rr,
            rec,
            "world/sim/contacts",
            cpt_s[j, on].reshape(-1, 3),
            scale * force_s[j, on].reshape(-1, 3),
            [rgb(MODE_COLORS[mj[i]]) for i in on],
            [f"{fingers[i]} {mj[i]}" for i in on],
            [f"{fingers[i]} {np.linalg.norm(force_s[j, i]):.2f} N" for i in on],
        )
    if dropped_at is not None:
        rec.set_time("time", duration=float(time_s[-1]))
        rec.log(
            "world/sim/dropped",
            rr.Points3D(
                pos_s[-1:],
                radii=0.01,
                colors=rgb(DROP_COLOR),
                labels=[f"dropped at t = {dropped_at:.3f} s"],
                show_labels=True,
            ),
        )

    # --- time series: errors at the plan samples reached, forces and slip at every step
    ser = report.get("series") or replay_series(plan, trace)
    col = lambda key: np.asarray(ser[key], dtype=np.float64)  # noqa: E731 (None -> NaN)

    def send(path, when, vals, name, color):
        rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)
        ok = np.isfinite(vals)
        if ok.any():
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn("time", duration=when[ok])],
                columns=rr.Scalars.columns(scalars=vals[ok]),
            )

    pos_err = np.where(alive, col("pos_err") * 1e3, np.nan)
    rot_err = np.where(alive, col("rot_err_deg"), np.nan)
    send("plots/position_error", t, pos_err, "position error", rgb(PATH_COLOR))
    send("plots/orientation_error", t, rot_err, "orientation error", rgb(PATH_COLOR))
    fn_plan = np.einsum("kfx,kfx->kf", f, plan["contact_normal"])
    fn_sim = np.asarray(trace.normal_force, dtype=np.float64).reshape(n_steps, F)
    slip = np.asarray(trace.slip, dtype=np.float64).reshape(n_steps, F) * 1e3
    t_steps = time_s[:n_steps]
    for i, fname in enumerate(fingers):
        fc = finger_color(i)
        send(f"plots/normal_force/{fname}/sim", t_steps, fn_sim[:, i], f"{fname} sim", rgb(fc))
        send(f"plots/normal_force/{fname}/plan", t, fn_plan[:, i], f"{fname} plan", _lighter(fc))
        send(f"plots/slip/{fname}", t_steps, slip[:, i], fname, rgb(fc))


def _perturbation_spec(pert) -> str:
    """``"friction=0.8,..."`` for a report's perturbation, ``""`` when nominal or absent."""
    from ..replay import Perturbation

    try:
        p = Perturbation(**(pert or {}))
    except TypeError:
        return ""
    return "" if p.is_nominal() else p.spec()


# ----------------------------------------------------------------------------- the figure


def _num(x, scale: float = 1.0, fmt: str = ".3f") -> str:
    """A report figure (None after a JSON load, NaN) for a title."""
    try:
        v = float(x) * scale
    except (TypeError, ValueError):
        return "n/a"
    return format(v, fmt) if math.isfinite(v) else "n/a"


def replay_figure(
    plan: dict,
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
    try:
        ser = report["series"]
        t = np.asarray(ser["t"], dtype=np.float64)
        edge = np.asarray(ser["edge"], dtype=np.int64)
        K = t.shape[0]
        pos = np.asarray(ser["pos_err"], dtype=np.float64).reshape(K) * 1e3
        rot = np.asarray(ser["rot_err_deg"], dtype=np.float64).reshape(K)
        fn_sim = np.asarray(ser["fn_sim"], dtype=np.float64).reshape(K, -1)
        fn_plan = np.asarray(ser["fn_plan"], dtype=np.float64).reshape(K, -1)
        slip = np.asarray(ser["slip"], dtype=np.float64).reshape(K, -1) * 1e3
    except (KeyError, TypeError, ValueError) as e:
        raise JaxmanipError(
            f"replay report has no usable series: {type(e).__name__}: {e}"
        ) from None
    mode = np.asarray(plan["mode"])
    E, F = mode.shape
    if K != len(plan["t"]) or fn_sim.shape[1] != F or (K and not 0 <= edge.min() <= edge.max() < E):
        raise JaxmanipError(
            f"replay report does not match the plan: {K} samples of {fn_sim.shape[1]} fingers, "
            f"the plan has {len(plan['t'])} of {F} in {E} edges"
        )
    with matplotlib.rc_context(rc):
        _replay_figure(plan, report, t, edge, pos, rot, fn_sim, fn_plan, slip, (w, h), dpi, path)


def _replay_figure(plan, report, t, edge, pos, rot, fn_sim, fn_plan, slip, size, dpi, path):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    mode = np.asarray(plan["mode"])
    E, F = mode.shape
    names = mode_names(mode)
    fig = new_figure(size, dpi)
    axs = fig.subplots(4, 1, sharex=True, gridspec_kw=dict(height_ratios=[2, 2, 3, 3]))
    fig.subplots_adjust(left=0.08, right=0.8, top=0.9, bottom=0.07, hspace=0.12)
    spans = {}  # edge -> (t first, t last)
    for e in range(E):
        idx = np.nonzero(edge == e)[0]
        if len(idx):
            spans[e] = (float(t[idx[0]]), float(t[idx[-1]]))

    legend = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small", frameon=False)
    plot_per_edge(axs[0], t, edge, pos, color=PATH_COLOR, lw=1.5, label="simulated - plan")
    axs[0].set_ylabel("position err. [mm]")
    plot_per_edge(axs[1], t, edge, rot, color=PATH_COLOR, lw=1.5, label="simulated vs plan")
    axs[1].set_ylabel("orientation err. [deg]")
    for i in range(F):
        col = finger_color(i)
        plot_per_edge(axs[2], t, edge, fn_sim[:, i], color=col, lw=1.5, label=f"finger {i + 1}")
        plot_per_edge(axs[2], t, edge, fn_plan[:, i], color=col, lw=1.2, ls="--")
    axs[2].set_ylabel("normal force [N]")
    handles = [
        Line2D([], [], color=finger_color(i), lw=3, label=f"finger {i + 1}") for i in range(F)
    ]
    handles += [
        Line2D([], [], color="k", lw=1.5, label="simulated"),
        Line2D([], [], color="k", lw=1.2, ls="--", label="plan"),
    ]
    axs[2].legend(handles=handles, **legend)
    # slip: log scale (rolling slip is orders of magnitude below planned sliding); zeros and
    # NaN are gaps. Planned sliding: a light band over the panel and a strip per finger on top.
    ax = axs[3]
    positive = np.where(slip > 0, slip, np.nan)
    for i in range(F):
        col = finger_color(i)
        plot_per_edge(ax, t, edge, positive[:, i], color=col, lw=1.3, label=f"finger {i + 1}")
        for e, (t0, t1) in spans.items():
            if mode[e, i]:
                ax.axvspan(t0, t1, color=col, alpha=0.08, lw=0)
                ax.axvspan(t0, t1, ymin=1 - 0.04 * (i + 1), ymax=1 - 0.04 * i, color=col, lw=0)
    if np.isfinite(positive).any():
        ax.set_yscale("log")
        # headroom: the data below the strips
        lo, hi = (math.log10(v) for v in ax.get_ylim())
        ax.set_ylim(top=10 ** (lo + (hi - lo) / (1 - 0.04 * F - 0.03)))
    ax.set_ylabel("slip speed [mm/s]")
    ax.set_xlabel("t [s]")
    handles = [
        Line2D([], [], color=finger_color(i), lw=1.3, label=f"finger {i + 1}") for i in range(F)
    ]
    handles.append(Patch(color="#bbbbbb", label="planned sliding\n(strip: which finger)"))
    ax.legend(handles=handles, **legend)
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
    dropped_at = report.get("dropped_at")
    if dropped_at is not None:
        for a in axs:
            a.axvline(float(dropped_at), color=DROP_COLOR, lw=1.2)
        axs[0].plot([], [], color=DROP_COLOR, lw=1.2, label=f"dropped, t = {dropped_at:.3f} s")
    axs[0].legend(**legend)
    axs[1].legend(**legend)
    for a in axs:
        a.grid(True, lw=0.3, alpha=0.5)
    if len(t):
        axs[-1].set_xlim(t[0], t[-1])
    within = report.get("within")
    verdict = (
        "within tolerance"
        if within
        else "OUTSIDE tolerance: " + "; ".join(report.get("failures") or [])
        if within is not None
        else ""
    )
    spec = _perturbation_spec(report.get("perturbation"))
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
    save_png(fig, path, dpi)


def _font_points() -> float:
    """The size of rc's 'medium' font [pt]."""
    import matplotlib

    return float(matplotlib.rcParams["font.size"])
