"""Path refinement (jaxmanip.planning.refine, issue 14): shortcuts, subgoal refinement, plan files, CLI.

Cheap by construction: one Refiner (REACHABLE compiled once, E = 4 as in test_reachable, so
the persistent compilation cache can share the program), and a plan built without the tree: a
small edge of the paper task that is reachable directly (test_reachable's "small": 5 deg about
the goal axis, +1 cm on each axis), split into three sub-edges along its geodesic and evaluated
edge after edge from the initial grasp.
"""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CFG, MODEL, lowered_during, one_line_error, run_cli

from jaxmanip import Refiner, RefineSettings, goal_pose, initial_pose
from jaxmanip.check import check_plan
from jaxmanip.io.planfile import (
    SAMPLE_KEYS,
    as_plan,
    model_meta,
    path_arrays,
    read_plan,
    write_plan,
)
from jaxmanip.kernels import geometry
from jaxmanip.planning.grasp import initial_grasp
from jaxmanip.planning.path import switches
from jaxmanip.planning.refine import margins, path_of_plan, refined_arrays
from jaxmanip.study.tasks import with_overrides

E = 4
SPLIT = 3


@pytest.fixture(scope="module")
def refiner():
    return Refiner(CFG, MODEL, batch=E)


def _plan(refiner, nodes_pos, nodes_rot, q0, cfg=CFG):
    """A plan file's arrays (meta as plan_arrays writes it, without the tree) for the path
    through the given nodes, 1 s per edge, each edge from the hand state the last reached;
    ``cfg``: the task in its meta (its goal the path's last node)."""
    m = len(nodes_pos) - 1
    dT = np.ones((1, m))
    cost, outs = refiner.evaluate(nodes_pos[None], nodes_rot[None], dT, q0)
    assert np.isfinite(cost[0]), "the test path must be feasible"
    path = refiner.path_from(nodes_pos[None], nodes_rot[None], dT, outs, 0)
    arrays = path_arrays(path.edges)
    arrays["nodes_pos"], arrays["nodes_rot"] = path.nodes_pos, path.nodes_rot
    seq = path.mode_sequence
    meta = dict(
        config=cfg.to_dict(),
        model=model_meta(cfg, MODEL),
        seed=0,
        edges=m,
        mode_sequence=seq,
        switches=switches(seq),
        solver={},
    )
    arrays["meta"] = np.array(json.dumps(meta))
    return as_plan(arrays), path


@pytest.fixture(scope="module")
def split_plan(refiner):
    """The direct small edge split into SPLIT sub-edges (a plan), and the direct edge's nodes."""
    g = initial_grasp(CFG, MODEL)
    x0, R0 = (np.asarray(a) for a in initial_pose(CFG))
    xg, Rg = (np.asarray(a) for a in goal_pose(CFG))
    k = geometry.so3_log(jnp.asarray(R0.T @ Rg))
    k = np.asarray(k) / np.linalg.norm(np.asarray(k))
    rotvec, dp = np.deg2rad(5.0) * k, np.full(3, 0.01)
    f = np.linspace(0.0, 1.0, SPLIT + 1)
    pos = x0 + f[:, None] * dp
    rot = np.stack([R0 @ np.asarray(geometry.so3_exp(jnp.asarray(s * rotvec))) for s in f])
    # the task of the plan's meta: its goal is where the split path ends (jaxmanip check holds a
    # plan to its config's goal)
    goal = {
        "task.goal_axis": list(k),
        "task.goal_angle_deg": 5.0,
        "task.goal_translation": list(dp),
    }
    plan, path = _plan(refiner, pos, rot, np.asarray(g.q), with_overrides(CFG, goal))
    return plan, path


def test_shortcut_of_a_split_edge_is_the_direct_edge(refiner, split_plan):
    plan, path = split_plan
    assert path.n_edges == SPLIT
    short = refiner.shortcut(path, plan.samples.q[0])
    assert short is not None and short.n_edges == 1
    np.testing.assert_array_equal(short.nodes_pos, path.nodes_pos[[0, -1]])
    np.testing.assert_array_equal(short.nodes_rot, path.nodes_rot[[0, -1]])
    assert short.cost < path.cost  # a third of the time holding the object


def test_costs_of_a_plan_file_are_reachables(refiner, split_plan):
    """The cost read back from a plan's samples (trapezoid of tau^T W tau) is REACHABLE's."""
    plan, path = split_plan
    np.testing.assert_allclose(path_of_plan(plan, refiner.W).costs, path.costs, rtol=1e-12)


SETTINGS = RefineSettings(iterations=10, seed=5)  # converges (patience) in about 10


