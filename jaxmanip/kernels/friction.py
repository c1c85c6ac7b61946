"""Friction cones and the force-distribution solver (paper eqs. 6, 7, 10, 11, 20).

At one instant and in one contact mode the object trajectory demands a wrench ``w`` from the
contact forces (eq. 10: ``G f = M_O Vdot_O - g_O``, with the gyroscopic term, palm frame) and
the hand needs joint torques ``tau0 = M_H theta_ddot + C theta_dot + g_H`` before contact
forces are counted (eq. 11). The
contact forces ``f`` (force of finger on object; per contact, in its contact frame: x, y
tangent, z the normal into the object) must satisfy ``G f = w`` and lie in each contact's
friction set, and the joints then apply ``tau = tau0 + Jc^T f`` (eq. 11). Of all such forces
we take the one of least torque cost (eq. 20's integrand ``L = tau^T W tau``)::

    minimise    0.5 tau^T diag(W) tau + 0.5 eps |f|^2,      tau = tau0 + Jc^T f
    subject to  G f = w,   f_i in C_i  (i = 1..F)

- rolling contact (eq. 6): ``C_i`` is the truncated Coulomb cone
  ``{|f_t| <= mu f_z, f_min <= f_z <= f_max}``;
- sliding contact that slips, ``|slip_i| >= slip_tol`` (eq. 7, signs made physical, see
  DESIGN.md section 3): the segment of the cone's boundary ray opposite the slip,
  ``{s u_i : f_min <= s <= f_max}``, ``u_i = (-mu d_i, 1)``, ``d_i = slip_i / |slip_i|``;
- sliding contact below ``slip_tol``: not slipping, the whole truncated cone (set-valued
  Coulomb law).

``f_min > 0`` keeps each finger touching; ``f_max`` is a finger's force capability, and it
makes every ``C_i`` compact, which is what makes the verdict of :func:`solve_forces` sound.

Everything here is written for one contact / one instant / one mode; callers vmap over modes
and time steps. All functions are pure, jittable, vmappable, use no Python control flow on
traced values, and compute in the dtype of their inputs (float32 or float64).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from ._pytree import pytree_dataclass, static
from .batch_minor import spd_inverse as _bm_spd_inverse
from .linalg import safe_div as _safe_div
from .linalg import safe_norm as _safe_norm

__all__ = [
    "ForceSolution",
    "SolverSettings",
    "contact_set_projection",
    "soc_projection",
    "solve_forces",
]


# --------------------------------------------------------------------------------------------
# Projections. Internally a projection onto a set that is symmetric about the z axis is
# ``(k v_t, z')``: a scale ``k`` of the tangential part and a new normal value ``z'``, computed
# on arrays of shape (..., 3) with elementwise operations only (no concatenation in the loop).
# --------------------------------------------------------------------------------------------


def _soc_scale(v: jax.Array, mu: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(k, z', t)`` with ``soc_projection(v) = (k v_t, z')``, ``t = |v_t|``; shape (...)."""
    t = _safe_norm(v[..., :2])
    z = v[..., 2]
    inside = (t <= mu * z) & (z >= 0)  # z >= 0 matters only for mu = 0 (the ray)
    polar = mu * t <= -z
    a = (mu * t + z) / (1 + mu * mu)
    # In the boundary branch t > 0 (for mu >= 0), so the guarded division is exact there.
    k = jnp.where(
        inside, jnp.ones_like(t), jnp.where(polar, jnp.zeros_like(t), mu * _safe_div(a, t))
    )
    zp = jnp.where(inside, z, jnp.where(polar, jnp.zeros_like(z), a))
    return k, zp, t


