"""A plan tracked in MuJoCo: the references, the initial state and :func:`simulate` (host only).

:func:`simulate` runs in named steps: the controls of every step (:func:`_controls`), the
contacts of the current state with the explicit friction of sliding plates
(:func:`_contacts`), the step loop with its drop test and the plates' contact settings per edge
(:func:`_step_loop`, :func:`set_plate_contacts`); :class:`_Record` holds the buffers and turns
them into the :class:`Trace`. The controller and the contact model: docs/replay.md,
"Controller", "Sliding contacts", "Lifted fingers"; :func:`contact_modes` reads the plan's
per-edge modes (rolling, sliding, lifted).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..io.plan import Plan
from .feedback import ObjectGains, feedback_torques, object_reference
from .model import SimModel, _geometry64, require_mujoco
from .perturbation import NOMINAL, Perturbation

# --------------------------------------------------------------------------------------------
# Reference trajectory and initial state
# --------------------------------------------------------------------------------------------


def contact_modes(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """``(sliding, lifted)``, (E, F) bool each: where the plan's ``edges.mode`` (E, F) has a
    finger sliding (code 1) and lifted (code 2, a regrasp edge: docs/replay.md, "Lifted
    fingers"); the codes are :mod:`jaxmanip.kernels.contact`'s."""
    from ..kernels.contact import LIFTED, SLIDING

    mode = np.asarray(plan.edges.mode)
    return mode == SLIDING, mode == LIFTED


def reference(plan: Plan, times: np.ndarray):
    """The tracked references at ``times`` (N,): ``q*``, ``qd*`` (N, J) cubic Hermite from the
    plan's q and qd, ``tau`` (N, J) linear, ``edge`` (N,) int. Between two samples of one edge;
    at an edge boundary (its node appears twice) the next edge's samples; after the end, the
    last sample held."""
    s = plan.samples
    t, q, qd, tau = s.t, s.q, s.qd, s.tau
    K = t.shape[0]
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, K - 2)
    h = t[k + 1] - t[k]
    h = np.where(h > 0, h, 1.0)
    u = np.clip((times - t[k]) / h, 0.0, 1.0)[:, None]
    hh = h[:, None]
    h00, h10, h01, h11 = (
        2 * u**3 - 3 * u**2 + 1,
        u**3 - 2 * u**2 + u,
        -2 * u**3 + 3 * u**2,
        u**3 - u**2,
    )
    q_ref = h00 * q[k] + h10 * hh * qd[k] + h01 * q[k + 1] + h11 * hh * qd[k + 1]
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    qd_ref = (d00 * q[k] + d01 * q[k + 1]) / hh + d10 * qd[k] + d11 * qd[k + 1]
    tau_ref = (1 - u) * tau[k] + u * tau[k + 1]
    return q_ref, qd_ref, tau_ref, s.edge[k]


