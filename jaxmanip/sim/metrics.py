"""The figures of a replay against its plan: errors, the report of :func:`evaluate`, the
series for figures, and their one-line and per-edge texts (host only).

:func:`evaluate` runs in named steps: the relative normal-force errors (:func:`_force_errors`),
the figures of each edge (:func:`_edge_figures`, its slips by :func:`_edge_slips`), the figures
at the goal and over the whole plan (:func:`_plan_figures`), and the tolerances exceeded
(:func:`_failures`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .model import SimModel, _geometry64, require_mujoco
from .tracking import Trace


def plan_slip(sim: SimModel, plan: dict) -> np.ndarray:
    """(K, F) the plan's own tangential slip speed of the object relative to each finger at its
    contact point [m/s], from MuJoCo's kinematics of the planned states (object velocity by
    the plan check's differences within each edge): the sliding the plan asks for."""
    mujoco = require_mujoco()
    from ..check import angular_velocity, sample_derivative

    m = sim.m
    d = mujoco.MjData(m)
    t, edge = plan["t"], plan["edge"]
    x, R = plan["object_pos"], plan["object_rot"]
    v, w = sample_derivative(x, t, edge), angular_velocity(R, t, edge)
    K, F = plan["contact_point"].shape[:2]
    out = np.zeros((K, F))
    jac_o, jac_f = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    quat = np.zeros(4)
    oq, od = sim.object_qpos, sim.object_dof
    for k in range(K):
        d.qpos[sim.hand_qpos] = plan["q"][k]
        mujoco.mju_mat2Quat(quat, R[k].reshape(-1))
        d.qpos[oq : oq + 3], d.qpos[oq + 3 : oq + 7] = x[k], quat
        d.qvel[:] = 0.0
        d.qvel[sim.hand_dof] = plan["qd"][k]
        d.qvel[od : od + 3], d.qvel[od + 3 : od + 6] = v[k], R[k].T @ w[k]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for i in range(F):
            p = plan["contact_point"][k, i]
            n = plan["contact_normal"][k, i]
            mujoco.mj_jac(m, d, jac_o, None, p, sim.object_body)
            mujoco.mj_jac(m, d, jac_f, None, p, int(sim.finger_body[i]))
            vr = (jac_o - jac_f) @ d.qvel
            out[k, i] = np.linalg.norm(vr - (vr @ n) * n)
    return out


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(K,) angle of Ra^T Rb [deg] (geometry.rotation_angle: accurate near 0 and pi)."""
    return np.degrees(_geometry64("rotation_angle", Ra, Rb))


def errors(plan: dict, trace: Trace) -> dict:
    """Per plan sample (K,): object position error [m] and orientation error [deg] of the
    simulated object against the plan (NaN after a drop), and per (K, F) the simulated and planned
    normal forces [N]."""
    k = trace.sample
    n_states = trace.object_pos.shape[0]
    alive = plan["t"] <= trace.time[-1] + 1e-12
    ks = np.minimum(k, n_states - 1)
    pos = np.linalg.norm(trace.object_pos[ks] - plan["object_pos"], axis=1)
    rot = _angle_deg(trace.object_rot[ks], plan["object_rot"])
    pos[~alive], rot[~alive] = np.nan, np.nan
    kf = np.clip(k, 0, max(trace.normal_force.shape[0] - 1, 0))
    fn_plan = np.einsum("kfa,kfa->kf", plan["contact_force"], plan["contact_normal"])
    fn_sim = trace.normal_force[kf] if trace.normal_force.shape[0] else np.zeros_like(fn_plan)
    return {"pos": pos, "rot": rot, "fn_sim": fn_sim, "fn_plan": fn_plan, "alive": alive}


def _finite_max(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else float("nan")


def _worst_median(rel: np.ndarray) -> float:
    """The largest per-finger median of (K, F) relative errors (NaN ignored)."""
    med = [np.median(c[np.isfinite(c)]) for c in rel.T if np.isfinite(c).any()]
    return float(max(med)) if med else float("nan")


def evaluate(plan: dict, trace: Trace, sim: SimModel, settings, plan_slip_speed=None) -> dict:
    """The replay's figures, per edge and at the goal (JSON-ready), and whether they are within
    the ``[replay]`` tolerances (``within``, with the ``failures`` named).

    Normal-force error: ``|f_sim - f_plan| / max(f_plan, f_floor)`` per (sample, finger),
    ``f_floor`` a tenth of the plan's median normal force (so that samples near zero force do
    not dominate a relative figure); ``force_err_median``
    is the worst finger's median, ``force_err_p90`` the 90th percentile over all. Slip: the
    simulated slip distance of each contact (integral of its tangential slip speed), while it is
    planned rolling, and while it is planned sliding beside the plan's own.
    """
    s = settings
    err = errors(plan, trace)
    dt = float(sim.m.opt.timestep)
    mode = np.asarray(plan["mode"], bool)
    ps = plan_slip(sim, plan) if plan_slip_speed is None else plan_slip_speed
    rel = _force_errors(err)
    ratio = np.abs(trace.torque) / sim.effort[None, :]
    edges = [
        _edge_figures(plan, trace, err, rel, ratio, ps, mode, dt, e) for e in range(mode.shape[0])
    ]
    out = _plan_figures(plan, trace, err, rel, ratio, edges)
    failures = _failures(out, trace, s)
    out["within"] = not failures
    out["failures"] = failures
    out["within_robust"] = (
        not out["dropped"]
        and out["pos_err_final"] <= s.robust_pos_tol
        and out["rot_err_final_deg"] <= s.robust_rot_tol_deg
    )
    return out


def _force_errors(err: dict) -> np.ndarray:
    """(K, F) relative normal-force error ``|f_sim - f_plan| / max(f_plan, f_floor)`` of
    :func:`errors`' ``err``, ``f_floor`` a tenth of the plan's median; NaN after a drop."""
    floor = 0.1 * float(np.median(err["fn_plan"]))
    rel = np.abs(err["fn_sim"] - err["fn_plan"]) / np.maximum(err["fn_plan"], floor)
    rel[~err["alive"]] = np.nan
    return rel


def _edge_slips(trace: Trace, steps, ks, t_e, ps, mode_e, dt: float) -> tuple[list, list, list]:
    """``(slip_rolling, slip_sliding, slip_sliding_plan)`` of one edge, (F,) lists with None
    where the contact is not in that mode on this edge: the simulated slip distance [m] over the
    edge's steps (``steps`` (N,) bool) and the plan's own over its samples ``ks`` at ``t_e``
    (``ps`` (K, F) the plan's slip speed); ``mode_e`` (F,) True where planned sliding."""
    slip_roll: list[float | None] = []
    slip_sim: list[float | None] = []
    slip_plan: list[float | None] = []
    for i in range(mode_e.shape[0]):
        dist = float(np.sum(trace.slip[steps, i]) * dt)
        planned = float(np.trapezoid(ps[ks, i], t_e)) if ks.size > 1 else 0.0
        if mode_e[i]:
            slip_roll.append(None)
            slip_sim.append(dist)
            slip_plan.append(planned)
        else:
            slip_roll.append(dist)
            slip_sim.append(None)
            slip_plan.append(None)
    return slip_roll, slip_sim, slip_plan


def _edge_figures(plan, trace: Trace, err, rel, ratio, ps, mode, dt: float, e: int) -> dict:
    """The figures of edge ``e`` (JSON-ready): its mode, position and orientation errors (worst
    and at its end), median force error, slips, fraction of steps each contact was lost, worst
    torque / effort. ``rel`` (K, F) from :func:`_force_errors`, ``ratio`` (N, J) torque over
    effort, ``ps`` (K, F) the plan's slip speed, ``mode`` (E, F) True where sliding."""
    F = mode.shape[1]
    ks = np.nonzero(plan["edge"] == e)[0]
    steps = trace.edge == e
    slip_roll, slip_sim, slip_plan = _edge_slips(trace, steps, ks, plan["t"][ks], ps, mode[e], dt)
    lost = (~trace.touching[steps]).mean(axis=0) if steps.any() else np.zeros(F)
    return {
        "edge": e,
        "mode": "".join("S" if x else "R" for x in mode[e]),
        "pos_err_max": _finite_max(err["pos"][ks]),
        "pos_err_final": float(err["pos"][ks[-1]]),
        "rot_err_max_deg": _finite_max(err["rot"][ks]),
        "rot_err_final_deg": float(err["rot"][ks[-1]]),
        "force_err_median": float(np.nanmedian(rel[ks]))
        if np.isfinite(rel[ks]).any()
        else float("nan"),
        "slip_rolling": slip_roll,
        "slip_sliding": slip_sim,
        "slip_sliding_plan": slip_plan,
        "contact_lost": [float(x) for x in lost],
        "torque_ratio_max": _finite_max(ratio[steps]) if steps.any() else float("nan"),
    }


def _plan_figures(plan, trace: Trace, err, rel, ratio, edges: list[dict]) -> dict[str, Any]:
    """The figures at the goal and over the whole plan (JSON-ready), with the per-edge
    ``edges`` of :func:`_edge_figures`."""
    finite = rel[np.isfinite(rel)]
    return {
        "pos_err_final": float(err["pos"][-1]),
        "rot_err_final_deg": float(err["rot"][-1]),
        "pos_err_max": _finite_max(err["pos"]),
        "rot_err_max_deg": _finite_max(err["rot"]),
        "force_err_median": _worst_median(rel),
        "force_err_p90": float(np.percentile(finite, 90)) if finite.size else float("nan"),
        "slip_rolling_max": max(
            [x for ed in edges for x in ed["slip_rolling"] if x is not None] or [0.0]
        ),
        "contact_lost": [float(x) for x in (~trace.touching).mean(axis=0)],
        "dropped": trace.dropped_at is not None,
        "dropped_at": trace.dropped_at,
        "torque_ratio_max": _finite_max(ratio),
        "saturated_steps": float(np.mean(np.any(ratio > 1.0, axis=1))) if ratio.size else 0.0,
        "plan_duration_s": float(plan["t"][-1]),
        "wall_s": trace.wall_s,
        "edges": edges,
    }


def _failures(out: dict, trace: Trace, s) -> list[str]:
    """The ``[replay]`` tolerances ``s`` that the figures ``out`` exceed, one line each: a drop
    (else the final position), the final orientation, the normal forces, the torques."""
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
    if not out["force_err_median"] <= s.force_tol:
        failures.append(
            f"normal-force error {100 * out['force_err_median']:.1f} % median > {100 * s.force_tol:g} %"
        )
    if not out["torque_ratio_max"] <= s.effort_tol:
        failures.append(f"torque {out['torque_ratio_max']:.2f} x effort > {s.effort_tol:g}")
    return failures


def series(plan: dict, trace: Trace) -> dict:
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

    alive = err["alive"][:, None]
    return {
        "t": plan["t"].tolist(),
        "edge": plan["edge"].tolist(),
        "pos_err": lst(err["pos"]),
        "rot_err_deg": lst(err["rot"]),
        "fn_sim": lst(np.where(alive, err["fn_sim"], np.nan)),
        "fn_plan": lst(err["fn_plan"]),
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
    "dropped",
    "torque_ratio_max",
    "wall_s",
)


def summary(rep: dict) -> dict:
    """The headline figures of a replay report (what a sweep record and a robustness run
    keep): verdict, failures, goal and worst errors, force agreement, drop, torque, wall time."""
    return {k: rep[k] for k in _SUMMARY_KEYS}


def format_report(rep: dict) -> str:
    """The one-line summary of a replay."""
    verdict = (
        "within tolerance"
        if rep["within"]
        else "OUTSIDE tolerance (" + "; ".join(rep["failures"]) + ")"
    )
    lost = 100 * max(rep["contact_lost"]) if rep["contact_lost"] else 0.0
    return (
        f"replay: {verdict} | goal {rep['pos_err_final'] * 1e3:.3f} mm / {rep['rot_err_final_deg']:.3f} deg "
        f"(max {rep['pos_err_max'] * 1e3:.3f} mm / {rep['rot_err_max_deg']:.3f} deg), normal forces "
        f"{100 * rep['force_err_median']:.2f} % median ({100 * rep['force_err_p90']:.2f} % p90), "
        f"slip while rolling <= {rep['slip_rolling_max'] * 1e3:.3f} mm, contact lost <= {lost:.1f} % "
        f"of steps, torque <= {rep['torque_ratio_max']:.2f} x effort, "
        f"{rep['wall_s']:.2f} s wall for {rep['plan_duration_s']:.2f} s"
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
        )
    return "\n".join(lines)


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
