"""The visual record of a MuJoCo replay (jaxmanip.viz.record_replay, replay_figure).

Two replays: a planned seed of the paper task (tests/_planner_cases.py; slow, it plans), which
replays to the end, and test_viz's synthetic plan, which MuJoCo drops about halfway (fast). The
.rrd is read back with rerun's own reader (test_viz.read_rrd): the entities, one simulated frame
per plan sample reached (two samples of a node share one state) and the last state, the plan at
every sample, the logged values against the trace and the report; the PNG size is read from its
IHDR chunk, the figure drawn from a report round-tripped through JSON (NaN written as null).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rerun")
pytest.importorskip("matplotlib")

from test_viz import column, png_size, read_rrd, synthetic_arrays, times  # noqa: E402

from jaxmanip.errors import JaxmanipError  # noqa: E402
from jaxmanip.io.planfile import plan_arrays, read_plan, write_plan  # noqa: E402
from jaxmanip.sim import replay, series  # noqa: E402
from jaxmanip.viz import record_replay, replay_figure, replay_frames  # noqa: E402

SEED = 1  # the 45-deg paper task: RRR RRR RRR RSR (a sliding edge to shade)

SIM = ("object", "hand/links", "hand/plates", "hand/skeleton", "contacts/points", "contacts/forces")


def ns(seconds) -> list[int]:
    return np.round(np.atleast_1d(seconds) * 1e9).astype(np.int64).tolist()


def json_round_trip(report: dict) -> dict:
    """The report as ``jaxmanip replay --json`` writes it (cli._write_json: NaN as null) and
    json.load reads it back (strictly: no NaN left)."""
    import tempfile

    from jaxmanip.cli import _write_json

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "replay.json"
        _write_json(path, report)
        text = path.read_text()
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))


def truncate(trace, m: int):
    """The trace's first ``m`` steps (m + 1 states), as if it had dropped there."""
    states = ("time", "object_pos", "object_rot", "q")
    steps = ("normal_force", "force", "contact_point", "touching", "slip", "torque", "edge")
    return dataclasses.replace(
        trace,
        **{k: getattr(trace, k)[: m + 1] for k in states},
        **{k: getattr(trace, k)[:m] for k in steps},
        sample=np.minimum(trace.sample, m),
        dropped_at=float(trace.time[m]),
    )


def rows(ents, path) -> int:
    """Rows of an entity's temporal data (its static SeriesLines row left out)."""
    return len(times(ents[path], "time"))


def scalars(ents, path) -> np.ndarray:
    return np.array([v[0] for v in column(ents[path], "Scalars:scalars")])


@pytest.fixture(scope="session")
def planned(tmp_path_factory):
    """(plan, report, trace): seed SEED planned, written, read back and replayed."""
    from _planner_cases import CFG, MODEL

    from jaxmanip.planning.tree import Planner

    (result,) = Planner(CFG, MODEL, batch=1).run([SEED])
    assert result.success
    path = tmp_path_factory.mktemp("replay") / "plan.npz"
    write_plan(path, plan_arrays(result, CFG, MODEL))
    plan = read_plan(path)
    report, trace = replay(plan)
    assert trace.dropped_at is None and np.asarray(plan.edges.mode).any()
    return plan, report, trace


@pytest.fixture(scope="module")
def dropped(tmp_path_factory):
    """(plan, report, trace) of the synthetic plan, which the simulated hand drops."""
    path = tmp_path_factory.mktemp("replay") / "synthetic.npz"
    write_plan(path, synthetic_arrays())
    plan = read_plan(path)
    report, trace = replay(plan)
    assert trace.dropped_at is not None and trace.time[-1] < plan.samples.t[-1]
    return plan, report, trace


