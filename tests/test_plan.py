"""The typed plan (jaxmanip.io.plan): a plan's arrays round-trip through Plan and through a plan
file unchanged, a malformed one fails naming its key, and files as write_plan wrote them before
the type existed still read (docs/design.md, "Plan files")."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmanip import Plan, PlanMeta, read_plan, write_plan
from jaxmanip.errors import PlanFileError
from jaxmanip.io.plan import KEYS, SAMPLE_KEYS, ModelMeta, Samples
from jaxmanip.io.planfile import as_plan
from jaxmanip.planning.path import SAMPLE_FIELDS

MODEL = {
    "urdf": "/somewhere/hand.urdf",
    "urdf_xml": "<robot name='hand'/>",
    "object_radii": [0.035, 0.035, 0.035],
    "object_mass": 0.1,
    "friction": 0.5,
    "gravity": [0.0, 0.0, -9.81],
}


def old_meta(E: int, F: int) -> dict:
    """A meta as plan_arrays wrote it (format 1), in its key order, with a null count (``ratio``
    of a plan without subgoals) and a key the type does not know."""
    names = ["R" * F] * E
    return {
        "config": {"object": {"radii": MODEL["object_radii"]}, "planner": {"max_iterations": 9}},
        "model": dict(MODEL),
        "seed": 3,
        "success": True,
        "time_s": 0.25,
        "compile_s": 30.5,
        "candidates": 1,
        "subgoals": 0,
        "ratio": None,
        "switches": 0,
        "edges": E,
        "relocations": 0,
        "iterations": 6,
        "mode_sequence": names,
        "stop": "goal",
        "solver": {"outer_iterations": 5, "eps": 1e-9},
        "tree": {"nodes_pos": [[0.0, 0.0, 0.1]], "parent": [-1]},
        "version": "0.1.0",
        "format": 1,
        "later_key": {"kept": [1, 2]},
    }


def plan_arrays_of(lengths, F: int, J: int, seed: int = 0) -> dict:
    """A plan file's arrays (meta the JSON string) of edges with ``lengths`` samples, F fingers,
    J joints: random float64 samples, rolling modes, as write_plan writes them."""
    rng = np.random.default_rng(seed)
    K, E = sum(lengths), len(lengths)
    out = {
        "t": np.cumsum(rng.uniform(0.01, 0.1, K)),
        "edge": np.repeat(np.arange(E), lengths).astype(np.int64),
        "object_pos": rng.normal(size=(K, 3)),
        "object_rot": rng.normal(size=(K, 3, 3)),
        "q": rng.normal(size=(K, J)),
        "qd": rng.normal(size=(K, J)),
        "tau": rng.normal(size=(K, J)),
        "contact_point": rng.normal(size=(K, F, 3)),
        "contact_normal": rng.normal(size=(K, F, 3)),
        "contact_force": rng.normal(size=(K, F, 3)),
        "mode": np.zeros((E, F), np.int64),
        "nodes_pos": rng.normal(size=(E + 1, 3)),
        "nodes_rot": rng.normal(size=(E + 1, 3, 3)),
    }
    out["meta"] = np.array(json.dumps(old_meta(E, F)))
    return out


def assert_same_arrays(a: dict, b: dict) -> None:
    """The same keys, dtypes and values (NaN equal to NaN), meta as the same mapping."""
    assert set(a) == set(b) == set(KEYS)
    for k in KEYS:
        if k == "meta":
            assert json.loads(str(a[k])) == json.loads(str(b[k]))
        else:
            assert a[k].dtype == b[k].dtype, k
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# ----------------------------------------------------------------------------- the keys


def test_the_sample_keys_are_the_path_edges_fields_and_the_edge_index():
    assert SAMPLE_KEYS == ("t", "edge", *SAMPLE_FIELDS[1:]) and SAMPLE_FIELDS[0] == "t"
    assert tuple(f.name for f in dataclasses.fields(Samples)) == SAMPLE_KEYS
    assert KEYS == SAMPLE_KEYS + ("mode", "nodes_pos", "nodes_rot", "meta")


# ----------------------------------------------------------------------------- round trips


@settings(max_examples=25, deadline=None)
@given(
    lengths=st.lists(st.integers(2, 7), min_size=1, max_size=5),
    F=st.integers(1, 5),
    J=st.integers(1, 16),
    seed=st.integers(0, 2**16),
)
def test_arrays_round_trip_through_plan(lengths, F, J, seed):
    """Any K, E, F, J: arrays -> Plan -> arrays is the identity, the meta's JSON string included
    (its key order, its null and its unknown key kept); the Plan's attributes are the arrays."""
    arrays = plan_arrays_of(lengths, F, J, seed)
    plan = Plan.from_arrays(arrays)
    back = plan.to_arrays()
    assert_same_arrays(back, arrays)
    assert str(back["meta"]) == str(arrays["meta"])
    assert Plan.from_arrays(back).meta == plan.meta
    K, E = sum(lengths), len(lengths)
    assert len(plan.samples) == K and len(plan.edges) == E and len(plan.nodes) == E + 1
    assert (plan.n_fingers, plan.n_joints) == (F, J)
    for e in range(E):
        rows = plan.edges.samples(e)
        assert rows.stop - rows.start == lengths[e]
        assert np.all(plan.samples.edge[rows] == e)
        np.testing.assert_array_equal(plan.edge_samples(e).q, arrays["q"][rows])
    assert not plan.edges.regrasp.any()


