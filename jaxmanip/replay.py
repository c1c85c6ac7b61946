"""Deprecated: the MuJoCo replay is the package :mod:`jaxmanip.sim`; this module re-exports its
names (and the private ones other code imported from here) for old imports."""

import warnings

from .sim import *  # noqa: F403
from .sim import __all__ as __all__
from .sim.metrics import _SUMMARY_KEYS as _SUMMARY_KEYS
from .sim.metrics import _angle_deg as _angle_deg
from .sim.metrics import _finite_max as _finite_max
from .sim.metrics import _worst_median as _worst_median
from .sim.model import _geometry64 as _geometry64
from .sim.model import _inertia64 as _inertia64
from .sim.model import require_mujoco
from .sim.perturbation import _FACTORS as _FACTORS
from .sim.tracking import _interp_positions as _interp_positions
from .sim.tracking import _seat as _seat

_mujoco = require_mujoco

warnings.warn(
    "jaxmanip.replay is deprecated: import from jaxmanip.sim", DeprecationWarning, stacklevel=2
)
