"""EXTEND_RANDOM_TREE end to end (slow: compiles the local planner for batches of 1 and 4)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _planner_cases import CFG, CHECK_NAMES, MODEL, lowered_during

from jaxmanip import Planner, check_plan, plan_arrays, read_plan, write_plan
from jaxmanip.io.planfile import KEYS, model_meta
from jaxmanip.planning.path import SAMPLE_FIELDS

pytestmark = pytest.mark.slow
SEED = 1


@pytest.fixture(scope="module")
def planner():
    return Planner(CFG, MODEL, batch=1)


@pytest.fixture(scope="module")
def first_run(planner):
    """The planner's first run, and the programs lowered (so compiled) while it ran."""
    (r,), lowered = lowered_during(lambda: planner.run([SEED]))
    return r, lowered


@pytest.fixture(scope="module")
def result(first_run):
    return first_run[0]


def test_no_compilation_while_planning(first_run):
    """Everything the planner runs is compiled when it is built: its first run lowers nothing
    (no eager host-side helpers either, e.g. ``jnp.asarray``'s staging or device-array
    indexing)."""
    assert first_run[1] == []


@pytest.fixture(scope="module")
def plan_file(result, tmp_path_factory):
    path = tmp_path_factory.mktemp("plan") / "plan.npz"
    write_plan(path, plan_arrays(result, CFG, MODEL))
    return path


def test_seed_succeeds(result):
    assert result.success
    assert result.candidates <= CFG.planner.max_iterations
    assert result.subgoals == len(result.nodes_pos) - 1 and result.subgoals >= len(result.path) - 1
    # counts agree with the path
    seq = result.mode_sequence
    assert result.edges == len(result.path) == len(seq)
    assert result.switches == sum(a != b for a, b in zip(seq[:-1], seq[1:], strict=True))
    # the path is connected: each edge starts where the previous ended, from the root to the goal
    np.testing.assert_allclose(result.path[0].object_pos[0], result.nodes_pos[0])
    for a, b in zip(result.path[:-1], result.path[1:], strict=True):
        for k in ("q", "object_pos", "object_rot"):
            np.testing.assert_allclose(getattr(a, k)[-1], getattr(b, k)[0], atol=1e-12)
    np.testing.assert_allclose(result.path[-1].object_pos[-1], result.goal_pos, atol=1e-12)
    np.testing.assert_allclose(result.path[-1].object_rot[-1], result.goal_rot, atol=1e-12)
    # tree invariants: parents precede children; every candidate's verdict is in the log
    assert all(result.parent[k] < k for k in range(1, len(result.parent)))
    assert len(result.drawn) == result.candidates
    assert sum(c.reachable for c in result.drawn) == result.subgoals


def test_same_seed_same_plan(planner, result):
    (again,) = planner.run([SEED])
    assert again.counts() | {"time_s": 0} == result.counts() | {"time_s": 0}
    for a, b in zip(again.path, result.path, strict=True):
        assert a.mode_name == b.mode_name and a.dT == b.dT
        for k in SAMPLE_FIELDS:
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


def test_seed_independent_of_batch(result):
    """A seed gives the same plan alone and in a batch of 4 (its draws are its own). The batch
    takes its 5 seeds from an iterator, one each time a slot is free: the fifth only once a
    tree has finished, never more trees than slots; results in the order given."""
    planner = Planner(CFG, MODEL, batch=4)
    finished: list[int] = []
    growing: list[int] = []  # trees started and not finished, at each draw

    def seeds():
        for s in (3, SEED, 2, 0, 5):
            growing.append(len(drawn) - len(finished))
            drawn.append(s)
            yield s

    drawn: list[int] = []
    batch = planner.run(seeds(), on_done=lambda r: finished.append(r.seed))
    assert [x.seed for x in batch] == drawn == [3, SEED, 2, 0, 5]
    assert sorted(finished) == sorted(drawn)
    assert growing[:4] == [0, 1, 2, 3] and growing[4] <= 3, growing  # the fifth waited
    assert all(x.candidates > 0 for x in batch)
    r = batch[1]
    assert r.seed == SEED and r.success
    keys = ("candidates", "subgoals", "switches", "edges", "mode_sequence", "iterations")
    assert {k: r.counts()[k] for k in keys} == {k: result.counts()[k] for k in keys}
    for a, b in zip(r.path, result.path, strict=True):
        for k in SAMPLE_FIELDS:
            np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=1e-9)
    assert len({x.seed for x in batch}) == 5


def test_plan_file_format(plan_file, result):
    with np.load(plan_file) as z:
        assert set(KEYS) <= set(z.files)
    plan = read_plan(plan_file)
    K = sum(e.t.shape[0] for e in result.path)
    E, F, J = len(result.path), MODEL.n_fingers, MODEL.n_joints
    s = plan.samples
    assert s.t.shape == (K,) and s.q.shape == (K, J) and s.contact_force.shape == (K, F, 3)
    assert (
        plan.edges.mode.shape == (E, F)
        and plan.nodes.pos.shape == (E + 1, 3)
        and plan.nodes.rot.shape == (E + 1, 3, 3)
    )
    assert np.all(np.diff(s.t) >= 0) and s.t[0] == 0.0
    meta = plan.meta.to_dict()
    for k in (
        "config",
        "model",
        "seed",
        "time_s",
        "candidates",
        "subgoals",
        "switches",
        "edges",
        "mode_sequence",
        "solver",
        "version",
    ):
        assert k in meta, k
    assert plan.meta.model.urdf_xml.lstrip().startswith("<?xml")
    assert list(plan.meta.model.gravity) == list(CFG.world.gravity)
    assert plan.meta.config["world"]["gravity"] == list(CFG.world.gravity)
    assert plan.meta.mode_sequence == result.mode_sequence and plan.meta.seed == SEED
    # rotations in the file are rotations
    R = s.object_rot
    np.testing.assert_allclose(
        np.einsum("kab,kac->kbc", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )


def test_gravity_in_the_plan_meta_is_the_configs():
    """The plan file's model records the config's gravity, not a constant."""
    other = dataclasses.replace(CFG, world=dataclasses.replace(CFG.world, gravity=(0.5, 0.0, -9.0)))
    assert model_meta(other, MODEL)["gravity"] == [0.5, 0.0, -9.0]
    assert model_meta(CFG, MODEL)["gravity"] == list(CFG.world.gravity)


def test_check_passes(plan_file):
    checks = check_plan(read_plan(plan_file))
    assert all(c.ok for c in checks), "\n".join(c.line() for c in checks)
    assert [c.name for c in checks] == CHECK_NAMES


@pytest.mark.parametrize(
    "key,change,failing",
    [
        (
            "contact_force",
            lambda a: a.__setitem__((10, 0, 2), a[10, 0, 2] * 1.2),
            "object Newton-Euler",
        ),
        ("tau", lambda a: a.__setitem__((20, 4), a[20, 4] + 0.2), "hand dynamics (eq. 11)"),
        (
            "contact_point",
            lambda a: a.__setitem__((30, 1, 0), a[30, 1, 0] + 1e-3),
            "contact on object",
        ),
    ],
)
def test_check_fails_perturbed(plan_file, tmp_path, key, change, failing):
    arrays = read_plan(plan_file).to_arrays()
    arr = arrays[key].copy()
    change(arr)
    arrays[key] = arr
    bad = tmp_path / "bad.npz"
    write_plan(bad, arrays)
    checks = {c.name: c for c in check_plan(read_plan(bad))}
    assert not checks[failing].ok, checks[failing].line()
