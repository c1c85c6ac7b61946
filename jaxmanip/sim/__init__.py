"""Replay of a plan in MuJoCo, an independent physics engine (host only; needs the ``sim`` extra).

The simulated system is built from the plan's own model (``meta.model``: the hand's URDF text,
the object's radii and mass, friction, gravity), so a plan replays anywhere. The object is a
free body with a solid-ellipsoid geom and inertia; the plates (the URDF's collision boxes)
collide with the object only. The hand is driven as a robot would drive it:

    tau = tau_plan(t) + kp (q*(t) - q) + kd (qd*(t) - qd)

with ``tau_plan`` the plan's torques (linear in time between samples, at an edge boundary the
next edge's), ``q*`` the cubic Hermite interpolant of the plan's ``q`` and ``qd``, and
``kd = 2 sqrt(kp M_ii)`` (critical damping of each joint's own inertia at the first sample).
Both terms are MuJoCo actuators (a motor carrying ``tau_plan + kd qd*``, a position servo with
gain ``kp`` and velocity gain ``kd``), so ``implicitfast`` integrates the damping implicitly and
MuJoCo clamps each joint's total actuator torque to its URDF effort, as a motor would; the torque
the controller asked for is reported beside the efforts. Feedforward alone has no stiffness
(the object drops); feedback alone fights the contact forces (NOTES.md).

Sliding contacts. MuJoCo's (complementarity) friction on a contact planned to slide chattered in
every setting tried (NOTES.md): a contact that slides at a speed set by the fingers, not by the
forces, has no stable solution of MuJoCo's soft constraint. So, during an edge in which a finger
is planned to slide, its plate-object contact is made frictionless (condim 1: MuJoCo still
solves the normal force) and Coulomb friction is applied explicitly,
``f_t = -mu f_n v_t / sqrt(|v_t|^2 + v_eps^2)`` with ``f_n`` MuJoCo's normal force (previous
step) and ``v_t`` the simulated slip of the object relative to the finger, as an equal and
opposite pair on the object and the finger at the contact point (``mj_applyFT``). It is the
regularised Coulomb law of eq. 7; with ``v_eps`` small against the planned slip speeds it is
the plan's model. Rolling contacts use MuJoCo's own elliptic-cone friction.

Lifted fingers (finger gaiting, DESIGN section 6). During a regrasp edge the lifted finger's
plate has no contact with the object (its geom's contype is 0 for the edge, set again as built
when the next edge starts, from which MuJoCo makes the new contact); its joints are tracked
like every other, and it never gets the sliding friction above. The metrics leave it out of
every comparison with the plan's contacts on that edge (its planned force is 0, its points
NaN), and report instead how far its plate stayed from the object (MuJoCo's distance of the
recorded states; negative: it would have gone into the object) and whether it touched the
object again once the next edge started (``touchdowns`` of ``regrasps``).

Settings (``[replay]``): timestep, gains, contact softness and tolerances; ``ccd_tolerance``
must be tight (1e-10): at MuJoCo's default the normal of a near-zero-penetration
plate-ellipsoid contact was 24 deg off (NOTES.md).

Modules, in the order a replay runs them:

``perturbation.py``  :class:`Perturbation`: model error in the simulator only (``--perturb``,
                     the ``[replay]`` robustness ranges)
``model.py``         :func:`build_model`: the MuJoCo model of the plan's hand and object
``tracking.py``      :func:`reference`, :func:`initial_state`, :func:`simulate` -> :class:`Trace`
``metrics.py``       :func:`evaluate`, :func:`series`, :func:`summary` and the report texts
``runner.py``        :func:`replay` (build, simulate, evaluate) and :func:`robustness`
"""

from .metrics import errors as errors
from .metrics import evaluate as evaluate
from .metrics import format_edges as format_edges
from .metrics import format_report as format_report
from .metrics import format_robustness as format_robustness
from .metrics import plan_slip as plan_slip
from .metrics import series as series
from .metrics import summary as summary
from .model import SimModel as SimModel
from .model import build_model as build_model
from .model import require_mujoco as require_mujoco
from .perturbation import Perturbation as Perturbation
from .perturbation import draw_perturbation as draw_perturbation
from .perturbation import parse_perturbation as parse_perturbation
from .runner import replay as replay
from .runner import robustness as robustness
from .tracking import Trace as Trace
from .tracking import contact_modes as contact_modes
from .tracking import initial_state as initial_state
from .tracking import reference as reference
from .tracking import simulate as simulate

__all__ = [
    "Perturbation",
    "parse_perturbation",
    "draw_perturbation",
    "require_mujoco",
    "SimModel",
    "build_model",
    "reference",
    "contact_modes",
    "initial_state",
    "Trace",
    "simulate",
    "plan_slip",
    "errors",
    "evaluate",
    "series",
    "summary",
    "format_report",
    "format_edges",
    "format_robustness",
    "replay",
    "robustness",
]
