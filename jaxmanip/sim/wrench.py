"""The contact forces of a replay split into the part that moves the object and the internal
force (host only): docs/replay.md, "Internal forces".

With three or more contacts a grasp is statically indeterminate: the contact forces that give
the object its planned wrench form a family, ``f_plan + null(G)`` (``G`` the grasp map of the
point contacts), and the member a hand realises is set by compliances the rigid-body plan does
not contain (the servos' stiffness against sub-0.1 mm geometric error). The difference
``f_sim - f_plan`` of each sample is therefore split into its net part ``G^+ G (f_sim -
f_plan)``, the least-norm contact forces of the wrench error, which the plan's dynamics claim,
and the rest, an internal force that changes the squeeze and not the object's motion.
"""

from __future__ import annotations

import numpy as np

from ..io.plan import Plan


def grasp_map(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(6, 3 n) the grasp map of point contacts at ``points`` (n, 3) about ``centre`` (3,)."""
    n = points.shape[0]
    G = np.zeros((6, 3 * n))
    for c, r in enumerate(points - centre):
        G[:3, 3 * c : 3 * c + 3] = np.eye(3)
        G[3:, 3 * c : 3 * c + 3] = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
    return G


def net_normal_errors(plan: Plan, force_sim: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """(K, F) each finger's normal component of the net part of ``force_sim - f_plan`` [N]
    (module docstring), ``force_sim`` (K, F, 3) the simulated force of each plate on the
    object at the plan's samples, ``contact`` (K, F) bool the planned contacts (not lifted, the
    replay alive there); NaN elsewhere and at samples with fewer than two contacts."""
    s = plan.samples
    K, F = contact.shape
    out = np.full((K, F), np.nan)
    for k in range(K):
        on = contact[k] & np.all(np.isfinite(s.contact_point[k]), axis=1)
        if on.sum() < 2:
            continue
        G = grasp_map(s.contact_point[k][on], s.object_pos[k])
        df = (force_sim[k][on] - s.contact_force[k][on]).reshape(-1)
        net = (np.linalg.pinv(G) @ (G @ df)).reshape(-1, 3)
        out[k, on] = np.einsum("ca,ca->c", net, s.contact_normal[k][on])
    return out