def check_recording(ents, plan, report, trace):
    """What every replay recording holds, whether or not the replay reached the end."""
    K, F = plan.samples.contact_point.shape[:2]
    fingers = [f"f{i + 1}" for i in range(F)]
    states, alive = replay_frames(plan, trace)
    want = {"/info", "/world", "/world/plan/trail", "/world/sim/trail"}
    want |= {f"/world/{w}/{p}" for w in ("sim", "plan") for p in SIM}
    want |= {"/plots/position_error", "/plots/orientation_error"}
    want |= {f"/plots/normal_force/{f}/{w}" for f in fingers for w in ("sim", "plan")}
    want |= {f"/plots/slip/{f}" for f in fingers}
    missing = want - set(ents)
    assert not missing, sorted(missing)
    # the simulation: once per state drawn (every plan sample reached, and the last state)
    assert states[-1] == len(trace.time) - 1
    assert set(states[:-1]) == set(trace.sample[alive]) - {states[-1]}
    for p in SIM[:4]:
        assert sorted(times(ents[f"/world/sim/{p}"], "time")) == ns(trace.time[states]), p
    centers = [c[0] for c in column(ents["/world/sim/object"], "Ellipsoids3D:centers")]
    np.testing.assert_allclose(centers, trace.object_pos[states], atol=1e-6)
    (trail,) = column(ents["/world/sim/trail"], "LineStrips3D:strips")[0]
    assert len(trail) == len(states)
    # simulated forces: the touching plates', arrows ending at their contact points
    j = np.minimum(states, len(trace.force) - 1)
    pts = column(ents["/world/sim/contacts/points"], "Points3D:positions")
    origins = column(ents["/world/sim/contacts/forces"], "Arrows3D:origins")
    vectors = column(ents["/world/sim/contacts/forces"], "Arrows3D:vectors")
    assert len(pts) == len(origins) == len(vectors) == len(states)
    for r, jr in enumerate(j):
        on = np.all(np.isfinite(trace.contact_point[jr]), axis=1)
        assert len(pts[r]) == len(origins[r]) == on.sum()
        if on.any():
            np.testing.assert_allclose(pts[r], trace.contact_point[jr][on], atol=1e-6)
            end = np.asarray(origins[r]) + np.asarray(vectors[r])
            np.testing.assert_allclose(end, trace.contact_point[jr][on], atol=1e-6)
            ratio = np.linalg.norm(vectors[r], axis=1) / np.linalg.norm(trace.force[jr][on], axis=1)
            assert np.allclose(ratio, ratio[0], rtol=1e-5)  # one scale for all arrows
    # the plan: at every sample, to the end
    for p in SIM:
        assert rows(ents, f"/world/plan/{p}") == K, p
    centers = [c[0] for c in column(ents["/world/plan/object"], "Ellipsoids3D:centers")]
    np.testing.assert_allclose(centers, plan.samples.object_pos, atol=1e-6)
    assert len(column(ents["/world/plan/contacts/forces"], "Arrows3D:origins")[0]) == F
    # time series: errors at the plan samples reached, simulated forces and slip every step
    ser = report["series"]
    err = np.asarray(ser["pos_err"], float)
    ok = alive & np.isfinite(err)
    assert sorted(times(ents["/plots/position_error"], "time")) == ns(plan.samples.t[ok])
    np.testing.assert_allclose(scalars(ents, "/plots/position_error"), err[ok] * 1e3, rtol=1e-6)
    rot = np.asarray(ser["rot_err_deg"], float)
    np.testing.assert_allclose(scalars(ents, "/plots/orientation_error"), rot[ok], rtol=1e-6)
    fn_plan = np.einsum("kfa,kfa->kf", plan.samples.contact_force, plan.samples.contact_normal)
    N = len(trace.normal_force)
    for i, f in enumerate(fingers):
        assert rows(ents, f"/plots/normal_force/{f}/sim") == N
        np.testing.assert_allclose(
            scalars(ents, f"/plots/normal_force/{f}/sim"), trace.normal_force[:, i], atol=1e-9
        )
        np.testing.assert_allclose(
            scalars(ents, f"/plots/normal_force/{f}/plan"), fn_plan[:, i], atol=1e-9
        )
        np.testing.assert_allclose(
            scalars(ents, f"/plots/slip/{f}"), trace.slip[:, i] * 1e3, atol=1e-9
        )
    assert max(times(ents[f"/plots/slip/{fingers[0]}"], "time")) < ns(trace.time[-1])[0] + 1
    # one timeline
    assert times(ents["/world/sim/object"], "sample") == []


# ----------------------------------------------------------------------------- a full replay


