"""Damped Gauss-Newton: the one least-squares iteration of the planner's inverse kinematics.

The grasp's IK (:func:`jaxmanip.planning.grasp.solve_ik`) and its joint solve over the hand and
the object's position (:func:`jaxmanip.planning.grasp.resolve_task`), the goal's touch IK
(:func:`jaxmanip.planning.goal.touch_ik`) and the regrasp's touchdown
(:func:`jaxmanip.planning.regrasp.touchdown`) all take steps ``x <- x - (H + lambda I)^-1 J^T r``,
``H = J^T J``, on a residual r(x) and its Jacobian J (forward-mode autodiff). They differ only
in their residual, their damping lambda, the linear solve, which variables move and whether
the step is projected onto bounds: the parameters of :func:`damped_step` and
:func:`damped_gauss_newton` (docs/local_planner.md, "Damped Gauss-Newton").

:func:`touch_residual` is the goal's and the touchdown's residual. Pure and traceable (not
jitted here: the callers jit at their boundaries).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels.contact import contact_state
from ..kernels.linalg import spd_solve

# lambda = FLOOR + SCALE tr(H) / n min(1, |r|^2): damped far from a zero residual, Gauss-Newton
# near one (the IKs' damping)
FLOOR = 1e-9
SCALE = 1e-3


class Linearization(NamedTuple):
    """A residual at x and its Jacobian: r (m,), Jr (m, n), H = Jr^T Jr (n, n)."""

    r: jnp.ndarray
    Jr: jnp.ndarray
    H: jnp.ndarray


def linearize(residual: Callable, x, mask=None) -> Linearization:
    """r = residual(x) (m,) and its Jacobian (m, n) by ``jax.jacfwd`` (columns of the variables
    outside ``mask`` (n,) zeroed when given), with H = Jr^T Jr."""
    r = residual(x)
    Jr = jax.jacfwd(residual)(x)
    if mask is not None:
        Jr = Jr * mask[None, :]
    return Linearization(r, Jr, Jr.T @ Jr)


def trace_damping(lin: Linearization, mask=None, floor=FLOOR, scale=SCALE):
    """The IKs' lambda (): ``floor + scale tr(H) / n min(1, |r|^2)``, n the variables that
    move (all, or those of ``mask`` (n,), at least 1)."""
    n = lin.H.shape[0] if mask is None else jnp.maximum(jnp.sum(mask), 1.0)
    return floor + scale * jnp.trace(lin.H) / n * jnp.minimum(1.0, lin.r @ lin.r)


def damped_step(lin: Linearization, damping, solve: Callable = spd_solve, mask=None):
    """The step dx (n,) = (H + damping I)^-1 Jr^T r; with ``mask`` (n,) (1.0 on the variables
    that move) the others get a unit diagonal and a zero step. ``solve(A, b)``: the linear
    solve (default :func:`jaxmanip.kernels.linalg.spd_solve`; ``jnp.linalg.solve`` also fits)."""
    H = lin.H
    diag = damping if mask is None else damping + (1 - mask)
    dx = solve(H + diag * jnp.eye(H.shape[0], dtype=H.dtype), lin.Jr.T @ lin.r)
    return dx if mask is None else mask * dx


def damped_gauss_newton(
    residual: Callable,
    x0,
    iterations: int,
    *,
    solve: Callable = spd_solve,
    mask=None,
    lower=None,
    upper=None,
    floor=FLOOR,
    scale=SCALE,
):
    """x (n,) after ``iterations`` (static) damped Gauss-Newton steps on ``residual`` from x0
    (n,), each damped by :func:`trace_damping` (``floor``, ``scale``) and solved by ``solve``;
    only the variables of ``mask`` (n,) 1.0 move when given; each iterate clipped to
    [``lower``, ``upper``] (n,) when given (a projected step). No convergence test: the
    callers judge the answer (their residual, their checks)."""

    def step(_, x):
        lin = linearize(residual, x, mask)
        x = x - damped_step(lin, trace_damping(lin, mask, floor, scale), solve, mask)
        return x if lower is None else jnp.clip(x, lower, upper)

    return jax.lax.fori_loop(0, iterations, step, x0)


# a round tip touches anywhere on its cap: the touch IK draws its contact toward the cap's centre
# with this weight against a plate's 1, so the posture stays near its start (docs/design.md,
# "Round fingertips")
ROUND_TIP_UV_WEIGHT = 0.1


def touch_residual(model, radii, q0, x, R, finger=None, mask=None):
    """The touch IK's residual of q (J,): ``(1e3 gap, w uv, 1e-2 (q - q0))``, the plates on the
    object (at (x, R)) at their face centres (a round tip drawn toward its cap's centre, w =
    ROUND_TIP_UV_WEIGHT; a plate w = 1), near q0 (J,); of one ``finger`` () int when given, its
    regularisation over the joints of ``mask`` (J,) float alone."""
    w = np.where(np.asarray(model.round_tips, bool), ROUND_TIP_UV_WEIGHT, 1.0)[:, None]
    plates = not any(model.round_tips)

    def residual(q):
        cs = contact_state(model, radii, q, x, R)
        uv = cs.uv if plates else cs.uv * jnp.asarray(w, cs.uv.dtype)
        if finger is None:
            return jnp.concatenate([1e3 * cs.gap, uv.reshape(-1), 1e-2 * (q - q0)])
        return jnp.concatenate([1e3 * cs.gap[finger][None], uv[finger], 1e-2 * mask * (q - q0)])

    return residual
