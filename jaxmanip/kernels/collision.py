"""Collision geometry of the clearance check (Reason.COLLISION, not in the paper; docs/design.md,
"The local planner"): exact distances between segments and between rectangles, the plates of
every two fingers (their two large faces), a separating-axis lower bound that clears most
samples cheaply, and the batched plate check REACHABLE runs (docs/kernels.md, "Clearance
geometry").

Pure functions of arrays and the static hand model, traceable, not jitted here (their jitted
callers: the local planner's geometric checks, :mod:`jaxmanip.planning.instant`; the regrasp
edge, :mod:`jaxmanip.planning.regrasp`; and ``jaxmanip check``, :mod:`jaxmanip.checks.hand`);
:func:`plate_pairs` is host-side (it fixes shapes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import fingertip
from .hand import HandModel, plate_boxes, plate_half_size
from .linalg import safe_normalize
from .shape import as_shape, support_reach


def segment_distance(p1, q1, p2, q2):
    """Distance between the segments [p1, q1] and [p2, q2] (..., 3) -> (...): the closest points
    with both parameters clamped to [0, 1] (Ericson, Real-Time Collision Detection 5.1.9).
    Part of the clearance check (Reason.COLLISION; not in the paper). Traceable, not jitted
    here; broadcasts over leading axes."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = jnp.sum(d1 * d1, -1)
    e = jnp.sum(d2 * d2, -1)
    b = jnp.sum(d1 * d2, -1)
    c = jnp.sum(d1 * r, -1)
    f = jnp.sum(d2 * r, -1)
    tiny = jnp.finfo(r.dtype).tiny
    denom = a * e - b * b
    parallel = denom <= 1e-12 * a * e
    s = jnp.where(parallel, 0.0, jnp.clip((b * f - c * e) / jnp.where(parallel, 1.0, denom), 0, 1))
    t = (b * s + f) / jnp.maximum(e, tiny)
    s = jnp.where(t < 0, jnp.clip(-c / jnp.maximum(a, tiny), 0, 1), s)
    s = jnp.where(t > 1, jnp.clip((b - c) / jnp.maximum(a, tiny), 0, 1), s)
    t = jnp.clip(t, 0, 1)
    d = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
    return jnp.sqrt(jnp.sum(d * d, -1))


def _point_rect_distance(p, c, axes, half):
    """Distance from points p (..., 3) to the rectangle centred at c (3,) with in-plane axes
    axes[0], axes[1] and normal axes[2] (rows of (3, 3)), half extents half (2,)."""
    local = jnp.einsum("ka,...a->...k", axes, p - c)
    out = jnp.maximum(jnp.abs(local[..., :2]) - half, 0.0)
    return jnp.sqrt(jnp.sum(out * out, -1) + local[..., 2] ** 2)


def _segment_crosses_rect(p, q, c, axes, half):
    """Whether the segments [p, q] (..., 3) pass through the rectangle (as in
    :func:`_point_rect_distance`) across its plane."""
    wp = jnp.einsum("a,...a->...", axes[2], p - c)
    wq = jnp.einsum("a,...a->...", axes[2], q - c)
    across = (wp * wq <= 0) & (wp != wq)
    s = wp / jnp.where(across, wp - wq, 1.0)
    x = p + s[..., None] * (q - p)
    uv = jnp.einsum("ka,...a->...k", axes[:2], x - c)
    return across & jnp.all(jnp.abs(uv) <= half, -1)


def rect_distance(ca, axes_a, half_a, cb, axes_b, half_b):
    """Exact distance between two rectangles in space (0 where they intersect): centre (3,),
    rows of axes (3, 3) the two in-plane axes and the normal, half extents (2,). The closest
    points of two convex polygons are a vertex and a face or two edges, and intersecting ones
    have an edge of one crossing the other. Returns () in the inputs' dtype. Part of the
    clearance check (Reason.COLLISION; not in the paper). Traceable, not jitted here."""

    def corners(c, axes, half):
        sgn = jnp.asarray([[1, 1], [-1, 1], [-1, -1], [1, -1]], c.dtype)
        return c + (sgn * half) @ axes[:2]

    va, vb = corners(ca, axes_a, half_a), corners(cb, axes_b, half_b)
    ea, eb = jnp.roll(va, -1, axis=0), jnp.roll(vb, -1, axis=0)
    d_edges = segment_distance(va[:, None], ea[:, None], vb[None], eb[None])  # (4, 4)
    d_vert = jnp.minimum(
        jnp.min(_point_rect_distance(va, cb, axes_b, half_b)),
        jnp.min(_point_rect_distance(vb, ca, axes_a, half_a)),
    )
    crossing = jnp.any(_segment_crosses_rect(va, ea, cb, axes_b, half_b)) | jnp.any(
        _segment_crosses_rect(vb, eb, ca, axes_a, half_a)
    )
    return jnp.where(crossing, 0.0, jnp.minimum(jnp.min(d_edges), d_vert))