def _truncated_cone_scale(
    v: jax.Array, mu: jax.Array, f_min: jax.Array, f_max: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``(k, z')`` with the projection onto ``K_mu ∩ {f_min <= z <= f_max}`` ``= (k v_t, z')``."""
    k, zp, t = _soc_scale(v, mu)
    below = zp < f_min
    above = zp > f_max
    z_plane = jnp.where(below, f_min, f_max)
    r = mu * z_plane
    k_plane = jnp.where(t > r, _safe_div(r, t), jnp.ones_like(t))
    on_plane = below | above
    return jnp.where(on_plane, k_plane, k), jnp.where(on_plane, z_plane, zp)


def _assemble(v: jax.Array, k: jax.Array, z: jax.Array) -> jax.Array:
    """``(k v_t, z)`` for ``v`` of shape (..., 3), by masks instead of concatenation."""
    t_mask = jnp.asarray([1, 1, 0], v.dtype)
    z_mask = jnp.asarray([0, 0, 1], v.dtype)
    return v * (k[..., None] * t_mask) + z[..., None] * z_mask


def soc_projection(v: jax.Array, mu: jax.Array | float) -> jax.Array:
    """Euclidean projection onto the friction cone ``K_mu = {x : |x_xy| <= mu x_z}`` (eq. 6).

    ``P(v) = argmin_{x in K_mu} |x - v|^2``, in closed form with ``t = |v_xy|``, ``z = v_z``:

    - ``t <= mu z`` (``v`` in ``K_mu``): ``P(v) = v``;
    - ``mu t <= -z`` (``v`` in the polar cone ``K_mu° = -K_{1/mu}``): ``P(v) = 0``;
    - otherwise onto the boundary ray at ``v``'s azimuth: ``a = (mu t + z) / (1 + mu^2)``,
      ``P(v) = (mu a v_xy / t, a)``.

    Moreau: ``v = P_{K_mu}(v) + P_{K_mu°}(v)`` with the two parts orthogonal.

    Args:
      v:  (..., 3) points; x, y tangent, z the cone axis.
      mu: scalar friction coefficient, ``mu >= 0``.

    Returns:
      (..., 3) projections, dtype of ``v``; NaN-safe (value and gradient) at ``v_xy = 0``.
    """
    k, zp, _ = _soc_scale(v, jnp.asarray(mu, v.dtype))
    return _assemble(v, k, zp)


def contact_set_projection(
    v: jax.Array,
    mu: jax.Array | float,
    f_min: jax.Array | float,
    f_max: jax.Array | float,
    sliding_slipping: jax.Array | bool,
    slip_dir: jax.Array,
) -> jax.Array:
    """Euclidean projection onto one contact's force set ``C_i`` (eqs. 6, 7).

    Rolling, or sliding without slipping: ``C = K_mu ∩ {f_min <= x_z <= f_max}``. With
    ``q = soc_projection(v, mu)``:

    - ``f_min <= q_z <= f_max``: ``P(v) = q`` (it is optimal over the larger set ``K_mu``);
    - ``q_z < f_min``: ``P(v) = (clip(v_xy, mu f_min), f_min)``;
    - ``q_z > f_max``: ``P(v) = (clip(v_xy, mu f_max), f_max)``;

    ``clip(a, r)`` the radial clip of ``a`` to the disc of radius ``r``. Why this is exact: let
    ``p*`` be the projection onto ``C`` and ``q_z < f_min``. Were ``p*_z > f_min``, the segment
    from ``q`` to ``p*`` would lie in ``K_mu`` (convex) and cross the plane ``z = f_min`` at a
    point ``p'`` of ``C``; ``|x - v|^2`` is strictly convex along the segment and no larger at
    ``q`` than at ``p*`` (``q`` minimises it over ``K_mu``), so ``|p' - v| < |p* - v|``: a
    contradiction. Hence ``p*_z = f_min`` and what is left is the projection of ``v_xy`` onto
    the disc ``|x_xy| <= mu f_min`` in that plane: the radial clip. Likewise for ``f_max``.

    Sliding and slipping (eq. 7): ``C = {s u : f_min <= s <= f_max}``, ``u = (-mu d, 1)``, and
    ``P(v) = s u`` with ``s = clip(v . u / |u|^2, f_min, f_max)`` (projection onto the line,
    then the segment's parameter clipped: exact for a segment).

    Args:
      v:        (3,) point in the contact frame.
      mu:       scalar friction coefficient ``>= 0``.
      f_min, f_max: scalar normal-force bounds, ``0 <= f_min <= f_max``.
      sliding_slipping: scalar bool; ``True`` selects the ray of a slipping sliding contact.
      slip_dir: (2,) slip direction ``d`` (object relative to finger, contact-frame x, y);
        normalised here, NaN-safe (a zero vector gives the ray along the normal).

    Returns:
      (3,) the projection, dtype of ``v``.
    """
    dt = v.dtype
    mu, f_min, f_max = (jnp.asarray(x, dt) for x in (mu, f_min, f_max))
    k, z = _truncated_cone_scale(v, mu, f_min, f_max)
    cone = _assemble(v, k, z)
    slip_dir = jnp.asarray(slip_dir, dt)
    d = _safe_div(slip_dir, _safe_norm(slip_dir))
    u = jnp.concatenate([-mu * d, jnp.ones((1,), dt)])
    s = jnp.clip(jnp.dot(v, u) / jnp.dot(u, u), f_min, f_max)
    return jnp.where(jnp.asarray(sliding_slipping, bool), s * u, cone)


# --------------------------------------------------------------------------------------------
# Settings and result
# --------------------------------------------------------------------------------------------


@pytree_dataclass
class SolverSettings:
    """Settings of :func:`solve_forces`.

    Static (they fix the iteration count; a change recompiles):
      outer_iterations  blocks of ADMM steps; after each block the penalty is rebalanced and
                        the verdict's tolerances are evaluated (``ForceSolution.iterations``
                        reports the first block end where they held)
      inner_iterations  ADMM steps per block, ``>= 1``; ``outer * inner`` steps at most
      early_exit        stop after the first block at whose end the verdict is decided: the
                        tolerances hold (feasible), or :func:`solve_forces`'s separating
                        hyperplane proves that they never can (infeasible), or the iterates
                        are not finite. Under vmap the batch runs until every instance is
                        decided and a decided instance keeps its state. ``False``: all
                        ``outer * inner`` steps, the verdict taken at the end
    Traced (a change never recompiles; Python floats or arrays of any float dtype, cast to the
    inputs' dtype):
      eps       weight of ``0.5 |f|^2`` in the cost [units of ``W`` times m^2]
      rho       initial ADMM penalty, relative: ``rho * trace(H) / n`` (so unit-free), ``H``
                the Hessian of the cost in ``f``; adapted after every block
      alpha     over-relaxation of ADMM, in (0, 2)
      mu        friction coefficient (eqs. 6, 7)
      friction_margin  m in [0, 1): rolling (and non-slipping) contacts stay inside the
                narrower cone ``|f_t| <= mu (1 - m) f_z``, a margin against model error; a
                slipping contact's ray keeps ``mu`` (kinetic friction is what the physics
                gives, not a choice)
      f_min     least normal force [N] (the finger keeps touching)
      f_max     a finger's normal-force capability [N]
      res_tol   wrench tolerance, relative: ``|S (G f - w)| <= res_tol * (|S w| + F f_min)``
      step_tol  convergence tolerance, relative: last ADMM step
                ``|dz| + |du| <= step_tol * (|f| + F f_min)``
      slip_tol  slip speed below which a sliding contact is not slipping [m/s]

    The defaults suit the paper's scale (1 kg object, forces of a few N, moment arms about
    0.2 m, torques about 1 N m, mu = 0.5). Chosen on random grasps (see :func:`solve_forces`):
    200 steps in 10 blocks; the median feasible instance meets both tolerances after 60 steps,
    the 99th percentile after 100-120. ``res_tol = 1e-4``: 300 random feasible instances
    reached relative residuals of at most 2e-5 (float32 too), 150 random infeasible ones kept
    at least 4e-3, and a wrench error of 1e-4 of the load (1 mN on the 9.81 N weight) is
    physically nothing.
    ``eps = 1e-4`` [m^2 for ``W = 1``] is about 1 % of the ``Jc Jc^T`` scale (0.2 m moment
    arms); it makes the optimum unique and hardly moves it. ``rho = 10``, ``alpha = 1.8``
    were the best of 3..30 and 1.0..1.8.
    """

    outer_iterations: int = static(default=10)
    inner_iterations: int = static(default=20)
    early_exit: bool = static(default=True)
    eps: float | jax.Array = 1e-4
    rho: float | jax.Array = 10.0
    alpha: float | jax.Array = 1.8
    mu: float | jax.Array = 0.5
    friction_margin: float | jax.Array = 0.0
    f_min: float | jax.Array = 0.1
    f_max: float | jax.Array = 30.0
    res_tol: float | jax.Array = 1e-4
    step_tol: float | jax.Array = 1e-4
    slip_tol: float | jax.Array = 1e-6

    @classmethod
    def default(cls, **overrides) -> SolverSettings:
        """The defaults above, with any field overridden by keyword."""
        return cls(**overrides)


@pytree_dataclass
class ForceSolution:
    """Result of :func:`solve_forces` for one instant and one mode (``n = 3F``).

    Attributes (shape):
      f          (n,)  contact forces, per contact (x, y, z) in its contact frame [N]; always
                       in the contact sets (up to rounding), whatever the verdict
      tau        (nq,) joint torques ``tau0 + Jc^T f`` (eq. 11) [N m]
      cost       ()    ``tau^T diag(W) tau``, the integrand ``L`` of eq. 20
      residual   ()    ``|S (G f - w)|`` [N]: force rows as they are, moment rows divided by
                       the grasp's characteristic length ``l`` (see :func:`solve_forces`)
      margin     (F,)  friction margin ``mu (1 - m) f_z - |f_t|`` [N] (``m`` the settings'
                       friction_margin; >= 0 up to rounding; ``-m mu f_z`` on a ray)
      feasible   ()    bool verdict (see :func:`solve_forces`)
      converged  ()    bool, the last ADMM step moved the iterates by at most ``step_tol``
      iterations ()    int32: ADMM steps run (``inner`` per block; with ``early_exit`` the
                       solve stops at the first block end where the verdict is decided)
      certified_infeasible () bool, a separating hyperplane proves that no force in the
                       contact sets meets the wrench within ``res_tol`` (so ``feasible`` is
                       ``False`` at any step count)
    """

    f: jax.Array
    tau: jax.Array
    cost: jax.Array
    residual: jax.Array
    margin: jax.Array
    feasible: jax.Array
    converged: jax.Array
    iterations: jax.Array
    certified_infeasible: jax.Array


# --------------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------------


def _spd_inverse(a: jax.Array) -> jax.Array:
    """Inverse of a small symmetric positive definite matrix (m, m), ``m`` static.

    In-place Gauss-Jordan elimination without pivoting (stable for SPD matrices), unrolled over
    ``m`` in plain ``jnp``: each step is one rank-1 update and three masked writes, which
    XLA fuses, so it costs a few kernels per pivot; no LAPACK custom call and no eigensolver
    (see NOTES.md on ``eigvalsh``), so it batches under vmap and shards. Pivots are floored at
    ``m * machine eps * max|diag|``: exact for well-conditioned matrices, finite (and then
    useless, which the verdict detects) for singular ones.
    """
    return _bm_spd_inverse(a)  # one elimination for both layouts (a (m, m): no batch axis)


def _null_basis(proj: jax.Array, k: int) -> jax.Array:
    """Orthonormal basis (m, k) of the range of an orthogonal projector ``proj`` (m, m) of rank k.

    Pivoted deflation: take the column of largest norm (for a projector, the largest
    diagonal entry, at least ``k / m``), normalise it, subtract its outer product, repeat.
    Plain ``jnp`` (no QR or SVD custom call), ``k`` static.
    """
    m = proj.shape[-1]
    idx = jnp.arange(m)
    cols = []
    for _ in range(k):
        pick = (idx == jnp.argmax(jnp.diagonal(proj))).astype(proj.dtype)
        col = proj @ pick
        q = _safe_div(col, _safe_norm(col))
        proj = proj - q[:, None] * q[None, :]
        cols.append(q)
    return jnp.stack(cols, axis=1) if cols else jnp.zeros((m, 0), proj.dtype)


@jax.jit
def solve_forces(
    G: jax.Array,
    w: jax.Array,
    Jc: jax.Array,
    tau0: jax.Array,
    W: jax.Array,
    sliding: jax.Array,
    slip: jax.Array,
    settings: SolverSettings,
    active: jax.Array | bool = True,
) -> ForceSolution:
    """Least-torque contact forces for one instant and one mode (eqs. 6, 7, 10, 11, 20).

    Jitted at its own boundary (``settings``' iteration counts are static: changing them
    recompiles; new values of the arrays and tolerances do not); vmap it over a leading
    batch axis of the arrays with ``in_axes=(0,) * 7 + (None,)``. Shapes, F contacts,
    n = 3F, nq joints: G (6, n), w (6,), Jc (n, nq), tau0 (nq,), W (nq,), sliding (F,) bool,
    slip (F, 2); returns a :class:`ForceSolution`.

    Solves the problem of the module docstring by ADMM with at most a fixed number of steps (OSQP's
    splitting, Stellato et al. 2020): ``x`` carries ``G f = w`` exactly, ``z`` the contact
    sets, ``u`` the scaled multiplier of ``x = z``::

        x  = argmin_{Gs x = ws} 0.5 x^T H x + g^T x + (rho/2) |x - z + u|^2   (closed form)
        xr = alpha x + (1 - alpha) z                                         (over-relaxation)
        z  = P_C(xr + u)                                                     (closed form)
        u  = u + xr - z

    The x-step is an affine map ``x = M (z - u) + c``: with ``x_p`` the least-norm solution of
    ``Gs x = ws`` and ``N`` (n, n - 6) an orthonormal basis of the null space of ``Gs`` (both
    built once per call, in plain ``jnp``), ``M = rho N (N^T H N + rho I)^-1 N^T``. So a step
    costs one n x n matvec and one projection, as a projected-gradient step would, and
    changing ``rho`` costs only an (n - 6)-square inverse. ``rho`` starts at
    ``settings.rho * trace(H) / n`` and is rebalanced after every block of
    ``inner_iterations`` steps by OSQP's rule (primal against dual residual). No step size
    and hence no spectral bound is needed (no eigensolver; NOTES.md).

    Why not accelerated projected gradient (FISTA with restart) on an augmented Lagrangian,
    which was the first plan: on the random grasps of tests/test_friction.py (100 instances,
    a third with a sliding contact) it still left relative cost errors of 0.04 to 0.6 on the
    worst instances after 1000 steps for every penalty tried (rho 10 to 1e4, with and
    without a growing penalty). Those were all modes with a sliding contact, where
    ``G f = w`` and the contact sets leave only a segment, 1-D, of feasible forces. Plain
    ADMM in the original variables was as bad. This solver, measured on 300 feasible and
    150 infeasible instances, agrees with Clarabel on every verdict and is within 8e-5 of
    its cost after 200 steps. Over 2 x 3000 random feasible instances, 0.2 % were not yet
    certified after 200 steps (typically degenerate ones: several contacts on their cone
    boundaries and a nearly singular ``Jc``) and so were called infeasible, the safe error;
    240 steps roughly halve that.

    Variables: a slipping contact's force is ``f_i = s_i u_i`` (eq. 7), so its three variables
    are reparametrised as ``(0, 0, s_i)`` (columns of ``G`` and ``Jc`` mapped to match, the
    regulariser still exactly ``eps |f|^2``). Its set is then the truncated cone with
    ``mu = 0``, an interval on one axis instead of a ray at a slant: this is what makes
    sliding modes converge as fast as rolling ones.

    Scaling: moment rows of ``G`` and ``w`` are divided by the grasp's characteristic length
    ``l = sqrt(|G_moment|_F^2 / |G_force|_F^2)`` (for contact-frame columns this is
    ``l = sqrt(2/3) rms |c_i - x_O|``, about 0.15 m for the paper's grasp), so that the
    residual is a force in N: ``S = diag(1, 1, 1, 1/l, 1/l, 1/l)``, ``Gs = S G``,
    ``ws = S w``.

    Verdict: ``feasible`` is true iff

    - every input and output is finite (a NaN anywhere gives ``False``, never a NaN verdict);
    - ``|S (G f - w)| <= res_tol * (|S w| + F f_min)`` (default ``res_tol = 1e-4``). The
      returned ``f`` lies exactly in the contact sets (it is a projection), so a ``True``
      verdict is a certificate: this ``f`` meets the wrench within the tolerance. In the
      other direction, ``f_max`` makes every set compact, so an infeasible wrench keeps, at
      any iteration count, a residual at least its distance to the set of reachable wrenches;
      and ADMM, unlike a penalty method, has no regularisation bias: for a feasible wrench the
      residual goes to zero (here typically below 1e-6 relative). The residuals of the two
      classes therefore do not overlap as they did for the penalty formulation (NOTES.md); a
      fixed step count can only call a slow feasible instance infeasible. A wrench within
      ``res_tol`` of the reachable set is borderline and may get either verdict;
    - ``converged``: the last step moved ``z`` and ``u`` by ``|dz| + |du| <= step_tol *
      (|f| + F f_min)`` (default ``1e-4``), so ``f`` is near the optimum and not merely
      feasible (without it, 1 instance in 3000 reached the residual with its cost still
      4e-3 off). For an infeasible wrench ``x - z`` does not vanish and this is ``False``.
    - ``active``: false skips the solve (no steps, verdict ``False``): for instants whose
      verdict cannot matter.

    Early exit (``settings.early_exit``, default): after each block the verdict may be
    decided. Feasible: both tolerances hold (the verdict above, at that block). Infeasible:
    with ``lam = (Gs Gs^T)^-1 (ws - Gs f)`` (for an infeasible wrench the ADMM gap ``x - z``
    tends to the least distance between the affine set and the contact sets, normal to both,
    which is ``Gs^T lam`` up to scale), the support function of the compact sets, summed in
    closed form over the contacts, gives ``lam . Gs f' <= sum_i max(f_min a_i, f_max a_i)``,
    ``a_i = d_iz + mu |d_it|``, ``d = Gs^T lam``, for every ``f'`` in the sets; if that bound
    is below ``lam . ws - res_tol (|S w| + F f_min) |lam|``, every ``f'`` has a residual above
    the tolerance (Cauchy-Schwarz): no step count could give ``True``, and the solve stops
    (``certified_infeasible``). So the early exit never changes an infeasible verdict, and a
    feasible verdict is still a certificate. Measured on the test instances: every infeasible
    one certified within 60 steps, feasible ones decided after 40 (median) to 80 steps, the
    cost then within 6.3e-5 of Clarabel's optimum (2.9e-9 after all 200 steps) and the
    forces within 3.1e-3 N (the cost is flat along directions weighted only by ``eps``). A
    tighter ``step_tol`` (1e-5) gave 3e-6, but slow sliding instances then failed to settle
    within 400 steps and were called infeasible (tests/test_reachable.py).

    Args:
      G:       (6, n) grasp map (force rows, then moment rows about the object's reference
               point); column ``3i + k`` is the wrench of a unit force along axis ``k`` of
               contact ``i``'s frame (eq. 10).
      w:       (6,) wrench the contact forces must supply (eq. 10).
      Jc:      (n, nq) contact Jacobian, rows in the contact frames (``tau = tau0 + Jc^T f``).
      tau0:    (nq,) joint torques without contact forces (eq. 11).
      W:       (nq,) diagonal torque weights of the cost (eq. 20), ``>= 0``.
      sliding: (F,) bool, the contact mode (True: sliding).
      slip:    (F, 2) tangential velocity of the object relative to the finger at each
               contact, contact-frame x, y [m/s] (read for sliding contacts only).
      settings: :class:`SolverSettings`.

    Returns:
      :class:`ForceSolution`.
    """
    p = _setup(G, w, Jc, tau0, W, sliding, slip, settings)
    active = jnp.asarray(active, bool)
    return _answer(p, _run_admm(p, settings, active), active, settings.inner_iterations)


# --------------------------------------------------------------------------------------------
# The solver's stages: setup (once per call), the ADMM block (x-step map, steps, checks,
# penalty), the stopping rule, the answer. Each is for one instance; solve_forces chains them.
# --------------------------------------------------------------------------------------------


@pytree_dataclass
class _Problem:
    """One instance of :func:`solve_forces`' problem after :func:`_setup` (cast, rows scaled,
    slipping contacts reparametrised ``f = B y``, affine set built); ``n = 3F``, ``nq`` joints.

    Attributes (shape):
      G, w, Jc, tau0, W, slip  the inputs, cast: (6, n), (6,), (n, nq), (nq,), (nq,), (F, 2)
      Gs, ws    (6, n), (6,)   ``S G``, ``S w`` (moment rows divided by the length ``l``)
      B         (F, 3, 3)      per contact ``f_i = B_i y_i`` (identity, or ``[0 0 u_i]``)
      Gy        (6, n)         ``Gs B``, the grasp map on ``y``
      GGinv     (6, 6)         ``(Gy Gy^T)^-1``
      x_p       (n,)           least-norm solution of ``Gy x = ws`` (refined once)
      N         (n, n - 6)     orthonormal basis of the null space of ``Gy`` (refined once)
      Hn, a     (n - 6, n - 6), (n - 6,)  the cost on the null space: N^T H N, N^T (g + H x_p)
      mu_y      (F,)           friction coefficient of each contact's set in ``y`` (0: a ray)
      mu_cone   ()             ``mu (1 - friction_margin)``, rolling and non-slipping contacts
      eps, rho_rel, alpha, f_min, f_max, res_tol, step_tol  () the settings, cast
      w_scale   ()             ``|ws| + F f_min``, the scale of the tolerances
      rho0      ()             the first ADMM penalty, ``rho_rel trace(H) / n``
    """

    G: jax.Array
    w: jax.Array
    Jc: jax.Array
    tau0: jax.Array
    W: jax.Array
    slip: jax.Array
    Gs: jax.Array
    ws: jax.Array
    B: jax.Array
    Gy: jax.Array
    GGinv: jax.Array
    x_p: jax.Array
    N: jax.Array
    Hn: jax.Array
    a: jax.Array
    mu_y: jax.Array
    mu_cone: jax.Array
    eps: jax.Array
    rho_rel: jax.Array
    alpha: jax.Array
    f_min: jax.Array
    f_max: jax.Array
    res_tol: jax.Array
    step_tol: jax.Array
    w_scale: jax.Array
    rho0: jax.Array


class _AdmmState(NamedTuple):
    """The ADMM loop's carry, one instance (``n`` variables ``y``).

    Attributes (shape):
      k          () int32  blocks run
      z          (n,)      the contact-set iterate
      u          (n,)      the scaled multiplier of ``x = z`` (for the current ``rho``)
      rho        ()        the penalty of the next block
      dz, du     ()        ``|z - z_prev|`` and ``|xr - z|`` of the last step
      done       () bool   the verdict is decided (or the instance is inactive)
      infeasible () bool   certified infeasible at the last block end
    """

    k: jax.Array
    z: jax.Array
    u: jax.Array
    rho: jax.Array
    dz: jax.Array
    du: jax.Array
    done: jax.Array
    infeasible: jax.Array


def _row_scaled(G: jax.Array, w: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(Gs, ws) = (S G, S w)``, (6, n) and (6,): moment rows in N, divided by the grasp's
    characteristic length ``l = sqrt(|G_moment|_F^2 / |G_force|_F^2)`` (1 where that is 0)."""
    dt = G.dtype
    length = jnp.sqrt(_safe_div(jnp.sum(G[3:] * G[3:]), jnp.sum(G[:3] * G[:3])))
    length = jnp.where(length > 0, length, jnp.ones_like(length))
    row_scale = jnp.concatenate([jnp.ones((3,), dt), jnp.full((3,), 1, dt) / length])
    return G * row_scale[:, None], w * row_scale


