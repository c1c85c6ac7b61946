"""Slip targets (``planner.slip_targets``, issue 22): a sliding finger's re-centring toward one
of K points of its plate, each (mode, target) one more instance of REACHABLE's batch, each
mode's best choice kept. Slow: compiles REACHABLE for K = 1 and K = 3."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_reachable import MAIN, E, setup

from jaxmanip import params_from_config
from jaxmanip.kernels.contact import SLIDING
from jaxmanip.planning import local_planner as R
from jaxmanip.planning.params import slip_targets

pytestmark = pytest.mark.slow
K = 3


def with_targets(cfg, k: int, radius: float = 0.5):
    return dataclasses.replace(
        cfg, planner=dataclasses.replace(cfg.planner, slip_targets=k, slip_target_radius=radius)
    )


@pytest.fixture(scope="module")
def S():
    with jax.numpy_dtype_promotion("strict"):
        return setup()


def test_target_rows_lie_on_the_plate(S):
    """Row 0 the plate centres; the other rows on the ellipse of the radius fraction of each
    plate's half size less the plate margin, evenly spaced in angle."""
    cfg, model = S["cfg"], S["model"]
    t = slip_targets(with_targets(cfg, 5, 0.4), model)
    assert t.shape == (5, model.n_fingers, 2) and np.all(t[0] == 0)
    half = np.asarray(model.plate_size)[:, :2] / 2 - cfg.contact.plate_margin
    np.testing.assert_allclose(np.sum((t[1:] / (0.4 * half)) ** 2, -1), 1.0, rtol=1e-12)
    ang = np.arctan2(t[1:, 0, 1] / half[0, 1], t[1:, 0, 0] / half[0, 0])
    np.testing.assert_allclose(np.diff(np.unwrap(ang)), np.pi / 2, rtol=1e-12)
    assert slip_targets(cfg, model).shape == (1, model.n_fingers, 2)  # the default: centres


def test_target_moves_only_sliding_fingers(S):
    """The velocity field with a target of zeros is the one without (exactly); a target off
    the centre changes the joint velocity of a sliding mode, not of the all-rolling one."""
    model, params = S["model"], S["params"]
    edge = jax.tree.map(lambda a: jnp.asarray(a[1]), S["main_edges"])  # "slide"
    q, t = jnp.asarray(S["g"].q), jnp.asarray(0.4)
    target = jnp.asarray(slip_targets(with_targets(S["cfg"], 3), model)[1])
    for mode in params.modes:
        m = jnp.asarray(mode, jnp.int32)
        plain = R.velocity_field(model, params, edge, m, q, t)[0]
        zero = R.velocity_field(model, params, edge, m, q, t, None, jnp.zeros_like(target))[0]
        moved = R.velocity_field(model, params, edge, m, q, t, None, target)[0]
        np.testing.assert_array_equal(zero, plain)
        if SLIDING in mode:
            assert np.abs(np.asarray(moved - plain)).max() > 1e-6, mode
        else:
            np.testing.assert_array_equal(moved, plain)


def test_each_mode_keeps_its_best_choice(S):
    """K = 3 on the main batch: every mode feasible wherever the centre alone made it
    feasible, at no higher cost (the centre is one of its choices); the all-rolling mode's
    verdict, first failing step and cost unchanged (its one choice); OPTIMAL_CM over the
    modes as before (the least cost among the feasible)."""
    model = S["model"]
    params = params_from_config(with_targets(S["cfg"], K), model)
    res = jax.tree.map(
        np.asarray, R.reachable(model, params, jax.tree.map(jnp.asarray, S["main_edges"]))
    )
    base = S["main"]
    assert res.feasible.shape == base.feasible.shape == (E, len(params.modes))
    assert np.all(res.feasible >= base.feasible), (MAIN, res.feasible, base.feasible)
    f = base.feasible
    assert np.all(res.cost[f] <= base.cost[f] * (1 + 1e-12))
    rolling = [i for i, m in enumerate(params.modes) if SLIDING not in m]
    for name in ("feasible", "first_fail", "reason", "cost"):
        np.testing.assert_array_equal(
            getattr(res, name)[:, rolling], getattr(base, name)[:, rolling]
        )
    assert np.all(res.reachable == res.feasible.any(axis=1))
    for e in np.flatnonzero(res.reachable):
        assert res.best[e] == np.argmin(np.where(res.feasible[e], res.cost[e], np.inf))
        L = np.sum(np.asarray(params.W) * res.tau[e] ** 2, -1)
        cost = np.sum(0.5 * (L[1:] + L[:-1]) * np.diff(res.t[e]))
        np.testing.assert_allclose(res.cost[e, res.best[e]], cost, rtol=1e-12)
