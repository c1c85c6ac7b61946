"""The rerun recording of a MuJoCo replay (:mod:`jaxmanip.sim`) over its plan:
:func:`record_replay` (``jaxmanip replay --rerun``; its entity paths are listed there), the
simulated hand and object drawn solid over the plan's translucent ghost, and the errors, forces
and slip as time series; :func:`replay_frames`, the simulated states it draws."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..io.plan import Plan
from ..io.planfile import as_plan
from .recording import (
    contact_label,
    log_contacts,
    log_hand,
    log_info,
    log_object,
    log_palm,
    log_series,
    recording_stream,
    rgb,
)
from .views import (
    DROP_COLOR,
    MODE_COLORS,
    PATH_COLOR,
    HandTrack,
    arrow_length,
    edge_lifted,
    finger_color,
    finger_names,
    force_scale,
    hand_track,
    mode_names,
    model_and_cfg,
    normal_tangential,
    perturbation_spec,
    quat_xyzw,
    sample_lifted,
    shown_contacts,
)

PLAN_GHOST = "#3a7bd5"  # the plan, drawn under the simulated hand and object
PLAN_ALPHA = 110  # of 255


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


def replay_frames(plan: Plan, trace) -> tuple[np.ndarray, np.ndarray]:
    """``(states, alive)``: the trace's state indices drawn by :func:`record_replay` (the state
    of every plan sample the replay reached, once each, and its last state), and per plan sample
    (K,) whether the replay reached it (a dropped or truncated trace stops early)."""
    n = int(np.asarray(trace.object_pos).shape[0])
    sample = np.asarray(trace.sample, dtype=np.int64)
    alive = (np.asarray(plan.samples.t, dtype=np.float64) <= float(trace.time[-1]) + 1e-9) & (
        sample < n
    )
    return np.unique(np.append(sample[alive], n - 1)), alive


def record_replay(
    plan, trace, report: dict, path, *, application_id: str = "jaxmanip-replay"
) -> None:
    """Write the rerun recording of a replay (:func:`jaxmanip.sim.replay`'s ``trace`` and
    ``report``) over its plan to ``path`` (atomically).

    The simulated hand and object are drawn solid, the plan's translucent blue (wireframes), at
    the state of every plan sample the replay reached and at its last state (a dropped replay
    stops there; the plan goes on); contact forces of both as arrows ending at their contact
    points (the simulated ones of the plates that touch, the plan's scale for both). One
    timeline, ``time`` [s]. A finger lifted on a regrasp edge is drawn as in
    :func:`~.recording.record_plan`: its plates (simulated and planned) labelled "lifted", the
    simulated one translucent, no planned contact between the edge's ends and no force arrow.
    Entity paths (palm frame {U}, metres)::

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
    urdf_xml = plan.meta.model.urdf_xml
    states, alive = replay_frames(plan, trace)
    ht_plan = hand_track(model, plan.samples.q, urdf_xml)
    ht_sim = hand_track(model, np.asarray(trace.q)[states], urdf_xml)
    scene = _replay_scene(plan, trace, report, cfg, ht_plan, ht_sim, states, alive)
    with recording_stream(application_id, path, blueprint=_replay_blueprint()) as rec:
        _log_replay(rr, rec, scene)


@dataclasses.dataclass(frozen=True)
class _ReplayScene:
    """What the steps of a replay's recording share: the plan (K samples, E edges, F fingers),
    the replay's ``trace`` and ``report``, and what is drawn.

    ``edge_modes`` (E,) the plan's mode names (e.g. ``"RSR"``, ``"RRFR"``), ``letters`` (K,) per
    sample; ``lifted`` (K, F) and ``edge_lifted`` (E, F) bool, the fingers lifted per sample and
    per edge;
    ``radii_plan``, ``radii_sim`` (3,) the object's semi-axes, planned and simulated (the
    perturbation's), ``exponent`` the object's; ``scale`` the force arrows' length per newton
    [m/N], the plan's for both;
    ``states`` and ``alive`` from :func:`replay_frames`; ``ht_plan`` the hand at the plan's
    samples, ``ht_sim`` at the drawn ``states``; ``ghost`` the plan's RGBA colour.
    """

    plan: Plan
    trace: Any
    report: dict
    fingers: list[str]
    edge_modes: list[str]
    letters: list[str]
    lifted: np.ndarray
    edge_lifted: np.ndarray
    radii_plan: np.ndarray
    radii_sim: np.ndarray
    exponent: float
    scale: float
    states: np.ndarray
    alive: np.ndarray
    ht_plan: HandTrack
    ht_sim: HandTrack
    ghost: list[int]


def _replay_scene(plan: Plan, trace, report, cfg, ht_plan, ht_sim, states, alive) -> _ReplayScene:
    edge_modes = mode_names(plan.edges.mode)
    pert = report.get("perturbation") or {}
    radii_plan = np.asarray(cfg.object.radii, dtype=np.float64)
    return _ReplayScene(
        plan=plan,
        trace=trace,
        report=report,
        fingers=finger_names(plan.samples.contact_point.shape[1]),
        edge_modes=edge_modes,
        letters=[edge_modes[e] for e in np.asarray(plan.samples.edge)],
        lifted=sample_lifted(plan),
        edge_lifted=edge_lifted(plan),
        radii_plan=radii_plan,
        radii_sim=radii_plan * float(pert.get("radii", 1.0)),
        exponent=float(cfg.object.exponent),
        scale=force_scale(plan.samples.contact_force, arrow_length(plan)),
        states=states,
        alive=alive,
        ht_plan=ht_plan,
        ht_sim=ht_sim,
        ghost=_rgba(PLAN_GHOST, PLAN_ALPHA),
    )


def _log_replay(rr, rec, s: _ReplayScene) -> None:
    log_info(rr, rec, _replay_text(s))
    log_palm(rr, rec)
    rec.log(
        "world/plan/trail",
        rr.LineStrips3D([s.plan.samples.object_pos], radii=0.0008, colors=s.ghost),
        static=True,
    )
    pos_s = np.asarray(s.trace.object_pos, dtype=np.float64)
    rec.log(
        "world/sim/trail",
        rr.LineStrips3D([pos_s[s.states]], radii=0.001, colors=rgb(PATH_COLOR)),
        static=True,
    )
    _log_plan_ghost(rr, rec, s)
    _log_sim_states(rr, rec, s)
    if s.trace.dropped_at is not None:
        _log_drop(rr, rec, s.trace)
    _log_replay_series(rr, rec, s)


def _replay_text(s: _ReplayScene) -> str:
    """``info``: the report's summary and per-edge table, the perturbation, the legend."""
    from ..sim import format_edges, format_report

    try:
        summary = format_report(s.report)
        table = format_edges(s.report)
    except (KeyError, TypeError, ValueError):  # a partial report: the figures it has not
        summary, table = "replay", ""
    spec = perturbation_spec(s.report.get("perturbation") or {})
    dropped_at = s.trace.dropped_at
    lines = [
        "# jaxmanip replay (MuJoCo)",
        summary,
        f"perturbation: {spec}" if spec else "",
        f"**dropped at t = {dropped_at:.3f} s**: the simulated object is drawn up to then"
        if dropped_at is not None
        else "",
        "## Legend\nSimulated hand and object solid (plates in finger colours), the plan's "
        "translucent blue. Contacts blue rolling, orange sliding (the planned mode); force arrows "
        f"end at the contact point, {s.scale * 100:g} cm per N, simulated ones where a plate "
        "touches. A lifted finger (regrasp edge): plates labelled *lifted*, the simulated one "
        "translucent (its contact is off), no force arrow. "
        f"{len(s.states)} simulated states drawn, of {len(s.trace.time)}.",
        f"## Per edge\n```\n{table}\n```" if table else "",
    ]
    return "\n\n".join(line for line in lines if line)


def _log_plan_ghost(rr, rec, s: _ReplayScene) -> None:
    """``world/plan/*`` at every plan sample: the object, the hand and the contacts, in the
    ghost colour."""
    plan = s.plan
    t = np.asarray(plan.samples.t, dtype=np.float64)
    c, f = plan.samples.contact_point, plan.samples.contact_force
    dot, arrow = shown_contacts(c, s.lifted)
    q_obj = quat_xyzw(np.asarray(plan.samples.object_rot, dtype=np.float64))
    for k in range(len(t)):
        rec.set_time("time", duration=float(t[k]))
        center = plan.samples.object_pos[k]
        obj = (s.radii_plan, s.exponent)
        log_object(rr, rec, "world/plan/object", obj, center, q_obj[k], s.ghost, 0.0006)
        up = s.lifted[k]
        log_hand(rr, rec, "world/plan/hand", s.ht_plan, k, s.fingers, ghost=s.ghost, lifted=up)
        on = np.nonzero(dot[k])[0]
        log_contacts(
            rr,
            rec,
            "world/plan/contacts",
            c[k, on],
            s.scale * f[k, on],
            [s.ghost],
            [f"{contact_label(s.fingers[i], s.letters[k][i])} plan" for i in on],
            [f"{s.fingers[i]} plan {np.linalg.norm(f[k, i]):.2f} N" for i in on],
            radii=(0.004, 0.0015),
            show_labels=False,
            arrow=arrow[k, on],
        )


def _log_sim_states(rr, rec, s: _ReplayScene) -> None:
    """``world/sim/*`` at the drawn states: the object, the hand, and the contacts of the plates
    that touch (the last state has no step: its step's contacts)."""
    tr = s.trace
    time_s = np.asarray(tr.time, dtype=np.float64)
    pos_s = np.asarray(tr.object_pos, dtype=np.float64)
    force_s = np.asarray(tr.force, dtype=np.float64)
    cpt_s = np.asarray(tr.contact_point, dtype=np.float64)
    edge_s = np.asarray(tr.edge)
    n_steps = force_s.shape[0]
    q_sim = quat_xyzw(np.asarray(tr.object_rot, dtype=np.float64)[s.states])
    for row, st in enumerate(s.states):
        rec.set_time("time", duration=float(time_s[st]))
        obj = (s.radii_sim, s.exponent)
        log_object(rr, rec, "world/sim/object", obj, pos_s[st], q_sim[row])
        j = min(int(st), n_steps - 1)
        up = s.edge_lifted[int(edge_s[j])] if n_steps else None
        log_hand(rr, rec, "world/sim/hand", s.ht_sim, row, s.fingers, lifted=up)
        if n_steps == 0:
            continue
        on = np.nonzero(np.all(np.isfinite(cpt_s[j]), axis=1))[0]
        mj = s.edge_modes[int(edge_s[j])]
        log_contacts(
            rr,
            rec,
            "world/sim/contacts",
            cpt_s[j, on].reshape(-1, 3),
            s.scale * force_s[j, on].reshape(-1, 3),
            [rgb(MODE_COLORS[mj[i]]) for i in on],
            [f"{s.fingers[i]} {mj[i]}" for i in on],
            [f"{s.fingers[i]} {np.linalg.norm(force_s[j, i]):.2f} N" for i in on],
        )


def _log_drop(rr, rec, trace) -> None:
    """``world/sim/dropped``: a marker at the last state of a dropped replay."""
    rec.set_time("time", duration=float(np.asarray(trace.time, dtype=np.float64)[-1]))
    rec.log(
        "world/sim/dropped",
        rr.Points3D(
            np.asarray(trace.object_pos, dtype=np.float64)[-1:],
            radii=0.01,
            colors=rgb(DROP_COLOR),
            labels=[f"dropped at t = {trace.dropped_at:.3f} s"],
            show_labels=True,
        ),
    )


def _log_replay_series(rr, rec, s: _ReplayScene) -> None:
    """``plots/*``: the errors at the plan samples reached, the normal forces (simulated at
    every step, planned at every sample) and the slip at every step."""
    from ..sim import series as replay_series

    plan, tr, F = s.plan, s.trace, len(s.fingers)
    t = np.asarray(plan.samples.t, dtype=np.float64)
    ser = s.report.get("series") or replay_series(plan, tr)
    col = lambda key: np.asarray(ser[key], dtype=np.float64)  # noqa: E731 (None -> NaN)

    def send(path, when, vals, name, color):  # the finite values only
        ok = np.isfinite(vals)
        indexes = [rr.TimeColumn("time", duration=when[ok])]
        log_series(rr, rec, path, indexes, vals[ok], name, color)

    pos_err = np.where(s.alive, col("pos_err") * 1e3, np.nan)
    rot_err = np.where(s.alive, col("rot_err_deg"), np.nan)
    send("plots/position_error", t, pos_err, "position error", rgb(PATH_COLOR))
    send("plots/orientation_error", t, rot_err, "orientation error", rgb(PATH_COLOR))
    n_steps = np.asarray(tr.force).shape[0]
    fn_plan = normal_tangential(plan.samples.contact_force, plan.samples.contact_normal)[0]
    fn_sim = np.asarray(tr.normal_force, dtype=np.float64).reshape(n_steps, F)
    slip = np.asarray(tr.slip, dtype=np.float64).reshape(n_steps, F) * 1e3
    t_steps = np.asarray(tr.time, dtype=np.float64)[:n_steps]
    for i, fname in enumerate(s.fingers):
        fc = finger_color(i)
        send(f"plots/normal_force/{fname}/sim", t_steps, fn_sim[:, i], f"{fname} sim", rgb(fc))
        send(f"plots/normal_force/{fname}/plan", t, fn_plan[:, i], f"{fname} plan", _lighter(fc))
        send(f"plots/slip/{fname}", t_steps, slip[:, i], fname, rgb(fc))