def test_a_written_plan_reads_back_identical(tmp_path):
    """write_plan -> read_plan: the same arrays (dtypes included) and the same meta."""
    arrays = plan_arrays_of([3, 5, 2], F=4, J=12)
    arrays["contact_point"][4, 1] = np.nan  # a lifted finger's point between its edge's ends
    path = tmp_path / "p.npz"
    write_plan(path, arrays)
    plan = read_plan(path)
    assert_same_arrays(plan.to_arrays(), arrays)
    assert plan.meta.to_dict() == json.loads(str(arrays["meta"]))
    write_plan(tmp_path / "again.npz", plan.to_arrays())
    with np.load(path) as a, np.load(tmp_path / "again.npz") as b:
        assert_same_arrays(dict(a), dict(b))
        assert str(a["meta"]) == str(b["meta"])
    assert as_plan(plan) is plan
    assert_same_arrays(as_plan(path).to_arrays(), arrays)
    assert_same_arrays(as_plan(str(path)).to_arrays(), arrays)


def test_an_old_file_reads_by_attribute(tmp_path):
    """A file as write_plan wrote it before the typed plan (meta a JSON string in plan_arrays'
    key order): every meta key by attribute, unknown ones in extra, nulls kept as null."""
    path = tmp_path / "old.npz"
    np.savez(path, **plan_arrays_of([4, 4], F=3, J=9))
    plan = read_plan(path)
    m = plan.meta
    assert isinstance(m.model, ModelMeta) and m.model.urdf_xml == MODEL["urdf_xml"]
    assert m.model.object_radii == tuple(MODEL["object_radii"]) and m.model.gravity[2] == -9.81
    assert (m.seed, m.edges, m.switches, m.mode_sequence) == (3, 2, 0, ["RRR", "RRR"])
    assert (m.candidates, m.subgoals, m.ratio, m.stop, m.format) == (1, 0, None, "goal", 1)
    assert m.solver["outer_iterations"] == 5 and m.tree == {
        "nodes_pos": [[0.0, 0.0, 0.1]],
        "parent": [-1],
    }
    assert m.refine is None and m.extra == {"later_key": {"kept": [1, 2]}}
    d = m.to_dict()
    assert list(d) == list(old_meta(2, 3)) and d["ratio"] is None and "refine" not in d


def test_meta_fields_set_or_dropped_after_reading():
    """A field set after reading is written (after the keys read); one set to None is left out
    unless the file held it as null; a meta made in code writes its set fields only."""
    m = Plan.from_arrays(plan_arrays_of([2], F=2, J=2)).meta
    d = dataclasses.replace(m, tree=None, refine={"iterations": 3}).to_dict()
    assert "tree" not in d and list(d)[-1] == "refine" and d["refine"] == {"iterations": 3}
    assert "ratio" in d and d["ratio"] is None
    made = PlanMeta(
        config={}, model=ModelMeta.from_dict(MODEL), seed=None, switches=0, edges=1,
        mode_sequence=["RR"], solver={},
    )  # fmt: skip
    d = made.to_dict()
    assert d["seed"] is None and "tree" not in d and "ratio" not in d and d["format"] == 1
    # in the fields' order, the same in every process (no set's order)
    assert list(d) == ["config", "model", "seed", "switches", "edges", "mode_sequence", "solver",
                       "format"]  # fmt: skip
    assert PlanMeta.from_dict(json.loads(json.dumps(d))) == made