def plate_pairs(model: HandModel) -> tuple:
    """Index pairs (a, b), a < b, of the plates of different fingers: a tuple of (int, int),
    F (F - 1) / 2 of them on a hand of plates; round tips are in no pair (their spheres are
    balls among the clearance points, :func:`jaxmanip.planning.params.body_points`). Host-side
    (static: it fixes :func:`plate_distances`' shape)."""
    flat = [f for f in range(model.n_fingers) if not model.round_tips[f]]
    return tuple((a, b) for i, a in enumerate(flat) for b in flat[i + 1 :])


def plate_distances(model: HandModel, link_R, link_p):
    """Distances (len(plate_pairs),) between the plates of every two fingers at link frames
    ``link_R`` (J, 3, 3), ``link_p`` (J, 3): exact, between each plate's two large faces (the
    contact face and the one behind it, each a rectangle), the least of the four face pairs
    (why exact: docs/kernels.md, "Clearance geometry"). Part of the clearance check
    (Reason.COLLISION; not in the paper). Traceable, not jitted here."""
    pairs = plate_pairs(model)
    if not pairs:
        return jnp.zeros((0,), link_p.dtype)
    dt = link_p.dtype
    Rb, pb = plate_boxes(model, link_R, link_p)  # (F, 3, 3), (F, 3)
    size = jnp.asarray(model.plate_size, dt)
    axes = jnp.swapaxes(Rb, -1, -2)  # rows: plate x, y, z (face normal) in {U}
    half = plate_half_size(model, dtype=dt)
    hz = size[:, 2] / 2
    centres = jnp.stack([pb + hz[:, None] * axes[:, 2], pb - hz[:, None] * axes[:, 2]], 1)
    ia = np.asarray([a for a, _ in pairs for _ in range(4)])
    ib = np.asarray([b for _, b in pairs for _ in range(4)])
    sa = np.asarray([0, 0, 1, 1] * len(pairs))
    sb = np.asarray([0, 1, 0, 1] * len(pairs))
    d = jax.vmap(rect_distance)(
        centres[ia, sa], axes[ia], half[ia], centres[ib, sb], axes[ib], half[ib]
    )
    return jnp.min(d.reshape(len(pairs), 4), axis=1)


def plate_separation_bound(model: HandModel, link_R, link_p):
    """Lower bounds (len(plate_pairs),) on the distances of :func:`plate_distances`, at link
    frames link_R (J, 3, 3), link_p (J, 3): the separating-axis gap of the two plate boxes
    (both faces :func:`plate_distances` measures lie on the box), the most over seven axes (the
    line between the box centres and each box's three axes); the gap of two convex sets along
    any unit axis is at most their distance. Traceable."""
    pairs = plate_pairs(model)
    dt = link_p.dtype
    if not pairs:
        return jnp.zeros((0,), dt)
    ia = np.asarray([a for a, _ in pairs], dtype=int)
    ib = np.asarray([b for _, b in pairs], dtype=int)
    Rb, centre = plate_boxes(model, link_R, link_p)  # (F, 3, 3), (F, 3)
    half = jnp.asarray(model.plate_size, dt) / 2  # (F, 3)
    d = centre[ib] - centre[ia]  # (P, 3)
    line = safe_normalize(d)[:, None, :]  # (P, 1, 3)
    axes = jnp.concatenate([line, jnp.swapaxes(Rb[ia], 1, 2), jnp.swapaxes(Rb[ib], 1, 2)], 1)
    extent = lambda R, h: jnp.sum(jnp.abs(jnp.einsum("pkx,pxi->pki", axes, R)) * h[:, None], -1)  # noqa: E731
    gap = jnp.abs(jnp.einsum("pkx,px->pk", axes, d)) - extent(Rb[ia], half[ia])
    gap = gap - extent(Rb[ib], half[ib])  # (P, 7)
    return jnp.max(gap, axis=-1)


