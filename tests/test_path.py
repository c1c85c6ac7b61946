"""Path edges (jaxmanip.planning.path): the one type from REACHABLE's answer to the plan file and back."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmanip import Plan
from jaxmanip.io.plan import SAMPLE_KEYS
from jaxmanip.io.planfile import path_arrays
from jaxmanip.planning.path import REACH_FIELDS, SAMPLE_FIELDS, PathEdge, switches


def _edge(rng, T, F=2, J=4, mode=(0, 1)) -> PathEdge:
    shapes = dict(t=(T,), object_pos=(T, 3), object_rot=(T, 3, 3), q=(T, J), qd=(T, J),
                  tau=(T, J), contact_point=(T, F, 3), contact_normal=(T, F, 3),
                  contact_force=(T, F, 3))  # fmt: skip
    assert set(shapes) == set(SAMPLE_FIELDS)
    arrays = {k: rng.normal(size=v) for k, v in shapes.items()}
    arrays["t"] = np.cumsum(rng.uniform(0.01, 0.1, T)) - 0.01  # increasing, from near 0
    arrays["t"] -= arrays["t"][0]
    return PathEdge(**arrays, mode=np.array(mode, np.int64), dT=float(arrays["t"][-1]))


@settings(max_examples=20, deadline=None)
@given(lengths=st.lists(st.integers(2, 6), min_size=1, max_size=4), seed=st.integers(0, 2**16))
def test_plan_file_arrays_give_the_edges_back(lengths, seed):
    """Edges -> the plan file's per-sample arrays (path_arrays) -> the edges again
    (PathEdge.from_samples, each edge's samples by the ``edge`` index): the same edges, times
    from each edge's start, modes and durations included."""
    rng = np.random.default_rng(seed)
    edges = [_edge(rng, T, mode=rng.integers(0, 2, 2)) for T in lengths]
    arrays = path_arrays(edges)
    assert set(arrays) == set(SAMPLE_KEYS) | {"mode"}
    # one clock along the path: increasing within edges, repeated where one ends and one starts
    dt = np.diff(arrays["t"])
    same_edge = np.diff(arrays["edge"]) == 0
    assert np.all(dt[same_edge] > 0) and np.all(dt[~same_edge] == 0)
    plan = _plan_of(arrays)
    for e, edge in enumerate(edges):
        idx = np.flatnonzero(plan.samples.edge == e)
        for rows in (idx, plan.edges.samples(e)):  # an index array or the edge's slice
            back = PathEdge.from_samples(plan, rows, plan.edges.mode[e])
            for k in SAMPLE_FIELDS:
                np.testing.assert_allclose(getattr(back, k), getattr(edge, k), rtol=0, atol=1e-12)
            assert back.mode_name == edge.mode_name
            assert back.dT == pytest.approx(edge.dT, abs=1e-12)
        back.q[:] = np.nan  # a copy, not a view of the plan's samples
        assert np.all(np.isfinite(plan.samples.q))


def _plan_of(arrays: dict) -> Plan:
    """The Plan of path_arrays' samples, with nodes and a meta that from_samples does not read."""
    E = arrays["mode"].shape[0]
    model = dict(urdf="", urdf_xml="", object_radii=[1, 1, 1], object_mass=1, friction=1,
                 gravity=[0, 0, -1])  # fmt: skip
    meta = dict(config={}, model=model, seed=0, mode_sequence=[], switches=0, edges=E, solver={})
    nodes = dict(nodes_pos=np.zeros((E + 1, 3)), nodes_rot=np.tile(np.eye(3), (E + 1, 1, 1)))
    return Plan.from_arrays({**arrays, **nodes, "meta": meta})


def test_from_reach_names_the_forces_once():
    """From REACHABLE's field names (``force``) to the plan file's (``contact_force``), row i,
    copied (not a view of the batch)."""
    rng = np.random.default_rng(1)
    a, b = _edge(rng, 3), _edge(rng, 3)
    res = {src: np.stack([getattr(a, k), getattr(b, k)]) for k, src in REACH_FIELDS.items()}
    assert "force" in res and "contact_force" not in res
    e = PathEdge.from_reach(res, 1, b.mode, b.dT)
    for k in SAMPLE_FIELDS:
        np.testing.assert_array_equal(getattr(e, k), getattr(b, k))
    res["force"][1] += 1.0
    np.testing.assert_array_equal(e.contact_force, b.contact_force)  # a copy


def test_reach_fields_are_reachables_trajectories():
    """REACH_FIELDS reads exactly the ReachResult fields the local planner names as a path
    edge's trajectories (local_planner.EDGE_KEYS)."""
    from jaxmanip.planning.local_planner import EDGE_KEYS

    assert sorted(REACH_FIELDS.values()) == sorted(EDGE_KEYS)


def test_switches():
    assert switches([]) == switches(["RRR"]) == 0
    assert switches(["RRR", "RRR", "RSR", "RSR", "RRR"]) == 2


def test_path_edge_names():
    e = _edge(np.random.default_rng(0), 3)
    assert e.mode_name == "RS"
    np.testing.assert_array_equal(e.q_B, e.q[-1])
