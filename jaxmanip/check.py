"""``jaxmanip check``: re-verify a plan file from its own samples and the model it names.

Independent of the planner's integrator and of its difference formulas: velocities and
accelerations of the object and the hand are seven-sample (sixth-order) differences of the
sampled poses and joint velocities inside each edge (:func:`sample_derivative`; the planner
uses five-sample ones), and the physics is re-evaluated from them (contact on both surfaces and
inside the plate, cones, no slip for rolling, slip-opposing friction for sliding, Newton-Euler
of the object, eq. 11 for the hand, clearance between fingers and of the links from the object,
limits, continuity at subgoals, counts). One line per check; any failure -> exit 1.

Eq. (11) is checked relative to the torques, per sample: ``|tau - tau_ref| <= hand_dynamics_rtol
|tau_ref| + 2 u``, where tau_ref takes qdd from the seven-sample differences and u, the
differences' own uncertainty at that sample, is the largest gap between tau_ref and the torques
of the five- and nine-sample ones (polynomial fits of one order less and more). u is small where
the samples resolve the motion and large only where they do not (a fast transient at a short
edge's end): the check asks of a plan what its samples can show, and no more.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .planfile import plan_model

# Tolerances (SI). Seven-sample differences over a 51-sample edge of 0.5-2 s have errors well
# below 1e-6 of the quantities here where the motion is resolved; the absolute bounds leave a
# wide factor above what correct plans show.
TOL = dict(
    surface=1e-6,  # |level - 1| of the object contact point
    normal=1e-6,  # plate normal vs contact_normal
    cone=1e-6,  # N, cone and f_min slack
    slip_rolling=3e-3,  # m/s, |v_rel| of a rolling contact
    slip_normal=3e-3,  # m/s, |v_rel . n| of any contact
    friction_angle=0.995,  # cos of the angle between -f_t and v_t when slipping
    force_balance=5e-2,  # N
    moment_balance=1e-2,  # N m
    hand_dynamics_rtol=1e-4,  # eq. 11 residual relative to |tau_ref| (plus the uncertainty)
    hand_dynamics_atol=1e-9,  # N m, a floor for torques that vanish
    continuity=1e-9,
    rest=1e-6,  # rad/s, |qd| at the ends of an edge
)
POINTS = 7  # samples of the check's differences (sixth order); POINTS + 2 for the uncertainty


@dataclasses.dataclass
class Check:
    """One property of a plan: its name, verdict, a one-line detail, and for the constraint
    checks the worst margin as a number (``None`` for the others): ``friction cones`` min
    ``mu f_n - |f_t|`` [N]; ``contact inside plate`` 1 - the largest contact coordinate over the
    plate's half size; ``joint limits`` the least distance to a limit [rad]; ``torque limits``
    1 - the largest ``|tau|`` / effort."""

    name: str
    ok: bool
    detail: str
    margin: float | None = None

    def line(self) -> str:
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name}: {self.detail}"


def _derivative_matrix(t, points: int) -> np.ndarray:
    """D (n, n) with ``D @ x`` the derivative at each of n samples t (n,) of the polynomial through
    the ``points`` samples nearest to it (a window kept inside [0, n), centred where it fits)."""
    n = len(t)
    if n < points:
        raise ValueError(f"an edge of {n} samples is too short for {points}-sample differences")
    D = np.zeros((n, n))
    for s in range(n):
        lo = min(max(s - points // 2, 0), n - points)
        h = (t[lo + points - 1] - t[lo]) / (points - 1)
        off = (t[lo : lo + points] - t[s]) / h  # scaled offsets: a well-conditioned Vandermonde
        V = np.vander(off, points, increasing=True).T  # V[i, j] = off_j^i
        rhs = np.zeros(points)
        rhs[1] = 1.0
        D[s, lo : lo + points] = np.linalg.solve(V, rhs) / h
    return D


def sample_derivative(x, t, edge, points: int = POINTS) -> np.ndarray:
    """d/dt of sampled x (K, ...) at times t (K,), edge by edge (edge (K,) int): the derivative
    of the polynomial through the ``points`` samples nearest inside the same edge (order
    ``points - 1``; one-sided windows at the edge ends, never across a subgoal, where velocities
    and forces may jump). Host-side (numpy); the plan's edges need at least ``points`` samples."""
    x = np.asarray(x, float)
    out = np.zeros_like(x)
    for e in np.unique(edge):
        idx = np.nonzero(edge == e)[0]
        D = _derivative_matrix(np.asarray(t, float)[idx], points)
        out[idx] = np.tensordot(D, x[idx], axes=1)
    return out