# ----------------------------------------------------------------------------- validation


def _bad(arrays: dict, match: str, where: str = "plan") -> None:
    with pytest.raises(PlanFileError, match=f"^{where}: .*{match}"):
        Plan.from_arrays(arrays, where)


@pytest.mark.parametrize("key", KEYS)
def test_a_missing_key_is_named(key):
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    del arrays[key]
    _bad(arrays, f"missing keys {key}$", where="x.npz")


@pytest.mark.parametrize(
    "key", [k for k in KEYS if k not in ("t", "meta", "q", "contact_point", "mode")]
)
def test_a_wrong_shape_is_named(key):
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    arrays[key] = arrays[key][:-1]
    _bad(arrays, f"{key} has shape .* expected")


@pytest.mark.parametrize("key", ["t", "q", "contact_point", "mode"])
def test_a_wrong_rank_is_named(key):
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    arrays[key] = arrays[key][..., None]
    _bad(arrays, key)


@pytest.mark.parametrize(
    "key", [k for k in SAMPLE_KEYS if k != "edge"] + ["nodes_pos", "nodes_rot"]
)
def test_samples_must_be_float64(key):
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    arrays[key] = arrays[key].astype(np.float32)
    _bad(arrays, f"{key} must be float64, got float32")


@pytest.mark.parametrize("key", ["edge", "mode"])
def test_edges_and_modes_must_be_integers(key):
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    arrays[key] = arrays[key].astype(np.float64)
    _bad(arrays, f"{key} must be integers, got float64")


@pytest.mark.parametrize(
    "edge",
    [
        [0, 0, 0, 1, 1, 0],
        [1, 1, 1, 0, 0, 0],
        [0, 0, 0, 0, 0, 1],
        [0, 0, 0, 0, 0, 0],
        [0, 0, 2, 2, 1, 1],
    ],
)
def test_edges_out_of_order_are_named(edge):
    """Samples must run through the edges 0 ... E - 1 in order, at least two each."""
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    arrays["edge"] = np.array(edge, np.int64)
    _bad(arrays, "edge must run through 0 ... 1 in order, at least 2 samples each")


def test_non_json_meta_is_named():
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    _bad({**arrays, "meta": np.array("{not json")}, "meta is not valid JSON")
    _bad({**arrays, "meta": np.array("[1, 2]")}, "meta must be a JSON object")
    meta = json.loads(str(arrays["meta"]))
    _bad({**arrays, "meta": {**meta, "seed": np.int64(3)}}, "meta.seed is not JSON")
    _bad({**arrays, "meta": {**meta, "tree": {"a": np.zeros(2)}}}, "meta.tree is not JSON")


@pytest.mark.parametrize(
    "key", ["config", "model", "seed", "mode_sequence", "switches", "edges", "solver"]
)
def test_meta_missing_a_required_key_is_named(key):
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    meta = json.loads(str(arrays["meta"]))
    del meta[key]
    _bad({**arrays, "meta": meta}, f"meta lacks '{key}'")


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("config", [], "meta.config must be a JSON object, got list"),
        ("solver", "x", "meta.solver must be a JSON object, got str"),
        ("mode_sequence", "RR", "meta.mode_sequence must be a list of mode names"),
        ("switches", 1.5, "meta.switches must be an integer, got float"),
        ("edges", None, "meta.edges must be an integer, got NoneType"),
        ("seed", "3", "meta.seed must be an integer or null"),
        ("model", {"urdf": "x"}, "meta.model is malformed .*KeyError"),
        ("model", {**MODEL, "gravity": [0.0, -9.81]}, "meta.model is malformed .*2 components"),
    ],
)
def test_meta_of_the_wrong_type_is_named(key, value, words):
    arrays = plan_arrays_of([3, 3], F=2, J=3)
    meta = json.loads(str(arrays["meta"]))
    meta[key] = value
    _bad({**arrays, "meta": meta}, words)


def test_not_a_plan(tmp_path):
    with pytest.raises(PlanFileError, match="plan file not found"):
        read_plan(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(PlanFileError, match="junk.npz: not a readable .npz plan file"):
        read_plan(tmp_path / "junk.npz")
    with pytest.raises(PlanFileError, match="expected a plan, a plan file path or a plan dict"):
        as_plan(3)