@pytest.mark.slow
def test_record_replay(planned, tmp_path):
    plan, report, trace = planned
    path = tmp_path / "replay.rrd"
    record_replay(plan, trace, report, path)
    assert not list(tmp_path.glob(".tmp-*"))
    ents = read_rrd(path)
    check_recording(ents, plan, report, trace)
    K, E = len(plan.samples.t), plan.edges.mode.shape[0]
    # each plan sample reached, once per state: a node's two samples (edge end, next start) share
    states, alive = replay_frames(plan, trace)
    assert alive.all() and len(states) == K - (E - 1)
    assert rows(ents, "/world/sim/object") == K - (E - 1)
    assert rows(ents, "/plots/position_error") == K
    assert "/world/sim/dropped" not in ents


@pytest.mark.slow
def test_record_truncated_replay(planned, tmp_path):
    """A trace cut halfway (as a drop would) records what exists: the simulation up to the cut,
    the plan to its end; a report whose series still runs to the end is cut too."""
    plan, report, trace = planned
    m = (len(trace.time) - 1) // 2
    half = truncate(trace, m)
    path = tmp_path / "half.rrd"
    record_replay(plan, half, report, path)
    ents = read_rrd(path)
    check_recording(ents, plan, report, half)
    states, alive = replay_frames(plan, half)
    assert 0 < alive.sum() < len(plan.samples.t) and states[-1] == m
    assert max(times(ents["/world/sim/object"], "time")) == ns(trace.time[m])[0]
    assert rows(ents, "/plots/position_error") == alive.sum()
    assert rows(ents, "/world/plan/object") == len(plan.samples.t)
    assert times(ents["/world/sim/dropped"], "time") == ns([trace.time[m]])
    # and with the series of the cut trace, as replay would report it
    record_replay(plan, half, {**report, "series": series(plan, half)}, tmp_path / "h2.rrd")
    assert rows(read_rrd(tmp_path / "h2.rrd"), "/plots/position_error") == alive.sum()


@pytest.mark.slow
def test_replay_figure_from_json(planned, tmp_path):
    plan, report, _ = planned
    rep = json_round_trip(report)
    replay_figure(plan, rep, tmp_path / "replay.png", size=(733, 517))
    assert png_size(tmp_path / "replay.png") == (733, 517)
    replay_figure(plan, rep, tmp_path / "default.png")
    assert png_size(tmp_path / "default.png") == (1200, 900)
    assert not list(tmp_path.glob(".tmp-*"))


# ----------------------------------------------------------------------------- a drop (fast)


def test_record_dropped_replay(dropped, tmp_path):
    plan, report, trace = dropped
    record_replay(plan, trace, report, tmp_path / "drop.rrd")
    ents = read_rrd(tmp_path / "drop.rrd")
    check_recording(ents, plan, report, trace)
    _, alive = replay_frames(plan, trace)
    assert not alive.all()
    (label,) = column(ents["/world/sim/dropped"], "Points3D:labels")
    assert label == [f"dropped at t = {trace.dropped_at:.3f} s"]
    assert max(times(ents["/world/sim/object"], "time")) == ns(trace.time[-1])[0]


def test_replay_figure_of_a_drop_from_json(dropped, tmp_path):
    plan, report, _ = dropped
    rep = json_round_trip(report)
    assert None in rep["series"]["pos_err"] and rep["pos_err_final"] is None
    replay_figure(plan, rep, tmp_path / "drop.png", size=(640, 480), dpi=80)
    assert png_size(tmp_path / "drop.png") == (640, 480)


def test_replay_figure_bad_input(dropped, tmp_path):
    plan, report, _ = dropped
    short = {**report, "series": {k: v[:-1] for k, v in report["series"].items()}}
    with pytest.raises(JaxmanipError, match="does not match the plan"):
        replay_figure(plan, short, tmp_path / "x.png")
    with pytest.raises(JaxmanipError, match="no usable series"):
        replay_figure(plan, {}, tmp_path / "x.png")
    with pytest.raises(JaxmanipError, match="does not exist"):
        replay_figure(plan, report, tmp_path / "nope" / "x.png")
    assert not list(tmp_path.glob("*.png"))
