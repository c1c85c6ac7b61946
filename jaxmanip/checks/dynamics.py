"""The equations of motion re-evaluated from the samples: the object's Newton-Euler equations
(eq. 10) and the hand's (eq. 11), accelerations by the checker's differences
(docs/checking.md, "Eq. 11 within what the samples resolve"). Host-side."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels import dynamics
from ..kernels import shape as shapes
from .common import TOL, Check, result
from .differences import POINTS, sample_derivative
from .samples import PlanSamples, finger_jacobians

if TYPE_CHECKING:
    from ..kernels.hand import HandModel


def check_object_newton_euler(s: PlanSamples) -> Check:
    """Newton-Euler of the object (eq. 10): the contact forces, gravity and the object's
    accelerations balance within ``TOL["force_balance"]`` and ``TOL["moment_balance"]``."""
    m, w = s.cfg.object.mass, s.w_obj
    I_body = np.asarray(shapes.inertia(s.shape, m))
    Iw = np.einsum("kab,bc,kdc->kad", s.R, I_body, s.R)
    f = s.f_load  # a lifted finger pushes with nothing
    res_f = f.sum(1) + m * s.g - m * s.a_obj
    res_m = np.cross(s.r, f).sum(1) - (
        np.einsum("kab,kb->ka", Iw, s.alpha_obj) + np.cross(w, np.einsum("kab,kb->ka", Iw, w))
    )
    return result(
        "object Newton-Euler",
        np.max(np.abs(res_f)) <= TOL["force_balance"]
        and np.max(np.abs(res_m)) <= TOL["moment_balance"],
        f"max force residual {np.max(np.abs(res_f)):.2e} N, moment {np.max(np.abs(res_m)):.2e} N m",
    )


def check_hand_dynamics(s: PlanSamples) -> Check:
    """Eq. (11), ``tau = M qdd + C qd + g_H + sum J_i^T f_i``, per sample within
    ``hand_dynamics_rtol |tau_ref| + 2 u``: u the spread of the torques of the five- and
    nine-sample qdd about the seven-sample one's, which must stay within
    ``hand_dynamics_spread`` of the torques."""
    qdd_list = [sample_derivative(s.qd, s.t, s.edge, p) for p in (POINTS, POINTS - 2, POINTS + 2)]
    tau_ref, tau_ref5, tau_ref9 = _hand_torques(s, qdd_list)
    err = np.linalg.norm(s.tau - tau_ref, axis=1)
    scale = np.maximum(np.linalg.norm(tau_ref, axis=1), TOL["hand_dynamics_atol"])
    # M (qdd - qdd5), M (qdd - qdd9): the spread of the fits, the differences' own uncertainty
    unc = np.maximum(*(np.linalg.norm(tau_ref - x, axis=1) for x in (tau_ref5, tau_ref9)))
    tol = TOL["hand_dynamics_rtol"] * scale + 2 * unc + TOL["hand_dynamics_atol"]
    k = int(np.argmax(err / tol))
    spread = unc / scale
    resolved = float(np.max(spread)) <= TOL["hand_dynamics_spread"]
    return result(
        "hand dynamics (eq. 11)",
        bool(np.all(err <= tol)) and resolved,
        f"max |tau - tau_ref| / |tau_ref| = {np.max(err / scale):.1e}, worst against its "
        f"tolerance at sample {k} (edge {int(s.edge[k])}): {err[k] / scale[k]:.1e} <= "
        f"{TOL['hand_dynamics_rtol']:g} + 2 x {spread[k]:.1e} (the spread of the {POINTS - 2}- to "
        f"{POINTS + 2}-sample qdd); the spread at most {np.max(spread):.1e} of |tau| (must be <= "
        f"{TOL['hand_dynamics_spread']:g}: samples that resolve the motion); tau_ref = M qdd + C qd "
        f"+ g_H + J^T f, qdd by {POINTS}-sample differences of qd",
    )


def _hand_torques(s: PlanSamples, qdd_list) -> list[np.ndarray]:
    """(K, J) ``M qdd + C qd + g_H + sum J_i^T f_i`` for each qdd (K, J) of ``qdd_list``."""
    g = jnp.asarray(s.g)
    q, qd = jnp.asarray(s.q), jnp.asarray(s.qd)
    others = tuple(jnp.asarray(v) for v in (s.Rl, s.pl, s.c, s.f_load))  # lifted: J^T 0
    return [
        np.asarray(_hand_torque(s.model, g, q, qd, jnp.asarray(a_), *others)) for a_ in qdd_list
    ]


@jax.jit
def _hand_torque(model: HandModel, g, q, qd, qdd, Rl, pl, c, f):
    """(K, J) ``M qdd + C qd + g_H + sum J_i^T f_i`` per sample (jitted once: the hand model
    an argument)."""

    def one(qk, qdk, qddk, Rk, pk, ck, fk_):
        tau0 = dynamics.inverse_dynamics(model, qk, qdk, qddk, g)
        for i, J in enumerate(finger_jacobians(model, Rk, pk, ck)):
            tau0 = tau0 + J.T @ fk_[i]
        return tau0

    return jax.vmap(one)(q, qd, qdd, Rl, pl, c, f)