def _slip_variables(Gs, Jc, sliding, slip, mu, slip_tol) -> tuple[jax.Array, ...]:
    """Slipping contacts (eq. 7) reparametrised: ``f_i = B_i y_i``, ``B_i = [0 0 u_i]``,
    ``y_i = (0, 0, s_i)``; identity for the others. Returns ``(slipping (F,) bool, B (F, 3, 3),
    Gy = Gs B (6, n), Jy = B^T Jc (n, nq), reg (n,))``, ``|f|^2 = y^T diag(reg) y`` on the sets
    (the dropped tangential variables are 0 there)."""
    dt = Gs.dtype
    n = Gs.shape[1]
    F = n // 3
    slipping = sliding & (_safe_norm(slip) >= slip_tol)
    d = _safe_div(slip, _safe_norm(slip)[:, None])
    u_ray = jnp.stack([-mu * d[:, 0], -mu * d[:, 1], jnp.ones((F,), dt)], axis=1)  # (F, 3)
    ray_B = jnp.zeros((F, 3, 3), dt).at[:, :, 2].set(u_ray)
    B = jnp.where(slipping[:, None, None], ray_B, jnp.eye(3, dtype=dt)[None])  # (F, 3, 3)
    Gy = jnp.einsum("rfk,fkl->rfl", Gs.reshape(6, F, 3), B).reshape(6, n)
    Jy = jnp.einsum("fkl,fkq->flq", B, Jc.reshape(F, 3, -1)).reshape(n, -1)
    z_axis = jnp.asarray([0, 0, 1], dt)
    reg = (1 + jnp.where(slipping[:, None], (mu * mu) * z_axis, jnp.zeros((F, 3), dt))).reshape(n)
    return slipping, B, Gy, Jy, reg


