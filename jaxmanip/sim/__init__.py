"""Replay of a plan in MuJoCo, an independent physics engine (host only; needs the ``sim`` extra).

The simulated hand and object are built from the plan's own ``meta.model`` and driven as a
robot would drive them, ``tau = tau_plan(t) + kp (q*(t) - q) + kd (qd*(t) - qd)`` (``q*`` the
cubic Hermite interpolant of the plan's ``q`` and ``qd``, ``kd = 2 sqrt(kp M_ii)``), MuJoCo
clamping each joint to its URDF effort. A contact planned to slide is frictionless in MuJoCo
and gets the regularised Coulomb force of eq. 7 explicitly; a finger lifted on a regrasp edge
has no contact with the object on that edge. Why, and what each figure means: docs/replay.md.

Modules, in the order a replay runs them:

``perturbation.py``  :class:`Perturbation`: model error in the simulator only (``--perturb``,
                     the ``[replay]`` robustness ranges)
``model.py``         :func:`build_model`: the MuJoCo model of the plan's hand and object
``tracking.py``      :func:`reference`, :func:`initial_state`, :func:`simulate` -> :class:`Trace`
``metrics.py``       :func:`evaluate`, :func:`series`, :func:`summary` and the report texts
``runner.py``        :func:`replay` (build, simulate, evaluate) and :func:`robustness`

Every function takes the plan as a :class:`~jaxmanip.io.plan.Plan` (``replay`` and
``robustness`` also what :func:`~jaxmanip.io.planfile.as_plan` takes).
"""

from .metrics import SampleErrors as SampleErrors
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
    "SampleErrors",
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