@pytest.fixture(scope="module")
def refined(refiner, split_plan):
    """The split plan refined twice with one seed (the second run: what it lowered)."""
    plan, _ = split_plan
    a = refiner.refine(plan, SETTINGS, check=False)
    b, lowered = lowered_during(lambda: refiner.refine(plan, SETTINGS, check=False))
    return (a.path, a.info), (b.path, b.info), lowered


def test_refined_plan_is_cheaper_and_passes_check(refined, split_plan):
    (path, info), _, _ = refined
    plan, _ = split_plan
    assert info.changed and info.edges_before == SPLIT and info.edges_after == 1
    assert info.cost_after <= info.cost_before * (1 - 0.3)
    assert info.cost_after == pytest.approx(path.cost)
    arrays = refined_arrays(plan, path, info, "split.npz")
    checks = check_plan(as_plan(arrays))
    assert all(c.ok for c in checks), [c.line() for c in checks if not c.ok]
    meta = as_plan(arrays).meta
    assert meta.edges == 1 and meta.tree is None
    assert meta.refine["source"] == "split.npz" and len(meta.refine["source_sha256"]) == 64
    assert meta.refine["cost_before"] == info.cost_before


def test_refinement_is_deterministic_and_compiles_nothing_again(refined):
    (pa, ia), (pb, ib), lowered = refined
    assert lowered == []
    assert ia.cost_after == ib.cost_after and ia.history == ib.history
    for ea, eb in zip(pa.edges, pb.edges, strict=True):
        for k in ("q", "tau", "contact_force", "object_pos"):
            np.testing.assert_array_equal(getattr(ea, k), getattr(eb, k))


def test_second_refinement_changes_little(refiner, refined, split_plan):
    """The refined plan, refined again with the same settings: its plan file gives back the
    first refinement's cost exactly (samples written and read back), it keeps its one edge,
    and the first refinement left less than 2 % to gain (it stopped at a local optimum, not
    early)."""
    (path, info), _, _ = refined
    plan, _ = split_plan
    again = as_plan(refined_arrays(plan, path, info))
    assert again.meta.refine["cost_after"] == info.cost_after
    r2 = refiner.refine(again, SETTINGS, check=False)
    path2, info2 = r2.path, r2.info
    assert info2.cost_before == pytest.approx(info.cost_after, rel=1e-12)
    assert info2.edges_before == info2.edges_after == info.edges_after == 1
    assert "shortcut" not in info2.stages  # one edge: nothing to shortcut
    assert info2.cost_after >= 0.98 * info2.cost_before  # little left to gain
    lineage = as_plan(refined_arrays(again, path2, info2)).meta.refine
    assert lineage["source_refine"] == again.meta.refine


def test_subgoal_refinement_without_shortcuts(refiner, split_plan):
    """Optimising the subgoals of the split path itself (no shortcut): it keeps its three
    edges and endpoints, moves the intermediate subgoals or the durations, is strictly
    cheaper (the input comes back only when nothing beat it), and is what REACHABLE says:
    the refined nodes and durations, evaluated again from the plan's first hand state, give
    its cost; the plan passes check."""
    plan, _ = split_plan
    r = refiner.refine(plan, RefineSettings(iterations=2, seed=1, shortcut=False), check=False)
    path, info = r.path, r.info
    assert "shortcut" not in info.stages
    assert info.changed, info.stages
    assert info.edges_after == SPLIT and path.n_edges == SPLIT
    assert info.cost_after < info.cost_before, info.stages
    assert info.cost_after == pytest.approx(path.cost)
    np.testing.assert_array_equal(path.nodes_pos[[0, -1]], plan.nodes.pos[[0, -1]])
    np.testing.assert_array_equal(path.nodes_rot[[0, -1]], plan.nodes.rot[[0, -1]])
    before = path_of_plan(plan, refiner.W)
    moved = np.abs(path.nodes_pos[1:-1] - before.nodes_pos[1:-1]).max()
    turned = np.abs(path.nodes_rot[1:-1] - before.nodes_rot[1:-1]).max()
    retimed = np.abs(path.dT - before.dT).max()
    assert max(moved, turned, retimed) > 1e-6, (moved, turned, retimed)
    cost, _ = refiner.evaluate(
        path.nodes_pos[None], path.nodes_rot[None], path.dT[None], plan.samples.q[0]
    )
    assert cost[0] == pytest.approx(path.cost, rel=1e-9)
    arrays = as_plan(refined_arrays(plan, path, info))
    checks = check_plan(arrays)
    assert all(c.ok for c in checks), [c.line() for c in checks if not c.ok]


