"""The plate-to-plate clearance of the local planner (issue 15): the separating-axis lower bound
that lets most samples skip the exact rectangle distances, and the batched check built on it,
which must give the exact check's answer sample by sample."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.config import load_config, load_model
from jaxmanip.kernels.collision import (
    plate_distances,
    plate_pairs,
    plate_separation_bound,
    plates_clear,
)
from jaxmanip.kernels.geometry import so3_exp

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
MODELS = {
    name: load_model(load_config(CONFIGS / name)) for name in ("yashima2004.toml", "yashima4f.toml")
}


def _frames(model, seed: int, B: int, spread: float):
    """B random sets of link frames (B, J, 3, 3), (B, J, 3): random rotations, positions within
    ``spread`` [m] of the origin (plates 20 cm long: overlapping, touching and far apart)."""
    rng = np.random.default_rng(seed)
    J = model.n_joints
    R = np.asarray(jax.vmap(so3_exp)(jnp.asarray(rng.normal(size=(B * J, 3)) * 2.0)))
    p = rng.normal(size=(B, J, 3)) * spread
    return jnp.asarray(R.reshape(B, J, 3, 3)), jnp.asarray(p)


_exact = jax.jit(jax.vmap(plate_distances, in_axes=(None, 0, 0)))
_bound = jax.jit(jax.vmap(plate_separation_bound, in_axes=(None, 0, 0)))


@pytest.mark.parametrize("name", sorted(MODELS))
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.05, 0.15, 0.5]))
def test_separation_bound_is_a_lower_bound(name, seed, spread):
    """Never above the exact distance; never below the centres' distance less both boxes'
    half diagonals (the centre line is one of its axes), so it clears plates far apart."""
    model = MODELS[name]
    R, p = _frames(model, seed, 32, spread)
    exact, bound = np.asarray(_exact(model, R, p)), np.asarray(_bound(model, R, p))
    assert exact.shape == bound.shape == (32, len(plate_pairs(model)))
    assert np.all(bound <= exact + 1e-12)
    leaf = np.asarray(model.leaf)
    size = np.asarray(model.plate_size)
    centre = np.asarray(p)[:, leaf] + np.einsum(
        "bfxy,fy->bfx", np.asarray(R)[:, leaf], np.asarray(model.plate_p)
    )
    for k, (a, b) in enumerate(plate_pairs(model)):
        dist = np.linalg.norm(centre[:, a] - centre[:, b], axis=-1)
        sphere = dist - 0.5 * (np.linalg.norm(size[a]) + np.linalg.norm(size[b]))
        assert np.all(bound[:, k] >= sphere - 1e-12)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
@pytest.mark.parametrize("name", sorted(MODELS))
def test_plates_clear_equals_the_exact_check(name, dtype):
    """Sample by sample the answer of ``plate_distances >= clearance`` (in the frames' dtype),
    for clearances that leave no sample, some (several gather rounds of 8) and all of them to
    the exact check; a NaN frame is never clear; samples not ``live`` are True, unchecked."""
    model = MODELS[name]
    R, p = _frames(model, 3, 40, 0.15)
    R, p = R.astype(dtype), p.at[5].set(jnp.nan).astype(dtype)
    exact = np.asarray(_exact(model, R, p)).min(-1)
    bound = np.asarray(_bound(model, R, p)).min(-1)
    check = jax.jit(lambda c, R, p, live: plates_clear(model, c, R, p, live))
    finite = np.isfinite(exact)
    live = np.arange(40) % 7 != 3
    for c in (1e-6, float(np.median(exact[finite])), float(np.max(exact[finite])) + 1.0):
        c = jnp.asarray(c, dtype)
        got = np.asarray(check(c, R, p, jnp.ones(40, bool)))
        np.testing.assert_array_equal(got, exact >= c)
        assert not got[5]
        got = np.asarray(check(c, R, p, jnp.asarray(live)))
        np.testing.assert_array_equal(got, np.where(live, exact >= c, True))
    # the middle clearance did leave more samples to the exact check than one round takes
    c = float(np.median(exact[finite]))
    assert np.sum(~(bound > c + 1e-9)) > 8
