"""Friction cones and the force-distribution solver (paper eqs. 6, 7, 10, 11, 20): the public
entry points and types.

At one instant and in one contact mode the object trajectory demands a wrench ``w`` from the
contact forces (eq. 10: ``G f = w``, palm frame) and the hand needs joint torques ``tau0`` before
contact forces are counted (eq. 11). Of the forces ``f`` (finger on object, per contact in its
contact frame: x, y tangent, z the normal into the object) that supply ``w`` within the contact
sets, the solver takes the one of least torque cost (eq. 20's integrand ``L = tau^T W tau``)::

    minimise    0.5 tau^T diag(W) tau + 0.5 eps |f|^2,      tau = tau0 + Jc^T f
    subject to  G f = w,   f_i in C_i  (i = 1..F)

- rolling contact (eq. 6): ``C_i`` the truncated cone ``{|f_t| <= mu f_z, f_min <= f_z <= f_max}``;
- sliding contact that slips, ``|slip_i| >= slip_tol`` (eq. 7, signs made physical:
  docs/friction.md, "Contact sets"): the segment ``{s u_i : f_min <= s <= f_max}`` of the cone's
  boundary ray opposite the slip, ``u_i = (-mu d_i, 1)``, ``d_i = slip_i / |slip_i|``;
- sliding contact below ``slip_tol``: not slipping, the whole truncated cone.

One program solves it, :func:`jaxmanip.kernels.friction_batch.solve_forces_batch`;
:func:`solve_forces` is that program on a batch of one. The projections onto the sets are
:mod:`jaxmanip.kernels.friction_cone`'s, the settings and answer types
:mod:`jaxmanip.kernels.friction_problem`'s (all re-exported here).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .friction_batch import solve_forces_batch
from .friction_cone import contact_set_projection as contact_set_projection
from .friction_cone import soc_projection as soc_projection
from .friction_problem import ForceSolution as ForceSolution
from .friction_problem import SolverSettings as SolverSettings

__all__ = [
    "ForceSolution",
    "SolverSettings",
    "contact_set_projection",
    "soc_projection",
    "solve_forces",
]


@jax.jit
def solve_forces(
    G: jax.Array,
    w: jax.Array,
    Jc: jax.Array,
    tau0: jax.Array,
    W: jax.Array,
    sliding: jax.Array,
    slip: jax.Array,
    settings: SolverSettings,
    active: jax.Array | bool = True,
) -> ForceSolution:
    """Least-torque contact forces for one instant and one mode (eqs. 6, 7, 10, 11, 20; the
    problem of the module docstring): :func:`~jaxmanip.kernels.friction_batch.solve_forces_batch`
    on a batch of one (docs/friction.md, "One program").

    Jitted at its own boundary (``settings``' iteration counts are static); vmap it with
    ``in_axes=(0,) * 7 + (None,)``.

    Args:
      G:       (6, n) grasp map, n = 3F (force rows, then moment rows about the object's
               reference point; column ``3i + k`` the wrench of a unit force along axis ``k``
               of contact ``i``'s frame, eq. 10).
      w:       (6,) wrench the contact forces must supply (eq. 10).
      Jc:      (n, nq) contact Jacobian, rows in the contact frames (``tau = tau0 + Jc^T f``).
      tau0:    (nq,) joint torques without contact forces (eq. 11).
      W:       (nq,) diagonal torque weights of the cost (eq. 20), ``>= 0``.
      sliding: (F,) bool, the contact mode (True: sliding).
      slip:    (F, 2) tangential velocity of the object relative to the finger at each contact,
               contact-frame x, y [m/s] (read for sliding contacts only).
      settings: :class:`SolverSettings`.
      active:  () bool; ``False`` runs no step (verdict ``False``).

    Returns:
      :class:`ForceSolution`; ``feasible`` is ``False`` for any non-finite input, an
      infeasible wrench, or an instance not settled within ``outer * inner`` steps.
    """
    args = (G, w, Jc, tau0, W, sliding, slip)
    one = [jnp.asarray(a)[None] for a in args]
    sol = solve_forces_batch(*one, settings, jnp.asarray(active, bool)[None])
    return jax.tree.map(lambda a: a[0], sol)
