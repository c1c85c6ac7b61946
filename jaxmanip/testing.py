"""Random instances shared by the tests and the benchmarks (host-side numpy; JAX only in
:func:`force_arguments`).

A *force instance* is one friction-cone force-distribution problem (eqs. 6, 7) with a known
solution: contacts on an ellipsoid of semi-axes ``radii``, inward normals, random tangent
frames, and an object wrench ``w = G f*`` made from forces ``f*`` strictly inside the contact
sets (rolling: inside the cone; sliding: on the Coulomb ray opposite the slip). It is a dict
of numpy arrays, F contacts and nq joints:

  G (6, 3F)      grasp map; block i = [R_i; [p_i]x R_i] (contact frame R_i, point p_i in {O})
  w (6,)         object wrench the contacts must supply
  Jc (3F, nq)    contact Jacobian (block-diagonal per finger when ``block``)
  tau0 (nq,)     joint torques without contact forces; W (nq,) torque weights (> 0)
  sliding (F,)   bool pattern; slip (F, 2) tangential slip velocity in the contact frame
  f_star (3F,)   the forces ``w`` was built from (contact frames, z along the inward normal)

:func:`force_arguments` stacks a list of them into the solver's positional arguments
(``FORCE_KEYS`` order: G, w, Jc, tau0, W, sliding, slip). :func:`make_infeasible` turns one
into a problem without solution, in one of five ways; :func:`mixed_instances` makes a seeded
list of them all (feasible and infeasible, rolling and sliding).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "FORCE_KEYS",
    "force_arguments",
    "force_instance",
    "grasp_map",
    "make_infeasible",
    "mixed_instances",
    "skew",
]

FORCE_KEYS = ("G", "w", "Jc", "tau0", "W", "sliding", "slip")


def skew(p) -> np.ndarray:
    """``[p]x`` (3, 3): ``skew(p) @ v == cross(p, v)``."""
    return np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]], dtype=float)


def grasp_map(rng: np.random.Generator, radii, F: int = 3) -> np.ndarray:
    """G (6, 3F): F contacts spread in azimuth on the ellipsoid ``radii`` (elevations -57..17
    deg), inward normals as contact z axes, random tangent frames."""
    A2 = np.diag(np.asarray(radii, dtype=float)) ** 2
    az0 = rng.uniform(0, 2 * np.pi)
    blocks = []
    for i in range(F):
        az = az0 + 2 * np.pi * i / F + rng.normal(0, 0.2)
        el = rng.uniform(-1.0, 0.3)
        n_out = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        p = A2 @ n_out / np.sqrt(n_out @ A2 @ n_out)  # surface point with outward normal n_out
        z = -n_out
        a = rng.normal(size=3)
        x = a - (a @ z) * z
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z], axis=1)
        blocks.append(np.vstack([R, skew(p) @ R]))
    return np.hstack(blocks)


def force_instance(
    rng: np.random.Generator,
    radii,
    mu: float,
    sliding=None,
    slipping: bool = True,
    block: bool = False,
    nq: int = 9,
    F: int = 3,
) -> dict:
    """A feasible force instance (module docstring) with ``w = G f*``, f* strictly inside the
    contact sets of friction coefficient ``mu``.

    ``sliding``: None (all rolling), a contact index, or an (F,) bool pattern. ``slipping``:
    sliding contacts get a slip velocity (else sliding without slip, which is rolling).
    ``block``: finger i's nq / F joints move contact i only, as on the paper's hand."""
    G = grasp_map(rng, radii, F)
    Jc = rng.normal(0, 0.15, (3 * F, nq))
    if block:
        Jc = Jc * np.kron(np.eye(F), np.ones((3, nq // F)))
    pattern = np.zeros(F, bool)
    if sliding is not None and np.ndim(sliding) == 0:
        pattern[int(sliding)] = True
    elif sliding is not None:
        pattern[:] = np.asarray(sliding, bool)
    slip = np.zeros((F, 2))
    if slipping:
        for k in np.flatnonzero(pattern):
            slip[k] = rng.normal(size=2) * rng.uniform(0.01, 0.1)
    fs = []
    for i in range(F):
        fz = rng.uniform(0.5, 8.0)
        if pattern[i] and slipping:
            d = slip[i] / np.linalg.norm(slip[i])
            fs.append(np.r_[-mu * d * fz, fz])
        else:
            ang, r = rng.uniform(0, 2 * np.pi), rng.uniform(0, 0.9) * mu * fz
            fs.append(np.r_[r * np.cos(ang), r * np.sin(ang), fz])
    f_star = np.concatenate(fs)
    return dict(
        G=G,
        w=G @ f_star,
        Jc=Jc,
        tau0=rng.normal(0, 0.5, nq),
        W=rng.uniform(0.5, 2.0, nq),
        sliding=pattern,
        slip=slip,
        f_star=f_star,
    )


def make_infeasible(rng: np.random.Generator, inst: dict, kind: int) -> dict:
    """``inst`` changed (in place, and returned) into a problem without solution, or one very
    likely so (kind 4; callers that need certainty measure the distance to feasibility):

    0: 6-15x the wrench (more force than f_max allows); 1: the wrench reversed (the fingers
    would have to pull); 2: a tangential load the cones cannot take; 3: a sliding contact's
    friction pointing the wrong way (kind 0 when no contact slides); 4: a 5 % random change
    of the wrench (a sliding mode leaves a thin feasible set)."""
    if kind == 1:
        inst["w"] = -inst["w"]
    elif kind == 2:
        t = np.zeros(6)
        t[:3] = rng.normal(size=3)
        inst["w"] = inst["w"] + 40 * t / np.linalg.norm(t)
    elif kind == 3 and inst["sliding"].any():
        i = int(np.argmax(inst["sliding"]))
        f = inst["f_star"].copy()
        f[3 * i : 3 * i + 2] *= -1
        inst["w"] = inst["G"] @ f
    elif kind == 4:
        delta = rng.normal(size=6)
        inst["w"] = inst["w"] + 0.05 * np.linalg.norm(inst["w"]) * delta / np.linalg.norm(delta)
    else:
        inst["w"] = inst["w"] * rng.uniform(6, 15)
    return inst


def mixed_instances(
    seed: int, count: int, radii=(0.2, 0.2, 0.16), mu: float = 0.5, F: int = 3, nq: int = 9
) -> list[dict]:
    """``count`` force instances from ``default_rng(seed)``: a third infeasible (every kind of
    :func:`make_infeasible` in turn), a sliding finger in three of four (slipping in four of
    five), half with block Jacobians."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        slide = None if k % 4 == 0 else int(rng.integers(F))
        inst = force_instance(
            rng, radii, mu, slide, slipping=k % 5 != 1, block=k % 2 == 0, nq=nq, F=F
        )
        if k % 3 == 2:
            inst = make_infeasible(rng, inst, (k // 3) % 5)
        out.append(inst)
    return out


def force_arguments(insts, dtype=np.float64) -> list:
    """The solver's arguments (``FORCE_KEYS`` order) for a list of B instances, stacked along a
    leading axis as jax arrays (``sliding`` bool, the rest ``dtype``): G (B, 6, 3F), w (B, 6),
    ... (vmap the solver over axis 0; for one instance, ``[a[0] for a in force_arguments([i])]``)."""
    import jax.numpy as jnp

    out = []
    for k in FORCE_KEYS:
        a = np.stack([np.asarray(i[k]) for i in insts])
        out.append(jnp.asarray(a if k == "sliding" else a.astype(dtype)))
    return out
