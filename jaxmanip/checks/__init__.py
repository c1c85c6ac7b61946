"""The checks of ``jaxmanip check`` (:func:`jaxmanip.check.check_plan`, the public entry), one
module per family, all host-side and independent of the planner (docs/checking.md):

``common``       a check's result (:class:`~jaxmanip.checks.common.Check`) and the tolerances
``differences``  the checker's own seven-sample derivatives of sampled trajectories
``samples``      what every check reads of a plan, computed once (:class:`PlanSamples`)
``path``         counts, continuity at the subgoals, regrasp edges, start and goal
``contacts``     contacts on the object and the plate, normals, friction cones, slip
``dynamics``     the object's Newton-Euler equations (eq. 10) and the hand's (eq. 11)
``hand``         clearance, joint limits, torque limits
"""
