"""What every check of a plan shares: its result (:class:`Check`) and the tolerances (:data:`TOL`,
SI units; docs/checking.md, "Tolerances"). Host-side."""

from __future__ import annotations

import dataclasses

import numpy as np

TOL = dict(
    surface=1e-6,  # |level - 1| of the object contact point
    normal=1e-6,  # plate normal vs contact_normal
    cone=1e-6,  # N, cone and f_min slack
    slip_rolling=3e-3,  # m/s, |v_rel| of a rolling contact
    slip_normal=3e-3,  # m/s, |v_rel . n| of any contact
    friction_angle=0.995,  # cos of the angle between -f_t and v_t when slipping
    force_balance=5e-2,  # N
    moment_balance=1e-2,  # N m
    hand_dynamics_rtol=1e-4,  # eq. 11 residual relative to |tau_ref| (plus the uncertainty)
    hand_dynamics_atol=1e-9,  # N m, a floor for torques that vanish
    # the most the uncertainty may be, relative to |tau_ref|: beyond it the samples do not
    # resolve the motion well enough to confirm eq. 11
    hand_dynamics_spread=1e-2,
    continuity=1e-9,
    rest=1e-6,  # rad/s, |qd| at the ends of an edge
    lifted_force=1e-9,  # N, |f| of a lifted finger (zero, as the planner writes it)
    object_rest=1e-9,  # m and rotation-matrix entries: the object's motion over a regrasp edge
)


@dataclasses.dataclass
class Check:
    """One property of a plan: its name, verdict, a one-line detail, and for the constraint
    checks the worst margin as a number (``None`` for the others): ``friction cones`` min
    ``mu f_n - |f_t|`` [N]; ``contact inside plate`` 1 - the largest contact coordinate over the
    plate's half size; ``joint limits`` the least distance to a limit [rad]; ``torque limits``
    1 - the largest ``|tau|`` / effort."""

    name: str
    ok: bool
    detail: str
    margin: float | None = None

    def line(self) -> str:
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name}: {self.detail}"


def result(name: str, ok, detail: str, margin=None) -> Check:
    """A :class:`Check` of numpy values (the verdict a bool, the margin a float)."""
    return Check(name, bool(ok), detail, None if margin is None else float(margin))


def worst_at(edge, err, ok) -> str:
    """Where the largest entry of ``err`` (K, F) is, as words for a failing check's line ("" when
    ``ok``): finger, sample, and its edge (``edge`` (K,), the plan's)."""
    if ok:
        return ""
    k, i = np.unravel_index(np.argmax(np.where(np.isnan(err), np.inf, err)), err.shape)
    return f"; worst: finger {int(i)} at sample {int(k)} of edge {int(edge[k])}"
