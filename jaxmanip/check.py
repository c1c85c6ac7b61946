"""``jaxmanip check``: re-verify a plan from its own samples and the model its meta names.

Independent of the planner's integrator and of its difference formulas: velocities and
accelerations are the checker's own seven-sample differences inside each edge, and the physics
is re-evaluated from them; one :class:`Check` per property, in the order of :data:`CHECKS`; any
failure -> exit 1 on the command line. What each check asks and why: docs/checking.md.

The checker's public names are here (:func:`check_plan`, :class:`Check`, :data:`TOL`, and the
differences :func:`sample_derivative`, :func:`angular_velocity`); its checks are in
:mod:`jaxmanip.checks`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import jax

from .checks import contacts, dynamics, hand, path
from .checks.common import TOL as TOL
from .checks.common import Check as Check
from .checks.differences import POINTS as POINTS
from .checks.differences import angular_velocity as angular_velocity
from .checks.differences import sample_derivative as sample_derivative
from .checks.samples import PlanSamples, plan_samples

if TYPE_CHECKING:
    from .io.plan import Plan

__all__ = [
    "CHECKS",
    "POINTS",
    "TOL",
    "Check",
    "angular_velocity",
    "check_plan",
    "sample_derivative",
]

# The checks of check_plan, in the order of its lines.
CHECKS: tuple[Callable[[PlanSamples], Check], ...] = (
    path.check_counts,
    path.check_continuity,
    path.check_regrasp_edges,
    path.check_start_and_goal,
    contacts.check_contact_on_object,
    contacts.check_contact_on_plate,
    contacts.check_contact_inside_plate,
    contacts.check_contact_normals,
    contacts.check_friction_cones,
    contacts.check_no_slip,
    contacts.check_normal_velocity,
    contacts.check_sliding_friction,
    dynamics.check_object_newton_euler,
    dynamics.check_hand_dynamics,
    hand.check_clearance,
    hand.check_joint_limits,
    hand.check_torque_limits,
)


def check_plan(plan: Plan) -> list[Check]:
    """Re-verify a read plan (:func:`~jaxmanip.io.planfile.read_plan`,
    :func:`~jaxmanip.io.planfile.as_plan`) from its own samples and the model its meta names;
    one :class:`Check` per property of :data:`CHECKS`. Host-side; computes in float64 inside a
    ``jax.enable_x64`` context, leaving the process's setting as it was."""
    with jax.enable_x64(True):
        s = plan_samples(plan)
        return [check(s) for check in CHECKS]