def test_plate_margin_is_kept(refiner, split_plan):
    """With ``plate_margin`` every new edge keeps its contacts that far inside the plates (and
    the refiner's own parameters are as they were afterwards)."""
    plan, _ = split_plan
    before = float(refiner.params.plate_margin)
    margin = 0.004  # [m]
    r = refiner.refine(plan, RefineSettings(iterations=2, seed=2, plate_margin=margin))
    info = r.info
    assert float(refiner.params.plate_margin) == before
    assert info.changed and info.cost_after <= info.cost_before
    m = margins(check_plan(as_plan(r.arrays)))
    assert info.margins_after == m  # the refiner's own check saw the same numbers
    half = np.asarray(MODEL.plate_size)[:, :2] / 2
    assert m["ok"] and m["plate"] >= margin / half.max() - 1e-9


def test_a_refined_plan_that_fails_check_is_dropped(refiner, split_plan, monkeypatch):
    """The policy every refinement shares (``plan --refine``, ``refine``, ``sweep --refine``,
    :func:`refine_plan`: all go through Refiner.refine): a refined plan that fails check where
    its input passed is dropped for the input's path, and says which check rejected it. Here
    check is made to fail the one check on any refined plan (its meta has ``refine``)."""
    import dataclasses

    import jaxmanip.check as check_module

    real = check_module.check_plan

    def strict(plan):
        checks = real(plan)
        if plan.meta.refine is not None:
            checks[-1] = dataclasses.replace(checks[-1], ok=False)
        return checks

    monkeypatch.setattr(check_module, "check_plan", strict)
    plan, _ = split_plan
    r = refiner.refine(plan, RefineSettings(iterations=0), source="split.npz")
    name = real(plan)[-1].name
    assert r.info.rejected_by_check == [name] and not r.info.changed
    assert r.path.n_edges == r.info.edges_after == SPLIT
    assert r.info.cost_after == r.info.cost_before == pytest.approx(r.path.cost)
    assert r.info.margins_after == r.info.margins_before and r.info.check_ok
    want = plan.to_arrays()
    for k in SAMPLE_KEYS + ("mode", "nodes_pos", "nodes_rot"):
        np.testing.assert_array_equal(r.arrays[k], want[k])
    meta = as_plan(r.arrays).meta.refine
    assert meta["rejected_by_check"] == [name] and meta["changed"] is False
    # without the rejection the same settings shorten the path: the rejection did the keeping
    monkeypatch.setattr(check_module, "check_plan", real)
    kept = refiner.refine(plan, RefineSettings(iterations=0))
    assert kept.info.changed and kept.info.rejected_by_check is None and kept.info.check_ok
    assert kept.path.n_edges < SPLIT


def test_margins_are_the_checks_numbers(split_plan):
    """The margins come from check_plan's numbers: torque and joint margins equal their
    definitions on the plan's own arrays."""
    plan = split_plan[0]
    m = margins(check_plan(plan))
    assert m["ok"] and all(m[k] is not None for k in ("cone_N", "plate", "joint_rad", "torque"))
    assert 0 < m["plate"] < 1 and m["cone_N"] > -1e-9
    eff, lo, hi = (np.asarray(a) for a in (MODEL.effort, MODEL.lower, MODEL.upper))
    q = plan.samples.q
    np.testing.assert_allclose(m["torque"], 1 - np.max(np.abs(plan.samples.tau) / eff), rtol=1e-12)
    np.testing.assert_allclose(m["joint_rad"], np.min(np.minimum(q - lo, hi - q)), rtol=1e-12)


def test_set_config_keeps_the_program(refiner):
    """Another config's numbers reuse the compiled program; a shape-deciding key is refused."""
    import dataclasses

    from jaxmanip.errors import JaxmanipError

    other = dataclasses.replace(CFG, contact=dataclasses.replace(CFG.contact, friction=0.45))
    try:
        refiner.set_config(other)
        assert float(refiner.params.solver.mu) == 0.45
        steps = dataclasses.replace(CFG, trajectory=dataclasses.replace(CFG.trajectory, steps=31))
        with pytest.raises(JaxmanipError, match="build a new Refiner"):
            refiner.set_config(steps)
    finally:
        refiner.set_config(CFG)
    assert float(refiner.params.solver.mu) == CFG.contact.friction


def test_settings_are_validated():
    from jaxmanip.errors import JaxmanipError

    with pytest.raises(JaxmanipError, match="iterations"):
        RefineSettings(iterations=-1)
    with pytest.raises(JaxmanipError, match="sigma"):
        RefineSettings(sigma=0.0)
    with pytest.raises(JaxmanipError, match="batch"):
        Refiner(CFG, MODEL, batch=2)


# ------------------------------------------------------------------------- CLI


