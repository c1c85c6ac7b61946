"""The contact checks: each contact on the object's surface, on its plate and inside it, the
normals agreeing, the forces in their friction cones, no slip where rolling, slip-opposing
friction where sliding (eqs. 1-7). A lifted finger between its edge's ends has no contact and is
left out (``PlanSamples.touching``). Host-side."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..kernels import shape as shapes
from ..kernels.contact import ROLLING, SLIDING
from ..kernels.hand import plate_half_size
from .common import TOL, Check, result, worst_at
from .samples import PlanSamples


def check_contact_on_object(s: PlanSamples) -> Check:
    """Each contact point on the object's surface: ``|level - 1| <= TOL["surface"]``."""
    lvl = np.asarray(shapes.level(s.shape, jnp.asarray(s.c_local)))
    err = np.where(s.touching, np.abs(lvl - 1), 0.0)  # lifted between its edge's ends: no contact
    ok = np.max(err) <= TOL["surface"]
    return result(
        "contact on object",
        ok,
        f"max |level - 1| = {np.max(err):.1e}" + worst_at(s.edge, err, ok),
    )


def tip_geometry(s: PlanSamples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each sample's contact point lies on its fingertip, from the hand's forward
    kinematics alone: ``(distance (K, F) from the tip's surface, the tip's normal there (K, F, 3)
    into the object, uv (K, F, 2) coordinates on the tip)``. A plate: the distance from its
    face plane, the face normal, the point in the face's axes. A round tip of radius r centred
    at c: ``| |p - c| - r |``, ``(p - c) / |p - c|`` and the arc lengths ``r atan2(d_x, d_z), r
    atan2(d_y, d_z)`` of that direction d in the tip's frame (docs/design.md, "Round
    fingertips")."""
    d = s.c - s.face
    gap = np.abs(np.einsum("kfa,kfa->kf", d, s.frame[:, :, :, 2]))
    normal = s.frame[:, :, :, 2]
    uv = np.stack([np.einsum("kfa,kfa->kf", d, s.frame[:, :, :, i]) for i in (0, 1)], -1)
    sph = np.asarray(s.model.round_tips, bool)
    if sph.any():
        r = np.asarray(s.model.tip_radius, float)
        centre = s.face - r[None, :, None] * s.frame[:, :, :, 2]
        v = s.c - centre
        dist = np.linalg.norm(v, axis=-1)
        n_s = v / np.where(dist > 0, dist, 1.0)[..., None]
        dl = np.einsum("kfab,kfa->kfb", s.frame, n_s)  # the direction in the tip's frame
        uv_s = r[None, :, None] * np.stack(
            [np.arctan2(dl[..., 0], dl[..., 2]), np.arctan2(dl[..., 1], dl[..., 2])], -1
        )
        gap = np.where(sph[None], np.abs(dist - r[None]), gap)
        normal = np.where(sph[None, :, None], n_s, normal)
        uv = np.where(sph[None, :, None], uv_s, uv)
    return gap, normal, uv


def check_contact_on_plate(s: PlanSamples) -> Check:
    """Each contact point on its fingertip (a plate's face, a round tip's sphere): distance at
    most ``contact.gap_tol``."""
    gap = np.where(s.touching, tip_geometry(s)[0], 0.0)
    gap_tol = s.cfg.contact.gap_tol
    ok = np.max(gap) <= gap_tol
    return result(
        "contact on plate",
        ok,
        f"max plate distance {np.max(gap):.1e} m (tol {gap_tol:g})" + worst_at(s.edge, gap, ok),
    )


def check_contact_inside_plate(s: PlanSamples) -> Check:
    """Each contact's plate (or cap) coordinates (u, v) within the plate's half size (the
    usable cap's); the margin is 1 - the largest ``|uv| / half``."""
    uv = np.where(s.touching[..., None], tip_geometry(s)[2], 0.0)
    half = plate_half_size(s.model)
    inside = np.all(np.abs(uv) <= half[None] + 1e-9)
    return result(
        "contact inside plate",
        inside,
        f"max |u|/half {np.max(np.abs(uv[..., 0]) / half[None, :, 0]):.3f}, "
        f"max |v|/half {np.max(np.abs(uv[..., 1]) / half[None, :, 1]):.3f}"
        + worst_at(s.edge, np.max(np.abs(uv) / half[None], -1), inside),
        1.0 - np.max(np.abs(uv) / half[None]),
    )


def check_contact_normals(s: PlanSamples) -> Check:
    """The fingertip's normal at the contact, minus the object's outward normal and the plan's
    contact_normal agree (within ``TOL["normal"]``)."""
    u, e = s.c_local / s.radii, s.exponent  # the gradient of sum |u_i|^e, e = 2: c / a^2
    n_out = s.c_local / s.radii**2 if e == 2 else np.sign(u) * np.abs(u) ** (e - 1) / s.radii
    n_out = np.einsum("kab,kfb->kfa", s.R, n_out / np.linalg.norm(n_out, axis=-1, keepdims=True))
    err = np.maximum(np.abs(tip_geometry(s)[1] - s.n), np.abs(n_out + s.n)).max(-1)
    err = np.where(s.touching, err, 0.0)
    ok = np.max(err) <= TOL["normal"]
    return result(
        "contact normals",
        ok,
        f"max error {np.max(err):.1e} (plate normal = -object normal = contact_normal)"
        + worst_at(s.edge, err, ok),
    )


def check_friction_cones(s: PlanSamples) -> Check:
    """Every loaded force in its cone (eq. 7) with ``f_n >= contact.f_min``, rolling ones in the
    cone narrowed by ``contact.friction_margin``, lifted fingers' forces zero; the margin is the
    least ``mu f_n - |f_t|`` [N]."""
    contact = s.cfg.contact
    mu, f_min, margin = contact.friction, contact.f_min, contact.friction_margin
    mu_cone = mu * (1.0 - margin)  # rolling cones with the plan's margin
    loaded = s.loaded  # a lifted finger's set is {0}: _lifted_forces
    fn, ftn = np.where(loaded, s.fn, np.inf), np.where(loaded, s.ftn, 0.0)
    slack = np.min(np.where(loaded, mu * fn - ftn, np.inf))
    rolling = s.mode_kf == ROLLING
    roll_slack = np.min((mu_cone * fn - ftn)[rolling]) if rolling.any() else 0.0
    lifted_ok, lifted_detail = _lifted_forces(s)
    return result(
        "friction cones",
        slack >= -TOL["cone"]
        and roll_slack >= -TOL["cone"]
        and np.min(fn) >= f_min - TOL["cone"]
        and lifted_ok,
        f"min mu f_n - |f_t| = {slack:.2e} N"
        + (
            f", rolling: min mu (1 - m) f_n - |f_t| = {roll_slack:.2e} N (m = {margin:g})"
            if margin > 0
            else ""
        )
        + f", min f_n = {np.min(fn):.3f} N (f_min {f_min:g})"
        + lifted_detail,
        slack,
    )


def _lifted_forces(s: PlanSamples) -> tuple[bool, str]:
    """Whether every lifted finger's force is zero (within ``TOL["lifted_force"]``) at every
    sample of its regrasp edge, and the friction-cone line's words on it ("" with none)."""
    if not s.lifted.any():
        return True, ""
    size = np.where(s.lifted, np.linalg.norm(s.f, axis=-1), 0.0)
    k, i = np.unravel_index(np.argmax(np.where(np.isnan(size), np.inf, size)), size.shape)
    worst, tol = size[k, i], TOL["lifted_force"]
    if worst <= tol:
        return True, f", lifted fingers: max |f| = {worst:.1e} N (must be 0, tol {tol:g})"
    return False, (
        f", lifted finger {int(i)} of edge {int(s.edge[k])} pushes with |f| = {worst:.2e} N at "
        f"sample {int(k)} (a lifted finger's force must be 0, tol {tol:g})"
    )


def check_no_slip(s: PlanSamples) -> Check:
    """A rolling contact's relative velocity ``|v_rel| <= TOL["slip_rolling"]``."""
    rolling = (s.mode_kf != SLIDING) & s.touching  # a lifted finger: at its edge's ends only
    worst = np.max(np.linalg.norm(s.v_rel, axis=-1)[rolling]) if rolling.any() else 0.0
    return result(
        "no slip (rolling)", worst <= TOL["slip_rolling"], f"max |v_rel| = {worst:.2e} m/s"
    )


def check_normal_velocity(s: PlanSamples) -> Check:
    """Every contact's normal relative velocity ``|v_n| <= TOL["slip_normal"]``."""
    v_n = np.where(s.touching, s.v_n, 0.0)
    return result(
        "normal velocity",
        np.max(np.abs(v_n)) <= TOL["slip_normal"],
        f"max |v_n| = {np.max(np.abs(v_n)):.2e} m/s",
    )


def check_sliding_friction(s: PlanSamples) -> Check:
    """Where a sliding contact slips, its friction opposes the slip and lies on the cone's edge,
    ``|f_t| = mu f_n``."""
    v_t = s.v_t
    mu, fn, ftn = s.cfg.contact.friction, s.fn, s.ftn
    slipping = (s.mode_kf == SLIDING) & (
        np.linalg.norm(v_t, axis=-1) > 10 * s.cfg.contact.slip_tol + TOL["slip_rolling"]
    )
    if not slipping.any():
        return result("sliding friction", True, "no slipping samples")
    cosang = -np.einsum("kfa,kfa->kf", s.ft, v_t)[slipping] / (
        ftn[slipping] * np.linalg.norm(v_t, axis=-1)[slipping] + 1e-300
    )
    on_edge = np.max(np.abs(ftn - mu * fn)[slipping])
    return result(
        "sliding friction",
        np.min(cosang) >= TOL["friction_angle"] and on_edge <= 1e-6 + 1e-6 * np.max(fn),
        f"{int(slipping.sum())} slipping samples: min cos(-f_t, v_t) = {np.min(cosang):.4f}, "
        f"max ||f_t| - mu f_n| = {on_edge:.1e} N",
    )