def angular_velocity(R, t, edge, points: int = POINTS) -> np.ndarray:
    """Angular velocity (K, 3) in {U} from rotation samples R (K, 3, 3): vee(Rdot R^T), Rdot by
    :func:`sample_derivative`. Host-side (numpy)."""
    Rd = sample_derivative(R, t, edge, points)
    W = np.einsum("kab,kcb->kac", Rd, R)
    return 0.5 * np.stack(
        [W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], axis=1
    )


def check_plan(plan: dict) -> list[Check]:
    """Re-verify a read plan (:func:`~jaxmanip.planfile.read_plan`) from its own samples and
    the model its meta names; one :class:`Check` per property. Host-side; computes in float64
    inside a ``jax.enable_x64`` context, leaving the process's setting as it was."""
    with jax.enable_x64(True):
        return _check_plan(plan)


def _check_plan(plan: dict) -> list[Check]:
    from . import dynamics, ellipsoid
    from .contact import mode_name
    from .hand import forward_kinematics, plate_frames, point_jacobian_from_frames

    cfg, model = plan_model(plan)
    meta = plan["meta"]
    t, edge = plan["t"], plan["edge"]
    x, R = plan["object_pos"], plan["object_rot"]
    q, qd, tau = plan["q"], plan["qd"], plan["tau"]
    c, n, f = plan["contact_point"], plan["contact_normal"], plan["contact_force"]
    mode = plan["mode"]
    K, F = c.shape[:2]
    radii = np.asarray(cfg.object.radii)
    mu, f_min = cfg.contact.friction, cfg.contact.f_min
    mu_cone = mu * (1.0 - cfg.contact.friction_margin)  # rolling cones with the plan's margin
    g = np.asarray(cfg.world.gravity)
    m = cfg.object.mass
    out: list[Check] = []

    def add(name, ok, detail, margin=None):
        out.append(Check(name, bool(ok), detail, None if margin is None else float(margin)))

    # counts
    names = [mode_name(mm) for mm in mode]
    switches = sum(a != b for a, b in zip(names[:-1], names[1:], strict=True))
    ok = (
        meta.get("edges") == len(names)
        and meta.get("mode_sequence") == names
        and meta.get("switches") == switches
    )
    add(
        "counts",
        ok,
        f"{len(names)} edges, modes {' -> '.join(names)}, {switches} switches "
        f"(meta: {meta.get('edges')}, {meta.get('mode_sequence')}, {meta.get('switches')})",
    )
    # continuity at subgoals and rest at the nodes
    E = len(names)
    bad = []
    for e in range(E):
        idx = np.nonzero(edge == e)[0]
        if len(idx) < 2 or np.any(np.diff(idx) != 1):
            bad.append(f"edge {e} samples not contiguous")
            continue
        if not np.allclose(
            x[idx[0]], plan["nodes_pos"][e], atol=TOL["continuity"]
        ) or not np.allclose(R[idx[0]], plan["nodes_rot"][e], atol=TOL["continuity"]):
            bad.append(f"edge {e} does not start at node {e}")
        if e == E - 1 and (
            not np.allclose(x[idx[-1]], plan["nodes_pos"][E], atol=TOL["continuity"])
            or not np.allclose(R[idx[-1]], plan["nodes_rot"][E], atol=TOL["continuity"])
        ):
            bad.append("the last edge does not end at the goal")
        if e > 0:
            prev = np.nonzero(edge == e - 1)[0][-1]
            for k_, arr in (("q", q), ("object_pos", x), ("object_rot", R)):
                if not np.allclose(arr[prev], arr[idx[0]], atol=TOL["continuity"]):
                    bad.append(f"{k_} jumps between edges {e - 1} and {e}")
        if np.max(np.abs(qd[idx[[0, -1]]])) > TOL["rest"]:
            bad.append(f"hand not at rest at the ends of edge {e}")
    add(
        "continuity",
        not bad,
        "; ".join(bad) or f"{E} edges join at their subgoals, hand at rest there",
    )

    # kinematics from the model
    fk = jax.jit(jax.vmap(lambda qq: forward_kinematics(model, qq)))
    Rl, pl = (np.asarray(a) for a in fk(jnp.asarray(q)))
    frame, face = (
        np.asarray(a)
        for a in jax.vmap(lambda a, b: plate_frames(model, a, b))(jnp.asarray(Rl), jnp.asarray(pl))
    )
    local = np.einsum("kba,kfb->kfa", R, c - x[:, None, :])
    lvl = np.asarray(ellipsoid.level(jnp.asarray(radii), jnp.asarray(local)))
    add(
        "contact on object",
        np.max(np.abs(lvl - 1)) <= TOL["surface"],
        f"max |level - 1| = {np.max(np.abs(lvl - 1)):.1e}",
    )
    gap = np.einsum("kfa,kfa->kf", c - face, frame[:, :, :, 2])
    add(
        "contact on plate",
        np.max(np.abs(gap)) <= cfg.contact.gap_tol,
        f"max plate distance {np.max(np.abs(gap)):.1e} m (tol {cfg.contact.gap_tol:g})",
    )
    uv = np.stack([np.einsum("kfa,kfa->kf", c - face, frame[:, :, :, i]) for i in (0, 1)], -1)
    half = np.asarray(model.plate_size)[:, :2] / 2
    inside = np.all(np.abs(uv) <= half[None] + 1e-9)
    add(
        "contact inside plate",
        inside,
        f"max |u|/half {np.max(np.abs(uv[..., 0]) / half[None, :, 0]):.3f}, max |v|/half {np.max(np.abs(uv[..., 1]) / half[None, :, 1]):.3f}",
        1.0 - np.max(np.abs(uv) / half[None]),
    )
    nerr = np.max(np.abs(frame[:, :, :, 2] - n))
    n_out = local / radii**2
    n_out = np.einsum("kab,kfb->kfa", R, n_out / np.linalg.norm(n_out, axis=-1, keepdims=True))
    nerr = max(nerr, np.max(np.abs(n_out + n)))
    add(
        "contact normals",
        nerr <= TOL["normal"],
        f"max error {nerr:.1e} (plate normal = -object normal = contact_normal)",
    )
    # cones
    fn = np.einsum("kfa,kfa->kf", f, n)
    ft = f - fn[..., None] * n
    ftn = np.linalg.norm(ft, axis=-1)
    slack = np.min(mu * fn - ftn)
    rolling_kf = mode[edge] == 0  # (K, F)
    roll_slack = np.min((mu_cone * fn - ftn)[rolling_kf]) if rolling_kf.any() else 0.0
    add(
        "friction cones",
        slack >= -TOL["cone"] and roll_slack >= -TOL["cone"] and np.min(fn) >= f_min - TOL["cone"],
        f"min mu f_n - |f_t| = {slack:.2e} N"
        + (
            f", rolling: min mu (1 - m) f_n - |f_t| = {roll_slack:.2e} N (m = {cfg.contact.friction_margin:g})"
            if cfg.contact.friction_margin > 0
            else ""
        )
        + f", min f_n = {np.min(fn):.3f} N (f_min {f_min:g})",
        slack,
    )
    # contact velocities (finite differences of poses; finger via the model's Jacobians)
    v_obj = sample_derivative(x, t, edge)
    w_obj = angular_velocity(R, t, edge)
    v_o = v_obj[:, None, :] + np.cross(w_obj[:, None, :], c - x[:, None, :])
    leaves = list(model.leaf)

    def finger_vel(Rk, pk, ck, qdk):
        return jnp.stack(
            [
                point_jacobian_from_frames(model, Rk, pk, leaf, ck[i]) @ qdk
                for i, leaf in enumerate(leaves)
            ]
        )

    v_f = np.asarray(
        jax.jit(jax.vmap(finger_vel))(
            jnp.asarray(Rl), jnp.asarray(pl), jnp.asarray(c), jnp.asarray(qd)
        )
    )
    v_rel = v_o - v_f
    v_n = np.einsum("kfa,kfa->kf", v_rel, n)
    v_t = v_rel - v_n[..., None] * n
    sliding = mode[edge] == 1  # (K, F)
    rolling = ~sliding
    worst_roll = np.max(np.linalg.norm(v_rel, axis=-1)[rolling]) if rolling.any() else 0.0
    add(
        "no slip (rolling)",
        worst_roll <= TOL["slip_rolling"],
        f"max |v_rel| = {worst_roll:.2e} m/s",
    )
    add(
        "normal velocity",
        np.max(np.abs(v_n)) <= TOL["slip_normal"],
        f"max |v_n| = {np.max(np.abs(v_n)):.2e} m/s",
    )
    slipping = sliding & (
        np.linalg.norm(v_t, axis=-1) > 10 * cfg.contact.slip_tol + TOL["slip_rolling"]
    )
    if slipping.any():
        cosang = -np.einsum("kfa,kfa->kf", ft, v_t)[slipping] / (
            ftn[slipping] * np.linalg.norm(v_t, axis=-1)[slipping] + 1e-300
        )
        on_edge = np.max(np.abs(ftn - mu * fn)[slipping])
        add(
            "sliding friction",
            np.min(cosang) >= TOL["friction_angle"] and on_edge <= 1e-6 + 1e-6 * np.max(fn),
            f"{int(slipping.sum())} slipping samples: min cos(-f_t, v_t) = {np.min(cosang):.4f}, max ||f_t| - mu f_n| = {on_edge:.1e} N",
        )
    else:
        add("sliding friction", True, "no slipping samples")
    # Newton-Euler of the object (eq. 10), accelerations by finite differences
    a = sample_derivative(v_obj, t, edge)
    alpha = sample_derivative(w_obj, t, edge)
    I_body = np.diag(
        m
        / 5
        * np.array(
            [
                radii[1] ** 2 + radii[2] ** 2,
                radii[0] ** 2 + radii[2] ** 2,
                radii[0] ** 2 + radii[1] ** 2,
            ]
        )
    )
    Iw = np.einsum("kab,bc,kdc->kad", R, I_body, R)
    res_f = f.sum(1) + m * g - m * a
    res_m = np.cross(c - x[:, None, :], f).sum(1) - (
        np.einsum("kab,kb->ka", Iw, alpha) + np.cross(w_obj, np.einsum("kab,kb->ka", Iw, w_obj))
    )
    add(
        "object Newton-Euler",
        np.max(np.abs(res_f)) <= TOL["force_balance"]
        and np.max(np.abs(res_m)) <= TOL["moment_balance"],
        f"max force residual {np.max(np.abs(res_f)):.2e} N, moment {np.max(np.abs(res_m)):.2e} N m",
    )
    # hand dynamics (eq. 11): tau = M qdd + C qd + g_H + sum J_i^T f_i
    qdd, qdd5, qdd9 = (sample_derivative(qd, t, edge, p) for p in (POINTS, POINTS - 2, POINTS + 2))

    def hand_tau(qk, qdk, qddk, Rk, pk, ck, fk_):
        tau0 = dynamics.inverse_dynamics(model, qk, qdk, qddk, jnp.asarray(g))
        for i, leaf in enumerate(leaves):
            tau0 = tau0 + point_jacobian_from_frames(model, Rk, pk, leaf, ck[i]).T @ fk_[i]
        return tau0

    hand_tau_k = jax.jit(jax.vmap(hand_tau))
    others = tuple(jnp.asarray(v) for v in (Rl, pl, c, f))
    tau_ref, tau_ref5, tau_ref9 = (
        np.asarray(hand_tau_k(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(a_), *others))
        for a_ in (qdd, qdd5, qdd9)
    )
    err = np.linalg.norm(tau - tau_ref, axis=1)
    scale = np.linalg.norm(tau_ref, axis=1)
    # M (qdd - qdd5), M (qdd - qdd9): the spread of the fits, the differences' own uncertainty
    unc = np.maximum(*(np.linalg.norm(tau_ref - x, axis=1) for x in (tau_ref5, tau_ref9)))
    tol = TOL["hand_dynamics_rtol"] * scale + 2 * unc + TOL["hand_dynamics_atol"]
    k = int(np.argmax(err / tol))
    add(
        "hand dynamics (eq. 11)",
        bool(np.all(err <= tol)),
        f"max |tau - tau_ref| / |tau_ref| = {np.max(err / np.maximum(scale, 1e-300)):.1e}, "
        f"worst against its tolerance at sample {k} (edge {int(edge[k])}): {err[k] / scale[k]:.1e} "
        f"<= {TOL['hand_dynamics_rtol']:g} + 2 x {unc[k] / scale[k]:.1e} (the spread of the "
        f"{POINTS - 2}- to {POINTS + 2}-sample qdd); tau_ref = M qdd + C qd + g_H + J^T f, qdd by "
        f"{POINTS}-sample differences of qd",
    )
    # clearance (DESIGN section 4): plates of different fingers (exact face distances), the
    # point samples of the links between fingers and against the object, as the planner checks
    from .local_planner import plate_distances
    from .params import body_points

    clr = cfg.contact.clearance
    d_plates = np.asarray(
        jax.jit(jax.vmap(lambda a, b: plate_distances(model, a, b)))(
            jnp.asarray(Rl), jnp.asarray(pl)
        )
    ).reshape(K, -1)
    links, pts_local, finger, on_obj, between = body_points(model)
    pts = np.einsum("kpab,pb->kpa", Rl[:, links], pts_local) + pl[:, links]
    ia, ib = np.nonzero(
        between[:, None]
        & between[None]
        & (finger[:, None] != finger[None])
        & np.triu(np.ones((len(links),) * 2, dtype=bool), 1)
    )
    d_pts = np.linalg.norm(pts[:, ia] - pts[:, ib], axis=-1)
    d_fingers = min(np.min(d_plates, initial=np.inf), np.min(d_pts, initial=np.inf))
    obj_local = np.einsum("kba,kpb->kpa", R, pts[:, on_obj] - x[:, None, :])
    lvl_links = np.asarray(ellipsoid.level(jnp.asarray(radii), jnp.asarray(obj_local)))
    lvl_min = np.min(lvl_links, initial=np.inf)
    add(
        "clearance",
        d_fingers >= clr - 1e-9 and lvl_min >= 1.0 + clr / np.max(radii) - 1e-9,
        f"min finger-finger distance {d_fingers * 1000:.1f} mm (plates {np.min(d_plates, initial=np.inf) * 1000:.1f} mm), "
        f"links vs object: min level {lvl_min:.4f} (clearance {clr * 1000:g} mm)",
    )
    # limits
    lo, hi, eff = (np.asarray(a) for a in (model.lower, model.upper, model.effort))
    add(
        "joint limits",
        np.all((q >= lo - 1e-9) & (q <= hi + 1e-9)),
        f"min margin {np.min(np.minimum(q - lo, hi - q)):.3f} rad",
        np.min(np.minimum(q - lo, hi - q)),
    )
    scale = 1.0 - cfg.hand.effort_margin  # the plan's declared headroom
    add(
        "torque limits",
        np.all(np.abs(tau) <= scale * eff + 1e-9),
        f"max |tau|/effort = {np.max(np.abs(tau) / eff):.3f}"
        + (f" (planned within {scale:g})" if scale < 1 else ""),
        1.0 - np.max(np.abs(tau) / eff),
    )
    return out
