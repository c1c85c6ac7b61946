"""Model error applied in the simulator only: :class:`Perturbation`, parsed from ``--perturb``
text or drawn from the ``[replay]`` robustness ranges (host only)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import JaxmanipError


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Model error applied in the simulator only (the plan is not changed).

    friction, mass, radii: factors on the model's mu, the object's mass (and inertia) and its
      semi-axes (the object is re-seated on the plates, see :func:`initial_state`);
    torque_noise: s, each joint's torque is multiplied by ``(1 + s xi_j)``, ``xi_j ~ N(0, 1)``
      drawn once per replay (an actuator's gain error), plus white noise of standard deviation
      ``s |tau_j|`` in every step;
    pose: the object's initial pose offset [m]: a translation of this length and a rotation of
      this arc length on the object's mean radius, in random directions, then re-seated.
    """

    friction: float = 1.0
    mass: float = 1.0
    radii: float = 1.0
    torque_noise: float = 0.0
    pose: float = 0.0

    def is_nominal(self) -> bool:
        return self == Perturbation()

    def spec(self) -> str:
        return ",".join(f"{f.name}={getattr(self, f.name):g}" for f in dataclasses.fields(self))


NOMINAL = Perturbation()  # the model as planned: the default of build_model, simulate, replay

_FACTORS = ("friction", "mass", "radii")


def parse_perturbation(text: str) -> Perturbation:
    """``"friction=0.8,mass=1.1"`` -> :class:`Perturbation`; JaxmanipError naming the bad item."""
    names = [f.name for f in dataclasses.fields(Perturbation)]
    vals: dict[str, float] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq:
            raise JaxmanipError(f"--perturb: {item!r}: expected KEY=VALUE")
        if key not in names:
            raise JaxmanipError(
                f"--perturb: unknown key {key!r} (expected one of {', '.join(names)})"
            )
        if key in vals:
            raise JaxmanipError(f"--perturb: {key} given twice")
        try:
            v = float(value)
        except ValueError:
            raise JaxmanipError(
                f"--perturb: {key}: expected a number, got {value.strip()!r}"
            ) from None
        if not math.isfinite(v):
            raise JaxmanipError(f"--perturb: {key}: must be finite, got {value.strip()!r}")
        if key in _FACTORS and v <= 0:
            raise JaxmanipError(f"--perturb: {key}: a factor must be > 0, got {v:g}")
        if key not in _FACTORS and v < 0:
            raise JaxmanipError(f"--perturb: {key}: must be >= 0, got {v:g}")
        vals[key] = v
    return Perturbation(**vals)


def draw_perturbation(settings, rng: np.random.Generator) -> Perturbation:
    """One perturbation drawn uniformly from the ``[replay]`` ranges."""
    s = settings
    u = lambda r: float(rng.uniform(r[0], r[1]))  # noqa: E731
    return Perturbation(
        friction=u(s.robust_friction),
        mass=u(s.robust_mass),
        radii=u(s.robust_radii),
        torque_noise=u(s.robust_torque_noise),
        pose=u(s.robust_pose),
    )