def _seat(sim: SimModel, d, pos: np.ndarray, R: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The object position nearest ``pos`` (least squares) at which every fingertip touches the
    object of orientation ``R``: each gives one linear equation ``z_i . x = z_i . c_i + h_i``,
    ``h_i`` the object's support distance along ``-z_i`` (:func:`~jaxmanip.kernels.shape.
    support_reach`), ``z_i`` into the object: a plate's face normal and ``c_i`` its face centre,
    or for a round tip the plan's first contact normal (``normals`` (F, 3)) and ``c_i`` the
    sphere's point along it (its centre + r z_i)."""
    mujoco = require_mujoco()
    mujoco.mj_kinematics(sim.m, d)
    rows, rhs = [], []
    for i, g in enumerate(sim.plate_geom):
        if sim.m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            z = np.asarray(normals[i], float)
            c = d.geom_xpos[g] + z * sim.m.geom_size[g][0]
        else:
            z = d.geom_xmat[g].reshape(3, 3)[:, 2]
            c = d.geom_xpos[g] + z * sim.m.geom_size[g][2]
        rows.append(z)
        rhs.append(z @ c + _support(sim, R.T @ -z))
    N, b = np.asarray(rows), np.asarray(rhs)
    # minimise |x - pos| subject to N x = b (minimum-norm correction)
    return pos + np.linalg.lstsq(N, b - N @ pos, rcond=None)[0]


def _support(sim: SimModel, n: np.ndarray) -> float:
    """The simulated object's support distance ``max n . p`` along ``n`` (object frame)."""
    import jax
    import jax.numpy as jnp

    from ..kernels.shape import ObjectShape, support_reach

    with jax.enable_x64(True):
        obj = ObjectShape(jnp.asarray(sim.radii, jnp.float64), sim.exponent)
        return float(support_reach(obj, jnp.asarray(n, jnp.float64)))


def initial_state(sim: SimModel, plan: Plan, perturbation: Perturbation, rng) -> tuple:
    """(qpos, qvel) at the plan's first sample; under a radii or pose perturbation the object is
    offset (pose) and re-seated so that every plate touches it (hand unchanged)."""
    mujoco = require_mujoco()
    m = sim.m
    d = mujoco.MjData(m)
    d.qpos[sim.hand_qpos] = plan.samples.q[0]
    pos = np.array(plan.samples.object_pos[0], float)
    R = np.array(plan.samples.object_rot[0], float)
    if perturbation.pose > 0:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = perturbation.pose / float(np.mean(sim.radii))
        R = _geometry64("so3_exp", axis * ang) @ R
        off = rng.normal(size=3)
        pos = pos + perturbation.pose * off / np.linalg.norm(off)
    if perturbation.pose > 0 or perturbation.radii != 1.0:
        pos = _seat(sim, d, pos, R, plan.samples.contact_normal[0])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.reshape(-1))
    d.qpos[sim.object_qpos : sim.object_qpos + 3] = pos
    d.qpos[sim.object_qpos + 3 : sim.object_qpos + 7] = quat
    d.qvel[:] = 0.0
    d.qvel[sim.hand_dof] = plan.samples.qd[0]
    return d.qpos.copy(), d.qvel.copy()


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Trace:
    """What one replay recorded, N+1 states at ``time`` (0, dt, ..., N dt); F fingers, J joints.

    object_pos (N+1, 3), object_rot (N+1, 3, 3), q (N+1, J); per step (N,): normal_force
    (N, F) [N] and force (N, F, 3) of each plate on the object (MuJoCo's, summed over the pair's
    contacts; for a sliding plate with the explicit friction added), contact_point (N, F, 3)
    (the pair's last contact; NaN without contact), touching (N, F) bool, slip (N, F) tangential slip speed of the object relative to
    the finger at the contact [m/s], torque (N, J) the torque the controller asked for (before
    MuJoCo's effort clamp), edge (N,); and sample (K,) the state index of each plan sample
    (clipped to the last state after a drop: mask samples with ``t > time[-1]``). Step n's
    forces act between states n and n + 1, so the final state has none of its own.
    """

    time: np.ndarray
    object_pos: np.ndarray
    object_rot: np.ndarray
    q: np.ndarray
    normal_force: np.ndarray
    force: np.ndarray
    contact_point: np.ndarray
    touching: np.ndarray
    slip: np.ndarray
    torque: np.ndarray
    edge: np.ndarray
    sample: np.ndarray
    dropped_at: float | None
    wall_s: float


@dataclasses.dataclass
class _Record:
    """The buffers of one replay of N steps (F fingers, J joints), filled in place: the fields
    of :class:`Trace` of the same names, with the object's orientation as quaternions ``quat``
    (N+1, 4) (w x y z) until :meth:`trace`."""

    pos: np.ndarray  # (N+1, 3)
    quat: np.ndarray  # (N+1, 4)
    q: np.ndarray  # (N+1, J)
    normal_force: np.ndarray  # (N, F)
    force: np.ndarray  # (N, F, 3)
    contact_point: np.ndarray  # (N, F, 3), NaN without contact
    touching: np.ndarray  # (N, F) bool
    slip: np.ndarray  # (N, F)
    torque: np.ndarray  # (N, J)

    @classmethod
    def empty(cls, N: int, F: int, J: int) -> _Record:
        return cls(
            pos=np.zeros((N + 1, 3)),
            quat=np.zeros((N + 1, 4)),
            q=np.zeros((N + 1, J)),
            normal_force=np.zeros((N, F)),
            force=np.zeros((N, F, 3)),
            contact_point=np.full((N, F, 3), np.nan),
            touching=np.zeros((N, F), bool),
            slip=np.zeros((N, F)),
            torque=np.zeros((N, J)),
        )

    def state(self, k: int, sim: SimModel, d) -> None:
        """Record state ``k``: the object's position and quaternion and the joint angles."""
        oq = sim.object_qpos
        self.pos[k], self.quat[k] = d.qpos[oq : oq + 3], d.qpos[oq + 3 : oq + 7]
        self.q[k] = d.qpos[sim.hand_qpos]

    def trace(self, mujoco, n_done: int, times, edge, sample, dropped_at, wall: float) -> Trace:
        """The :class:`Trace` of the first ``n_done`` steps (and ``n_done + 1`` states)."""
        rot = np.zeros((n_done + 1, 9))
        for k in range(n_done + 1):
            mujoco.mju_quat2Mat(rot[k], self.quat[k])
        return Trace(
            time=times[: n_done + 1],
            object_pos=self.pos[: n_done + 1],
            object_rot=rot.reshape(-1, 3, 3),
            q=self.q[: n_done + 1],
            normal_force=self.normal_force[:n_done],
            force=self.force[:n_done],
            contact_point=self.contact_point[:n_done],
            touching=self.touching[:n_done],
            slip=self.slip[:n_done],
            torque=self.torque[:n_done],
            edge=edge[:n_done],
            sample=sample,
            dropped_at=dropped_at,
            wall_s=wall,
        )


def simulate(
    sim: SimModel, plan: Plan, settings, perturbation: Perturbation = NOMINAL, seed: int = 0
) -> Trace:
    """Run the plan in ``sim`` under ``perturbation`` (deterministic for a seed)."""
    mujoco = require_mujoco()
    m = sim.m
    rng = np.random.default_rng(seed)
    t_end = float(plan.samples.t[-1])
    dt = float(m.opt.timestep)
    N = int(math.ceil(t_end / dt - 1e-9))
    times = np.arange(N + 1) * dt
    ctrl, edge = _controls(sim, plan, times, perturbation, rng)
    x_plan = _interp_positions(plan, times)

    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = initial_state(sim, plan, perturbation, rng)
    mujoco.mj_forward(m, d)

    rec = _Record.empty(N, len(sim.plate_geom), len(sim.hand_dof))
    rec.state(0, sim, d)
    fb = None
    if settings.feedback == "object":
        fb = (object_reference(plan, times), ObjectGains.of(plan, settings.object_bandwidth))
    built = (m.geom_condim[sim.plate_geom].copy(), m.geom_contype[sim.plate_geom].copy())
    t0 = time.perf_counter()
    try:
        n_done, dropped_at = _step_loop(mujoco, sim, d, plan, ctrl, edge, x_plan, rec, settings,
                                        fb)  # fmt: skip
    finally:  # leave the model as built
        m.geom_condim[sim.plate_geom], m.geom_contype[sim.plate_geom] = built
    wall = time.perf_counter() - t0
    sample = np.minimum(np.rint(plan.samples.t / dt).astype(int), n_done)
    return rec.trace(mujoco, n_done, times, edge, sample, dropped_at, wall)


def _controls(
    sim: SimModel, plan: Plan, times: np.ndarray, perturbation: Perturbation, rng
) -> tuple[np.ndarray, np.ndarray]:
    """``(ctrl, edge)``: the actuator controls (N+1, 2J) at ``times`` (N+1,), the motors'
    ``tau_plan (1 + s xi) + s |tau_plan| eta + kd qd*`` (``s`` the torque noise, ``xi`` (J,) and
    ``eta`` (N+1, J) standard normal, drawn in that order from ``rng``) beside the servos'
    ``q*``; and the edge (N+1,) of each time."""
    q_ref, qd_ref, tau_ref, edge = reference(plan, times)
    J = len(sim.hand_dof)
    gain = 1.0 + perturbation.torque_noise * rng.normal(size=J)
    ff = tau_ref * gain + perturbation.torque_noise * np.abs(tau_ref) * rng.normal(
        size=tau_ref.shape
    )
    return np.concatenate([ff + sim.kd * qd_ref, q_ref], axis=1), edge


def set_plate_contacts(sim: SimModel, slides, lifted, contype) -> None:
    """The plates' contact settings for one edge: a plate planned to slide (``slides`` (F,)
    bool) frictionless (condim 1, its friction applied by :func:`_contacts`); a lifted plate
    (``lifted`` (F,) bool, a regrasp edge) without contacts (contype 0: MuJoCo's collision
    filter then skips its pairs with the object, so the finger moves through free space as
    planned even where its plate would brush the object); every other plate as built (condim
    3, ``contype`` (F,) its built contype)."""
    m = sim.m
    for i, g in enumerate(sim.plate_geom):
        m.geom_condim[g] = 1 if slides[i] else 3
        m.geom_contype[g] = 0 if lifted[i] else contype[i]


def _step_loop(mujoco, sim: SimModel, d, plan, ctrl, edge, x_plan, rec: _Record, s, fb=None):
    """Step ``d`` through the N steps of ``ctrl`` (N+1, 2J), recording into ``rec``; at each
    change of edge the plates get that edge's contact settings (:func:`set_plate_contacts`:
    sliding plates frictionless, lifted plates without contact, the others as built; so a
    lifted plate's contact is on again from the next edge). With ``fb`` (the object reference
    and gains, ``replay.feedback = "object"``) the motors also carry the corrective wrench of
    :func:`jaxmanip.sim.feedback.feedback_torques` of each step's contacts. Stops when the object is not
    finite or farther than ``s.drop_distance`` from the plan's position ``x_plan`` (N+1, 3).
    Returns ``(n_done, dropped_at)``: the steps done and the drop time (None: no drop). Leaves
    the plates as the last edge set them."""
    m = sim.m
    dt = float(m.opt.timestep)
    N = ctrl.shape[0] - 1
    J, F = len(sim.hand_dof), len(sim.plate_geom)
    sliding_mode, lifted_mode = contact_modes(plan)  # (E, F) each
    contype = m.geom_contype[sim.plate_geom].copy()  # as built
    scratch = _Scratch.empty(sim)
    last_fn = np.zeros(F)
    cur_edge = -1
    slides = lifted = np.zeros(F, bool)
    for n in range(N):
        e = int(edge[n])
        if e != cur_edge:
            cur_edge = e
            slides, lifted = sliding_mode[e], lifted_mode[e]
            set_plate_contacts(sim, slides, lifted, contype)
        _contacts(mujoco, sim, d, rec, n, slides, lifted, last_fn, s.slip_regularisation, scratch)
        last_fn = rec.normal_force[n].copy()
        d.ctrl[:] = ctrl[n]
        if fb is not None:
            d.ctrl[:J] += feedback_torques(sim, d, fb[0], n, fb[1], rec.contact_point[n],
                                           rec.touching[n], scratch.jac_f)  # fmt: skip
        mujoco.mj_step(m, d)
        rec.torque[n] = d.actuator_force[:J] + d.actuator_force[J:]
        rec.state(n + 1, sim, d)
        if (
            not np.all(np.isfinite(rec.pos[n + 1]))
            or np.linalg.norm(rec.pos[n + 1] - x_plan[n + 1]) > s.drop_distance
        ):
            return n + 1, (n + 1) * dt
    return N, None


@dataclasses.dataclass
class _Scratch:
    """Work arrays of :func:`_contacts`, allocated once per replay: the finger of each plate
    geom, point Jacobians (3, nv) on the object and on a finger, MuJoCo's contact force (6,)."""

    finger_of_geom: dict[int, int]
    jac_o: np.ndarray
    jac_f: np.ndarray
    f6: np.ndarray

    @classmethod
    def empty(cls, sim: SimModel) -> _Scratch:
        nv = sim.m.nv
        return cls(
            finger_of_geom={int(g): i for i, g in enumerate(sim.plate_geom)},
            jac_o=np.zeros((3, nv)),
            jac_f=np.zeros((3, nv)),
            f6=np.zeros(6),
        )


def _contacts(
    mujoco,
    sim: SimModel,
    d,
    rec: _Record,
    n: int,
    slides,
    lifted,
    last_fn,
    v_eps: float,
    w: _Scratch,
) -> None:
    """The plate-object contacts of the current state into step ``n`` of ``rec`` (forces,
    points, slip speeds), and the explicit Coulomb friction of the sliding plates (``slides``
    (F,) bool) on ``d.qfrc_applied``: ``f_t = -mu f_n v_t / sqrt(|v_t|^2 + v_eps^2)``, ``f_n``
    the previous step's normal force ``last_fn`` (F,), as an equal and opposite pair on the
    object and the finger. A lifted plate (``lifted`` (F,) bool) is neither recorded nor given
    friction: ``d.contact`` is the last step's, so at the first step of a regrasp edge it may
    still hold the contact the plate had before its contact was turned off, which does not act
    in this step; after that MuJoCo makes none."""
    m = sim.m
    ogeom, obody = sim.object_geom, sim.object_body
    d.qfrc_applied[:] = 0.0
    for ci in range(d.ncon):
        con = d.contact[ci]
        g1, g2 = int(con.geom1), int(con.geom2)
        if g1 == ogeom and g2 in w.finger_of_geom:
            i, sign = w.finger_of_geom[g2], -1.0
        elif g2 == ogeom and g1 in w.finger_of_geom:
            i, sign = w.finger_of_geom[g1], 1.0
        else:
            continue
        if lifted[i]:
            continue
        mujoco.mj_contactForce(m, d, ci, w.f6)
        frame = con.frame.reshape(3, 3)
        f_obj = sign * (frame.T @ w.f6[:3])  # force of the plate on the object
        normal = sign * frame[0]  # into the object
        p = con.pos.copy()
        mujoco.mj_jac(m, d, w.jac_o, None, p, obody)
        mujoco.mj_jac(m, d, w.jac_f, None, p, sim.finger_body[i])
        v = (w.jac_o - w.jac_f) @ d.qvel
        vt = v - (v @ normal) * normal
        speed = float(np.linalg.norm(vt))
        rec.touching[n, i] = True
        rec.normal_force[n, i] += w.f6[0]
        rec.force[n, i] += f_obj
        rec.contact_point[n, i] = p
        rec.slip[n, i] = max(rec.slip[n, i], speed)
        if slides[i] and last_fn[i] > 0:
            ft = -sim.mu * last_fn[i] * vt / math.sqrt(speed * speed + v_eps * v_eps)
            rec.force[n, i] += ft
            mujoco.mj_applyFT(m, d, ft, np.zeros(3), p, obody, d.qfrc_applied)
            mujoco.mj_applyFT(m, d, -ft, np.zeros(3), p, int(sim.finger_body[i]), d.qfrc_applied)


def _interp_positions(plan: Plan, times: np.ndarray) -> np.ndarray:
    """(N+1, 3) the plan's object position at ``times``, linear between samples."""
    t, x = plan.samples.t, plan.samples.object_pos
    return np.stack([np.interp(times, t, x[:, a]) for a in range(3)], axis=1)