@pytest.mark.parametrize("command", ["refine", "plan", "sweep"])
def test_cli_help(command, capsys):
    from jaxmanip.cli import main

    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0 and "--iterations" in capsys.readouterr().out


def test_cli_bad_input(tmp_path, capsys):
    from jaxmanip.cli import main

    out = str(tmp_path / "r.npz")
    assert main(["refine", str(tmp_path / "missing.npz"), "--out", out]) == 2
    assert "plan file not found" in capsys.readouterr().err
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    assert main(["refine", str(tmp_path / "bad.npz"), "--out", out]) == 2
    assert "not a readable .npz" in capsys.readouterr().err
    assert main(["refine", str(tmp_path / "bad.npz"), "--out", out, "--iterations", "-2"]) == 2
    assert "--iterations must be >= 0, got -2" in capsys.readouterr().err
    assert main(["refine", str(tmp_path / "bad.npz"), "--out", out, "--refine-batch", "1"]) == 2
    assert "--refine-batch must be >= 3, got 1" in capsys.readouterr().err
    assert main(["refine", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "no" / "x")]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["plan", "--refine", "--iterations", "-1"]) == 2
    assert "--iterations" in capsys.readouterr().err
    assert not (tmp_path / "r.npz").exists()
    line = one_line_error(run_cli(["refine", "x.npz", "--out", out, "--seed", "-1"], timeout=120))
    assert "--seed must be >= 0, got -1" in line


def test_cli_refine_writes_a_checked_plan(tmp_path, split_plan):
    """``jaxmanip refine`` end to end on the split plan (a subprocess: compiles REACHABLE for
    its own batch size once, through the shared persistent cache when warm)."""
    plan, _ = split_plan
    src = tmp_path / "split.npz"
    write_plan(src, plan.to_arrays())
    out = tmp_path / "refined.npz"
    r = run_cli(["refine", str(src), "--out", str(out), "--iterations", "2", "--refine-batch", "4"])
    assert r.returncode == 0, r.stderr
    assert "edges 3 -> 1" in r.stdout and "refined: check passes" in r.stdout, r.stdout
    ref = read_plan(out)
    assert ref.meta.refine["source"] == "split.npz"
    assert ref.meta.refine["margins_after"]["ok"]  # check_plan, as `jaxmanip check` runs it
    for k in SAMPLE_KEYS:
        assert getattr(ref.samples, k).shape[0] == ref.samples.t.shape[0]


@pytest.mark.slow
def test_plan_and_sweep_refine_end_to_end(tmp_path):
    """``jaxmanip plan --refine`` on the +-45 deg task: the refined plan is no costlier, passes
    check and, where MuJoCo is installed, replay; ``sweep --refine`` records cost and edges
    before and after. Batch 4 throughout: the programs of this module and test_tree, loaded
    from the persistent compilation cache when warm."""
    from _planner_cases import write_config

    cfg = write_config(tmp_path)
    out = tmp_path / "p.npz"
    opts = ["--refine", "--refine-batch", "4", "--iterations", "4"]
    r = run_cli(["plan", "--config", str(cfg), "--seed", "1", *opts, "--out", str(out)], 1200)
    assert r.returncode == 0, r.stderr
    assert "refined: check passes" in r.stdout, r.stdout
    ref = read_plan(out)
    info = ref.meta.refine
    assert info["cost_after"] <= info["cost_before"] and info["margins_after"]["ok"]
    assert info["settings"]["seed"] == 1 and info["source"] is None
    # what `jaxmanip check` exits 0 on (jaxmanip/cli/plan.py: every check of check_plan on the
    # file read back), in this process: the command itself is test_cli_planner's
    # test_plan_then_check (a CLI process more cost ~10 s on 2 cores)
    failed = [c.line() for c in check_plan(read_plan(out)) if not c.ok]
    assert failed == [], failed
    res = tmp_path / "r.jsonl"
    r = run_cli(["sweep", "--config", str(cfg), "--seeds", "1", *opts, "--out", str(res)], 1200)
    assert r.returncode == 0, r.stderr
    (rec,) = [json.loads(line) for line in res.read_text().splitlines()]
    keys = ("cost_before", "cost_after", "edges_before", "edges_after")
    assert all(rec["refine"][k] == info[k] for k in keys), (rec["refine"], info)
    assert rec["refine"]["check_ok"] is True
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return
    # what `jaxmanip replay` exits 0 on (jaxmanip/cli/view.py: the nominal replay with the
    # plan's own [replay] settings within tolerance), in this process: the command itself is
    # test_replay's test_cli_replays_and_writes_json
    from jaxmanip import sim

    rep, _ = sim.replay(read_plan(out))  # settings: the plan's config's, as the command's
    assert rep["within"], sim.format_report(rep)
