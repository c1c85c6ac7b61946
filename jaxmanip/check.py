"""``jaxmanip check``: re-verify a plan file from its own samples and the model it names.

Independent of the planner's integrator: velocities and accelerations of the object and the
hand are finite differences of the sampled poses and joint velocities inside each edge, and the
physics is re-evaluated from them (contact on both surfaces and inside the plate, cones, no slip
for rolling, slip-opposing friction for sliding, Newton-Euler of the object, eq. 11 for the
hand, clearance between fingers and of the links from the object, limits, continuity at
subgoals, counts). One line per check; any failure -> exit 1.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .planfile import plan_model

# Tolerances (SI). Finite differences over a 51-sample edge of 1 s have errors ~1e-4 of the
# quantities here; the bounds leave a factor of ~10 above what correct plans show.
TOL = dict(
    surface=1e-6,  # |level - 1| of the object contact point
    normal=1e-6,  # plate normal vs contact_normal
    cone=1e-6,  # N, cone and f_min slack
    slip_rolling=3e-3,  # m/s, |v_rel| of a rolling contact
    slip_normal=3e-3,  # m/s, |v_rel . n| of any contact
    friction_angle=0.995,  # cos of the angle between -f_t and v_t when slipping
    force_balance=5e-2,  # N
    moment_balance=1e-2,  # N m
    hand_dynamics=5e-2,  # N m, eq. 11 residual
    continuity=1e-9,
    rest=1e-6,  # rad/s, |qd| at the ends of an edge
)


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


def _fd(x, t, edge):
    """Central differences of x (K, ...) in t within each edge (one-sided at the edge ends)."""
    out = np.zeros_like(x)
    for e in np.unique(edge):
        idx = np.nonzero(edge == e)[0]
        out[idx] = np.gradient(x[idx], t[idx], axis=0, edge_order=2)
    return out


def _omega(R, t, edge):
    """Angular velocity in {U} from rotation samples: vee(Rdot R^T)."""
    Rd = _fd(R, t, edge)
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
    v_obj = _fd(x, t, edge)
    w_obj = _omega(R, t, edge)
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
    a = _fd(v_obj, t, edge)
    alpha = _fd(w_obj, t, edge)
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
    qdd = _fd(qd, t, edge)

    def hand_tau(qk, qdk, qddk, Rk, pk, ck, fk_):
        tau0 = dynamics.inverse_dynamics(model, qk, qdk, qddk, jnp.asarray(g))
        for i, leaf in enumerate(leaves):
            tau0 = tau0 + point_jacobian_from_frames(model, Rk, pk, leaf, ck[i]).T @ fk_[i]
        return tau0

    tau_ref = np.asarray(
        jax.jit(jax.vmap(hand_tau))(*(jnp.asarray(v) for v in (q, qd, qdd, Rl, pl, c, f)))
    )
    err = np.max(np.abs(tau_ref - tau))
    add(
        "hand dynamics (eq. 11)",
        err <= TOL["hand_dynamics"],
        f"max |tau - (M qdd + C qd + g_H + J^T f)| = {err:.2e} N m",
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
