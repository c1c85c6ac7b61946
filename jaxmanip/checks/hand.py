"""The hand's checks: clearance (finger against finger, links against the object, a lifted
plate against the object; docs/design.md, "The local planner"), joint limits and
torque limits. Host-side."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels import shape as shapes
from ..kernels.collision import plate_distances, plate_object_gap
from ..planning.params import body_points, finger_radius, object_reach
from .common import Check, result
from .samples import PlanSamples

if TYPE_CHECKING:
    from ..kernels.hand import HandModel


def check_clearance(s: PlanSamples) -> Check:
    """As the planner checks it: the plates of different fingers (exact face distances) and the
    point samples of the links between fingers at least ``contact.clearance`` apart, the links'
    points outside the object's level set ``1 + clearance / max(radii)``, and a lifted plate out
    of the object (:func:`_lifted_plates_clear`)."""
    model, Rl, pl = s.model, s.Rl, s.pl
    clr = s.cfg.contact.clearance
    d_plates = np.asarray(_plate_distances(model, jnp.asarray(Rl), jnp.asarray(pl))).reshape(
        len(s.t), -1
    )
    links, pts_local, finger, on_obj, between, radius = body_points(model)
    pts = np.einsum("kpab,pb->kpa", Rl[:, links], pts_local) + pl[:, links]
    ia, ib = np.nonzero(
        between[:, None]
        & between[None]
        & (finger[:, None] != finger[None])
        & np.triu(np.ones((len(links),) * 2, dtype=bool), 1)
    )
    tip = finger_radius(on_obj, radius)
    d_pts = np.linalg.norm(pts[:, ia] - pts[:, ib], axis=-1) - tip[ia] - tip[ib]
    d_plates_min = np.min(d_plates, initial=np.inf)
    d_fingers = min(d_plates_min, np.min(d_pts, initial=np.inf))
    obj_local = np.einsum("kba,kpb->kpa", s.R, pts[:, on_obj] - s.x[:, None, :])
    lvl_links = np.asarray(shapes.level(s.shape, jnp.asarray(obj_local)))
    lvl_links = lvl_links - object_reach(radius[on_obj], clr) / np.max(
        s.radii
    )  # a ball's near side
    lvl_min = np.min(lvl_links, initial=np.inf)
    lifted_ok, lifted_detail = _lifted_plates_clear(s)
    return result(
        "clearance",
        d_fingers >= clr - 1e-9 and lvl_min >= 1.0 + clr / np.max(s.radii) - 1e-9 and lifted_ok,
        f"min finger-finger distance {d_fingers * 1000:.1f} mm (plates {d_plates_min * 1000:.1f} mm), "
        f"links vs object: min level {lvl_min:.4f} (clearance {clr * 1000:g} mm)" + lifted_detail,
    )


def _lifted_plates_clear(s: PlanSamples) -> tuple[bool, str]:
    """Whether each lifted plate stays out of the object between its regrasp edge's ends:
    :func:`~jaxmanip.kernels.collision.plate_object_gap` >= -``contact.gap_tol`` (a lower bound
    of the distance, 0 touching; a contact's own tolerance), and the clearance line's words on it
    ("" with no such sample). The lifted plate's start and touchdown are contacts, checked as
    such."""
    free = ~s.touching
    if not free.any():
        return True, ""
    gap_tol = s.cfg.contact.gap_tol
    gap = np.asarray(
        _plate_object_gaps(s.model, s.shape, *(jnp.asarray(a) for a in (s.x, s.R, s.Rl, s.pl)))
    )
    gap = np.where(free, gap, np.inf)
    k, i = np.unravel_index(np.argmin(np.where(np.isnan(gap), -np.inf, gap)), gap.shape)
    worst = gap[k, i]
    where = f"finger {int(i)}, sample {int(k)} of edge {int(s.edge[k])}"
    return bool(worst >= -gap_tol), (
        f", lifted plates vs object: min gap bound {worst * 1000:.3g} mm at {where} (must be >= "
        f"-gap_tol = {-gap_tol * 1000:g} mm)"
    )


def check_joint_limits(s: PlanSamples) -> Check:
    """Every joint within its limits; the margin is the least distance to one [rad]."""
    q, lo, hi = s.q, np.asarray(s.model.lower), np.asarray(s.model.upper)
    margin = np.min(np.minimum(q - lo, hi - q))
    return result(
        "joint limits",
        np.all((q >= lo - 1e-9) & (q <= hi + 1e-9)),
        f"min margin {margin:.3f} rad",
        margin,
    )


def check_torque_limits(s: PlanSamples) -> Check:
    """Every torque within its effort less ``hand.effort_margin``; the margin is
    1 - the largest ``|tau|`` / effort."""
    eff = np.asarray(s.model.effort)
    scale = 1.0 - s.cfg.hand.effort_margin  # the plan's declared headroom
    ratio = np.max(np.abs(s.tau) / eff)
    return result(
        "torque limits",
        np.all(np.abs(s.tau) <= scale * eff + 1e-9),
        f"max |tau|/effort = {ratio:.3f}" + (f" (planned within {scale:g})" if scale < 1 else ""),
        1.0 - ratio,
    )


# the per-sample kernels, jitted once (the hand model an argument, as in .samples)


@jax.jit
def _plate_distances(model: HandModel, Rl, pl):
    """(K, P) the distances between the plates of different fingers, per sample."""
    return jax.vmap(lambda a, b: plate_distances(model, a, b))(Rl, pl)


@jax.jit
def _plate_object_gaps(model: HandModel, radii, x, R, Rl, pl):
    """(K, F) the separating-axis lower bounds of each plate's distance to the object."""
    return jax.vmap(lambda a, b, c, d: plate_object_gap(model, radii, a, b, c, d))(x, R, Rl, pl)
