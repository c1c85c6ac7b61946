"""Tasks other than the paper's: random goals and option overrides of a config (host only).

A random goal (issue "any goal"): the axis uniform on the unit sphere, the angle uniform in
``angle_deg``, each translation component uniform in ``[-translation, translation]``; drawn
from ``numpy.random.default_rng(seed)`` in a fixed order, so goal ``i`` of a suite depends on
the suite's seed and ``i`` only.
"""

from __future__ import annotations

import numpy as np

from ..config import Config
from ..config import with_overrides as with_overrides  # goal_task's, and the studies'


def random_goals(
    n: int, seed: int = 0, angle_deg=(10.0, 60.0), translation: float = 0.03
) -> list[dict]:
    """``n`` goals as ``task`` overrides: ``goal_axis`` (3,), ``goal_angle_deg``,
    ``goal_translation`` (3,) [m] (see the module docstring)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(int(n)):
        g = rng.normal(size=3)
        axis = g / np.linalg.norm(g)
        angle = rng.uniform(*angle_deg)
        trans = rng.uniform(-translation, translation, size=3)
        out.append(
            dict(
                goal_axis=tuple(float(v) for v in axis),
                goal_angle_deg=float(angle),
                goal_translation=tuple(float(v) for v in trans),
            )
        )
    return out


def goal_task(cfg: Config, goal: dict) -> Config:
    """``cfg`` with the goal of :func:`random_goals` (``task.goal_*``)."""
    return with_overrides(cfg, {f"task.{k}": v for k, v in goal.items()})
