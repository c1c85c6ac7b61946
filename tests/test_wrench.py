"""The replay's force difference split into the net wrench's part and the internal force
(jaxmanip/sim/wrench.py): an internal force (one the grasp map sends to zero) leaves no net
error, a net wrench error comes back whole, and the split is a projection (hypothesis over
contact layouts)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmanip.sim.wrench import grasp_map, net_normal_errors

layout = st.integers(3, 5).flatmap(
    lambda n: st.tuples(
        st.lists(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), min_size=n, max_size=n),
        st.lists(st.floats(-3.0, 3.0), min_size=3 * n, max_size=3 * n),
        st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    )
)


def _case(dirs, forces):
    d = np.asarray(dirs, float)
    keep = np.linalg.norm(d, axis=1) > 0.1
    d = np.where(keep[:, None], d, [1.0, 0.0, 0.0]) / np.where(keep, np.linalg.norm(d, axis=1),
                                                                1.0)[:, None]  # fmt: skip
    centre = np.array([0.0, 0.0, 0.3])
    points = centre + 0.1 * d  # on a sphere, normals inward
    normals = -d
    f = np.asarray(forces, float).reshape(-1, 3)
    plan = SimpleNamespace(samples=SimpleNamespace(
        contact_point=points[None], contact_normal=normals[None], contact_force=f[None],
        object_pos=centre[None]))  # fmt: skip
    return plan, points, normals, f, centre


@settings(max_examples=60, deadline=None)
@given(layout)
def test_internal_forces_leave_no_net_error_and_net_errors_come_back(case):
    dirs, forces, wrench = case
    plan, points, normals, f, centre = _case(dirs, forces)
    G = grasp_map(points, centre)
    if np.linalg.matrix_rank(G, tol=1e-6) < 6:
        return  # a degenerate layout (collinear contacts): no unique split to test
    n = len(points)
    contact = np.ones((1, n), bool)
    # an internal force: any vector projected onto G's null space
    v = np.random.default_rng(0).normal(size=3 * n)
    internal = v - np.linalg.pinv(G) @ (G @ v)
    np.testing.assert_allclose(G @ internal, 0.0, atol=1e-9)
    err = net_normal_errors(plan, (f.reshape(-1) + internal).reshape(1, n, 3), contact)
    np.testing.assert_allclose(err, 0.0, atol=1e-9)
    # the least-norm forces of a wrench error come back whole (their normal components)
    net = np.linalg.pinv(G) @ np.asarray(wrench)
    err = net_normal_errors(plan, (f.reshape(-1) + net + internal).reshape(1, n, 3), contact)
    np.testing.assert_allclose(err[0], np.einsum("ca,ca->c", net.reshape(-1, 3), normals),
                               atol=1e-9)  # fmt: skip


def test_contacts_left_out_are_nan():
    plan, points, normals, f, _ = _case([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, -1, 0]], [1.0] * 12)
    contact = np.array([[True, True, True, False]])
    err = net_normal_errors(plan, f[None] + 0.1, contact)
    assert np.isnan(err[0, 3]) and np.all(np.isfinite(err[0, :3]))
    one = net_normal_errors(plan, f[None], np.array([[True, False, False, False]]))
    assert np.all(np.isnan(one))