def _affine_set(Gy: jax.Array, ws: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The affine set ``{Gy x = ws} = {x_p + N t}``: ``(GGinv (6, 6), x_p (n,), N (n, n - 6))``,
    ``x_p`` the least-norm solution, ``N`` an orthonormal basis of the null space of ``Gy``.

    One step of iterative refinement each: the normal equations square the condition number
    of Gy, which in float32 left equality residuals up to 2e-3 relative; after it, ~1e-6."""
    n = Gy.shape[1]
    eye = jnp.eye(n, dtype=Gy.dtype)
    GGinv = _spd_inverse(Gy @ Gy.T)
    Gp = Gy.T @ GGinv  # (n, 6) pseudo-inverse
    x_p = Gp @ ws
    N = _null_basis(eye - Gp @ Gy, n - 6)
    x_p = x_p + Gp @ (ws - Gy @ x_p)
    N = N - Gp @ (Gy @ N)
    return GGinv, x_p, N


def _setup(G, w, Jc, tau0, W, sliding, slip, s: SolverSettings) -> _Problem:
    """Once per call: cast to one dtype, scale the rows, reparametrise slipping contacts, build
    the cost ``0.5 y^T H y + g^T y`` and the affine set (:func:`solve_forces`' arguments)."""
    dt = jnp.result_type(G, w, Jc, tau0, W, slip)
    G, w, Jc, tau0, W, slip = (jnp.asarray(a, dt) for a in (G, w, Jc, tau0, W, slip))
    n = G.shape[1]
    F = n // 3
    eps, rho_rel, alpha, mu, f_min, f_max, res_tol, step_tol, slip_tol, fmargin = (
        jnp.asarray(a, dt)
        for a in (
            s.eps, s.rho, s.alpha, s.mu, s.f_min, s.f_max, s.res_tol, s.step_tol, s.slip_tol,
            s.friction_margin,
        )
    )  # fmt: skip
    mu_cone = mu * (1 - fmargin)  # rolling and non-slipping contacts
    sliding = jnp.asarray(sliding, bool)
    Gs, ws = _row_scaled(G, w)
    slipping, B, Gy, Jy, reg = _slip_variables(Gs, Jc, sliding, slip, mu, slip_tol)
    # Cost 0.5 y^T H y + g^T y + const.
    JW = Jy * W[None, :]
    H = JW @ Jy.T + jnp.diag(eps * reg)
    g = JW @ tau0
    rho0 = rho_rel * jnp.trace(H) / n
    rho0 = jnp.where(rho0 > 0, rho0, jnp.ones_like(rho0))
    # Built once; then the x-step for any rho is an (n - 6)-square inverse (_x_step_map).
    GGinv, x_p, N = _affine_set(Gy, ws)
    Hn = N.T @ H @ N
    a = N.T @ (g + H @ x_p)
    # In y the set of a slipping contact is {(0, 0, s): f_min <= s <= f_max}: the truncated
    # cone with mu = 0, so one projection serves all contacts (no select in the loop).
    mu_y = jnp.where(slipping, jnp.zeros_like(mu), mu_cone)
    w_scale = _safe_norm(ws) + F * f_min
    return _Problem(
        G=G, w=w, Jc=Jc, tau0=tau0, W=W, slip=slip, Gs=Gs, ws=ws, B=B, Gy=Gy, GGinv=GGinv,
        x_p=x_p, N=N, Hn=Hn, a=a, mu_y=mu_y, mu_cone=mu_cone, eps=eps, rho_rel=rho_rel,
        alpha=alpha, f_min=f_min, f_max=f_max, res_tol=res_tol, step_tol=step_tol,
        w_scale=w_scale, rho0=rho0,
    )  # fmt: skip


def _x_step_map(p: _Problem, rho: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(M (n, n), c (n,))`` with ``argmin_{Gy x = ws} 0.5 x^T H x + g^T x + rho/2 |x - v|^2
    = M v + c``: ``x = x_p + N (N^T H N + rho I)^-1 N^T (rho v - g - H x_p)``. Once per block
    (the penalty changes between blocks)."""
    k = p.Hn.shape[0]
    NR = p.N @ _spd_inverse(p.Hn + rho * jnp.eye(k, dtype=p.Hn.dtype))
    return rho * (NR @ p.N.T), p.x_p - NR @ p.a


def _project(p: _Problem, y: jax.Array) -> jax.Array:
    """``P_C(y)``, (n,) -> (n,): every contact's set in ``y`` is a truncated cone (``mu_y``)."""
    n = y.shape[0]
    y3 = y.reshape(n // 3, 3)
    k, z = _truncated_cone_scale(y3, p.mu_y, p.f_min, p.f_max)
    return _assemble(y3, k, z).reshape(n)


def _admm_step(p: _Problem, M, c, z, u):
    """One ADMM step (:func:`solve_forces`): ``(z, u, x, xr)`` after it, each (n,)."""
    x = M @ (z - u) + c
    xr = p.alpha * x + (1 - p.alpha) * z
    z_new = _project(p, xr + u)
    # Written as (u + xr) - z_new: the form u + (xr - z_new) made XLA:CPU insert a copy
    # in the loop and ran 2.2x slower (measured, B = 256).
    return z_new, u + xr - z_new, x, xr


def _check(p: _Problem, z, dz, du):
    """The tolerances at ``z``: ``(f (n,), residual (), met () bool, settled () bool)``, ``f =
    B z`` the forces, ``met`` the wrench tolerance, ``settled`` the step tolerance."""
    n = z.shape[0]
    F = n // 3
    f = jnp.einsum("fkl,fl->fk", p.B, z.reshape(F, 3)).reshape(n)
    residual = _safe_norm(p.Gs @ f - p.ws)
    met = residual <= p.res_tol * p.w_scale
    settled = dz + du <= p.step_tol * (_safe_norm(f) + F * p.f_min)
    return f, residual, met, settled


def _certified_infeasible(p: _Problem, z: jax.Array) -> jax.Array:
    """() bool, a separating hyperplane: with ``lam = (Gy Gy^T)^-1 (ws - Gy z)`` (for an
    infeasible wrench ``x - z`` tends to the gap between the affine set and the contact
    sets, which is ``Gy^T lam``: normal to both), every y in the sets has
    ``lam . Gy y <= support`` (closed form, the sets are compact); if that is below
    ``lam . ws - res_tol w_scale |lam|``, no y meets the wrench within the tolerance, ever,
    so the verdict of any step count is ``False``."""
    lam = p.GGinv @ (p.ws - p.Gy @ z)
    d = (p.Gy.T @ lam).reshape(-1, 3)
    a = d[:, 2] + p.mu_y * _safe_norm(d[:, :2])
    support = jnp.sum(jnp.maximum(p.f_min * a, p.f_max * a))
    bound = jnp.dot(lam, p.ws) - p.res_tol * p.w_scale * _safe_norm(lam)
    return support < bound


def _rebalanced_penalty(p: _Problem, rho, x, z, dz, u) -> jax.Array:
    """The next block's penalty (OSQP's rule, applied after every block since the
    refactorisation is paid anyway): balance the relative primal residual
    ``|x - z| / max(|x|, |z|)`` and the relative dual residual ``|dz| / |u|``; kept within
    [1e-3, 1e3] of the first one."""
    prim = _safe_div(_safe_norm(x - z), jnp.maximum(_safe_norm(x), _safe_norm(z)))
    dual = _safe_div(dz, _safe_norm(u))
    ratio = jnp.sqrt(_safe_div(prim, dual))
    ratio = jnp.where(jnp.isfinite(ratio) & (ratio > 0), ratio, jnp.ones_like(ratio))
    return jnp.clip(rho * ratio, p.rho0 * 1e-3, p.rho0 * 1e3)


def _decided(met, settled, infeasible, z) -> jax.Array:
    """The stopping rule, () bool: both tolerances hold, or certified infeasible, or the
    iterates are not finite (the verdict is then ``False`` at any step count)."""
    return (met & settled) | infeasible | ~jnp.all(jnp.isfinite(z))


def _admm_block(p: _Problem, s: SolverSettings, st: _AdmmState) -> _AdmmState:
    """``inner_iterations`` ADMM steps at the penalty ``st.rho``, then the checks of the block
    end and the rebalanced penalty."""
    M, c = _x_step_map(p, st.rho)
    # inner - 1 steps with the smallest carry (loop-carried extras cost copies), then the
    # last step in the open, whose x, dz and du the checks and the penalty update need.
    z, u = lax.fori_loop(
        0, s.inner_iterations - 1, lambda _, zu: _admm_step(p, M, c, *zu)[:2], (st.z, st.u)
    )
    z_prev = z
    z, u, x, xr = _admm_step(p, M, c, z, u)
    dz, du = _safe_norm(z - z_prev), _safe_norm(xr - z)
    _, _, met, settled = _check(p, z, dz, du)
    infeasible = _certified_infeasible(p, z)
    rho_new = _rebalanced_penalty(p, st.rho, x, z, dz, u)
    u = u * (st.rho / rho_new)
    done = _decided(met, settled, infeasible, z)
    return _AdmmState(st.k + 1, z, u, rho_new, dz, du, done, infeasible)


def _run_admm(p: _Problem, s: SolverSettings, active: jax.Array) -> _AdmmState:
    """The ADMM blocks from ``z = P_C(0)``, ``u = 0``: until decided (``early_exit``; at most
    ``outer_iterations``) or all ``outer_iterations``; none for an inactive instance."""
    dt = p.ws.dtype
    n = p.x_p.shape[0]
    zero = jnp.zeros((), dt)
    z0 = _project(p, jnp.zeros((n,), dt))
    init = _AdmmState(
        jnp.int32(0), z0, jnp.zeros((n,), dt), p.rho0, zero, zero, ~active, jnp.bool_(False)
    )
    if s.early_exit:
        return lax.while_loop(
            lambda st: (st.k < s.outer_iterations) & ~st.done,
            lambda st: _admm_block(p, s, st),
            init,
        )
    return lax.fori_loop(0, s.outer_iterations, lambda _, st: _admm_block(p, s, st), init)


def _answer(p: _Problem, st: _AdmmState, active: jax.Array, inner: int) -> ForceSolution:
    """The forces of the last iterate ``f = B z``, their torques, cost, margins and the verdict
    (:func:`solve_forces`' Verdict)."""
    f, residual, met, converged = _check(p, st.z, st.dz, st.du)
    tau = p.tau0 + p.Jc.T @ f
    cost = jnp.dot(tau, p.W * tau)
    f3 = f.reshape(-1, 3)
    margin = p.mu_cone * f3[:, 2] - _safe_norm(f3[:, :2])
    inputs = (
        p.G, p.w, p.Jc, p.tau0, p.W, p.slip, p.eps, p.rho_rel, p.alpha, p.mu_cone, p.f_min,
        p.f_max, p.res_tol, p.step_tol,
    )  # fmt: skip
    finite_in = jnp.stack([jnp.all(jnp.isfinite(a)) for a in inputs]).all()
    finite_out = jnp.all(jnp.isfinite(f)) & jnp.all(jnp.isfinite(tau)) & jnp.isfinite(st.u).all()
    feasible = finite_in & finite_out & met & converged & active & ~st.infeasible
    return ForceSolution(
        f=f, tau=tau, cost=cost, residual=residual, margin=margin, feasible=feasible,
        converged=converged & finite_out, iterations=st.k * inner,
        certified_infeasible=st.infeasible & finite_in & finite_out,
    )  # fmt: skip
