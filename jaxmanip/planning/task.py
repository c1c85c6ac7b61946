"""A config resolved into the task the planner needs, once (issue 21).

:func:`task_from_config` turns a validated :class:`~jaxmanip.config.Config` into a
:class:`Task`: the config with ``task.init_position`` resolved
(:func:`jaxmanip.planning.grasp.resolve_task`, a grasp solve where the config leaves it out),
the init and goal poses (:func:`jaxmanip.planning.poses.initial_pose`,
:func:`jaxmanip.planning.poses.goal_pose`), the initial grasp
(:func:`jaxmanip.planning.grasp.grasp_at_init`) and the local planner's parameters (with the
solver's settings, :func:`jaxmanip.planning.params.params_from_config`). The planner
(:class:`jaxmanip.planning.tree.Planner`) and the goal's static check
(:func:`jaxmanip.planning.goal.goal_grasp`) take a Task and read these from it, instead of
each resolving the config again.

Host-side (numpy and Python; not traceable).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import Config
from .grasp import Grasp, grasp_at_init, resolve_task
from .instant import LocalPlannerParams
from .params import params_from_config
from .poses import goal_pose, initial_pose


@dataclasses.dataclass(frozen=True)
class Task:
    """What the planner needs of a config, resolved once (:func:`task_from_config`).

    cfg: the config, ``task.init_position`` resolved; x0, xg (3,), R0, Rg (3, 3): the init and
    goal poses (numpy float64); grasp: the initial grasp
    (:class:`jaxmanip.planning.grasp.Grasp`, its ``q`` (J,) the hand at X_init); params: the
    local planner's (:class:`~jaxmanip.planning.instant.LocalPlannerParams`, the solver's
    settings inside).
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
        """The force solver's settings (:class:`jaxmanip.kernels.friction.SolverSettings`)."""
        return self.params.solver


def task_from_config(cfg: Config, model, params=None) -> Task:
    """The :class:`Task` of ``cfg`` for the hand ``model``: ``task.init_position`` resolved
    (:func:`jaxmanip.planning.grasp.resolve_task`: a grasp solve where the config leaves it
    out), the
    poses, the initial grasp (its inverse kinematics and statics) and, unless given, the
    local planner's ``params``. ConfigError from the resolution; the grasp may be infeasible
    (``task.grasp.feasible``: the caller decides). Host-side."""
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
