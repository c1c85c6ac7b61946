"""Host-side config adapters of the local planner: a validated config and its hand model ->
the pytrees the jitted kernels take (:class:`jaxmanip.planning.instant.LocalPlannerParams`,
:class:`jaxmanip.kernels.friction.SolverSettings`), and the link sample points of the
clearance checks.

Nothing here is traced: these functions run once per config on the host (numpy, Python
loops over the hand's links) and hand their answer to jitted code. Floats become arrays of
the requested dtype (traced leaves: changing a tolerance never recompiles); the numbers that
decide shapes (steps, chunk, modes, point indices) become static fields.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..kernels import friction
from ..kernels import shape as shapes
from ..kernels.contact import admissible_modes
from ..kernels.hand import HandModel, plate_half_size
from .local_planner import LAG, LocalPlannerParams

DEFAULT_CHUNKS = 6  # chunks per edge: the early exit's granularity (bench/RESULTS.md)


def body_points(model: HandModel, per_segment: int = 5):
    """Sample points on each finger for the clearance checks (Reason.COLLISION). Host-side.

    Round tips also add their distal link's box corners (``model.tip_hull``, radius
    :data:`HULL`: checked against the object for non-penetration only). Non-leaf links:
    ``per_segment`` points on the segment from the link origin to each child joint, balls of the
    link's thickness (``model.link_radius``; checked against the object,
    and between fingers unless the link hangs off the palm); plates: the face's corners, edge midpoints and centre (between fingers only); a
    round tip: its sphere's centre, of radius r (between fingers only). docs/local_planner.md,
    "Clearance sample points".

    Args:
      model: the static hand model; per_segment: points per link segment.
    Returns:
      numpy arrays (link (P,) int, local (P, 3) float64 [m] in the link's frame, finger (P,)
      int (-1: on no finger), on_object (P,) bool, between (P,) bool, radius (P,) float64 [m]:
      a point stands for a ball of this radius: a round tip's, a thick link's, else 0; the
      finger-finger check counts the tips' alone, :func:`finger_radius`).
    """
    finger_of: dict[int, int] = {}
    for f, joints in enumerate(model.finger_joints):
        for j in joints:
            finger_of.setdefault(j, f)
    links, local, finger, on_obj, between, radius = [], [], [], [], [], []
    leaf_index = {leaf: i for i, leaf in enumerate(model.leaf)}
    for l in range(model.n_joints):
        children = [c for c in range(model.n_joints) if model.parent[c] == l]
        if l in leaf_index and model.round_tips[leaf_index[l]]:
            i = leaf_index[l]
            links.append(l)
            local.append(np.asarray(model.plate_p[i], float))
            finger.append(finger_of.get(l, -1))
            on_obj.append(False)
            between.append(True)
            radius.append(float(model.tip_radius[i]))
            for corner in np.unique(np.asarray(model.tip_hull[i], float), axis=0):
                if np.allclose(corner, model.plate_p[i]):
                    continue
                links.append(l)  # the distal link's box corners: against the object only
                local.append(corner)
                finger.append(finger_of.get(l, -1))
                on_obj.append(True)
                between.append(False)
                radius.append(HULL)
            continue
        if l in leaf_index:
            i = leaf_index[l]
            hx, hy, hz = np.asarray(model.plate_size[i]) / 2
            Rb, pb = np.asarray(model.plate_R[i]), np.asarray(model.plate_p[i])
            for u in (-hx, 0.0, hx):
                for v in (-hy, 0.0, hy):
                    links.append(l)
                    local.append(pb + Rb @ np.array([u, v, hz]))
                    finger.append(finger_of.get(l, -1))
                    on_obj.append(False)
                    between.append(True)
                    radius.append(0.0)
            continue
        for c in children:
            end = np.asarray(model.origin_p[c])
            for s in np.linspace(0.0, 1.0, per_segment):
                links.append(l)
                local.append(s * end)
                finger.append(finger_of.get(l, -1))
                on_obj.append(True)
                between.append(model.parent[l] >= 0)
                radius.append(float(model.link_radius[l]))
    return (
        np.array(links),
        np.array(local),
        np.array(finger),
        np.array(on_obj),
        np.array(between),
        np.array(radius),
    )


# the radius marking a round tip's link-box corner: checked against the object for
# non-penetration only (the corners sit a few mm behind the contact's tangent plane by design, so
# the clearance would forbid what the hand is built to do); object_reach -clearance cancels it
HULL = -1.0


def object_reach(radius: np.ndarray, clearance: float) -> np.ndarray:
    """(O,) the object check's reach per point of the object points' radii: a ball's radius, or
    -clearance for a :data:`HULL` corner (then the check asks it be outside, nothing more)."""
    return np.where(radius == HULL, -clearance, radius)


def finger_radius(on_obj: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(P,) the radius of each clearance point in the finger-finger check: a round tip's, 0 for
    link points (their thickness counts against the object only: the simulator's fingers never
    collide with each other, and neighbouring Allegro links' boxes would overlap as balls)."""
    return np.where(on_obj, 0.0, radius)


def params_from_config(
    cfg, model: HandModel, dtype=jnp.float64, chunks: int = DEFAULT_CHUNKS
) -> LocalPlannerParams:
    """The local planner's parameters (REACHABLE, Fig. 5) from a validated config. Host-side.

    Args:
      cfg: a validated :class:`jaxmanip.config.Config`; model: its hand model (J joints, F
      fingers); dtype: the float dtype of every traced leaf; chunks: the T samples of an edge
      are integrated and checked in this many chunks of ``C = max(5, ceil((T + 2) / chunks))``
      samples (the last one padded; the checks run 2 samples behind the integration).
    Returns:
      :class:`jaxmanip.planning.instant.LocalPlannerParams`: object radii (3,), mass (), inertia
      (3, 3) of the solid (its exponent static); gravity (3,); torque weights W (J,) of the cost (eq. 20);
      check tolerances (); the friction solver's settings (eqs. 6, 7); body points (P, 3).
      Static: steps T, chunk C, the admissible modes (N, F) of eq. (19), the clearance pairs.
    """
    T = cfg.trajectory.steps
    # C >= 5: the qdd stencil of an edge's first sample reads qd up to sample 4 within chunk 0
    chunk = max(5, -(-(T + LAG) // max(1, int(chunks))))
    c = cfg.contact
    links, local, finger, on_obj, between, radius = body_points(model)
    tip = finger_radius(on_obj, radius)
    pairs = [
        (a, b)
        for a in range(len(links))
        for b in range(a + 1, len(links))
        if between[a] and between[b] and finger[a] != finger[b]
    ]
    modes = admissible_modes(model.n_fingers, model.n_joints)
    obj = shapes.of_config(cfg.object, dtype)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return LocalPlannerParams(
        radii=obj.radii,
        exponent=obj.exponent,
        mass=f(cfg.object.mass),
        inertia=shapes.inertia(obj, f(cfg.object.mass)),
        gravity=f(cfg.world.gravity),
        W=f(cfg.cost.torque_weights),
        gap_tol=f(c.gap_tol),
        plate_margin=f(c.plate_margin),
        clearance=f(c.clearance),
        rank_tol=f(c.rank_tol),
        effort_scale=f(1.0 - cfg.hand.effort_margin),
        baumgarte=f(20.0),
        recentre_gain=f(cfg.planner.recentre_gain),
        recentre_damping=f(1e-3),
        slip_targets=f(slip_targets(cfg, model)),
        solver=solver_settings(cfg, dtype),
        body_points=f(local),
        pair_reach=f(np.array([tip[a] + tip[b] for a, b in pairs])),
        object_reach=f(object_reach(radius[on_obj], c.clearance)),
        steps=T,
        chunk=chunk,
        modes=tuple(tuple(int(x) for x in m) for m in modes),
        body_link=tuple(int(x) for x in links),
        object_points=tuple(int(i) for i in np.nonzero(on_obj)[0]),
        finger_pairs=tuple(pairs),
    )


def slip_targets(cfg, model: HandModel) -> np.ndarray:
    """(K, F, 2) [m] the slip targets of ``planner.slip_targets`` K and
    ``planner.slip_target_radius`` r: row 0 every plate's centre, row k >= 1 the point at angle
    2 pi (k - 1) / (K - 1) on the ellipse r (plate half size less ``contact.plate_margin``)
    around it, in each finger's plate coordinates (u, v). Host-side (numpy float64)."""
    K, r = cfg.planner.slip_targets, cfg.planner.slip_target_radius
    half = plate_half_size(model, cfg.contact.plate_margin)
    out = np.zeros((K, model.n_fingers, 2))
    for k in range(1, K):
        a = 2 * np.pi * (k - 1) / (K - 1)
        out[k] = r * half * np.array([np.cos(a), np.sin(a)])
    return out


def solver_settings(cfg, dtype=jnp.float64) -> friction.SolverSettings:
    """The force-distribution solver's settings (eqs. 6, 7, 10, 11) from the config's
    ``contact`` and ``solver`` sections. Host-side.

    Args:
      cfg: a validated :class:`jaxmanip.config.Config`; dtype: the float dtype of the traced
      leaves.
    Returns:
      :class:`jaxmanip.kernels.friction.SolverSettings`: iteration counts and ``early_exit`` static;
      eps, rho, alpha, mu, friction_margin, f_min, f_max, res_tol, step_tol, slip_tol () arrays
      of ``dtype``.
    """
    c, s = cfg.contact, cfg.solver
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return friction.SolverSettings(
        outer_iterations=s.outer_iterations,
        early_exit=s.early_exit,
        inner_iterations=s.inner_iterations,
        eps=f(s.eps),
        rho=f(s.rho),
        alpha=f(s.relaxation),
        mu=f(c.friction),
        friction_margin=f(c.friction_margin),
        f_min=f(c.f_min),
        f_max=f(c.f_max),
        res_tol=f(s.tol_residual),
        step_tol=f(s.tol_step),
        slip_tol=f(c.slip_tol),
    )
