"""The task's two poses, X_init and X_goal, from a config (the paper's section IV task).

Host-side (numpy and Python; not traceable).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from ..config import Config
from ..errors import JaxmanipError
from ..kernels import geometry


def initial_pose(cfg: Config, dtype=jnp.float64):
    """(x_init (3,), R_init (3,3)) of the object, from ``task``, as ``dtype`` arrays (host-side);
    ``cfg`` must be resolved (:func:`jaxmanip.planning.grasp.resolve_task`) when it leaves
    ``task.init_position`` out."""
    if cfg.task.init_position is None:
        raise JaxmanipError(
            f"{cfg.path}: task.init_position is not set: call "
            "jaxmanip.planning.grasp.resolve_task(cfg, model) first, which takes it from the "
            "grasp solve"
        )
    qw = jnp.asarray(cfg.task.init_quaternion, dtype)
    return jnp.asarray(cfg.task.init_position, dtype), geometry.matrix_from_quat_wxyz(
        qw / jnp.linalg.norm(qw)
    )


def goal_pose(cfg: Config, dtype=jnp.float64):
    """(x_goal (3,), R_goal (3, 3)), host-side: R_goal = R_init exp(phi k^) with k the unit
    ``task.goal_axis`` and phi ``task.goal_angle_deg``, x_goal = x_init + ``task.goal_translation``
    (the paper's section IV task)."""
    x0, R0 = initial_pose(cfg, dtype)
    k = jnp.asarray(cfg.task.goal_axis, dtype)
    k = k / jnp.linalg.norm(k)
    phi = math.radians(cfg.task.goal_angle_deg)
    return x0 + jnp.asarray(cfg.task.goal_translation, dtype), R0 @ geometry.so3_exp(k * phi)
