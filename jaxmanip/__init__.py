"""jaxmanip: randomized manipulation planning with contact-mode switching (Yashima 2004), in JAX.

The public API (``__all__``), loaded on first use so that ``import jaxmanip`` and the command
line stay light. Jitted kernels (pure functions of pytrees; float64 on the CPU when
``jax_enable_x64`` is on, any float dtype otherwise):

- kinematics: :func:`forward_kinematics` (link frames), :func:`plate_frames` (plates),
  :func:`point_jacobian`; :func:`contact_state` (contacts at an instant, eqs. 1-3, with an
  :class:`ObjectShape`: an ellipsoid, or a superellipsoid for round fingertips),
  :func:`grasp_map`, :func:`hand_jacobian` (G and J of eq. 5);
- dynamics: :func:`mass_matrix`, :func:`inverse_dynamics`, :func:`gravity_torques` (eq. 11),
  :func:`object_wrench` (eq. 10);
- the force solver: :func:`solve_forces_batch` with :class:`SolverSettings` (eqs. 6, 7), a
  whole batch with the ADMM loop batch-minor (what REACHABLE calls); :func:`solve_forces`, one
  instance: the same program on a batch of one;
- the local planner: :func:`reachable` on a batch of :class:`Edge` (REACHABLE + OPTIMAL_CM,
  Fig. 5), answering a :class:`ReachResult` with :class:`Reason` codes; its parameters from a
  config, :func:`params_from_config` and :func:`solver_settings` (``jaxmanip.planning.params``);
  per instant of an edge, :func:`velocity_field` (qd = v(q, t), eqs. 3-5, with the contact
  kinematics it used) and :func:`check_instant` (INVERSE_PROBLEM of Fig. 5: the checks and the
  force solve at one step); :func:`admissible_modes` (eq. 19), :func:`mode_name`.

Host-side (numpy, Python): :func:`load_config`, :func:`load_model`; :class:`Planner` (one seed
or a lockstep batch, EXTEND_RANDOM_TREE of Fig. 4) and :func:`plan`, answering a
:class:`PlanResult` whose log holds every edge tried by its :class:`EdgeKind`;
:func:`initial_grasp`; the plan, a typed :class:`Plan` (samples, edges, nodes,
:class:`PlanMeta`): plan files :func:`read_plan`, :func:`write_plan`, :func:`plan_arrays`,
:func:`plan_model`, :func:`check_plan`; path refinement :func:`refine_plan` (:class:`Refiner`,
:class:`RefineSettings`: shortcuts and subgoals optimised with optax); the MuJoCo replay
:func:`replay_plan` (``jaxmanip.sim.replay``; the ``sim`` extra). Random instances for tests and
benchmarks of your own: ``jaxmanip.testing``. The layers and their folders: docs/design.md,
"Layout".
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> the module that defines it
_API = {
    "Config": "config",
    "load_config": "config",
    "load_model": "config",
    "ConfigError": "errors",
    "JaxmanipError": "errors",
    "PlanFileError": "errors",
    "HandModel": "kernels.hand",
    "load_hand": "kernels.hand",
    "forward_kinematics": "kernels.hand",
    "plate_frames": "kernels.hand",
    "point_jacobian": "kernels.hand",
    "ObjectShape": "kernels.shape",
    "contact_state": "kernels.contact",
    "grasp_map": "kernels.contact",
    "hand_jacobian": "kernels.contact",
    "admissible_modes": "kernels.contact",
    "mode_name": "kernels.contact",
    "mass_matrix": "kernels.dynamics",
    "inverse_dynamics": "kernels.dynamics",
    "gravity_torques": "kernels.dynamics",
    "object_wrench": "kernels.dynamics",
    "solve_forces": "kernels.friction",
    "solve_forces_batch": "kernels.friction_batch",
    "SolverSettings": "kernels.friction_problem",
    "ForceSolution": "kernels.friction_problem",
    "reachable": "planning.local_planner",
    "velocity_field": "planning.local_planner",
    "check_instant": "planning.local_planner",
    "Edge": "planning.local_planner",
    "make_edges": "planning.local_planner",
    "ReachResult": "planning.local_planner",
    "Reason": "planning.local_planner",
    "reason_name": "planning.local_planner",
    "LocalPlannerParams": "planning.local_planner",
    "params_from_config": "planning.params",
    "solver_settings": "planning.params",
    "initial_grasp": "planning.grasp",
    "initial_pose": "planning.poses",
    "goal_pose": "planning.poses",
    "Task": "planning.task",
    "task_from_config": "planning.task",
    "resolve_task": "planning.grasp",
    "Planner": "planning.tree",
    "EdgeKind": "planning.search_tree",
    "PlanResult": "planning.plan_result",
    "plan": "planning.planners",
    "make_planner": "planning.planners",
    "PathPlanner": "planning.path_search",
    "Plan": "io.plan",
    "PlanMeta": "io.plan",
    "read_plan": "io.planfile",
    "write_plan": "io.planfile",
    "plan_arrays": "io.planfile",
    "plan_model": "io.planfile",
    "check_plan": "check",
    "refine_plan": "planning.refine",
    "Refiner": "planning.refine",
    "RefineSettings": "planning.refine",
    "Refinement": "planning.refine",
    "RefineInfo": "planning.refine",
    "PathEdge": "planning.path",
    # the MuJoCo replay (the sim extra)
    "replay_plan": ("sim", "replay"),
}
__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    where = _API.get(name)
    if where is None:
        raise AttributeError(f"module 'jaxmanip' has no attribute {name!r}")
    mod, attr = where if isinstance(where, tuple) else (where, name)
    value = getattr(importlib.import_module(f".{mod}", __name__), attr)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(__all__) | set(globals()))
