"""The checker's own derivatives of sampled trajectories: polynomial differences inside each
edge, never across a subgoal (docs/checking.md, "Derivatives"). Host-side (numpy)."""

from __future__ import annotations

import numpy as np

POINTS = 7  # samples of the check's differences (sixth order); POINTS + 2 for the uncertainty


def _derivative_matrix(t, points: int) -> np.ndarray:
    """D (n, n) with ``D @ x`` the derivative at each of n samples t (n,) of the polynomial through
    the ``points`` samples nearest to it (a window kept inside [0, n), centred where it fits);
    an edge of fewer samples uses all it has (order n - 1; a single sample: derivative 0)."""
    n = len(t)
    points = min(points, n)
    D = np.zeros((n, n))
    if n < 2:
        return D
    for s in range(n):
        lo = min(max(s - points // 2, 0), n - points)
        h = (t[lo + points - 1] - t[lo]) / (points - 1)
        off = (t[lo : lo + points] - t[s]) / h  # scaled offsets: a well-conditioned Vandermonde
        V = np.vander(off, points, increasing=True).T  # V[i, j] = off_j^i
        rhs = np.zeros(points)
        rhs[1] = 1.0
        D[s, lo : lo + points] = np.linalg.solve(V, rhs) / h
    return D


def sample_derivative(x, t, edge, points: int = POINTS) -> np.ndarray:
    """d/dt of sampled x (K, ...) at times t (K,), edge by edge (edge (K,) int): the derivative
    of the polynomial through the ``points`` samples nearest inside the same edge (order
    ``points - 1``; one-sided windows at the edge ends, never across a subgoal, where velocities
    and forces may jump; an edge shorter than ``points`` samples uses all of them)."""
    x = np.asarray(x, float)
    out = np.zeros_like(x)
    for e in np.unique(edge):
        idx = np.nonzero(edge == e)[0]
        D = _derivative_matrix(np.asarray(t, float)[idx], points)
        out[idx] = np.tensordot(D, x[idx], axes=1)
    return out


def angular_velocity(R, t, edge, points: int = POINTS) -> np.ndarray:
    """Angular velocity (K, 3) in {U} from rotation samples R (K, 3, 3): vee(Rdot R^T), Rdot by
    :func:`sample_derivative`."""
    Rd = sample_derivative(R, t, edge, points)
    W = np.einsum("kab,kcb->kac", Rd, R)
    return 0.5 * np.stack(
        [W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], axis=1
    )
