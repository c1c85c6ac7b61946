"""The figures of a replay against its plan: errors, the report of :func:`evaluate`, the
series for figures, and their one-line and per-edge texts (host only).

:func:`evaluate` runs in named steps: the relative normal-force errors (:func:`force_errors`),
the figures of each edge (:func:`_edge_figures`, its slips by :func:`_edge_slips`, a regrasp
edge's lifted plates by :func:`_edge_lifted`), the figures at the goal and over the whole plan
(:func:`_plan_figures`), and the tolerances exceeded (:func:`_failures`).

A finger lifted on a regrasp edge (mode code 2) is left out of every comparison with the
plan's contacts on that edge (docs/replay.md, "Lifted fingers").
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..io.plan import Plan
from .model import SimModel, _geometry64, require_mujoco
from .tracking import Trace, contact_modes
from .wrench import net_normal_errors

_GAP_CAP = 0.05  # [m] a lifted plate's distance to the object is measured up to this


def plan_slip(sim: SimModel, plan: Plan) -> np.ndarray:
    """(K, F) the plan's own tangential slip speed of the object relative to each finger at its
    contact point [m/s], from MuJoCo's kinematics of the planned states (object velocity by
    the plan check's differences within each edge): the sliding the plan asks for; 0 for a
    finger lifted on the sample's edge (no contact)."""
    mujoco = require_mujoco()
    from ..check import angular_velocity, sample_derivative

    m = sim.m
    d = mujoco.MjData(m)
    s = plan.samples
    t, edge = s.t, s.edge
    x, R = s.object_pos, s.object_rot
    v, w = sample_derivative(x, t, edge), angular_velocity(R, t, edge)
    K, F = s.contact_point.shape[:2]
    lifted = lifted_samples(plan)
    out = np.zeros((K, F))
    jac_o, jac_f = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    quat = np.zeros(4)
    oq, od = sim.object_qpos, sim.object_dof
    for k in range(K):
        d.qpos[sim.hand_qpos] = s.q[k]
        mujoco.mju_mat2Quat(quat, R[k].reshape(-1))
        d.qpos[oq : oq + 3], d.qpos[oq + 3 : oq + 7] = x[k], quat
        d.qvel[:] = 0.0
        d.qvel[sim.hand_dof] = s.qd[k]
        d.qvel[od : od + 3], d.qvel[od + 3 : od + 6] = v[k], R[k].T @ w[k]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for i in range(F):
            if lifted[k, i]:
                continue
            p = s.contact_point[k, i]
            n = s.contact_normal[k, i]
            mujoco.mj_jac(m, d, jac_o, None, p, sim.object_body)
            mujoco.mj_jac(m, d, jac_f, None, p, int(sim.finger_body[i]))
            vr = (jac_o - jac_f) @ d.qvel
            out[k, i] = np.linalg.norm(vr - (vr @ n) * n)
    return out


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(K,) angle of Ra^T Rb [deg] (geometry.rotation_angle: accurate near 0 and pi)."""
    return np.degrees(_geometry64("rotation_angle", Ra, Rb))


def lifted_samples(plan: Plan) -> np.ndarray:
    """(K, F) bool: the finger is lifted on the sample's edge (a regrasp edge, every sample of
    it, its ends included: the planned force is 0 there)."""
    return contact_modes(plan)[1][np.asarray(plan.samples.edge)]


@dataclasses.dataclass(frozen=True)
class SampleErrors:
    """The replay against its plan at the plan's K samples (F fingers): ``pos`` (K,) the object's
    position error [m] and ``rot`` (K,) its orientation error [deg] (NaN after a drop);
    ``fn_sim``, ``fn_plan`` (K, F) the simulated and planned normal forces [N] (planned: 0 for a
    lifted finger); ``alive`` (K,) bool, the samples the replay reached; ``lifted`` (K, F) bool
    (:func:`lifted_samples`)."""

    pos: np.ndarray
    rot: np.ndarray
    fn_sim: np.ndarray
    fn_plan: np.ndarray
    alive: np.ndarray
    lifted: np.ndarray


def errors(plan: Plan, trace: Trace) -> SampleErrors:
    """The :class:`SampleErrors` of ``trace`` against ``plan``: the simulated state at each plan
    sample (the last state after a drop, those samples NaN), the simulated normal force of the
    step that starts there; a lifted finger's planned normal (NaN between the edge's ends)
    counts as 0."""
    k = trace.sample
    n_states = trace.object_pos.shape[0]
    s = plan.samples
    alive = s.t <= trace.time[-1] + 1e-12
    ks = np.minimum(k, n_states - 1)
    pos = np.linalg.norm(trace.object_pos[ks] - s.object_pos, axis=1)
    rot = _angle_deg(trace.object_rot[ks], s.object_rot)
    pos[~alive], rot[~alive] = np.nan, np.nan
    kf = np.clip(k, 0, max(trace.normal_force.shape[0] - 1, 0))
    lifted = lifted_samples(plan)
    normal = np.where(lifted[..., None], 0.0, s.contact_normal)
    fn_plan = np.einsum("kfa,kfa->kf", s.contact_force, normal)
    fn_sim = trace.normal_force[kf] if trace.normal_force.shape[0] else np.zeros_like(fn_plan)
    return SampleErrors(pos, rot, fn_sim, fn_plan, alive, lifted)


def _finite_max(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else float("nan")


def _worst_median(rel: np.ndarray) -> float:
    """The largest per-finger median of (K, F) relative errors (NaN ignored)."""
    med = [np.median(c[np.isfinite(c)]) for c in rel.T if np.isfinite(c).any()]
    return float(max(med)) if med else float("nan")


def evaluate(plan: Plan, trace: Trace, sim: SimModel, settings, plan_slip_speed=None) -> dict:
    """The replay's figures, per edge and at the goal (JSON-ready), and whether they are within
    the ``[replay]`` tolerances (``within``, with the ``failures`` named).

    Normal-force error: ``|f_sim - f_plan| / max(f_plan, f_floor)`` per (sample, finger),
    ``f_floor`` a tenth of the plan's median normal force (so that samples near zero force do
    not dominate a relative figure); ``force_err_median``
    is the worst finger's median, ``force_err_p90`` the 90th percentile over all. Slip: the
    simulated slip distance of each contact (integral of its tangential slip speed), while it is
    planned rolling, and while it is planned sliding beside the plan's own.

    Regrasp edges (a lifted finger, whose plate has no contact there): the lifted finger is
    left out of the force errors, the slips and ``contact_lost`` on that edge; per edge
    ``lifted_gap_max`` and ``lifted_penetration`` (how far its plate got from the object, and
    how deep into it it would have gone [m], MuJoCo's distance at the recorded states) and
    ``touchdown_s`` (from the next edge's start to the first step with a positive simulated
    normal force of that plate; None when there was none, or when the next edge lifts it
    again); over the plan ``regrasps`` (the regrasp edges), ``touchdowns`` (the touchdowns the
    plan has, a lifted finger in contact on the next edge, that made contact again),
    ``touchdowns_missed`` (``[edge, finger]`` of those that did not: each a failure) and
    ``lifted_penetration_max``.
    """
    s = settings
    err = errors(plan, trace)
    dt = float(sim.m.opt.timestep)
    sliding, lifted = contact_modes(plan)  # (E, F) each
    ps = plan_slip(sim, plan) if plan_slip_speed is None else plan_slip_speed
    rel = force_errors(err)
    ratio = np.abs(trace.torque) / sim.effort[None, :]
    gap = _lifted_gaps(sim, trace, lifted)
    edges = [
        _edge_figures(plan, trace, err, rel, ratio, ps, sliding, lifted, gap, dt, e)
        for e in range(sliding.shape[0])
    ]
    out = _plan_figures(plan, trace, err, rel, ratio, edges, lifted)
    out["wrench_err_median"] = _worst_median(wrench_errors(plan, trace, err))
    failures = _failures(out, trace, s)
    out["within"] = not failures
    out["failures"] = failures
    out["within_robust"] = (
        not out["dropped"]
        and out["pos_err_final"] <= s.robust_pos_tol
        and out["rot_err_final_deg"] <= s.robust_rot_tol_deg
    )
    return out


def wrench_errors(plan: Plan, trace: Trace, err: SampleErrors) -> np.ndarray:
    """(K, F) relative normal-force error of the net part of the force difference only
    (:func:`jaxmanip.sim.wrench.net_normal_errors`: the internal force taken out), over the
    same ``max(f_plan, f_floor)`` as :func:`force_errors`; NaN where that is."""
    if not trace.force.shape[0]:
        return np.full(err.fn_plan.shape, np.nan)
    k = np.clip(trace.sample, 0, trace.force.shape[0] - 1)
    net = net_normal_errors(plan, trace.force[k], ~err.lifted & err.alive[:, None])
    return np.abs(net) / np.maximum(err.fn_plan, _force_floor(err))


def _force_floor(err: SampleErrors) -> float:
    """``f_floor`` of the relative force errors: a tenth of the plan's median normal force over
    its contacts (0 without any)."""
    fn = err.fn_plan[~err.lifted]
    return 0.1 * float(np.median(fn)) if fn.size else 0.0


def force_errors(err: SampleErrors) -> np.ndarray:
    """(K, F) relative normal-force error ``|f_sim - f_plan| / max(f_plan, f_floor)`` of
    :func:`errors`' ``err``, ``f_floor`` a tenth of the plan's median over its contacts; NaN
    after a drop and where the finger is lifted (no planned contact)."""
    contact = ~err.lifted
    rel = np.abs(err.fn_sim - err.fn_plan) / np.maximum(err.fn_plan, _force_floor(err))
    rel[~err.alive] = np.nan
    rel[~contact] = np.nan
    return rel


def _lifted_gaps(sim: SimModel, trace: Trace, lifted: np.ndarray) -> np.ndarray:
    """(N, F) the distance [m] between each plate and the object at the state that starts each
    step in which the plan has that finger lifted (``lifted`` (E, F), by the step's edge), NaN
    at the other steps: MuJoCo's ``mj_geomDistance`` of the recorded state (the lifted plate's
    contact is off, so a negative distance is how far it would have gone into the object),
    capped at :data:`_GAP_CAP`."""
    N, F = trace.touching.shape
    out = np.full((N, F), np.nan)
    if N == 0 or not lifted.any():
        return out
    mujoco = require_mujoco()
    m = sim.m
    d = mujoco.MjData(m)
    steps = lifted[np.asarray(trace.edge)]  # (N, F)
    quat = np.zeros(4)
    fromto = np.zeros(6)
    oq = sim.object_qpos
    for n in np.nonzero(steps.any(axis=1))[0]:
        d.qpos[sim.hand_qpos] = trace.q[n]
        mujoco.mju_mat2Quat(quat, trace.object_rot[n].reshape(-1))
        d.qpos[oq : oq + 3], d.qpos[oq + 3 : oq + 7] = trace.object_pos[n], quat
        mujoco.mj_kinematics(m, d)
        for i in np.nonzero(steps[n])[0]:
            g = int(sim.plate_geom[i])
            out[n, i] = mujoco.mj_geomDistance(m, d, g, sim.object_geom, _GAP_CAP, fromto)
    return out


def _edge_slips(
    trace: Trace, steps, ks, t_e, ps, mode_e, lifted_e, dt: float
) -> tuple[list, list, list]:
    """``(slip_rolling, slip_sliding, slip_sliding_plan)`` of one edge, (F,) lists with None
    where the contact is not in that mode on this edge: the simulated slip distance [m] over the
    edge's steps (``steps`` (N,) bool) and the plan's own over its samples ``ks`` at ``t_e``
    (``ps`` (K, F) the plan's slip speed); ``mode_e`` (F,) True where planned sliding,
    ``lifted_e`` (F,) True where lifted (None in all three)."""
    slip_roll: list[float | None] = []
    slip_sim: list[float | None] = []
    slip_plan: list[float | None] = []
    for i in range(mode_e.shape[0]):
        dist = float(np.sum(trace.slip[steps, i]) * dt)
        planned = float(np.trapezoid(ps[ks, i], t_e)) if ks.size > 1 else 0.0
        if lifted_e[i]:
            slip_roll.append(None)
            slip_sim.append(None)
            slip_plan.append(None)
        elif mode_e[i]:
            slip_roll.append(None)
            slip_sim.append(dist)
            slip_plan.append(planned)
        else:
            slip_roll.append(dist)
            slip_sim.append(None)
            slip_plan.append(None)
    return slip_roll, slip_sim, slip_plan


def _edge_figures(
    plan: Plan, trace: Trace, err, rel, ratio, ps, sliding, lifted, gap, dt: float, e: int
) -> dict:
    """The figures of edge ``e`` (JSON-ready): its mode, position and orientation errors (worst
    and at its end), median force error, slips, fraction of steps each contact was lost (0 for
    a lifted finger: it has no contact to lose), worst torque / effort, and a regrasp edge's
    lifted plates (:func:`_edge_lifted`). ``rel`` (K, F) from :func:`force_errors`, ``ratio``
    (N, J) torque over effort, ``ps`` (K, F) the plan's slip speed, ``sliding`` and ``lifted``
    (E, F) the plan's modes, ``gap`` (N, F) from :func:`_lifted_gaps`."""
    from ..kernels.contact import mode_name

    F = sliding.shape[1]
    ks = np.arange(*plan.edges.bounds[e])  # the edge's samples
    steps = trace.edge == e
    slip_roll, slip_sim, slip_plan = _edge_slips(
        trace, steps, ks, plan.samples.t[ks], ps, sliding[e], lifted[e], dt
    )
    lost = (~trace.touching[steps]).mean(axis=0) if steps.any() else np.zeros(F)
    lost = np.where(lifted[e], 0.0, lost)
    return {
        "edge": e,
        "mode": mode_name(plan.edges.mode[e]),
        "pos_err_max": _finite_max(err.pos[ks]),
        "pos_err_final": float(err.pos[ks[-1]]),
        "rot_err_max_deg": _finite_max(err.rot[ks]),
        "rot_err_final_deg": float(err.rot[ks[-1]]),
        "force_err_median": float(np.nanmedian(rel[ks]))
        if np.isfinite(rel[ks]).any()
        else float("nan"),
        "slip_rolling": slip_roll,
        "slip_sliding": slip_sim,
        "slip_sliding_plan": slip_plan,
        "contact_lost": [float(x) for x in lost],
        "torque_ratio_max": _finite_max(ratio[steps]) if steps.any() else float("nan"),
        **_edge_lifted(trace, steps, lifted, gap, e),
    }


def _edge_lifted(trace: Trace, steps, lifted, gap, e: int) -> dict:
    """A regrasp edge's figures of its lifted plates, (F,) lists with None for the fingers not
    lifted on edge ``e`` (``lifted`` (E, F); ``steps`` (N,) the edge's steps; ``gap`` (N, F) from
    :func:`_lifted_gaps`): ``lifted_gap_max`` the plate's greatest distance from the object
    and ``lifted_penetration`` the depth it would have gone into it (``max(0, -least
    distance)``) [m] (at the edge's ends the plate touches, so this is at least the contact's
    own compression, micrometres), ``touchdown_s`` the time from the next edge's start to the
    first step at which the plate's simulated normal force is positive (None: none in that
    edge, no next edge simulated, or the next edge lifts the finger again: no touchdown
    planned); all None on an edge without a lifted finger or without simulated steps."""
    F = lifted.shape[1]
    out: dict[str, list[float | None]] = {
        k: [None] * F for k in ("lifted_gap_max", "lifted_penetration", "touchdown_s")
    }
    if not steps.any():
        return out
    nxt = np.nonzero(trace.edge == e + 1)[0]
    for i in np.nonzero(lifted[e])[0]:
        g = gap[steps, i]  # finite: measured at every step of the edge
        out["lifted_gap_max"][i] = float(np.max(g))
        out["lifted_penetration"][i] = max(0.0, -float(np.min(g)))
        if e + 1 < lifted.shape[0] and lifted[e + 1, i]:
            continue  # lifted again: no touchdown between the two edges
        made = nxt[trace.normal_force[nxt, i] > 0]
        if made.size:
            out["touchdown_s"][i] = float(trace.time[made[0]] - trace.time[nxt[0]])
    return out


def _plan_figures(
    plan: Plan, trace: Trace, err, rel, ratio, edges: list[dict], lifted: np.ndarray
) -> dict[str, Any]:
    """The figures at the goal and over the whole plan (JSON-ready), with the per-edge
    ``edges`` of :func:`_edge_figures`; ``lifted`` (E, F) the plan's lifted fingers: left out
    of ``contact_lost`` where lifted; ``regrasps`` the edges with one; the touchdowns the plan
    has (a finger lifted on an edge and not on the next, in a replay that did not drop) made
    (``touchdowns``, a count) and missed (``touchdowns_missed``, ``[edge, finger]`` each);
    ``lifted_penetration_max`` the deepest a lifted plate would have gone into the object [m]
    (0 without regrasps)."""
    finite = rel[np.isfinite(rel)]
    planned = ~lifted[np.asarray(trace.edge)]  # (N, F): steps with a planned contact
    n_planned = planned.sum(axis=0)
    lost = np.sum(~trace.touching & planned, axis=0) / np.maximum(n_planned, 1)
    regrasp = [ed for ed in edges if lifted[ed["edge"]].any()]
    E = lifted.shape[0]
    planned = [(e, int(i)) for e in range(E - 1) for i in np.nonzero(lifted[e] & ~lifted[e + 1])[0]]
    made = [(e, i) for e, i in planned if edges[e]["touchdown_s"][i] is not None]
    missed = [] if trace.dropped_at is not None else sorted(set(planned) - set(made))
    depth = [x for ed in regrasp for x in ed["lifted_penetration"] if x is not None]
    return {
        "pos_err_final": float(err.pos[-1]),
        "rot_err_final_deg": float(err.rot[-1]),
        "pos_err_max": _finite_max(err.pos),
        "rot_err_max_deg": _finite_max(err.rot),
        "force_err_median": _worst_median(rel),
        "force_err_p90": float(np.percentile(finite, 90)) if finite.size else float("nan"),
        "slip_rolling_max": max(
            [x for ed in edges for x in ed["slip_rolling"] if x is not None] or [0.0]
        ),
        "contact_lost": [float(x) for x in lost],
        "regrasps": len(regrasp),
        "touchdowns": len(made),
        "touchdowns_missed": [[e, i] for e, i in missed],
        "lifted_penetration_max": _finite_max(depth) if depth else 0.0,
        "dropped": trace.dropped_at is not None,
        "dropped_at": trace.dropped_at,
        "torque_ratio_max": _finite_max(ratio),
        "saturated_steps": float(np.mean(np.any(ratio > 1.0, axis=1))) if ratio.size else 0.0,
        "plan_duration_s": float(plan.samples.t[-1]),
        "wall_s": trace.wall_s,
        "edges": edges,
    }


def _failures(out: dict, trace: Trace, s) -> list[str]:
    """The ``[replay]`` tolerances ``s`` that the figures ``out`` exceed, one line each: a drop
    (else the final position), the final orientation, the normal forces of the net wrench (the
    internal force is reported, not judged: docs/replay.md, "Internal forces"), a rolling
    contact's slip beyond the position tolerance, a planned contact lost in more than
    ``contact_lost_tol`` of its steps, the torques, a missed touchdown, a lifted plate deeper
    in the object than the position tolerance."""
    failures = []
    if out["dropped"]:
        failures.append(f"dropped at t = {trace.dropped_at:.3f} s")
    elif not out["pos_err_final"] <= s.pos_tol:
        failures.append(
            f"final position error {out['pos_err_final'] * 1e3:.2f} mm > {s.pos_tol * 1e3:g} mm"
        )
    if not out["dropped"] and not out["rot_err_final_deg"] <= s.rot_tol_deg:
        failures.append(
            f"final orientation error {out['rot_err_final_deg']:.2f} deg > {s.rot_tol_deg:g} deg"
        )
    if not out["wrench_err_median"] <= s.force_tol:
        failures.append(
            f"normal-force error of the net wrench {100 * out['wrench_err_median']:.1f} % "
            f"median > {100 * s.force_tol:g} %"
        )
    if not out["slip_rolling_max"] <= s.pos_tol:
        failures.append(
            f"a rolling contact slipped {out['slip_rolling_max'] * 1e3:.2f} mm > "
            f"{s.pos_tol * 1e3:g} mm"
        )
    lost = max(out["contact_lost"], default=0.0)
    if not out["dropped"] and not lost <= s.contact_lost_tol:
        failures.append(
            f"a planned contact was lost in {100 * lost:.0f} % of its steps > "
            f"{100 * s.contact_lost_tol:g} %"
        )
    if not out["torque_ratio_max"] <= s.effort_tol:
        failures.append(f"torque {out['torque_ratio_max']:.2f} x effort > {s.effort_tol:g}")
    for e, i in out["touchdowns_missed"]:
        failures.append(f"finger {i + 1} made no contact again after regrasp edge {e}")
    # a lifted plate has no contact in the simulation, so going into the object costs nothing
    # there: held to the position tolerance instead
    if not out.get("lifted_penetration_max", 0.0) <= s.pos_tol:
        failures.append(
            f"a lifted plate went {out['lifted_penetration_max'] * 1e3:.2f} mm into the object "
            f"> {s.pos_tol * 1e3:g} mm"
        )
    return failures


def series(plan: Plan, trace: Trace) -> dict:
    """The replay at the plan's K samples, JSON-ready (for figures): ``t`` (K,), object
    position error [m] and orientation error [deg] (K,), simulated and planned normal forces
    (K, F) [N], simulated slip speed (K, F) [m/s], touching (K, F); NaN after a drop."""
    err = errors(plan, trace)
    kf = np.clip(trace.sample, 0, max(trace.slip.shape[0] - 1, 0))

    def lst(a):  # NaN -> None (JSON null)
        a = np.asarray(a, float)
        out = a.astype(object)
        out[~np.isfinite(a)] = None
        return out.tolist()

    alive = err.alive[:, None]
    return {
        "t": plan.samples.t.tolist(),
        "edge": plan.samples.edge.tolist(),
        "pos_err": lst(err.pos),
        "rot_err_deg": lst(err.rot),
        "fn_sim": lst(np.where(alive, err.fn_sim, np.nan)),
        "fn_plan": lst(err.fn_plan),
        "slip": lst(np.where(alive, trace.slip[kf], np.nan)),
        "touching": np.where(alive, trace.touching[kf], False).tolist(),
    }


_SUMMARY_KEYS = (
    "within",
    "failures",
    "pos_err_final",
    "rot_err_final_deg",
    "pos_err_max",
    "rot_err_max_deg",
    "force_err_median",
    "wrench_err_median",
    "dropped",
    "torque_ratio_max",
    "wall_s",
)


def summary(rep: dict) -> dict:
    """The headline figures of a replay report (what a sweep record and a robustness run
    keep): verdict, failures, goal and worst errors, force agreement, drop, torque, wall time
    (a failed touchdown after a regrasp is among the failures)."""
    return {k: rep[k] for k in _SUMMARY_KEYS}


def format_report(rep: dict) -> str:
    """The one-line summary of a replay."""
    verdict = (
        "within tolerance"
        if rep["within"]
        else "OUTSIDE tolerance (" + "; ".join(rep["failures"]) + ")"
    )
    lost = 100 * max(rep["contact_lost"]) if rep["contact_lost"] else 0.0
    mode = " with object feedback" if rep.get("feedback") == "object" else ""
    return (
        f"replay{mode}: {verdict} | goal {rep['pos_err_final'] * 1e3:.3f} mm / {rep['rot_err_final_deg']:.3f} deg "
        f"(max {rep['pos_err_max'] * 1e3:.3f} mm / {rep['rot_err_max_deg']:.3f} deg), normal forces "
        f"{100 * rep['wrench_err_median']:.2f} % median of the net wrench's, "
        f"{100 * rep['force_err_median']:.2f} % with the internal force "
        f"({100 * rep['force_err_p90']:.2f} % p90), "
        f"slip while rolling <= {rep['slip_rolling_max'] * 1e3:.3f} mm, contact lost <= {lost:.1f} % "
        f"of steps, torque <= {rep['torque_ratio_max']:.2f} x effort, "
        f"{rep['wall_s']:.2f} s wall for {rep['plan_duration_s']:.2f} s" + _regrasp_text(rep)
    )


def _regrasp_text(rep: dict) -> str:
    """The regrasps' part of :func:`format_report` (empty for a plan without any)."""
    n = rep.get("regrasps") or 0
    if not n:
        return ""
    made = rep["touchdowns"]
    return (
        f", {n} regrasp edge{'s' * (n != 1)}: {made}/{made + len(rep['touchdowns_missed'])} "
        "touchdowns made, "
        f"lifted plates <= {rep['lifted_penetration_max'] * 1e3:.3f} mm into the object"
    )


def format_edges(rep: dict) -> str:
    """A per-edge table of a replay's figures."""
    lines = [
        "edge mode  pos max/final [mm]  rot max/final [deg]  force med  slip roll [mm]  slide sim/plan [mm]  lost [%]  torque/effort"
    ]
    for ed in rep["edges"]:
        roll = max([x for x in ed["slip_rolling"] if x is not None] or [0.0])
        slide = (
            ", ".join(
                f"{a * 1e3:.1f}/{b * 1e3:.1f}"
                for a, b in zip(ed["slip_sliding"], ed["slip_sliding_plan"], strict=True)
                if a is not None
            )
            or "-"
        )
        lines.append(
            f"{ed['edge']:>4} {ed['mode']:<4}  {ed['pos_err_max'] * 1e3:8.3f}/{ed['pos_err_final'] * 1e3:<8.3f}  "
            f"{ed['rot_err_max_deg']:8.3f}/{ed['rot_err_final_deg']:<8.3f}  {100 * ed['force_err_median']:7.2f} %  "
            f"{roll * 1e3:12.3f}  {slide:>19}  {100 * max(ed['contact_lost']):7.1f}  {ed['torque_ratio_max']:12.2f}"
            + _lifted_text(ed)
        )
    return "\n".join(lines)


def _lifted_text(ed: dict) -> str:
    """A regrasp edge's lifted plates for its row of :func:`format_edges` (empty otherwise)."""
    parts = []
    for i, gap in enumerate(ed.get("lifted_gap_max") or []):
        if gap is None:
            continue
        td = ed["touchdown_s"][i]
        parts.append(
            f"f{i + 1} lifted: up to {gap * 1e3:.1f} mm off, "
            f"{ed['lifted_penetration'][i] * 1e3:.3f} mm in"
            + ("" if td is None else f", touchdown after {td * 1e3:.1f} ms")
        )
    return ("  " + "; ".join(parts)) if parts else ""


def format_robustness(rob: dict) -> str:
    w = rob["worst"]
    tol = rob["tolerance"]
    worst = (
        f"worst: {'DROPPED, ' if w['dropped'] else ''}{w['pos_err_final'] * 1e3:.2f} mm / "
        f"{w['rot_err_final_deg']:.2f} deg under "
        + ",".join(f"{k}={v:.3g}" for k, v in w["perturbation"].items())
        if w
        else "no runs"
    )
    return (
        f"robustness: {rob['within']}/{rob['n']} replays within {tol['pos'] * 1e3:g} mm / "
        f"{tol['rot_deg']:g} deg ({100 * rob['fraction']:.0f} %); {worst}"
    )
