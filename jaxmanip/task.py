"""A config resolved into the task the planner needs, once (issue 21).

:func:`task_from_config` turns a validated :class:`~jaxmanip.config.Config` into a
:class:`Task`: the config with ``task.init_position`` resolved
(:func:`jaxmanip.grasp.resolve_task`, a grasp solve where the config leaves it out), the init
and goal poses (:func:`initial_pose`, :func:`goal_pose`), the initial grasp
(:func:`jaxmanip.grasp.grasp_at_init`) and the local planner's parameters (with the solver's
settings, :func:`jaxmanip.params.params_from_config`). The planner
(:class:`jaxmanip.tree.Planner`) and the goal's static check (:func:`jaxmanip.goal.goal_grasp`)
take a Task and read these from it, instead of each resolving the config again.

Host-side (numpy and Python; not traceable).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from . import geometry
from .config import Config
from .errors import JaxmanipError

if TYPE_CHECKING:  # the planner's types; importing them here would import the grasp solve
    from .grasp import Grasp
    from .instant import LocalPlannerParams


def initial_pose(cfg: Config, dtype=jnp.float64):
    """(x_init (3,), R_init (3,3)) of the object, from ``task``, as ``dtype`` arrays (host-side);
    ``cfg`` must be resolved (:func:`jaxmanip.grasp.resolve_task`) when it leaves
    ``task.init_position`` out."""
    if cfg.task.init_position is None:
        raise JaxmanipError(
            f"{cfg.path}: task.init_position is not set: call jaxmanip.grasp.resolve_task(cfg, "
            "model) first, which takes it from the grasp solve"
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


@dataclasses.dataclass(frozen=True)
class Task:
    """What the planner needs of a config, resolved once (:func:`task_from_config`).

    cfg: the config, ``task.init_position`` resolved; x0, xg (3,), R0, Rg (3, 3): the init and
    goal poses (numpy float64); grasp: the initial grasp (:class:`jaxmanip.grasp.Grasp`, its
    ``q`` (J,) the hand at X_init); params: the local planner's
    (:class:`~jaxmanip.local_planner.LocalPlannerParams`, the solver's settings inside).
    """

    cfg: Config
    x0: np.ndarray
    R0: np.ndarray
    xg: np.ndarray
    Rg: np.ndarray
    grasp: Grasp
    params: LocalPlannerParams

    @property
    def solver(self):
        """The force solver's settings (:class:`jaxmanip.friction.SolverSettings`)."""
        return self.params.solver


def task_from_config(cfg: Config, model, params=None) -> Task:
    """The :class:`Task` of ``cfg`` for the hand ``model``: ``task.init_position`` resolved
    (:func:`jaxmanip.grasp.resolve_task`: a grasp solve where the config leaves it out), the
    poses, the initial grasp (its inverse kinematics and statics) and, unless given, the
    local planner's ``params``. ConfigError from the resolution; the grasp may be infeasible
    (``task.grasp.feasible``: the caller decides). Host-side."""
    from .grasp import grasp_at_init, resolve_task
    from .params import params_from_config

    cfg = resolve_task(cfg, model)
    x0, R0 = (np.asarray(a) for a in initial_pose(cfg))
    xg, Rg = (np.asarray(a) for a in goal_pose(cfg))
    return Task(
        cfg=cfg,
        x0=x0,
        R0=R0,
        xg=xg,
        Rg=Rg,
        grasp=grasp_at_init(cfg, model),
        params=params_from_config(cfg, model) if params is None else params,
    )