def plates_clear(model: HandModel, clearance, link_R, link_p, live=None):
    """Whether the plates of every two fingers are ``clearance`` apart, for a batch of B
    instants: link frames link_R (B, J, 3, 3), link_p (B, J, 3) -> (B,) bool, sample by sample
    the answer of ``plate_distances(...) >= clearance`` (True, unchecked, where ``live`` (B,)
    bool is False: samples whose answer the caller does not read).

    :func:`plate_separation_bound` first, for all samples (it decides only with a margin of
    ``1e3 eps`` above ``clearance``); the exact :func:`plate_distances` only for the live
    samples it does not clear, gathered ``min(B, max(8, B // 64))`` at a time and scattered
    back (docs/kernels.md, "Clearance geometry"). Traceable, not jitted here (REACHABLE's
    geometric checks and the regrasp edge's call it)."""
    B = link_p.shape[0]
    if not plate_pairs(model):
        return jnp.ones((B,), bool)
    bound = jax.vmap(lambda R, p: plate_separation_bound(model, R, p))(link_R, link_p)
    # a margin well above the exact distances' round-off (coordinates of order 1 m): the bound
    # decides only where the exact check would agree, in float32 too
    margin = 1e3 * jnp.finfo(link_p.dtype).eps
    need = ~jnp.all(bound > clearance + margin, axis=-1)  # NaN: needs the exact answer too
    if live is not None:
        need = need & live
    cap = min(B, max(8, B // 64))
    order = jnp.argsort(~need, stable=True)  # the samples that need it first
    rounds = (jnp.sum(need) + cap - 1) // cap

    def round_(r, ok):
        idx = jax.lax.dynamic_slice(order, (jnp.minimum(r * cap, B - cap),), (cap,))
        d = jax.vmap(lambda R, p: plate_distances(model, R, p))(link_R[idx], link_p[idx])
        return ok.at[idx].set(jnp.where(need[idx], jnp.all(d >= clearance, -1), ok[idx]))

    return jax.lax.fori_loop(0, rounds, round_, jnp.ones((B,), bool))


def plate_object_gap(model: HandModel, obj, x_O, R_O, link_R, link_p):
    """Lower bounds (F,) on each plate's distance to the object (``obj``: a
    :class:`jaxmanip.kernels.shape.ObjectShape` or an ellipsoid's semi-axes (3,), posed at
    ``x_O`` (3,), ``R_O`` (3, 3)), at link frames ``link_R`` (J, 3, 3), ``link_p`` (J, 3): the
    separating-axis gap of the plate box and the object, the most over four axes (the plate's
    three axes, and the line from the object's centre to the box's) of
    ``min_box d.x - max_object d.x`` (the object's support function), d pointed from the object toward the box. A lower
    bound of the signed distance: ``g >= -eps`` proves the plate at most eps into the object,
    ``g > 0`` proves it clear by g, a low bound proves nothing; a plate touching with its
    contact face (the box's nearest side) gives 0; the centre line is left out where the two
    centres coincide (docs/kernels.md, "Clearance geometry"). For a lifted finger (finger
    gaiting, :mod:`jaxmanip.planning.regrasp`), whose plate the link-point checks leave out.
    A round tip's entry is its sphere's exact gap to the object
    (:func:`jaxmanip.kernels.fingertip.sphere_contacts`), not its bounding box's: the box's
    corners reach into the object while the sphere touches it. Traceable."""
    dt = link_p.dtype
    Rb, centre = plate_boxes(model, link_R, link_p)  # (F, 3, 3), (F, 3)
    if any(model.round_tips):
        r = jnp.asarray(model.tip_radius, dt)
        sphere_gap = fingertip.sphere_contacts(as_shape(obj, dt), x_O, R_O, centre, Rb, r)[2]
        if all(model.round_tips):
            return sphere_gap
        return jnp.where(
            jnp.asarray(model.round_tips), sphere_gap, _box_gap(model, obj, x_O, R_O, Rb, centre)
        )
    return _box_gap(model, obj, x_O, R_O, Rb, centre)


def _box_gap(model: HandModel, obj, x_O, R_O, Rb, centre):
    """:func:`plate_object_gap` of every finger taken as a plate box (F,)."""
    dt = centre.dtype
    half = jnp.asarray(model.plate_size, dt) / 2  # (F, 3)
    line = safe_normalize(centre - x_O)[:, None, :]  # (F, 1, 3)
    axes = jnp.concatenate([line, jnp.swapaxes(Rb, 1, 2)], 1)  # (F, 4, 3) rows
    s = jnp.sign(jnp.einsum("fkx,fx->fk", axes, centre - x_O))  # point each from object to box
    d = axes * jnp.where(s == 0, 1.0, s)[..., None]
    box_lo = jnp.einsum("fkx,fx->fk", d, centre) - jnp.sum(
        jnp.abs(jnp.einsum("fkx,fxi->fki", d, Rb)) * half[:, None, :], -1
    )
    local = jnp.einsum("xa,fkx->fka", R_O, d)  # the axes in the object frame
    reach = support_reach(as_shape(obj, dt), local)
    ell_hi = jnp.einsum("fkx,x->fk", d, x_O) + reach
    gap = box_lo - ell_hi
    # the centre line is no axis when the box's centre is the object's (it proves nothing there)
    degenerate = jnp.sum(jnp.square(centre - x_O), -1) == 0
    gap = gap.at[:, 0].set(jnp.where(degenerate, -jnp.inf, gap[:, 0]))
    return jnp.max(gap, axis=-1)
